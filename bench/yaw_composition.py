"""Where the yaw deviation comes from: a drift off the heading, or the swing within each stride?

The protocol's yaw deviation is the mean |yaw(t) - yaw(0)| of a 50 s run. For each policy, at the
range suite's targets (0, 0.1, ..., 1.5 m/s; from standing, deterministic policy, the env it was
trained in), this splits it after the start (the first 2 s, ``START_SECONDS``) into

- the *drift*: the mean |1 s running mean of the yaw| (what a heading loop can remove), and the
  signed mean of the yaw;
- the *in-stride swing*: the standard deviation of the yaw about that running mean, and the
  frequency that holds most of its power (a trot's swing sits at 1 / T');

and reports the start's share (mean |yaw| of the first 2 s) and the mean of the paper's yaw-rate
term ``R_ori = exp(-24 |omega_z - omega_cmd|)`` after the start (1: no yaw-rate error). ``--heading-tau`` reruns every
policy with the heading correction's time constant set to each value given (0: off), to see
whether the loop's gain moves either part. Writes the record ``yaw_composition`` (``--name``) of
bench/results/results.jsonl.

    .venv/bin/python bench/yaw_composition.py go1_track go1_level --heading-tau 0.05,0.1,0.2
"""

from __future__ import annotations

import numpy as np

from _runner import Bench
from hopftrack.env.config import CONTROL_HZ
from hopftrack.errors import UsageError
from hopftrack.evaluate.protocol import START_SECONDS, evaluation_env, run_policy
from hopftrack.env.metrics import running_mean

BENCH = Bench(__file__, __doc__)
SPEEDS = tuple(round(0.1 * k, 1) for k in range(16))


def composition(policy, seconds: float = 50.0, heading_tau: float | None = None) -> list[dict]:
    lo, hi = policy.config.env.command.speed_range
    speeds = np.array([v for v in SPEEDS if lo - 1e-9 <= v <= hi + 1e-9])
    env_cfg = None if heading_tau is None else evaluation_env(policy, **{"action.heading_correction_tau": heading_tau})
    s = run_policy(policy, speeds, seconds, env_cfg=env_cfg, reward_terms=("ori",))
    k, w = int(round(START_SECONDS * CONTROL_HZ)), CONTROL_HZ
    rows = []
    for i, v in enumerate(speeds):
        yaw = s["yaw"][:, i]
        after = yaw[k:]
        slow = running_mean(after, w)[w - 1:]  # the 1 s trailing means over whole windows
        swing = after[w - 1:] - slow
        power = np.abs(np.fft.rfft(after - after.mean())) ** 2
        freq = np.fft.rfftfreq(after.size, 1.0 / CONTROL_HZ)
        rows.append({
            "target": float(v), "yaw_deviation": float(np.abs(yaw).mean()),
            "start_mean_abs_yaw": float(np.abs(yaw[:k]).mean()),
            "mean_abs_yaw_after": float(np.abs(after).mean()), "mean_yaw_after": float(after.mean()),
            "drift": float(np.abs(slow).mean()), "swing_std": float(swing.std()),
            "swing_frequency_hz": float(freq[1:][np.argmax(power[1:])]),
            "stride_frequency_hz": float(1.0 / s["period"][k:, i].mean()),
            "mean_r_ori_after": float(s["reward_ori"][k:, i].mean()),
            "fell": bool(not s["alive"][-1, i]),
        })
    return rows


def _taus(text: str | None) -> list[float | None]:
    if text is None:
        return [None]
    try:
        taus = [float(t) for t in text.split(",")]
    except ValueError:
        raise UsageError(f"--heading-tau {text!r}: give comma-separated seconds, e.g. 0.05,0.1,0.2") from None
    if any(not np.isfinite(t) or t < 0 for t in taus):
        raise UsageError(f"--heading-tau {text!r}: each time constant must be >= 0 s (0: the correction off)")
    return taus


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional")
    ap.add_argument("--heading-tau", help="comma-separated heading-correction time constants (s) to rerun with "
                                          "(default: each policy's own)")
    args = BENCH.parse(ap, argv)
    taus = _taus(args.heading_tau)
    result = {"speeds": list(SPEEDS), "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        for tau in taus:
            label = name if tau is None else f"{name} tau={tau:g}"
            rows = composition(policy, heading_tau=tau)
            summary = {key: float(np.mean([r[key] for r in rows]))
                       for key in ("yaw_deviation", "drift", "swing_std", "start_mean_abs_yaw", "mean_r_ori_after")}
            result["policies"][label] = {"summary": summary, "rows": rows}
            print(f"{label}: yaw deviation {summary['yaw_deviation']:.4f} (range mean); after the start: drift "
                  f"{summary['drift']:.4f}, in-stride swing std {summary['swing_std']:.4f}; first 2 s "
                  f"{summary['start_mean_abs_yaw']:.4f}; R_ori {summary['mean_r_ori_after']:.2f}")
            for r in rows:
                print(f"  {r['target']:.1f} m/s: yaw dev. {r['yaw_deviation']:.4f} = start {r['start_mean_abs_yaw']:.4f} "
                      f"(2 s) + after {r['mean_abs_yaw_after']:.4f} (mean {r['mean_yaw_after']:+.4f}, drift "
                      f"{r['drift']:.4f}, swing std {r['swing_std']:.4f} at {r['swing_frequency_hz']:.1f} Hz; "
                      f"1/T' {r['stride_frequency_hz']:.1f} Hz; R_ori {r['mean_r_ori_after']:.2f})")
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
