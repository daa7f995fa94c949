"""What the start from rest costs: the first 2 s of the protocol's runs against the rest.

For each policy, the protocol's runs (from standing, deterministic policy, the env it was trained
in; 10 s here) at 0.4, 0.7, 1.0 and 1.5 m/s. Per target: the max |roll| and |pitch| in the first
2 s and after them, the time of the whole run's max |roll|; the mean pitch after 2 s (a constant
lean, which ``R_balance``, a penalty on the rates, does not see); the yaw at 0.5 s and its mean
|yaw| over the first 2 s and after; the tracking error the first 2 s add to a 50 s protocol run
(their summed error / 5000 steps); and the first swing: which legs are in the air first and the
mean T' over the first 0.15 s. Writes the record ``start_from_rest`` (``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/start_from_rest.py go1_track go1_level
"""

from __future__ import annotations

import numpy as np

from _runner import Bench
from hopftrack.env.config import CONTROL_HZ
from hopftrack.evaluate.protocol import START_SECONDS, run_policy
from hopftrack.robot.model import LEGS

BENCH = Bench(__file__, __doc__)
SPEEDS = (0.4, 0.7, 1.0, 1.5)
PROTOCOL_STEPS = 50 * CONTROL_HZ


def start(policy, seconds: float = 10.0) -> list[dict]:
    s = run_policy(policy, np.array(SPEEDS), seconds)
    k = int(round(START_SECONDS * CONTROL_HZ))
    rows = []
    for i, target in enumerate(SPEEDS):
        roll, pitch, yaw = np.abs(s["roll"][:, i]), s["pitch"][:, i], s["yaw"][:, i]
        err = np.abs(s["v_robot"][:, i] - target)
        air = s["foot_contact"][5, i] < 0.5  # 50 ms in: which feet the first swing lifted
        rows.append({
            "target": target,
            "max_roll_start": float(roll[:k].max()), "max_roll_after": float(roll[k:].max()),
            "max_roll_at_s": float(np.argmax(roll) / CONTROL_HZ),
            "max_pitch_start": float(np.abs(pitch[:k]).max()), "max_pitch_after": float(np.abs(pitch[k:]).max()),
            "mean_pitch_after": float(pitch[k:].mean()),
            "yaw_at_0.5s": float(yaw[int(0.5 * CONTROL_HZ)]),
            "mean_abs_yaw_start": float(np.abs(yaw[:k]).mean()), "mean_abs_yaw_after": float(np.abs(yaw[k:]).mean()),
            "start_error_in_50s_run": float(err[:k].sum() / PROTOCOL_STEPS),
            "first_swing_legs": [leg for leg, a in zip(LEGS, air) if a],
            "first_swing_period": float(s["period"][: int(0.15 * CONTROL_HZ), i].mean()),
            "fell": bool(not s["alive"][-1, i]),
        })
    return rows


def main(argv=None) -> int:
    args = BENCH.parse(BENCH.parser(policies="positional"), argv)
    result = {}
    for name, policy in BENCH.policies(args.policies):
        rows = start(policy)
        result[name] = rows
        for r in rows:
            print(f"{name} {r['target']:.1f} m/s: roll max {r['max_roll_start']:.3f} in the first 2 s "
                  f"(at {r['max_roll_at_s']:.2f} s), {r['max_roll_after']:.3f} after; pitch {r['max_pitch_start']:.3f} / "
                  f"{r['max_pitch_after']:.3f} (mean after {r['mean_pitch_after']:+.3f}); yaw at 0.5 s "
                  f"{r['yaw_at_0.5s']:+.3f}, mean |yaw| {r['mean_abs_yaw_start']:.3f} / {r['mean_abs_yaw_after']:.3f}; "
                  f"start adds {r['start_error_in_50s_run']:.4f} m/s to a 50 s run; first swing "
                  f"{'+'.join(r['first_swing_legs']) or 'none'}, T' {r['first_swing_period']:.3f} s")
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
