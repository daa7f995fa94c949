"""Push recovery as a distribution: the robustness suite's four push conditions over several seeds.

The suite (``hopftrack eval --suite robust``, seed 0) reports the longest recovery of its 72
pushes; the robustness goal is <= 1.0 s. One long push decides that number, and which push
is long depends on the push directions the env's seed draws (each push is +-y or +-x at random).
This bench reruns the suite's push conditions (0.5 and 1.0 m/s, sideways and fore-aft, every
5 s, at the six protocol speeds, 20 s from standing) with ``--seeds`` seeds and reports, per
policy: the longest recovery per seed, the share of all pushes that take over ``--limit`` s
(a fall counts as unrecovered), the 95th percentile and the mean, and the falls. Recovery is
``hopftrack.env.metrics.recovery_time`` (the 0.3 s running mean of v_x back within 0.05 m/s of
the target). Writes the record ``push_recovery`` (``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/push_recovery.py go1_track go1_level --seeds 5
"""

from __future__ import annotations

import numpy as np

from _runner import Bench, check_positive
from hopftrack.errors import UsageError
from hopftrack.evaluate.robustness import CONDITIONS, robustness_suite

BENCH = Bench(__file__, __doc__)
PUSHES = tuple(c for c in CONDITIONS if c[0].startswith("push"))


def push_recovery(policy, seeds: int, limit: float) -> dict:
    per_seed, recoveries, falls = [], [], 0
    for seed in range(seeds):
        r = robustness_suite(policy, conditions=PUSHES, seed=seed)
        per_seed.append(r["recovery_max_s"])
        falls += r["falls"]
        recoveries += [x for c in r["conditions"] for row in c["speeds"] for x in row.get("recovery_s", [])]
    rec = np.array([np.inf if x is None else x for x in recoveries])
    done = rec[np.isfinite(rec)]
    return {"recovery_max_per_seed": per_seed, "pushes": int(rec.size), "unrecovered": int(np.sum(~np.isfinite(rec))),
            "share_over_limit": float(np.mean(rec > limit)), "p95_s": float(np.percentile(rec, 95)),
            "mean_s": float(done.mean()) if done.size else None, "falls": int(falls)}


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional")
    ap.add_argument("--seeds", type=int, default=5, help="env seeds 0..N-1 (default 5)")
    ap.add_argument("--limit", type=float, default=1.0, help="recovery time (s) a push should not exceed (default 1.0)")
    args = BENCH.parse(ap, argv)
    if args.seeds < 1:
        raise UsageError(f"--seeds {args.seeds}: give at least 1")
    check_positive(args.limit, "--limit", "number of seconds, e.g. 1.0")
    result = {"seeds": args.seeds, "limit_s": args.limit, "conditions": [name for name, _ in PUSHES], "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        r = push_recovery(policy, args.seeds, args.limit)
        result["policies"][name] = r
        worst = ", ".join("fell" if m is None else f"{m:.2f}" for m in r["recovery_max_per_seed"])
        print(f"{name}: longest recovery per seed {worst}; {r['share_over_limit']:.1%} of {r['pushes']} pushes over "
              f"{args.limit:g} s; p95 {r['p95_s']:.2f} s, mean {r['mean_s']:.2f} s; falls {r['falls']}")
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
