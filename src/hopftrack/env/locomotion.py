"""LocomotionEnv: N Go1s tracking target speeds with the PMTG architecture, stepped together.

Control at 100 Hz; each control step runs ``robot.substeps`` MuJoCo steps for all envs in
MuJoCo's threads (``BatchedPhysics``). Everything else is vectorised NumPy over envs.

Observation (58) and action (14): see the table in ``hopftrack.env.observation``.
Joint target = nominal pose + TG offsets(A_h', T') + residual_scale * a[0:12], with
``A_h' = a0 + a1 |a[12]|`` and ``T' = t0 + t1 |a[13]|`` (``EnvConfig.scaling``).

Reward (``hopftrack.env.rewards``), reported per term in ``info["reward_terms"]``:

==========  ===============================================  ==========
term        definition                                       weight
==========  ===============================================  ==========
vel         (1 - |v_ref - v_R|) exp(-C |v_R - v_T|)          1
            (``original``: exp(-C |v_R - v_T|)),
            C = c_gain / (2 max(|v|, 0.1)), v = v_R
            (``c_from="robot"``, paper) or v_T
ori         exp(-24 |omega_z - omega_cmd_z|)                 0.5
            omega_cmd_z = clip(-k (yaw - yaw0), -1, 1), k =
            ``heading_gain`` (0: the paper's command 0)
motion      exp(-sum |I_phase - I_contact|)                  0.2
smooth      |a_{t-2} - 2 a_{t-1} + a_t|                      -0.001
balance     |roll rate| + |pitch rate|                       -0.2
torque      |tau|                                            -0.00002
==========  ===============================================  ==========

v_R is the trunk-frame forward speed. Episodes: v_T drawn uniformly from ``speed_range`` at reset
(optionally redrawn every ``command_resample_steps``); 1000 steps; a fall (trunk below 0.15 m,
|roll| or |pitch| > 0.8 rad, trunk / hip / thigh on the floor) terminates, the step limit
truncates (``info["time_outs"]``). Envs that end are reset in the same step; the observation
returned is the new episode's first, ``info["final_obs"]`` holds the last one.
A NaN or exploding state resets that env only (``info["nan_resets"]``).
"""

from __future__ import annotations

import numpy as np

from hopftrack.env.config import EnvConfig
from hopftrack.env.mirror import MirrorMaps
from hopftrack.env.observation import ACTION_DIM, OBS_DIM, obs_slices
from hopftrack.env.physics import BatchedPhysics
from hopftrack.env.rewards import (
    balance_penalty, heading_yaw_rate_command, motion_reward, orientation_reward, smoothness_penalty, torque_penalty,
    total_reward, velocity_reward,
)
from hopftrack.env.state import RobotState, wrap_angle
from hopftrack.env.termination import fallen
from hopftrack.errors import UsageError
from hopftrack.robot import CONTROL_DT, Robot, load_robot
from hopftrack.tg import SCALINGS, HopfTG, reference_speed


