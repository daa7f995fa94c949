"""Which inputs a policy's actor reads: per observation channel, the mean L2 norm of the first
layer's weight columns over that channel's inputs (the inputs are normalised, so the norms
compare across channels). A channel added by fine-tuning starts at 0 (``learn.network.grow_inputs``);
docs/terrain.md quotes how far the foot force channels grew.

    .venv/bin/python bench/actor_inputs.py runs/touch/s0/policy runs/touch/s1/policy
"""

from __future__ import annotations

import numpy as np
import torch

from _runner import Bench
from hopftrack.env.observation import obs_layout, obs_slices

BENCH = Bench(__file__, __doc__)


def input_norms(policy) -> dict[str, float]:
    """Channel name -> mean column norm of the actor's first linear layer over its inputs."""
    first = next(m for m in policy.actor.modules() if isinstance(m, torch.nn.Linear))
    w = first.weight.detach().numpy()
    slices = obs_slices(obs_layout(policy.config.env))
    return {name: float(np.linalg.norm(w[:, sl], axis=0).mean()) for name, sl in slices.items()}


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional")
    args = BENCH.parse(ap, argv)
    result = {"policies": {}}
    for name, policy in BENCH.policies(args.policies):
        result["policies"][name] = norms = input_norms(policy)
        print(f"{name}: " + ", ".join(f"{k} {v:.3f}" for k, v in norms.items()), flush=True)
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
