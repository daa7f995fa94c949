"""Randomised dynamics, latency, sensor noise and pushes: the ``env.randomization`` section.

Off by default (every field at its "off" value: the paper's setting, and what the ablation
uses). When on, each env gets its own ``MjModel`` copy in the batched physics
(``mujoco.rollout`` takes one model per data), and its parameters are drawn again at every reset
of that env, from the env's generator:

=================  ===========================================================  =============
field              what is drawn per env and episode                             peers
=================  ===========================================================  =============
friction           floor sliding friction, uniform in [lo, hi]                  legged_gym, Playground
payload            mass added to the trunk (kg), uniform in [lo, hi]            legged_gym, Playground
com_offset         trunk centre-of-mass shift (m), uniform in [-c, c] on x, y   Playground
kp_scale, kd_scale servo gains x a factor per joint, uniform in [lo, hi]        Playground (kp), mjlab
motor_strength     torque limits x a factor per joint, uniform in [lo, hi]      legged_gym
latency_steps      joint targets applied that many control steps late           (our addition)
obs_noise          Gaussian noise on the actor's observation, x NOISE_SCALES    legged_gym
push_*             trunk velocity impulses at random intervals                  legged_gym, Playground
=================  ===========================================================  =============

The critic sees the clean observation (``info["critic_obs"]``): an asymmetric actor-critic.
Commands that change mid-episode are ``env.command.resample_steps``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from hopftrack.config import Section
from hopftrack.env.observation import obs_slices

#: Standard deviation of the observation noise per channel at obs_noise = 1 (legged_gym's scales;
#: its projected-gravity 0.05 stands for our roll / pitch / yaw).
NOISE_SCALES = {"base_linvel": 0.1, "base_height": 0.01, "rpy": 0.05, "base_angvel": 0.2,
                "joint_pos": 0.01, "joint_vel": 1.5}

Range = tuple[float, float]


class RandomizationConfig(Section):
    """Per-episode randomisation (all off by default)."""

    friction: Range | None = None
    """floor friction range, e.g. [0.4, 1.2] (null: the file's)"""
    payload: Range | None = None
    """mass added to the trunk (kg), e.g. [-0.5, 3.0] (null: none)"""
    com_offset: float = Field(0.0, ge=0.0, le=0.2)
    """trunk centre-of-mass shift (m), uniform in [-c, c] on x and y"""
    kp_scale: Range | None = None
    """servo stiffness factor per joint, e.g. [0.8, 1.2] (null: 1)"""
    kd_scale: Range | None = None
    """servo damping factor per joint, e.g. [0.8, 1.2] (null: 1)"""
    motor_strength: Range | None = None
    """torque-limit factor per joint, e.g. [0.85, 1.1] (null: 1)"""
    latency_steps: tuple[int, int] = (0, 0)
    """joint targets applied this many 10 ms control steps late, uniform integer in [lo, hi]"""
    obs_noise: float = Field(0.0, ge=0.0, le=10.0)
    """actor observation noise, x NOISE_SCALES (0: none, 1: legged_gym's)"""
    push_velocity: Range = (0.0, 0.0)
    """magnitude of a push (m/s added to the trunk's horizontal velocity), uniform in [lo, hi]"""
    push_interval: Range = (5.0, 5.0)
    """seconds between pushes, uniform in [lo, hi]"""
    push_direction: Literal["any", "lateral", "longitudinal"] = "any"
    """push direction in the trunk's heading frame: any angle, +-y, or +-x"""

    @field_validator("friction", "payload", "kp_scale", "kd_scale", "motor_strength", "push_velocity",
                     "push_interval", "latency_steps")
    @classmethod
    def _range(cls, v, info):
        if v is None:
            return v
        lo, hi = v
        bounds = {"friction": (0.05, 3.0), "payload": (-3.0, 10.0), "kp_scale": (0.2, 3.0), "kd_scale": (0.0, 5.0),
                  "motor_strength": (0.2, 3.0), "push_velocity": (0.0, 5.0), "push_interval": (0.1, 1e4),
                  "latency_steps": (0, 5)}[info.field_name]
        if not bounds[0] <= lo <= hi <= bounds[1]:
            raise ValueError(f"need {bounds[0]:g} <= low <= high <= {bounds[1]:g}")
        return v

    @property
    def dynamics(self) -> bool:
        """Whether any model parameter is randomised (each env then has its own MjModel)."""
        return any(x is not None for x in (self.friction, self.payload, self.kp_scale, self.kd_scale,
                                           self.motor_strength)) or self.com_offset > 0

    @property
    def active(self) -> bool:
        return self.dynamics or self.latency_steps != (0, 0) or self.obs_noise > 0 or self.push_velocity[1] > 0


class Randomizer:
    """Draws and applies the randomisation of a LocomotionEnv's batch (see the module table)."""

    PARAMS = ("friction", "payload", "com", "kp", "kd", "strength", "latency", "next_push")
    #: the per-episode parameters :meth:`hold` can fix per env (none needs the generator when fixed)
    HOLDABLE = ("friction", "payload", "kp", "kd", "strength", "latency")

    def __init__(self, cfg: RandomizationConfig, physics, robot, control_dt: float):
        self.cfg, self.physics, self.robot, self.dt = cfg, physics, robot, control_dt
        n, m = physics.num_envs, physics.model
        self.floor = np.array(robot.ground_geoms)
        self.trunk = robot.trunk_body
        self.act = robot.actuator
        if cfg.dynamics:  # one model per env; mujoco.rollout steps each data with its own
            for mi in physics.own_models():
                mi.geom_priority[self.floor] = int(m.geom_priority.max()) + 1
        self.nominal = {"friction": float(m.geom_friction[self.floor[0], 0]), "mass": float(m.body_mass[self.trunk]),
                        "ipos": m.body_ipos[self.trunk].copy(), "kp": robot.kp, "kd": robot.kd,
                        "forcerange": m.actuator_forcerange[self.act].copy()}
        self.p = {"friction": np.full(n, self.nominal["friction"]), "payload": np.zeros(n), "com": np.zeros((n, 2)),
                  "kp": np.ones((n, 12)), "kd": np.ones((n, 12)), "strength": np.ones((n, 12)),
                  "latency": np.zeros(n, dtype=np.int64), "next_push": np.full(n, np.inf)}
        depth = cfg.latency_steps[1] + 1
        self.history = np.zeros((n, depth, 12))  # joint targets, newest first
        self.pushes = np.zeros(n, dtype=np.int64)
        self.impulse = np.zeros((n, 3))  # the world-frame velocity change of this step's pushes (m/s)
        self.held: dict[str, np.ndarray] = {}  # per-env values that replace the draws (hold)
        s = obs_slices()  # the noisy channels are all in the base layout
        self._noise = [(s[name], scale) for name, scale in NOISE_SCALES.items()]

    # ------------------------------------------------------------------ per-episode draws
    def resample(self, envs: np.ndarray, rng: np.random.Generator, episode_step: np.ndarray) -> None:
        c, k = self.cfg, envs.size
        u = lambda r, shape=(k,): rng.uniform(r[0], r[1], shape)  # noqa: E731
        if c.friction is not None:
            self.p["friction"][envs] = u(c.friction)
        if c.payload is not None:
            self.p["payload"][envs] = u(c.payload)
        if c.com_offset > 0:
            self.p["com"][envs] = rng.uniform(-c.com_offset, c.com_offset, (k, 2))
        for name, r in (("kp", c.kp_scale), ("kd", c.kd_scale), ("strength", c.motor_strength)):
            if r is not None:
                self.p[name][envs] = u(r, (k, 12))
        lo, hi = c.latency_steps
        if hi > 0:
            self.p["latency"][envs] = rng.integers(lo, hi + 1, k)
        if c.push_velocity[1] > 0:
            self.p["next_push"][envs] = episode_step[envs] + np.round(u(c.push_interval) / self.dt)
        for name, v in self.held.items():  # after the draws: the generator's stream is the same
            self.p[name][envs] = v[envs, None] if self.p[name].ndim == 2 else v[envs]
        self.history[envs] = 0.0
        self._write_models(envs)

    def hold(self, **values) -> None:
        """Holds per-env values (arrays over the batch) instead of the draws, from the next reset
        on: ``friction``, ``payload`` (kg), ``kp``, ``kd``, ``strength`` (one factor on every
        joint), ``latency`` (control steps). The configured ranges still switch the machinery on
        (per-env models for the first five, the latency buffer's depth for the last) and are still
        drawn from. The evaluation suites run several fixed conditions in one batch this way."""
        n = self.physics.num_envs
        for name, v in values.items():
            if name not in self.HOLDABLE:
                raise ValueError(f"hold: {name!r} is not one of {', '.join(self.HOLDABLE)}")
            v = np.array(v, dtype=np.int64 if name == "latency" else float)
            if v.shape != (n,):
                raise ValueError(f"hold: {name} needs one value per env ({n}), got shape {v.shape}")
            if name == "latency" and not (v.min() >= 0 and v.max() < self.history.shape[1]):
                raise ValueError(f"hold: latency must be in 0..{self.history.shape[1] - 1} (the configured range)")
            if name != "latency" and not self.cfg.dynamics:
                raise ValueError(f"hold: {name} needs a randomised model parameter (per-env models)")
            self.held[name] = v

    def _write_models(self, envs: np.ndarray) -> None:
        if not self.cfg.dynamics:
            return
        nom = self.nominal
        for i in envs:
            m = self.physics.models[i]
            m.geom_friction[self.floor, 0] = self.p["friction"][i]
            m.body_mass[self.trunk] = nom["mass"] + self.p["payload"][i]
            m.body_ipos[self.trunk, :2] = nom["ipos"][:2] + self.p["com"][i]
            kp, kd = nom["kp"] * self.p["kp"][i], nom["kd"] * self.p["kd"][i]
            m.actuator_gainprm[self.act, 0] = kp
            m.actuator_biasprm[self.act, 1] = -kp
            m.actuator_biasprm[self.act, 2] = -kd
            m.actuator_forcerange[self.act] = nom["forcerange"] * self.p["strength"][i][:, None]

    # ------------------------------------------------------------------ per-step effects
    def delay(self, targets: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """Joint targets after the per-env latency; ``fresh`` envs (just reset) start undelayed."""
        self.history[:, 1:] = self.history[:, :-1]
        self.history[:, 0] = targets
        if fresh.any():
            self.history[fresh] = targets[fresh, None, :]
        return self.history[np.arange(targets.shape[0]), self.p["latency"]]

    def push(self, episode_step: np.ndarray, heading: np.ndarray, state, rng: np.random.Generator) -> np.ndarray:
        """Adds velocity impulses to the envs whose push time has come; returns their mask."""
        c = self.cfg
        due = episode_step >= self.p["next_push"]
        self.impulse[:] = 0.0
        if not due.any():
            return due
        idx = np.flatnonzero(due)
        speed = rng.uniform(*c.push_velocity, idx.size)
        if c.push_direction == "any":
            angle = rng.uniform(-np.pi, np.pi, idx.size)
        else:
            angle = (np.pi / 2 if c.push_direction == "lateral" else 0.0) + np.pi * rng.integers(0, 2, idx.size)
        angle = angle + heading[idx]
        v = self.physics.qvel  # a view into physics.state (world-frame linear velocity of the free joint)
        v[idx, state.free_v] += speed * np.cos(angle)
        v[idx, state.free_v + 1] += speed * np.sin(angle)
        self.impulse[idx, 0], self.impulse[idx, 1] = speed * np.cos(angle), speed * np.sin(angle)
        self.p["next_push"][idx] = episode_step[idx] + np.round(rng.uniform(*c.push_interval, idx.size) / self.dt)
        self.pushes[idx] += 1
        return due

    def noisy(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.cfg.obs_noise <= 0:
            return obs
        out = obs.copy()
        for sl, scale in self._noise:
            out[:, sl] += rng.normal(0.0, scale * self.cfg.obs_noise, (obs.shape[0], sl.stop - sl.start))
        return out

    # ------------------------------------------------------------------ state (checkpoints)
    def get_state(self) -> dict:
        return {f"rand_{k}": v.copy() for k, v in self.p.items()} | {"rand_history": self.history.copy(),
                                                                     "rand_pushes": self.pushes.copy()}

    def set_state(self, s: dict, arr) -> None:
        for k in self.p:
            self.p[k][:] = arr(s[f"rand_{k}"])
        self.history[:] = arr(s["rand_history"])
        self.pushes[:] = arr(s["rand_pushes"])
        self._write_models(np.arange(self.physics.num_envs))
