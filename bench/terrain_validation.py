"""The validation score that picks the shipped seed of a terrain recipe (declared before any seed
was scored on the terrain suite or the flat suites): runs that are in no suite, ``--seconds``
each (15), on other ground (the suite's ground drawn from another seed) at levels and speeds
the suite does not use, and on flat ground at speeds the protocol does not use.

Per run the mean |v - v_T| along the ground (``Terrain.speed_along_ground``; a fall scores 1);
the score is the mean over the terrain runs plus the mean over the flat runs (the flat task
counts as much as all the terrain). The recipe ships the median seed.

    .venv/bin/python bench/terrain_validation.py runs/terrain/s0/policy runs/terrain/s1/policy runs/terrain/s2/policy
"""

from __future__ import annotations

import numpy as np

from _runner import Bench, check_positive, median_policy
from hopftrack.evaluate.terrain import run_on_terrain

BENCH = Bench(__file__, __doc__)
TYPES = ("slope", "rough", "steps", "stairs")
LEVELS = (4, 8)
SPEEDS = (0.3, 0.7, 1.1)
FLAT_SPEEDS = (0.3, 0.5, 0.7, 0.9, 1.1, 1.3)
SEED = 101


def score(policy, seconds: float) -> dict:
    cells = [(t, lv, v) for t in TYPES for lv in LEVELS for v in SPEEDS] + [("flat", 0, v) for v in FLAT_SPEEDS]
    kinds, levels, speeds = zip(*cells)
    s = run_on_terrain(policy, kinds, levels, speeds, seconds, seed=SEED)
    errors = []
    for i, v in enumerate(speeds):
        alive = s["alive"][:, i]
        fell = not alive[-1] or bool(s["policy_failed"][i])
        errors.append(1.0 if fell else float(np.mean(np.abs(s["v_ground"][:, i] - v))))
    errors = np.array(errors)
    flat = np.array([k == "flat" for k in kinds])
    return {"score": float(errors[~flat].mean() + errors[flat].mean()), "terrain": float(errors[~flat].mean()),
            "flat": float(errors[flat].mean()), "falls": int(np.sum(errors == 1.0)),
            "per_run": [[k, int(lv), float(v), float(e)] for (k, lv, v), e in zip(cells, errors)]}


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional")
    ap.add_argument("--seconds", type=float, default=15.0, help="seconds per run (default 15)")
    args = BENCH.parse(ap, argv)
    check_positive(args.seconds, "--seconds", "number of seconds, e.g. 15")
    result = {"types": TYPES, "levels": LEVELS, "speeds": SPEEDS, "flat_speeds": FLAT_SPEEDS, "seed": SEED,
              "seconds": args.seconds, "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        result["policies"][name] = r = score(policy, args.seconds)
        print(f"{name}: validation score {r['score']:.4f} (terrain {r['terrain']:.4f}, flat {r['flat']:.4f}, "
              f"falls {r['falls']})")
    result["median"] = median_policy(result["policies"])
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
