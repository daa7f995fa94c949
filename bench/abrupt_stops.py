"""Stops at full speed: a command that drops from a running speed straight to 0 (stand).

For each policy and each running speed (1.5, 1.4, 1.2 m/s), 30 robots start standing, run at
that speed for 5 s and get the stand command at 5.00, 5.01, ..., 5.29 s (30 points spread over
the gait cycle, whose period is about 0.3 s), then 3 s more; the number that fell. The range
suite steps 1.5 -> 0 once per policy; this is the same stop at every phase of the stride.
Writes bench/results/abrupt_stops.json.

    .venv/bin/python bench/abrupt_stops.py go1_track go1_robust_fp
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from hopftrack.evaluate.protocol import run_policy
from hopftrack.errors import exit_code_of
from hopftrack.files import atomic_write_json
from hopftrack.learn.policy import load_policy

OUT = os.path.join(os.path.dirname(__file__), "results")
SPEEDS = (1.5, 1.4, 1.2)
PHASES = 30


def falls_on_stop(policy, speed: float, hold: float = 5.0, after: float = 3.0) -> int:
    t_stop = hold + np.arange(PHASES) * 0.01
    s = run_policy(policy, np.full(PHASES, speed), hold + after,
                   schedule=lambda t: np.where(t < t_stop - 1e-9, speed, 0.0))
    return int((~s["alive"][-1]).sum())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", help="policies (folders or shipped names)")
    ap.add_argument("--out", default=os.path.join(OUT, "abrupt_stops.json"))
    args = ap.parse_args(argv)
    result = {}
    for name in args.policies:
        policy = load_policy(name)
        lo, hi = policy.config.env.command.speed_range
        falls = {str(v): falls_on_stop(policy, v) for v in SPEEDS if lo <= v <= hi}
        result[name] = falls
        print(f"{name}: falls of {PHASES} stops from " + ", ".join(f"{v} m/s: {n}" for v, n in falls.items()))
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    atomic_write_json(args.out, {"phases": PHASES, "speeds": list(SPEEDS), "falls": result})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(exit_code_of(main, os.path.basename(__file__)))
