"""The stumble reflex as a probe: a policy's weights, unchanged, with the ``stumble_reflex``
controller term added (``configure``'s ``env.control.terms``) in each of six settings, on the
terrain suite's parts 2 and 3 (``evaluate.terrain.special``: 8 runs of 30 s on 8 cm steps at
0.5 m/s, 10 runs of 30 s on stairs with 10 cm risers at 0.4 m/s), beside the policy without it;
and how often the reflex fires on flat ground (the share of control steps a leg is "stumbled",
per leg, at 0.2-1.5 m/s for 10 s) with the default setting. docs/terrain.md quotes it.

    .venv/bin/python bench/stumble_probe.py --policy go1_sense
"""

from __future__ import annotations

import numpy as np

from _runner import Bench
from hopftrack.evaluate.protocol import run_policy
from hopftrack.evaluate.terrain import special
from hopftrack.learn.policy import Policy

BENCH = Bench(__file__, __doc__)
SETTINGS = ({"hold": 0.0}, {"hold": 0.0, "knee": 0.25}, {"hold": 0.0, "knee": 0.6, "force": 40.0}, {},
            {"knee": 0.7, "end": 0.9}, {"knee": 0.25})
FLAT_SPEEDS = (0.2, 0.5, 0.8, 1.0, 1.2, 1.5)


def with_reflex(policy, params: dict) -> Policy:
    """The policy's weights with the reflex term (``params``) added to its controller."""
    terms = dict(policy.config.env.control.terms) | {"stumble_reflex": params}
    return policy.with_changes(**{"env.control.terms": terms})


def flat_triggers(policy, seconds: float = 10.0) -> list[float]:
    count = {"stumbled": np.zeros(4), "steps": 0}

    def on_step(k, env):
        st = env.control.state["stumbled"]
        count["stumbled"] += st.sum(0)
        count["steps"] += st.shape[0]

    run_policy(policy, np.array(FLAT_SPEEDS), seconds, on_step=on_step)
    return (count["stumbled"] / count["steps"]).tolist()


def main(argv=None) -> int:
    ap = BENCH.parser(policies="option", default_policy="go1_sense")
    args = BENCH.parse(ap, argv)
    base = BENCH.policy(args.policy)
    result = {"policy": args.policy, "without": special(base), "settings": []}
    print(f"without the reflex: {result['without']['steps']}, {result['without']['stairs']}", flush=True)
    for params in SETTINGS:
        r = special(with_reflex(base, params))
        result["settings"].append({"params": params, **r})
        print(f"reflex {params}: steps {r['steps']['crossings']} crossings, {r['steps']['falls']} falls; "
              f"stairs {r['stairs']['successes']}/{r['stairs']['runs']}", flush=True)
    result["flat_stumbled_share_per_leg"] = flat_triggers(with_reflex(base, {}))
    print(f"flat ground, default setting: share of steps stumbled per leg {result['flat_stumbled_share_per_leg']}")
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
