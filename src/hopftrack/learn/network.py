"""The actor and critic networks: rsl_rl ``MLPModel`` specs built from ``PolicyNetConfig``.

Inference (``hopftrack.learn.policy``) and training (``hopftrack.learn.trainer``) both build
their networks here, so loading a policy never imports the trainer.
"""

from __future__ import annotations

import contextlib
import io

import torch
from tensordict import TensorDict

from hopftrack.learn.config import PolicyNetConfig

#: rsl_rl observation groups: the actor and the critic both see the full observation.
OBS_GROUPS = {"actor": ["policy"], "critic": ["critic"]}


def mlp_spec(net: PolicyNetConfig) -> dict:
    """rsl_rl's critic spec (an MLPModel with observation normalisation)."""
    from rsl_rl.models import MLPModel

    return {"class_name": MLPModel, "hidden_dims": list(net.hidden_dims), "activation": "elu",
            "obs_normalization": True}


def actor_spec(net: PolicyNetConfig) -> dict:
    """rsl_rl's actor spec: the MLP with a Gaussian head of scalar std ``init_std``."""
    return mlp_spec(net) | {"distribution_cfg": {"class_name": "GaussianDistribution",
                                                 "init_std": net.init_std, "std_type": "scalar"}}


def observation_td(obs: torch.Tensor) -> TensorDict:
    """The TensorDict rsl_rl's models read: the same observation for both groups."""
    return TensorDict({"policy": obs, "critic": obs}, batch_size=[obs.shape[0]])


def build_actor(net: PolicyNetConfig, obs_dim: int, action_dim: int) -> torch.nn.Module:
    spec = actor_spec(net)
    cls = spec.pop("class_name")
    with contextlib.redirect_stdout(io.StringIO()):
        return cls(observation_td(torch.zeros(1, obs_dim)), OBS_GROUPS, "actor", action_dim, **spec)
