"""The protocol at 24 targets between and beside the range suite's: does a policy hold its heading
and its speed where it was not measured?

For each policy, 50 s protocol runs (from standing, deterministic policy, the env it was trained
in) at 0.03-0.17 m/s (dense: slow walking is where a policy's gait changes) and at the midpoints
0.25, 0.35, ..., 1.45 m/s. Per target: the tracking error, the yaw deviation (mean |yaw -
yaw(0)|), and after the first 2 s the speed's standard deviation, the mean A_h' and each foot's share
of time on the ground (an uneven gait shows there);
per policy: the mean and max of the first two, the targets whose yaw deviation is over
``--yaw-limit`` (0.03 rad: four times the goal of 0.007), and the falls. Writes the record
``between_targets`` (``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/between_targets.py go1_track go1_level
"""

from __future__ import annotations

import numpy as np

from _runner import Bench
from hopftrack.errors import UsageError
from hopftrack.env.config import CONTROL_HZ
from hopftrack.evaluate.protocol import START_SECONDS, run_policy
from hopftrack.env.metrics import run_metrics
from hopftrack.robot.model import LEGS

BENCH = Bench(__file__, __doc__)
SPEEDS = (0.03, 0.05, 0.07, 0.09, 0.095, 0.1, 0.105, 0.11, 0.13, 0.15, 0.17) + tuple(
    round(0.25 + 0.1 * k, 2) for k in range(13))


def between(policy, seconds: float = 50.0) -> list[dict]:
    lo, hi = policy.config.env.command.speed_range
    speeds = np.array([v for v in SPEEDS if lo <= v <= hi])
    s = run_policy(policy, speeds, seconds)
    k = int(round(START_SECONDS * CONTROL_HZ))  # the speed's spread is taken after the start from rest
    rows = []
    for i, v in enumerate(speeds):
        m = run_metrics(s["v_robot"][:, i], v, s["yaw"][:, i], s["roll"][:, i], s["pitch"][:, i])
        rows.append({"target": float(v), "tracking_error": m["tracking_error"], "yaw_deviation": m["yaw_deviation"],
                     "speed_std_after_start": float(s["v_robot"][k:, i].std()),
                     "amplitude_after_start": float(s["amplitude"][k:, i].mean()),
                     "foot_contact_share": dict(zip(LEGS, s["foot_contact"][k:, i].mean(axis=0).round(3).tolist())),
                     "final_yaw": float(s["yaw"][-1, i]), "fell": bool(not s["alive"][-1, i])})
    return rows


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional")
    ap.add_argument("--yaw-limit", type=float, default=0.03, help="yaw deviation (rad) that counts as losing the heading")
    args = BENCH.parse(ap, argv)
    if not np.isfinite(args.yaw_limit) or args.yaw_limit <= 0:
        raise UsageError(f"--yaw-limit {args.yaw_limit}: give a positive number of radians, e.g. 0.03")
    result = {"speeds": list(SPEEDS), "yaw_limit": args.yaw_limit, "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        rows = between(policy)
        err, yaw = [r["tracking_error"] for r in rows], [r["yaw_deviation"] for r in rows]
        lost = [(r["target"], round(r["yaw_deviation"], 3)) for r in rows if r["yaw_deviation"] > args.yaw_limit]
        summary = {"tracking_error_mean": float(np.mean(err)), "tracking_error_max": float(np.max(err)),
                   "yaw_deviation_mean": float(np.mean(yaw)), "yaw_deviation_max": float(np.max(yaw)),
                   "heading_lost": lost, "falls": int(sum(r["fell"] for r in rows))}
        result["policies"][name] = {"summary": summary, "rows": rows}
        print(f"{name}: tracking error {summary['tracking_error_mean']:.4f} mean, {summary['tracking_error_max']:.3f} max; "
              f"yaw {summary['yaw_deviation_mean']:.4f} mean, {summary['yaw_deviation_max']:.3f} max; "
              f"heading lost (yaw > {args.yaw_limit:g} rad) at {lost or 'no target'}; falls {summary['falls']}")
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
