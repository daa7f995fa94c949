"""Conditions the robustness suite does not hold, at speeds and seeds it does not use.

``hopftrack eval --suite robust`` is what the issues measure; a policy (or a training recipe)
chosen on it can fit it. This bench checks the choice on conditions held out from it: other
latencies, frictions, payloads, servo gains and motor strengths, pushes in between and beyond
the suite's, and combinations, at the target speeds 0.3, 0.7, 1.1 and 1.4 m/s, 20 s from
standing, ``--seeds`` seeds (the env's seed sets the push directions and times). Per condition:
the tracking error (mean over speeds and seeds; the metrics stop at a fall) and the falls.
Writes the record ``unseen_<label>`` (``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/unseen_conditions.py --policy go1_robust_fp
    .venv/bin/python bench/unseen_conditions.py --policy runs/x/policy --label x --speed-integral 2.0
"""

from __future__ import annotations

import os

import numpy as np

from _runner import Bench
from hopftrack.evaluate.protocol import check_seconds
from hopftrack.evaluate.robustness import fixed_condition, push_condition, robustness_suite
from hopftrack.errors import UsageError

BENCH = Bench(__file__, __doc__)
SPEEDS = (0.3, 0.7, 1.1, 1.4)


def _fixed(**values) -> dict:
    """The randomisation fields ``values`` held at one value each (a degenerate range)."""
    out = {}
    for name, v in values.items():
        out |= fixed_condition(name, [v, v])
    return out


#: (name, env overrides): none of them is a condition of the suite.
CONDITIONS = (
    ("latency 30 ms", _fixed(latency_steps=3)),
    ("friction 0.6", _fixed(friction=0.6)),
    ("friction 0.3", _fixed(friction=0.3)),
    ("payload +1.5 kg", _fixed(payload=1.5)),
    ("payload +5 kg", _fixed(payload=5.0)),
    ("kp x 0.8, kd x 0.8", _fixed(kp_scale=0.8, kd_scale=0.8)),
    ("kp x 1.25, kd x 0.75", _fixed(kp_scale=1.25, kd_scale=0.75)),
    ("motor strength x 0.85", _fixed(motor_strength=0.85)),
    ("centre of mass 3 cm off", {"randomization.com_offset": 0.03}),
    ("observation noise x 1.5", {"randomization.obs_noise": 1.5}),
    ("push 0.75 m/s, any direction", push_condition(0.75, "any", 4.0)),
    ("push 1.2 m/s fore-aft", push_condition(1.2, "longitudinal", 4.0)),
    ("friction 0.5 + 2 kg + 20 ms", _fixed(friction=0.5, payload=2.0, latency_steps=2)),
    ("kp x 0.85 + noise x 1 + push 0.5 m/s any", _fixed(kp_scale=0.85, kd_scale=0.85)
     | {"randomization.obs_noise": 1.0} | push_condition(0.5, "any")),
)


def main(argv=None) -> int:
    ap = BENCH.parser(policies="option", name=None)
    ap.add_argument("--label", default=None, help="the record is unseen_LABEL (default: the policy's folder name)")
    ap.add_argument("--seeds", type=int, default=2, help="seeds per condition (default 2)")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--speed-integral", type=float, default=None,
                    help="evaluate with env.command.speed_integral_gain set to this (without retraining)")
    args = BENCH.parse(ap, argv)
    if not 1 <= args.seeds <= 100:
        raise UsageError(f"--seeds {args.seeds}: give 1 to 100 seeds")
    check_seconds(args.seconds)
    if args.speed_integral is not None and not (np.isfinite(args.speed_integral) and args.speed_integral >= 0):
        raise UsageError(f"--speed-integral {args.speed_integral}: give a gain >= 0 (1/s)")
    policy = BENCH.policy(args.policy)
    label = args.label or os.path.basename(os.path.normpath(policy.source)).replace("policy", "") or "policy"
    extra = {} if args.speed_integral is None else {"command.speed_integral_gain": args.speed_integral}
    rows = []
    conditions = tuple((name, overrides | extra) for name, overrides in CONDITIONS)
    # one suite per seed: the conditions that draw nothing share env batches (their numbers as alone)
    suites = [robustness_suite(policy, SPEEDS, args.seconds, seed=100 + s, conditions=conditions)["conditions"]
              for s in range(args.seeds)]
    for j, (name, overrides) in enumerate(CONDITIONS):
        runs = [suite[j] for suite in suites]
        err = float(np.mean([r["tracking_error"] for r in runs]))
        falls = int(sum(r["falls"] for r in runs))
        rows.append({"condition": name, "overrides": overrides, "tracking_error": err, "falls": falls,
                     "per_seed": [r["tracking_error"] for r in runs]})
        print(f"  {name:<46} tracking error {err:.3f} m/s, falls {falls} of {len(SPEEDS) * args.seeds}", flush=True)
    out = {"policy": policy.source, "speeds": list(SPEEDS), "seeds": args.seeds, "seconds": args.seconds,
           "speed_integral_gain": args.speed_integral, "conditions": rows,
           "tracking_error_mean": float(np.mean([r["tracking_error"] for r in rows])),
           "falls": int(sum(r["falls"] for r in rows))}
    print(f"mean {out['tracking_error_mean']:.3f} m/s, falls {out['falls']}")
    BENCH.save(args, out, name=args.name or f"unseen_{label}")
    return 0


if __name__ == "__main__":
    BENCH.run(main)
