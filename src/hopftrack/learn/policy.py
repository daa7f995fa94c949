"""A trained actor, loaded for inference from a policy folder or a training checkpoint."""

from __future__ import annotations

import contextlib
import io
import json
import os

import numpy as np
import torch
from tensordict import TensorDict

from hopftrack.errors import UsageError
from hopftrack.learn.checkpoint import load_checkpoint, load_policy_files
from hopftrack.learn.config import TrainConfig

POLICIES_DIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "policies")
DEFAULT_POLICY = os.path.join(POLICIES_DIR, "go1_full")


class Policy:
    """Deterministic actor: ``policy(obs (N, 58)) -> actions (N, 14)`` (NumPy in, NumPy out)."""

    def __init__(self, actor: torch.nn.Module, config: TrainConfig, source: str):
        self.actor = actor.eval()
        self.config = config
        self.source = source

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            t = torch.as_tensor(obs, dtype=torch.float32)
            td = TensorDict({"policy": t, "critic": t}, batch_size=[t.shape[0]])
            return self.actor(td).numpy().astype(np.float64)


def build_actor(cfg: TrainConfig, obs_dim: int, action_dim: int) -> torch.nn.Module:
    from rsl_rl.models import MLPModel

    from hopftrack.learn.trainer import rsl_rl_config

    c = rsl_rl_config(cfg)["actor"]
    kwargs = {k: v for k, v in c.items() if k != "class_name"}
    obs = TensorDict({"policy": torch.zeros(1, obs_dim), "critic": torch.zeros(1, obs_dim)}, batch_size=[1])
    with contextlib.redirect_stdout(io.StringIO()):
        return MLPModel(obs, {"actor": ["policy"], "critic": ["critic"]}, "actor", action_dim, **kwargs)


def load_policy(path: str | None = None) -> Policy:
    """``path``: a policy folder (policy.safetensors + config.json), a run folder (its
    ``policy/``), or a ``checkpoint.pt``. None: the shipped default policy."""
    from hopftrack.env.observation import ACTION_DIM, OBS_DIM

    path = DEFAULT_POLICY if path is None else path
    if os.path.isdir(path) and not os.path.isfile(os.path.join(path, "policy.safetensors")) \
            and os.path.isdir(os.path.join(path, "policy")):
        path = os.path.join(path, "policy")
    if os.path.isdir(path):
        state, meta = load_policy_files(path)
        try:
            cfg = TrainConfig.from_dict(meta["train"])
        except (KeyError, TypeError, UsageError) as exc:
            raise UsageError(f"policy config in {path!r} is not a hopftrack config ({exc})") from None
    elif os.path.isfile(path):
        ck = load_checkpoint(path)
        cfg = TrainConfig.from_dict(json.loads(ck["config"]))
        state = ck["actor"]
    else:
        raise UsageError(f"policy {path!r} does not exist; pass a policy folder, a run folder or a checkpoint.pt")
    actor = build_actor(cfg, OBS_DIM, ACTION_DIM)
    try:
        actor.load_state_dict(state)
    except (RuntimeError, KeyError) as exc:
        raise UsageError(f"policy {path!r} does not fit the actor network ({str(exc).splitlines()[0][:120]})") from None
    return Policy(actor, cfg, path)