class LocomotionEnv:
    obs_dim = OBS_DIM
    action_dim = ACTION_DIM

    def __init__(self, config: EnvConfig = EnvConfig(), robot: Robot | None = None, seed: int = 0):
        self.cfg = config.validate()
        self.robot = robot or load_robot()
        self.num_envs = n = self.cfg.num_envs
        self.scaling = SCALINGS[self.cfg.scaling]
        self.physics = BatchedPhysics(self.robot, n, self.cfg.nthread)
        self.state = RobotState(self.physics)
        self.tg = HopfTG(n, self.cfg.tg)
        self.mirror = MirrorMaps(self.robot)
        self.dt = CONTROL_DT
        self._slices = obs_slices()
        self._lo, self._hi = self.robot.nominal_joint_range()
        self._shaping = self.cfg.reward_mode == "shaping"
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
        self.nan_resets = 0
        self._target_override: np.ndarray | None = None
        self.reset_all()

    # ---------------------------------------------------------------------------- resets
    def reset_all(self, seed: int | None = None) -> np.ndarray:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset(np.arange(self.num_envs))
        return self.observation()

    def set_target_speed(self, speed, envs=None) -> None:
        """Commands a target speed (m/s) for the given envs (default all), now and at resets."""
        speed = np.asarray(speed, dtype=float)
        lo, hi = self.cfg.speed_range
        if np.any(~np.isfinite(speed)) or np.any(speed < lo - 1e-9) or np.any(speed > hi + 1e-9):
            raise UsageError(f"target speed {speed.tolist()} m/s is outside the supported range "
                             f"{lo:g}-{hi:g} m/s")
        envs = np.arange(self.num_envs) if envs is None else np.asarray(envs)
        if self._target_override is None:
            self._target_override = np.full(self.num_envs, np.nan)
        self._target_override[envs] = speed
        self.target_speed[envs] = speed

    def _draw_targets(self, envs: np.ndarray) -> np.ndarray:
        lo, hi = self.cfg.speed_range
        v = self.rng.uniform(lo, hi, size=envs.size)
        if self._target_override is not None:
            fixed = self._target_override[envs]
            v = np.where(np.isnan(fixed), v, fixed)
        return v

    def _reset(self, envs: np.ndarray) -> None:
        if envs.size == 0:
            return
        r = self.robot
        qpos = np.tile(r.home_qpos, (envs.size, 1))
        qpos[:, r.qpos_adr] += self.rng.uniform(-1, 1, (envs.size, 12)) * self.cfg.init_joint_noise
        self.physics.set_state(envs, qpos, np.zeros((envs.size, r.model.nv)))
        self.target_speed[envs] = self._draw_targets(envs)
        self.episode_length[envs] = 0
        self.yaw0[envs] = self.state.rpy[envs, 2]
        self.actions[envs] = 0.0
        self.prev_actions[envs] = 0.0
        self.prev_prev_actions[envs] = 0.0
        self.amplitude[envs] = self.scaling.amplitude(0.0)
        self.period[envs] = self.scaling.period(0.0)
        mask = np.zeros(self.num_envs, bool)
        mask[envs] = True
        self.tg.reset(self.amplitude, mask)

    # ---------------------------------------------------------------------------- observation
    def reference_speed(self) -> np.ndarray:
        return reference_speed(self.amplitude, self.period, self.cfg.tg.beta,
                               self.robot.link_length, self.robot.theta0)

    def observation(self) -> np.ndarray:
        s, st = self._slices, self.state
        obs = np.empty((self.num_envs, OBS_DIM))
        obs[:, s["base_linvel"]] = st.base_linvel
        obs[:, s["target_speed"]] = self.target_speed[:, None]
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
        return obs

    # ---------------------------------------------------------------------------- step
    def step(self, action: np.ndarray):
        """Advances every env one control step. Returns obs, reward, terminated, truncated, info."""
        a = np.clip(np.nan_to_num(np.asarray(action, dtype=float).reshape(self.num_envs, ACTION_DIM)), -1.0, 1.0)
        self.prev_prev_actions[:] = self.prev_actions
        self.prev_actions[:] = self.actions
        self.actions[:] = a
        self.amplitude[:] = self.scaling.amplitude(a[:, 12])
        self.period[:] = self.scaling.period(a[:, 13])
        self.tg.step(self.amplitude, self.period, self.dt)
        r = self.robot
        targets = r.nominal + self.tg.joint_offsets(r.thigh_sign, r.knee_sign) + self.cfg.residual_scale * a[:, :12]
        t_before = self.physics.time.copy()
        self.physics.step(np.clip(targets, self._lo, self._hi))
        self.episode_length += 1

        # MuJoCo itself resets an MjData whose qpos/qvel/qacc went bad (mj_resetData: time back
        # to 0, state finite again), so a broken env is also one whose clock went backwards.
        broken = (
            (self.physics.time < t_before + 0.5 * self.dt)
            | ~np.all(np.isfinite(self.physics.state), axis=1)
            | (np.abs(self.physics.qvel).max(axis=1) > self.cfg.max_qvel)
        )
        if broken.any():  # make the rows readable before computing anything from them
            self.physics.state[broken] = 0.0
            self.physics.qpos[broken] = r.home_qpos
            self.physics.sensordata[broken] = 0.0

        st = self.state
        v_r = st.base_linvel[:, 0]
        angvel = st.base_angvel
        v_ref = self.reference_speed()
        rpy = st.rpy
        yaw_error = wrap_angle(rpy[:, 2] - self.yaw0)
        terms = {
            "vel": velocity_reward(v_r, self.target_speed, v_ref, self._shaping, c_from=self.cfg.c_from, c_gain=self.cfg.c_gain),
            "ori": orientation_reward(angvel[:, 2], heading_yaw_rate_command(yaw_error, self.cfg.heading_gain)),
            "motion": motion_reward(self.tg.stance(), st.foot_contact),
            "smooth": smoothness_penalty(self.actions, self.prev_actions, self.prev_prev_actions),
            "balance": balance_penalty(angvel[:, 0], angvel[:, 1]),
            "torque": torque_penalty(st.torque),
        }
        reward = total_reward(terms, self.cfg.weights)
        fell = fallen(st.base_pos[:, 2], rpy, st.body_contact, self.cfg.fall) & ~broken
        terminated = fell | broken
        truncated = (self.episode_length >= self.cfg.episode_length) & ~terminated
        reward = np.where(broken, 0.0, reward)
        info = {
            "reward_terms": terms,
            "v_robot": v_r.copy(),
            "v_target": self.target_speed.copy(),
            "v_ref": v_ref,
            "amplitude": self.amplitude.copy(),
            "period": self.period.copy(),
            "tracking_error": np.abs(v_r - self.target_speed),
            "yaw": yaw_error,
            "roll": rpy[:, 0],
            "pitch": rpy[:, 1],
            "foot_contact": st.foot_contact,
            "fell": fell,
            "time_outs": truncated,
            "nan_resets": int(broken.sum()),
        }
        self.nan_resets += int(broken.sum())
        k = self.cfg.command_resample_steps
        if k > 0:
            redraw = (self.episode_length % k == 0) & ~(terminated | truncated)
            idx = np.flatnonzero(redraw)
            if idx.size:
                self.target_speed[idx] = self._draw_targets(idx)
        done = np.flatnonzero(terminated | truncated)
        if done.size:
            info["final_obs"] = self.observation()[done]
            info["final_envs"] = done
            self._reset(done)
        return self.observation(), reward, terminated, truncated, info

    def close(self) -> None:
        self.physics.close()
