"""Stops at full speed: a command that drops from a running speed straight to 0 (stand).

For each policy and each running speed (1.5, 1.4, 1.2 m/s), 30 robots start standing, run at
that speed for 5 s and get the stand command at 5.00, 5.01, ..., 5.29 s (30 points spread over
the gait cycle, whose period is about 0.3 s), then 3 s more; the number that fell. The range
suite steps 1.5 -> 0 once per policy; this is the same stop at every phase of the stride.
Writes the record ``abrupt_stops`` (``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/abrupt_stops.py go1_track go1_robust_fp
"""

from __future__ import annotations

import numpy as np

from _runner import Bench
from hopftrack.evaluate.protocol import run_policy

BENCH = Bench(__file__, __doc__)
SPEEDS = (1.5, 1.4, 1.2)
PHASES = 30


def falls_on_stop(policy, speed: float, hold: float = 5.0, after: float = 3.0) -> int:
    t_stop = hold + np.arange(PHASES) * 0.01
    s = run_policy(policy, np.full(PHASES, speed), hold + after,
                   schedule=lambda t: np.where(t < t_stop - 1e-9, speed, 0.0))
    return int((~s["alive"][-1]).sum())


def main(argv=None) -> int:
    args = BENCH.parse(BENCH.parser(policies="positional"), argv)
    result = {}
    for name, policy in BENCH.policies(args.policies):
        lo, hi = policy.config.env.command.speed_range
        falls = {str(v): falls_on_stop(policy, v) for v in SPEEDS if lo <= v <= hi}
        result[name] = falls
        print(f"{name}: falls of {PHASES} stops from " + ", ".join(f"{v} m/s: {n}" for v, n in falls.items()))
    BENCH.save(args, {"phases": PHASES, "speeds": list(SPEEDS), "falls": result})
    return 0


if __name__ == "__main__":
    BENCH.run(main)
