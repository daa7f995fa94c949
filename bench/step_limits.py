"""What a step between targets asks of the robot: is a slow step the policy's or the physics'?

The range suite's settling time (``hopftrack.env.metrics.recovery_time``: the 0.3 s trailing
mean of v_x within 0.05 m/s of the new target, over a window wholly after the step) has a floor
set by the acceleration alone. A speed that ramps at a constant ``a`` from the old target to the
new one settles at the first ``T >= 0.3 s`` whose window mean is within the tolerance; this bench
computes that ``T(a)`` and the acceleration the 0.5 s goal needs for each of the suite's steps,
and measures the policy's own acceleration (80 % of the change over the 10-90 % rise time of
the 0.1 s running mean of v_x). Per step it reports the settling time measured,
the floor at the policy's own acceleration, and the acceleration the goal needs. Writes the
record ``step_limits`` (``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/step_limits.py go1_range go1_track
"""

from __future__ import annotations

import numpy as np

from _runner import Bench
from hopftrack.env.config import CONTROL_HZ
from hopftrack.env.metrics import recovery_time
from hopftrack.evaluate.speed_range import STEP_SPEEDS, step_runs

BENCH = Bench(__file__, __doc__)
HOLD = 5.0
DT = 1.0 / CONTROL_HZ


def ramp_settle(v0: float, v1: float, accel: float, seconds: float = 5.0) -> float | None:
    """Settling time of a speed that ramps from v0 to v1 at ``accel`` (m/s^2) and stays there."""
    t = np.arange(1, int(round(seconds * CONTROL_HZ)) + 1) * DT
    v = v0 + np.sign(v1 - v0) * np.minimum(accel * t, abs(v1 - v0))
    return recovery_time(v, v1, 0, DT)


def needed_accel(v0: float, v1: float, goal: float = 0.5) -> float:
    """The least constant acceleration whose ramp settles within ``goal`` s (bisection)."""
    lo, hi = 0.01, 100.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        t = ramp_settle(v0, v1, mid)
        lo, hi = (lo, mid) if t is not None and t <= goal + 1e-9 else (mid, hi)
    return hi


def step_limits(policy) -> list[dict]:
    pairs, s, k = step_runs(policy, STEP_SPEEDS, HOLD)  # the range suite's step runs
    rows = []
    for i, (a, b) in enumerate(pairs):
        # the policy's own acceleration: 80 % of the change over its 10-90 % rise time (0.1 s running mean)
        v = np.convolve(s["v_robot"][k:, i], np.ones(10) / 10, mode="valid")
        frac = (v - a) / (b - a)
        rise = float((np.argmax(frac >= 0.9) - np.argmax(frac >= 0.1)) * DT) if (frac >= 0.9).any() else None
        accel = None if not rise else 0.8 * abs(b - a) / rise
        rows.append({"from": a, "to": b, "settle_s": recovery_time(s["v_robot"][:, i], b, k, DT),
                     "rise_10_90_s": rise, "accel_m_s2": accel,
                     "floor_at_own_accel_s": None if accel is None else ramp_settle(a, b, accel),
                     "accel_for_goal_m_s2": needed_accel(a, b)})
    return rows


def main(argv=None) -> int:
    args = BENCH.parse(BENCH.parser(policies="positional"), argv)
    result = {"goal_s": 0.5, "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        rows = step_limits(policy)
        result["policies"][name] = rows
        for r in rows:
            settle = "never" if r["settle_s"] is None else f"{r['settle_s']:.2f} s"
            own = ("no 10-90 % rise" if r["accel_m_s2"] is None else
                   f"own acceleration {r['accel_m_s2']:.1f} m/s^2 (rise {r['rise_10_90_s']:.2f} s, ramp floor "
                   f"{r['floor_at_own_accel_s']:.2f} s)")
            print(f"{name} {r['from']:.1f} -> {r['to']:.1f} m/s: settles {settle}; {own}; the 0.5 s goal "
                  f"needs {r['accel_for_goal_m_s2']:.1f} m/s^2")
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
