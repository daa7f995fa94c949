"""Tracking error against training steps: evaluates every policy snapshot of a run.

    .venv/bin/python bench/eval_curve.py --run runs/go1-full [--seconds 50]

A run keeps snapshots when trained with ``snapshot_every`` > 0. Each snapshot gets the paper's
protocol (6 targets x ``--seconds``). Writes the record ``eval_curve`` (``--name``) of
bench/results/results.jsonl and the figure bench/results/eval_curve.png (``--plot``), with the
training curve (history.json, noisy policy, random targets) drawn beside it.
"""

from __future__ import annotations

import json
import os

import numpy as np

from _runner import BENCH_DIR, Bench
from hopftrack.errors import UsageError
from hopftrack.evaluate.protocol import check_seconds, evaluate
from hopftrack.files import atomic_savefig, writable_file

BENCH = Bench(__file__, __doc__)


def main(argv=None) -> int:
    p = BENCH.parser()
    p.add_argument("--run", required=True)
    p.add_argument("--seconds", type=float, default=50.0)
    p.add_argument("--plot", default=os.path.join(BENCH_DIR, "results", "eval_curve.png"), help="the figure (PNG)")
    args = BENCH.parse(p, argv)
    check_seconds(args.seconds)
    writable_file(args.plot, "--plot", ".png")
    snap_dir = os.path.join(args.run, "snapshots")
    snaps = sorted(os.listdir(snap_dir)) if os.path.isdir(snap_dir) else []
    if not snaps:
        raise UsageError(f"no snapshots in {snap_dir}: train with snapshot_every > 0")
    rows = []
    for s in snaps:
        r = evaluate(BENCH.policy(os.path.join(snap_dir, s)), seconds=args.seconds)
        rows.append({"env_steps": int(s), "tracking_error": r["tracking_error"], "yaw_deviation": r["yaw_deviation"],
                     "falls": r["falls"], "per_speed": [x["tracking_error"] for x in r["speeds"]]})
        print(f"{int(s):>9d} steps: tracking error {r['tracking_error']:.3f} m/s, yaw deviation "
              f"{r['yaw_deviation']:.3f} rad, falls {r['falls']}, worst bucket {max(rows[-1]['per_speed']):.3f}")
    hist_path = os.path.join(args.run, "history.json")
    hist = json.load(open(hist_path)) if os.path.isfile(hist_path) else []
    BENCH.save(args, {"run": args.run, "seconds": args.seconds, "evaluations": rows})

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    if hist:
        steps = np.array([h["env_steps"] for h in hist])
        err = np.array([h["tracking_error"] for h in hist])
        k = max(1, len(err) // 50)
        ax.plot(steps[k - 1:], np.convolve(err, np.ones(k) / k, "valid"), color="0.6",
                label="training (stochastic policy, random targets)")
    ax.plot([r["env_steps"] for r in rows], [r["tracking_error"] for r in rows], "o-",
            label=f"eval protocol (deterministic, 6 targets x {args.seconds:g} s)")
    ax.plot([r["env_steps"] for r in rows], [max(r["per_speed"]) for r in rows], "s--", ms=3,
            label="eval: worst target")
    ax.axhline(0.041, color="red", ls=":", label="paper: 0.041 m/s")
    ax.axvline(800_000, color="k", ls=":", lw=0.8, label="paper's budget")
    ax.set_ylim(0, max(0.3, 1.1 * max(r["tracking_error"] for r in rows[1:] or rows)))
    ax.set_xlabel("environment steps")
    ax.set_ylabel("tracking error [m/s]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    atomic_savefig(fig, args.plot)
    print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    BENCH.run(main)
