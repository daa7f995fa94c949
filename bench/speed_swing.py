"""How a policy's tracking error splits into a steady bias and the in-stride speed swing.

For each policy, 20 s runs from standing at 0.4, 0.8, 1.0 and 1.2 m/s (deterministic policy, the
env it was trained in); over the last 15 s: the tracking error (mean |v_x - v_T|), the bias
(mean v_x - v_T), the swing (standard deviation of v_x), the share of the swing's power within
0.3 Hz of the TG's step frequencies (1, 2 and 4 / T'), and the mean T'. A bias is what an outer
loop removes (``env.command.speed_integral_gain``); a swing locked to the gait is what it cannot.
Writes the record ``speed_swing`` (``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/speed_swing.py go1_robust_fp go1_full
"""

from __future__ import annotations

import numpy as np

from _runner import Bench
from hopftrack.evaluate.protocol import run_policy

BENCH = Bench(__file__, __doc__)
SPEEDS = (0.4, 0.8, 1.0, 1.2)


def swing(policy, seconds: float = 20.0, skip: float = 5.0) -> list[dict]:
    s = run_policy(policy, np.array(SPEEDS), seconds)
    k = int(skip * 100)
    rows = []
    for i, target in enumerate(SPEEDS):
        v = s["v_robot"][k:, i]
        period = float(s["period"][k:, i].mean())
        power = np.abs(np.fft.rfft(v - v.mean())) ** 2
        freq = np.fft.rfftfreq(v.size, 0.01)
        gait = np.zeros_like(freq, bool)
        for m in (1, 2, 4):
            gait |= np.abs(freq - m / period) < 0.3
        rows.append({"target": target, "tracking_error": float(np.mean(np.abs(v - target))),
                     "bias": float(v.mean() - target), "swing_std": float(v.std()),
                     "gait_band_share": float(power[gait].sum() / power.sum()), "period": period,
                     "fell": bool(not s["alive"][-1, i])})
    return rows


def main(argv=None) -> int:
    args = BENCH.parse(BENCH.parser(policies="positional"), argv)
    result = {}
    for name, policy in BENCH.policies(args.policies):
        rows = swing(policy)
        result[name] = rows
        for r in rows:
            print(f"{name} {r['target']:.1f} m/s: error {r['tracking_error']:.3f}, bias {r['bias']:+.3f}, "
                  f"swing std {r['swing_std']:.3f} ({r['gait_band_share']:.0%} at the step frequencies), "
                  f"T' {r['period']:.3f} s")
    BENCH.save(args, {"speeds": list(SPEEDS), "policies": result})
    return 0


if __name__ == "__main__":
    BENCH.run(main)
