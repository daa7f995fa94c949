"""LocomotionEnv: N Go1s tracking target speeds with the PMTG architecture, stepped together.

Control at ``CONTROL_HZ`` (100 Hz); each control step runs ``robot.substeps`` MuJoCo steps for
all envs in MuJoCo's threads (``BatchedPhysics``). Everything else is vectorised NumPy over envs.

* Observation and action: the layout tables in ``hopftrack.env.observation``.
* Joint targets: :func:`joint_targets` (nominal pose + TG offsets + scaled residuals, clipped to
  the joint range); ``A_h' = a0 + a1 |a_amp|``, ``T' = t0 + t1 |a_per|`` (``cfg.tg.scaling``).
* Reward: the registry ``hopftrack.env.rewards.REWARD_TERMS``, each term in
  ``info["reward_terms"]``; the table is generated into docs/env.md.
* Metrics: ``hopftrack.env.metrics``.

Episodes: v_T drawn uniformly from ``cfg.command.speed_range`` at reset (optionally redrawn every
``cfg.command.resample_steps``); ``cfg.episode.length`` steps; a fall (``cfg.episode.fall``:
trunk too low, roll or pitch too large, trunk / hip / thigh on the floor) terminates, the step
limit truncates (``info["time_outs"]``). Envs that end are reset in the same step; the
observation returned is the new episode's first, ``info["final_obs"]`` holds the last one.
A NaN or exploding state resets that env only (``info["nan_resets"]``). The base velocity is the
trunk-frame velocity of the end-of-step state.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np

from hopftrack.env.config import CONTROL_HZ, EnvConfig
from hopftrack.env.metrics import tracking_error
from hopftrack.env.mirror import MirrorMaps
from hopftrack.env.features import (amplitude_rate_limit, commanded_speed, ema_step, foot_placement_offsets,
                                    heading_stride_scale, heading_turn_offsets, lateral_foot_placement,
                                    speed_integral_step)
from hopftrack.env.observation import ACTION, ACTION_DIM, obs_dim, obs_layout, obs_slices
from hopftrack.env.physics import BatchedPhysics
from hopftrack.env.randomization import Randomizer
from hopftrack.env.rewards import RewardInputs, reward_terms, total_reward
from hopftrack.env.state import RobotState, wrap_angle
from hopftrack.env.termination import fallen
from hopftrack.errors import UsageError
from hopftrack.robot import Robot, load_robot
from hopftrack.robot.model import ABAD_JOINTS, FRONT_LEGS, LEFT_LEGS, THIGH_JOINTS
from hopftrack.tg import HopfTG, reference_speed


def robot_for(cfg: EnvConfig) -> Robot:
    """Our Go1 with the config's servo gains, timestep and ground friction."""
    p = cfg.physics
    robot = load_robot(kp=p.kp, kd=p.kd, timestep=p.timestep)
    if p.friction is not None:  # the floor's friction decides every floor contact (geom priority)
        m = robot.model
        floor = int(np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)[0])
        m.geom_friction[floor, 0] = p.friction
        m.geom_priority[floor] = int(m.geom_priority.max()) + 1
    return robot


