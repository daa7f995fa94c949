"""The validation score that picks the shipped seed of a steering recipe (declared before any seed
was scored on the steer suite): commands that are in no suite, ``--seconds`` each (15), the first
2 s left out; per command the yaw-rate error (heading change / time vs the command), the lateral
and the forward error of the means; the score is their sum, averaged over the commands (a fall
scores 1). The recipe ships the median seed.

    .venv/bin/python bench/steer_validation.py runs/steer/s0/policy runs/steer/s1/policy runs/steer/s2/policy
"""

from __future__ import annotations

import numpy as np

from _runner import Bench, check_positive, median_policy
from hopftrack.env.config import CONTROL_HZ
from hopftrack.errors import UsageError
from hopftrack.evaluate.steer import check_steering, run_commands, window_metrics

BENCH = Bench(__file__, __doc__)
VALIDATION = ((0.25, 0.0, 0.7), (0.75, 0.0, -1.2), (0.0, 0.0, 0.9), (0.0, -0.3, 0.0), (0.6, 0.25, 0.0),
              (0.45, 0.0, 0.0), (1.15, 0.0, 0.0), (0.35, -0.15, -0.6))


def score(policy, seconds: float) -> dict:
    cmds = np.array(VALIDATION)
    s = run_commands(policy, len(cmds), seconds, lambda k, odo: cmds.T, seed=11)
    rows = []
    for i, c in enumerate(cmds):
        m = window_metrics(s, i, 2 * CONTROL_HZ, len(s["yaw"]), c)
        rows.append(1.0 if m["fell"] else m["yaw_rate_error"] + m["lateral_error"] + m["forward_error"])
    return {"score": float(np.mean(rows)), "per_command": [float(r) for r in rows]}


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional")
    ap.add_argument("--seconds", type=float, default=15.0, help="seconds per command (default 15)")
    args = BENCH.parse(ap, argv)
    check_positive(args.seconds, "--seconds", "number of seconds, e.g. 15")
    if args.seconds <= 3.0:
        raise UsageError(f"--seconds {args.seconds:g}: give more than 3 s (the first 2 s are left out)")
    result = {"commands": [list(c) for c in VALIDATION], "seconds": args.seconds, "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        check_steering(policy)
        result["policies"][name] = r = score(policy, args.seconds)
        print(f"{name}: validation score {r['score']:.4f}")
    result["median"] = median_policy(result["policies"])
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
