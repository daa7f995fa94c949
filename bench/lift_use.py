"""Where a policy that sets the TG's knee lift (``env.tg.lift_range``) lifts: each policy on each
terrain type of a preset's curriculum (flat, slope, rough, steps, stairs) held at ``--level``, at ``--speeds``,
``--episodes`` runs each (one training episode, the suite's fall criterion; the ground of each
run drawn from its own seed). Per run, the knee lift A_k' the TG swung with, averaged over the
control steps the robot was up; per ground and speed, the median over the runs and the 10th-90th
percentile range of the per-step values, and the falls. A policy with the fixed lift reads its
A_k throughout. Writes the record ``lift_use`` of bench/results/results.jsonl and the figure
``--plot`` (A_k' against the target speed, a line per ground, a panel per policy).

    .venv/bin/python bench/lift_use.py runs/x/policy --level 6 --speeds 0.2,0.4,0.6,0.8,1.0
"""

from __future__ import annotations

import os

import numpy as np

from _runner import BENCH_DIR, Bench, check_positive, episode_ends, terrain_cells
from hopftrack.env.config import CONTROL_HZ
from hopftrack.errors import UsageError
from hopftrack.evaluate.protocol import evaluation_env, run_policy
from hopftrack.evaluate.terrain import SUITE_FALL
from hopftrack.files import atomic_savefig, writable_file

BENCH = Bench(__file__, __doc__)
GROUNDS = ("flat", "slope", "rough", "steps", "stairs")


def lift_runs(policy, terrain: dict, level: int, speeds, episodes: int, seed: int = 7) -> dict:
    """Every ground x speed x episode in one batch: {ground: {speed: summary}}."""
    cells = [(g, v) for g in GROUNDS for v in speeds for _ in range(episodes)]
    steps = policy.config.env.episode.length
    cfg = evaluation_env(policy, terrain=terrain | {"curriculum": False}, **SUITE_FALL)
    lift = np.zeros((steps + 1, len(cells)))
    x = np.zeros((steps + 1, len(cells)))

    def setup(env):
        env.terrain.hold([g for g, _ in cells], level, seed=seed)

    def on_step(k, env):
        lift[min(k, steps)] = env.control.knee_lift
        x[min(k, steps)] = env.state.base_pos[:, 0]

    s = run_policy(policy, np.array([v for _, v in cells]), steps / CONTROL_HZ, env_cfg=cfg, seed=seed,
                   on_step=on_step, setup=setup)
    out: dict = {g: {} for g in GROUNDS}
    ends = episode_ends(s["alive"], x)
    for g in GROUNDS:
        for v in speeds:
            idx = [i for i, c in enumerate(cells) if c == (g, v)]
            per_run = [float(lift[1:ends[i][1] + 1, i].mean()) for i in idx]
            every = np.concatenate([lift[1:ends[i][1] + 1, i] for i in idx])
            out[g][f"{v:g}"] = {"knee_lift": round(float(np.median(per_run)), 4),
                                "p10_p90": [round(float(q), 4) for q in np.percentile(every, [10, 90])],
                                "runs": len(idx), "falls": int(sum(ends[i][2] for i in idx))}
    return out


def plot(result: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["policies"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.6), sharey=True, squeeze=False)
    for ax, name in zip(axes[0], names):
        for g, cells in result["policies"][name].items():
            v = [float(k) for k in cells]
            k = [c["knee_lift"] for c in cells.values()]
            lo = [c["p10_p90"][0] for c in cells.values()]
            hi = [c["p10_p90"][1] for c in cells.values()]
            (line,) = ax.plot(v, k, marker="o", label=g)
            ax.fill_between(v, lo, hi, color=line.get_color(), alpha=0.12)
        ax.set_title(os.path.basename(os.path.normpath(name)), fontsize=9)
        ax.set_xlabel("target speed [m/s]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("knee lift A_k' [rad]")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"knee lift the policy sets, level {result['level']} ground (band: 10-90 % of steps)", fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, path)


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional")
    ap.add_argument("--config", default="robust_terrain_lift", help="the preset or file whose terrain is used")
    ap.add_argument("--level", type=int, default=6, help="the terrain level the lanes are held at (default 6)")
    ap.add_argument("--speeds", default="0.2,0.4,0.6,0.8,1.0", help="comma-separated target speeds, m/s")
    ap.add_argument("--episodes", type=int, default=3, help="runs per ground and speed (default 3)")
    ap.add_argument("--plot", default=os.path.join(BENCH_DIR, "results", "lift_use.png"), help="the figure (PNG)")
    args = BENCH.parse(ap, argv)
    check_positive(args.episodes, "--episodes", "number of runs per ground and speed, e.g. 3")
    writable_file(args.plot, "--plot", ".png")
    terrain, _, speeds = terrain_cells(args.config, "0", args.speeds)
    level = args.level
    if not 0 <= level < terrain.levels:
        raise UsageError(f"--level {level}: give a level in 0..{terrain.levels - 1}")
    result = {"config": args.config, "level": level, "speeds": speeds, "episodes": args.episodes, "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        cells = lift_runs(policy, terrain.to_dict(), level, speeds, args.episodes)
        result["policies"][name] = cells
        print(f"{name}: median knee lift A_k' (rad) per target speed {', '.join(f'{v:g}' for v in speeds)} m/s")
        for g, row in cells.items():
            print(f"  {g:>7}  " + "  ".join(f"{c['knee_lift']:.3f}" + (f" ({c['falls']} fell)" if c["falls"] else "")
                                            for c in row.values()), flush=True)
    plot(result, args.plot)
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
