"""Adapter from LocomotionEnv to rsl_rl's VecEnv (TensorDict observations, time_outs, ...)."""

from __future__ import annotations

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from hopftrack.env.locomotion import LocomotionEnv


class RslRlVecEnv(VecEnv):
    """rsl_rl view of a LocomotionEnv. ``extras["info"]`` carries the env's per-step info."""

    def __init__(self, env: LocomotionEnv, device: str = "cpu"):
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.action_dim
        self.max_episode_length = env.cfg.episode.length
        self.device = device
        self.cfg = env.cfg.to_dict()

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return torch.from_numpy(self.env.episode_length.copy())

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length[:] = np.asarray(value.cpu(), dtype=np.int64)

    def _td(self, obs: np.ndarray, critic_obs: np.ndarray | None = None) -> TensorDict:
        """The actor's observation, and the critic's (the clean one when the env adds sensor noise)."""
        t = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        c = t if critic_obs is None else torch.as_tensor(critic_obs, dtype=torch.float32, device=self.device)
        return TensorDict({"policy": t, "critic": c}, batch_size=[self.num_envs])

    def get_observations(self) -> TensorDict:
        """The observations (the actor's and the clean one) of the env now. Before the first step
        after a reset they are measured again (a new draw of the sensor noise, as rsl_rl's first
        call and the trainer's each get: the random stream of every run started from scratch is
        the one it always was); after ``set_state`` (a resumed run), the state's own, so that a
        resumed run continues exactly."""
        env = self.env
        if env.unstepped:
            obs, actor = env.observe(np.ones(env.num_envs, bool))
        else:
            obs, actor = env.obs, env.actor_obs
        return self._td(actor, obs if env.asymmetric else None)

    def step(self, actions: torch.Tensor):
        obs, reward, terminated, truncated, info = self.env.step(actions.detach().cpu().numpy())
        extras = {
            "time_outs": torch.as_tensor(truncated, device=self.device),
            "info": info,
        }
        rew = torch.as_tensor(reward, dtype=torch.float32, device=self.device)
        dones = torch.as_tensor(terminated | truncated, device=self.device)
        return self._td(obs, info.get("critic_obs")), rew, dones, extras


def mirror_augmentation(env: RslRlVecEnv = None, obs: TensorDict | None = None, actions: torch.Tensor | None = None):
    """rsl_rl's symmetry function: returns (obs, psi_o(obs)) and (a, psi_a(a)) stacked along dim 0."""
    maps = env.env.mirror
    obs_aug = None
    if obs is not None:
        obs_aug = torch.cat([obs, obs.apply(maps.mirror_observation)], dim=0)
    act_aug = None
    if actions is not None:
        act_aug = torch.cat([actions, maps.mirror_action(actions)], dim=0)
    return obs_aug, act_aug
