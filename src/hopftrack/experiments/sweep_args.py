"""``hopftrack sweep``'s own flags, apart from :mod:`hopftrack.experiments.sweep` so that building
the CLI's parser (``hopftrack --help``) imports neither torch nor Ray."""

from __future__ import annotations


def add_arguments(p) -> None:
    """``hopftrack sweep``'s own flags (the configuration flags are the CLI's)."""
    p.add_argument("--trials", type=int, default=8, help="number of Tune trials (points of the space)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per trial (0, 1, ...); the objective is their mean")
    p.add_argument("--params", default=None,
                   help="comma-separated names of the space to search (default: all; see docs/sweep.md)")
    p.add_argument("--out", default="runs/sweep", help="folder for sweep.json, sweep.md, best_config.json, tune/")
    p.add_argument("--eval-seconds", type=float, default=50.0, help="seconds per target of the protocol (paper: 50)")
    p.add_argument("--address", default=None, help="join an existing Ray cluster (e.g. auto); default: a local one")
    p.add_argument("--cpus-per-trial", type=int, default=1, help="CPUs (and physics threads) of one trial")
    p.add_argument("--concurrency", type=int, default=None, help="most trials at once (default: as many as fit)")
    p.add_argument("--search-seed", type=int, default=0, help="seed of Optuna's sampler")
    p.add_argument("--force", action="store_true", help="write into --out even if it is not empty and was not "
                   "written by hopftrack (no .hopftrack marker); nothing is deleted")
    p.add_argument("--config", default=None,
                   help="JSON object (inline or a file) of fixed config fields for every trial (not searched)")
