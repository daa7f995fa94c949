"""The actor and critic networks: rsl_rl ``MLPModel`` specs built from ``PolicyNetConfig``.

Inference (``hopftrack.learn.policy``) and training (``hopftrack.learn.trainer``) both build
their networks here, so loading a policy never imports the trainer.
"""

from __future__ import annotations

import contextlib
import io

import numpy as np

import torch
from tensordict import TensorDict

from hopftrack.learn.config import PolicyNetConfig

#: rsl_rl's ``EmpiricalNormalization`` eps: it normalises ``(x - mean) / (std + eps)``.
NORMALIZER_EPS = 1e-2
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


def grow_inputs(state: dict, old_layout, new_layout, grown=("prev_action",)) -> dict:
    """An actor's weights (``state_dict``) for an observation with more channels: the columns of
    the first layer and of the observation normaliser moved to where ``new_layout`` (name, size,
    ...) puts the channels of ``old_layout``; a new channel starts with weight 0 (the actor acts
    as before on it), normaliser mean 0 and std 1. Fine-tuning a forward-only policy into a
    steering one keeps its gait. A channel named in ``grown`` may be longer than the source's
    (prev_action, when the action gains a TG parameter): its first values keep their columns,
    the new ones start as a new channel. ValueError if a channel of the old layout is missing or
    resized otherwise."""
    old = {row[0]: row[1] for row in old_layout}
    new_dim = sum(row[1] for row in new_layout)
    old_dim = sum(old.values())
    src, dst, i, j = [], [], 0, 0
    starts = {}
    for name, n, *_ in old_layout:
        starts[name] = i
        i += n
    for name, n, *_ in new_layout:
        if name in old:
            if old[name] != n and not (name in grown and old[name] < n):
                raise ValueError(f"channel {name} has {old[name]} values in the source, {n} here")
            src += range(starts[name], starts[name] + old[name])
            dst += range(j, j + old[name])
        j += n
    if len(src) != old_dim:
        raise ValueError("the source observation has channels this one lacks")
    out = {}
    for key, t in state.items():
        if t.ndim >= 1 and t.shape[-1] == old_dim and ("obs_normalizer" in key or key.endswith("0.weight")):
            fill = 1.0 if key.endswith(("_std", "_var")) else 0.0
            g = torch.full((*t.shape[:-1], new_dim), fill, dtype=t.dtype)
            g[..., dst] = t[..., src]
            out[key] = g
        else:
            out[key] = t
    return out


def _output_layer(state: dict) -> tuple[str, str]:
    """The keys of the MLP's last layer's weight and bias in an actor's ``state_dict``."""
    last = max((key for key in state if key.startswith("mlp.") and key.endswith(".weight")),
               key=lambda key: int(key.split(".")[1]))
    return last, last[: -len("weight")] + "bias"


def grow_outputs(state: dict, old_dim: int, new_dim: int, std: float) -> dict:
    """An actor's weights (``state_dict``) for an action with more values after its ``old_dim``
    (a TG parameter of its own, ``env.tg.lift_range``): the new output rows and biases start at
    0, so the new actions' mean is 0 (the middle of their range) and the actor acts as before;
    their Gaussian std starts at ``std`` (the run's ``policy.init_std``, as a fresh actor's)."""
    last, bias = _output_layer(state)
    out = dict(state)
    for key, fill in ((last, 0.0), (bias, 0.0), ("distribution.std_param", std)):
        t = state[key]
        if t.shape[0] != old_dim:
            raise ValueError(f"{key} has {t.shape[0]} actions, not {old_dim}")
        g = torch.full((new_dim, *t.shape[1:]), fill, dtype=t.dtype)
        g[:old_dim] = t
        out[key] = g
    return out


def rescale_residuals(state: dict, old_scales, new_scales, prev_action: slice) -> dict:
    """An actor's weights (``state_dict``) for joint residuals of other scales (rad per unit,
    (12,) each, ``env.action.joint_residual_scales``) that command the same joint targets: with
    ``k_j = old_j / new_j`` the output rows and the Gaussian's std of residual j are multiplied by
    ``k_j``, and so are the observation normaliser's mean and std of its column in the
    observation's ``prev_action`` channel (its std so that ``std + eps`` scales by ``k_j``, rsl_rl's
    normalisation being ``(x - mean) / (std + eps)``: the first layer then sees the same
    normalised input; a joint whose scale is 0 on either side is left as it is). Where the old action was within [-1, 1] the new policy acts as
    the old one did; the new scale only widens what it can reach."""
    old, new = np.asarray(old_scales, dtype=np.float64), np.asarray(new_scales, dtype=np.float64)
    k = torch.as_tensor(np.where((old > 0) & (new > 0), old / np.where(new > 0, new, 1.0), 1.0))
    out = dict(state)
    last, bias = _output_layer(state)
    cols = list(range(prev_action.start, prev_action.start + len(k)))
    for key, t in state.items():
        t = t.clone()
        kk = k.to(t.dtype)
        if key == last:
            t[: len(k)] *= kk[:, None]
        elif key in (bias, "distribution.std_param"):
            t[: len(k)] *= kk
        elif key == "obs_normalizer._mean":
            t[..., cols] *= kk
        out[key] = t
    if "obs_normalizer._std" in state:  # (x - mean) / (std + eps): std + eps scales by k
        std = out["obs_normalizer._std"]
        std[..., cols] = k.to(std.dtype) * (std[..., cols] + NORMALIZER_EPS) - NORMALIZER_EPS
        out["obs_normalizer._var"] = out["obs_normalizer._var"].clone()
        out["obs_normalizer._var"][..., cols] = std[..., cols] ** 2
    return out