def joint_targets(robot: Robot, tg_offsets: np.ndarray, residual: np.ndarray, residual_scale,
                  joint_range: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """``q* = clip(q_nominal + TG offsets + residual_scale * residual, joint range)`` (N, 12);
    ``residual_scale`` is one number or one per joint (12,)."""
    return np.clip(robot.nominal + tg_offsets + residual_scale * residual, *joint_range)


def check_target_speeds(speed, speed_range) -> np.ndarray:
    """Target speeds (m/s) as an array, or a UsageError naming the supported range."""
    speed = np.asarray(speed, dtype=float)
    lo, hi = speed_range
    if np.any(~np.isfinite(speed)) or np.any(speed < lo - 1e-9) or np.any(speed > hi + 1e-9):
        raise UsageError(f"target speed {speed.tolist()} m/s is outside the supported range {lo:g}-{hi:g} m/s")
    return speed


class LocomotionEnv:
    action_dim = ACTION_DIM
    #: per-env episode arrays that, with the physics and TG state and the generator, are the state
    STATE_ARRAYS = ("episode_length", "target_speed", "yaw0", "amplitude", "period", "actions",
                    "prev_actions", "prev_prev_actions")

    def __init__(self, config: EnvConfig = EnvConfig(), robot: Robot | None = None, seed: int = 0):
        self.cfg = config
        self.robot = robot or robot_for(config)
        self.num_envs = n = config.num_envs
        self.scaling = config.tg.box
        self.physics = BatchedPhysics(self.robot, n, config.physics.nthread)
        self.state = RobotState(self.physics)
        self.tg = HopfTG(n, config.tg)
        self.obs_layout = obs_layout(config.observation)
        self.obs_dim = obs_dim(config.observation)
        self.mirror = MirrorMaps(self.robot, self.obs_layout)
        self.dt = 1.0 / CONTROL_HZ
        self._slices = obs_slices(self.obs_layout)
        self._ema_taus = config.observation.speed_error_ema
        self._joint_range = self.robot.nominal_joint_range()
        self._residual_scales = config.action.joint_residual_scales()
        self._abad = list(ABAD_JOINTS)
        self.measured_lateral_speed = np.zeros(config.num_envs)  # the foot placement's v_y (of the actor's observations)
        self.foot_placement_held = np.zeros((config.num_envs, 4))  # swing_hold: each leg's ab/ad offset at touchdown
        # the heading correction's inputs, from the actor's observation: yaw - yaw0 and v_T
        self.measured_yaw_error = np.zeros(config.num_envs)
        self.heading_speed = np.zeros(config.num_envs)
        self._thigh = list(THIGH_JOINTS)
        self._track_width = self.robot.track_width if config.action.heading_correction_tau else 0.0
        self._heading_loop = bool(config.action.heading_correction_tau or config.action.heading_turn_gain)
        self.rng = np.random.default_rng(seed)
        # per-env episode state
        self.episode_length = np.zeros(n, dtype=np.int64)
        self.target_speed = np.zeros(n)
        self.yaw0 = np.zeros(n)
        self.amplitude = np.zeros(n)
        self.period = np.zeros(n)
        self.actions = np.zeros((n, ACTION_DIM))
        self.prev_actions = np.zeros((n, ACTION_DIM))
        self.prev_prev_actions = np.zeros((n, ACTION_DIM))
        self.speed_error_ema = np.zeros((n, len(self._ema_taus)))
        self.speed_correction = np.zeros(n)  # u of the integral speed correction (command.speed_integral_*)
        self.speed_correction_target = np.zeros(n)  # the v_T u was found at
        self.nan_resets = 0
        self._target_override: np.ndarray | None = None
        rc = config.randomization
        self.randomizer = Randomizer(rc, self.physics, self.robot, self.dt) if rc.active else None
        self._fresh = np.ones(n, bool)  # envs reset since their last step (latency buffer restarts)
        self.reset_all()

    # ---------------------------------------------------------------------------- resets
    def reset_all(self, seed: int | None = None) -> np.ndarray:
        """Resets every env; returns the actor's observation (:meth:`policy_observation`)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset(np.arange(self.num_envs))
        return self.policy_observation(self.observation())

    def set_target_speed(self, speed, envs=None) -> None:
        """Commands a target speed (m/s) for the given envs (default all), now and at resets."""
        speed = check_target_speeds(speed, self.cfg.command.speed_range)
        envs = np.arange(self.num_envs) if envs is None else np.asarray(envs)
        if self._target_override is None:
            self._target_override = np.full(self.num_envs, np.nan)
        self._target_override[envs] = speed
        self.target_speed[envs] = speed

    def _draw_targets(self, envs: np.ndarray) -> np.ndarray:
        c = self.cfg.command
        lo, hi = c.speed_range
        v = self.rng.uniform(lo, hi, size=envs.size)
        if c.slow_probability > 0:  # more slow walking than a uniform draw gives (draws as before at 0)
            slow = self.rng.uniform(*c.slow_range, size=envs.size)
            v = np.where(self.rng.uniform(size=envs.size) < c.slow_probability, np.clip(slow, lo, hi), v)
        if c.zero_probability > 0:  # standing still is a command of its own, not a rare draw
            v = np.where(self.rng.uniform(size=envs.size) < c.zero_probability, 0.0, v)
        if self._target_override is not None:
            fixed = self._target_override[envs]
            v = np.where(np.isnan(fixed), v, fixed)
        return v

    def _reset(self, envs: np.ndarray) -> None:
        if envs.size == 0:
            return
        r = self.robot
        qpos = np.tile(r.home_qpos, (envs.size, 1))
        qpos[:, r.qpos_adr] += self.rng.uniform(-1, 1, (envs.size, 12)) * self.cfg.episode.init_joint_noise
        self.physics.set_state(envs, qpos, np.zeros((envs.size, r.model.nv)))
        self.target_speed[envs] = self._draw_targets(envs)
        self.episode_length[envs] = 0
        self.yaw0[envs] = self.state.rpy[envs, 2]
        self.actions[envs] = 0.0
        self.prev_actions[envs] = 0.0
        self.prev_prev_actions[envs] = 0.0
        self.speed_error_ema[envs] = 0.0
        self.speed_correction[envs] = 0.0
        self.speed_correction_target[envs] = self.target_speed[envs]
        self.foot_placement_held[envs] = 0.0
        self.amplitude[envs] = self.scaling.amplitude(0.0)
        self.period[envs] = self.scaling.period(0.0)
        mask = np.zeros(self.num_envs, bool)
        mask[envs] = True
        self.tg.reset(self.amplitude, mask)
        if self.randomizer is not None:
            self.randomizer.resample(envs, self.rng, self.episode_length)
            self._fresh[envs] = True

    # ---------------------------------------------------------------------------- state
    @property
    def state_arrays(self) -> tuple[str, ...]:
        return (self.STATE_ARRAYS + (("speed_error_ema",) if self._ema_taus else ())
                + (("speed_correction", "speed_correction_target") if self.cfg.command.speed_integral_gain else ())
                + (("measured_lateral_speed",) if self.cfg.action.foot_placement_gain else ())
                + (("foot_placement_held",) if self.cfg.action.foot_placement_legs == "swing_hold" else ())
                + (("measured_yaw_error", "heading_speed") if self._heading_loop else ()))

    def get_state(self) -> dict[str, np.ndarray | str]:
        """Everything that determines the future of the env (for checkpoints): physics rows,
        sensors, TG, the per-env episode arrays and the generator (JSON)."""
        out: dict = {"physics_state": self.physics.state.copy(), "sensordata": self.physics.sensordata.copy(),
                     "tg": self.tg.get_state()}
        out |= {k: getattr(self, k).copy() for k in self.state_arrays}
        out["rng"] = json.dumps(self.rng.bit_generator.state)
        if self.randomizer is not None:
            out |= self.randomizer.get_state() | {"fresh": self._fresh.copy()}
        return out

    def set_state(self, s: dict) -> None:
        """Restores :meth:`get_state`'s dict (arrays or tensors); the next step continues exactly."""
        a = lambda v: np.asarray(v.numpy() if hasattr(v, "numpy") else v)  # noqa: E731
        self.physics.state[:] = a(s["physics_state"])
        self.physics.sensordata[:] = a(s["sensordata"])
        self.tg.set_state(a(s["tg"]))
        for k in self.state_arrays:
            getattr(self, k)[:] = a(s[k])
        self.rng.bit_generator.state = json.loads(s["rng"])
        if self.randomizer is not None:
            self.randomizer.set_state(s, a)
            self._fresh[:] = a(s["fresh"])

    # ---------------------------------------------------------------------------- observation
    def reference_speed(self) -> np.ndarray:
        return reference_speed(self.amplitude, self.period, self.cfg.tg.beta,
                               self.robot.link_length, self.robot.theta0)

    def commanded_speed(self) -> np.ndarray:
        """The speed the policy is commanded: v_T, or v_T + u with the integral speed correction."""
        if not self.cfg.command.speed_integral_gain:
            return self.target_speed
        return commanded_speed(self.target_speed, self.speed_correction)

    def observation(self) -> np.ndarray:
        s, st = self._slices, self.state
        obs = np.empty((self.num_envs, self.obs_dim))
        obs[:, s["base_linvel"]] = st.base_linvel
        obs[:, s["target_speed"]] = self.commanded_speed()[:, None]
        obs[:, s["reference_speed"]] = self.reference_speed()[:, None]
        r = np.maximum(np.hypot(self.tg.x, self.tg.z), 1e-9)
        obs[:, s["phase_cos"]] = self.tg.x / r
        obs[:, s["phase_sin"]] = self.tg.z / r
        obs[:, s["base_height"]] = st.base_pos[:, 2:3]
        rpy = st.rpy
        rpy[:, 2] = wrap_angle(rpy[:, 2] - self.yaw0)
        obs[:, s["rpy"]] = rpy
        obs[:, s["base_angvel"]] = st.base_angvel
        obs[:, s["joint_pos"]] = st.joint_pos - self.robot.nominal
        obs[:, s["joint_vel"]] = st.joint_vel
        obs[:, s["prev_action"]] = self.actions
        if self._ema_taus:
            obs[:, s["speed_error_ema"]] = self.speed_error_ema
        return obs

    def policy_observation(self, obs: np.ndarray) -> np.ndarray:
        """What the actor sees: ``obs`` with the randomisation's sensor noise (if any). Its
        lateral speed and yaw (and the v_T of now) are also what the foot placement and the
        heading correction of the next action use (the measurement, as on the robot)."""
        out = obs if self.randomizer is None else self.randomizer.noisy(obs, self.rng)
        if self._heading_loop:
            self.measured_yaw_error[:] = out[:, self._slices["rpy"].start + 2]
            self.heading_speed[:] = self.target_speed
        if not self.cfg.action.foot_placement_gain:
            return out
        v_y = out[:, self._slices["base_linvel"].start + 1]
        tau = self.cfg.action.foot_placement_tau
        if tau > 0.0:  # a moving average, restarted at an episode's first measurement
            first = self.episode_length == 0
            v_y = np.where(first, v_y, ema_step(self.measured_lateral_speed[:, None], v_y, self.dt, (tau,))[:, 0])
        self.measured_lateral_speed[:] = v_y
        return out

    # ---------------------------------------------------------------------------- step stages
    def _apply_action(self, action: np.ndarray) -> np.ndarray:
        """Clips the action, steps the TG with its parameters; returns the joint targets."""
        a = np.clip(np.nan_to_num(np.asarray(action, dtype=float).reshape(self.num_envs, ACTION_DIM)), -1.0, 1.0)
        self.prev_prev_actions[:] = self.prev_actions
        self.prev_actions[:] = self.actions
        self.actions[:] = a
        amplitude = self.scaling.amplitude(a[:, ACTION["tg_amplitude"]][:, 0])
        if self.cfg.tg.amplitude_rate:
            amplitude = amplitude_rate_limit(amplitude, self.amplitude, self.cfg.tg.amplitude_rate, self.dt)
        self.amplitude[:] = amplitude
        self.period[:] = self.scaling.period(a[:, ACTION["tg_period"]][:, 0])
        self.tg.step(self.amplitude, self.period, self.dt)
        offsets = self.tg.joint_offsets(self.robot.thigh_sign, self.robot.knee_sign)
        act = self.cfg.action
        if act.heading_correction_tau:
            offsets[:, self._thigh] *= heading_stride_scale(self.measured_yaw_error, self.heading_speed,
                                                            act.heading_correction_tau, self._track_width, LEFT_LEGS)
        if act.heading_turn_gain:
            offsets[:, self._abad] += heading_turn_offsets(self.measured_yaw_error, act.heading_turn_gain, FRONT_LEGS,
                                                           self.tg.z)
        if act.foot_placement_gain:
            abad = lateral_foot_placement(self.measured_lateral_speed, act.foot_placement_gain,
                                          act.foot_placement_deadband)[:, None]
            abad, self.foot_placement_held[:] = foot_placement_offsets(abad, self.tg.z, act.foot_placement_legs,
                                                                      self.foot_placement_held)
            offsets[:, self._abad] += abad
        q = joint_targets(self.robot, offsets, a[:, ACTION["residual"]], self._residual_scales,
                          self._joint_range)
        if self.randomizer is not None:  # latency: the targets of a few steps ago reach the servos
            q = self.randomizer.delay(q, self._fresh)
            self._fresh[:] = False
        return q

    def _simulate(self, targets: np.ndarray) -> np.ndarray:
        """Runs the physics one control step; returns the envs whose simulation broke."""
        t_before = self.physics.time.copy()
        if self.randomizer is not None:
            self.randomizer.push(self.episode_length, self.state.rpy[:, 2], self.state, self.rng)
        self.physics.step(targets)
        self.episode_length += 1
        # MuJoCo itself resets an MjData whose qpos/qvel/qacc went bad (mj_resetData: time back
        # to 0, state finite again), so a broken env is also one whose clock went backwards.
        broken = (
            (self.physics.time < t_before + 0.5 * self.dt)
            | ~np.all(np.isfinite(self.physics.state), axis=1)
            | (np.abs(self.physics.qvel).max(axis=1) > self.cfg.physics.max_qvel)
        )
        if broken.any():  # make the rows readable before computing anything from them
            self.physics.state[broken] = 0.0
            self.physics.qpos[broken] = self.robot.home_qpos
            self.physics.sensordata[broken] = 0.0
        return broken

    def _rewards(self, v_r, v_ref, rpy, yaw_error, broken) -> tuple[dict, np.ndarray]:
        st = self.state
        inputs = RewardInputs(
            v_robot=v_r, v_target=self.target_speed, v_ref=v_ref, yaw_error=yaw_error, roll=rpy[:, 0],
            pitch=rpy[:, 1], angvel=st.base_angvel,
            phase_stance=self.tg.stance(), foot_contact=st.foot_contact, action=self.actions,
            prev_action=self.prev_actions, prev_prev_action=self.prev_prev_actions, torque=st.torque)
        terms = reward_terms(inputs, self.cfg.reward)
        reward = total_reward(terms, self.cfg.reward.weights)
        return terms, np.where(broken, 0.0, reward)

    def _update_commands(self, ended: np.ndarray) -> None:
        k = self.cfg.command.resample_steps
        if k > 0:
            idx = np.flatnonzero((self.episode_length % k == 0) & ~ended)
            if idx.size:
                self.target_speed[idx] = self._draw_targets(idx)

    def _auto_reset(self, ended: np.ndarray, info: dict) -> None:
        done = np.flatnonzero(ended)
        if done.size:
            info["final_obs"] = self.observation()[done]
            info["final_envs"] = done
            self._reset(done)

    def step(self, action: np.ndarray):
        """Advances every env one control step. Returns obs, reward, terminated, truncated, info."""
        broken = self._simulate(self._apply_action(action))
        st = self.state
        v_r = st.base_linvel[:, 0]
        v_ref = self.reference_speed()
        rpy = st.rpy
        yaw_error = wrap_angle(rpy[:, 2] - self.yaw0)
        terms, reward = self._rewards(v_r, v_ref, rpy, yaw_error, broken)
        fell = fallen(st.base_pos[:, 2], rpy, st.body_contact, self.cfg.episode.fall) & ~broken
        terminated = fell | broken
        truncated = (self.episode_length >= self.cfg.episode.length) & ~terminated
        info = {
            "reward_terms": terms,
            "v_robot": v_r.copy(),
            "v_target": self.target_speed.copy(),
            "v_ref": v_ref,
            "amplitude": self.amplitude.copy(),
            "period": self.period.copy(),
            "tracking_error": tracking_error(v_r, self.target_speed),
            "yaw": yaw_error,
            "roll": rpy[:, 0],
            "pitch": rpy[:, 1],
            "foot_contact": st.foot_contact,
            "fell": fell,
            "time_outs": truncated,
            "nan_resets": int(broken.sum()),
        }
        self.nan_resets += int(broken.sum())
        self._update_commands(terminated | truncated)
        self._auto_reset(terminated | truncated, info)
        obs, noisy = self.observe(terminated | truncated)
        if self.randomizer is not None:
            info["critic_obs"] = obs  # the clean observation, for an asymmetric critic
            info["pushes"] = self.randomizer.pushes.copy()
        return noisy, reward, terminated, truncated, info

    def observe(self, fresh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The observation stage of a step: (clean observation, the actor's observation), the
        features with memory (speed correction, speed-error averages) moved in the envs not
        ``fresh`` (just reset). :meth:`step` ends with it; a replay of the step stages calls it."""
        obs = self.observation()
        noisy = self.policy_observation(obs)
        if self.cfg.command.speed_integral_gain:
            self._update_speed_correction(noisy, ~fresh, (obs, noisy))
        if self._ema_taus:
            self._update_speed_error(noisy, ~fresh, (obs, noisy))
        return obs, noisy

    def _update_speed_correction(self, measured_obs: np.ndarray, envs: np.ndarray, outputs) -> None:
        """Moves the integral speed correction u from the speed the actor measures, in the envs that
        did not just begin an episode, and writes the commanded speed into ``outputs``."""
        c, s = self.cfg.command, self._slices
        v_x = measured_obs[:, s["base_linvel"].start]
        u = speed_integral_step(self.speed_correction, self.target_speed, v_x, self.speed_correction_target,
                                self.dt, c.speed_integral_gain, c.speed_integral_limit, c.speed_integral_band)
        self.speed_correction[envs] = u[envs]
        self.speed_correction_target[envs] = self.target_speed[envs]
        for o in outputs:
            o[:, s["target_speed"].start] = self.commanded_speed()

    def _update_speed_error(self, measured_obs: np.ndarray, envs: np.ndarray, outputs) -> None:
        """Moves the speed-error averages toward v_c - v_x (v_c: the commanded speed, v_T without the
        integral correction) as the actor measures it (with the sensor noise) in the envs that did
        not just begin an episode, and writes them into ``outputs`` (the observations of this step)."""
        s = self._slices
        err = self.commanded_speed() - measured_obs[:, s["base_linvel"].start]
        self.speed_error_ema[envs] = ema_step(self.speed_error_ema[envs], err[envs], self.dt, self._ema_taus)
        for o in outputs:
            o[:, s["speed_error_ema"]] = self.speed_error_ema

    def close(self) -> None:
        self.physics.close()


def make_env(cfg: EnvConfig, seed: int = 0, robot: Robot | None = None) -> LocomotionEnv:
    """The one way to build the environment from its config (training, evaluation, demo, play)."""
    return LocomotionEnv(cfg, robot=robot, seed=seed)
