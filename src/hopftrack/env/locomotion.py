"""LocomotionEnv: N Go1s tracking target speeds with the PMTG architecture, stepped together.

Control at ``CONTROL_HZ`` (100 Hz); each control step runs ``robot.substeps`` MuJoCo steps for
all envs in MuJoCo's threads (``BatchedPhysics``). Everything else is vectorised NumPy over envs.

* The controller around the policy (TG, observation, outer loops, action -> joint targets) is
  ``hopftrack.control.ControllerCore`` for the N envs (``self.control``), with the parameters
  ``hopftrack.env.control.control_params`` builds from the config: the exported runtime runs
  the same core for one robot. Layouts: ``hopftrack.control.layout``.
* Reward: the registry ``hopftrack.env.rewards.REWARD_TERMS``, each term in
  ``info["reward_terms"]``; the table is generated into docs/env.md.
* Metrics: ``hopftrack.env.metrics``.
* Sensors: with ``env.sensors.estimator`` the controller reads the robot's sensors
  (``hopftrack.env.sensors.SensorModel``: IMU, encoders, foot forces with their errors) and its
  state estimator makes the trunk velocity and height of the actor's observation; the clean
  observation (the critic's, ``info["critic_obs"]``), the rewards, falls and metrics use the
  true state (:meth:`LocomotionEnv.true_state`).

Episodes: v_T drawn uniformly from ``cfg.command.speed_range`` at reset (optionally redrawn every
``cfg.command.resample_steps``); ``cfg.episode.length`` steps; a fall (``cfg.episode.fall``:
trunk too low, roll or pitch too large, trunk / hip / thigh on the floor) terminates, the step
limit truncates (``info["time_outs"]``). Envs that end are reset in the same step; the
observation returned is the new episode's first, ``info["final_obs"]`` holds the last one.
A NaN or exploding state resets that env only (``info["nan_resets"]``). The base velocity is the
trunk-frame velocity of the end-of-step state.

Terrain (``cfg.terrain``, ``hopftrack.env.terrain``; off: the plane): each env walks its own lane
of uneven ground; heights (the critic's base height, the fall criterion) are above the ground
under the trunk, the reward's roll and pitch relative to the ground's mean plane, leaving the
lane is a time-out, and ``info`` gains ``v_ground`` and ``terrain_level``.
"""

from __future__ import annotations

import json

import numpy as np

from hopftrack.control import ControllerCore, wrap_angle
from hopftrack.env.config import CONTROL_HZ, LATERAL_RANGE, YAW_RATE_RANGE, EnvConfig
from hopftrack.env.control import control_params
from hopftrack.env.metrics import tracking_error
from hopftrack.env.mirror import MirrorMaps
from hopftrack.env.physics import BatchedPhysics
from hopftrack.env.randomization import Randomizer
from hopftrack.env.rewards import RewardInputs, reward_terms, total_reward
from hopftrack.env.sensors import SensorModel
from hopftrack.env.state import RobotState
from hopftrack.env.terrain import Terrain
from hopftrack.env.termination import fallen
from hopftrack.errors import UsageError
from hopftrack.robot import Robot, load_robot


def robot_for(cfg: EnvConfig) -> Robot:
    """Our Go1 with the config's servo gains, timestep, sensors, ground (with ``terrain``: the
    terrain's heightfield and boxes in place of the plane) and ground friction."""
    p = cfg.physics
    robot = load_robot(kp=p.kp, kd=p.kd, timestep=p.timestep, robot_sensors=cfg.sensors.estimator,
                       terrain=cfg.terrain.grid() if cfg.terrain.active else None)
    if p.friction is not None:  # the floor's friction decides every floor contact (geom priority)
        m = robot.model
        floor = np.array(robot.ground_geoms)
        m.geom_friction[floor, 0] = p.friction
        m.geom_priority[floor] = int(m.geom_priority.max()) + 1
    return robot


def check_target_speeds(speed, speed_range) -> np.ndarray:
    """Target speeds (m/s) as an array, or a UsageError naming the supported range."""
    speed = np.asarray(speed, dtype=float)
    lo, hi = speed_range
    if np.any(~np.isfinite(speed)) or np.any(speed < lo - 1e-9) or np.any(speed > hi + 1e-9):
        raise UsageError(f"target speed {speed.tolist()} m/s is outside the supported range {lo:g}-{hi:g} m/s")
    return speed


def check_steer(lateral, yaw_rate) -> tuple[np.ndarray, np.ndarray]:
    """Lateral speeds (m/s) and yaw rates (rad/s) as arrays, or a UsageError naming the supported range."""
    out = []
    for name, v, (lo, hi), unit in (("lateral speed", lateral, LATERAL_RANGE, "m/s"),
                                    ("yaw rate", yaw_rate, YAW_RATE_RANGE, "rad/s")):
        try:
            v = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise UsageError(f"{name} {v!r:.40}: a number ({unit}) expected") from None
        if np.any(~np.isfinite(v)) or np.any(v < lo - 1e-9) or np.any(v > hi + 1e-9):
            raise UsageError(f"{name} {v.tolist()} {unit} is outside the supported range {lo:g} to {hi:g} {unit}")
        out.append(v)
    return out[0], out[1]


class LocomotionEnv:
    #: per-env episode arrays that, with the physics, the controller's state and the generator, are the state
    STATE_ARRAYS = ("episode_length", "target_speed", "target_steer", "prev_actions", "prev_prev_actions", "obs",
                    "actor_obs")

    def __init__(self, config: EnvConfig = EnvConfig(), robot: Robot | None = None, seed: int = 0):
        self.cfg = config
        self.robot = robot or robot_for(config)
        self.num_envs = n = config.num_envs
        self.physics = BatchedPhysics(self.robot, n, config.physics.nthread)
        self.state = RobotState(self.physics)
        self.control = ControllerCore(control_params(config, self.robot), n)
        self.tg = self.control.tg
        self.obs_layout = self.control.layout
        self.obs_dim = self.control.obs_dim
        self.action_dim = self.control.action_dim
        self.mirror = MirrorMaps(self.robot, self.obs_layout)
        self.dt = 1.0 / CONTROL_HZ
        self.rng = np.random.default_rng(seed)
        # per-env episode state (the controller's is self.control.state)
        self.episode_length = np.zeros(n, dtype=np.int64)
        self.target_speed = np.zeros(n)
        self.target_steer = np.zeros((n, 2))  # (v_y,c m/s, omega_c rad/s): 0 without observation.steer
        self.prev_actions = np.zeros((n, self.action_dim))
        self.prev_prev_actions = np.zeros((n, self.action_dim))
        self.obs = np.zeros((n, self.obs_dim))  # the last observation: clean (the critic's)
        self.actor_obs = np.zeros((n, self.obs_dim))  # and as the actor saw it (sensor noise)
        self.nan_resets = 0
        self._target_override: np.ndarray | None = None
        self._steer_override: np.ndarray | None = None
        rc = config.randomization
        self.randomizer = Randomizer(rc, self.physics, self.robot, self.dt) if rc.active else None
        self.sensor_model = SensorModel(config.sensors, self.physics, self.state, self.dt) if config.sensors.estimator else None
        self._readings: dict | None = None  # the sensor model's last reading
        self._fresh = np.ones(n, bool)  # envs reset since their last step (latency buffer restarts)
        self.terrain = None
        if config.terrain.active:
            try:
                self.terrain = Terrain(config.terrain, self.physics, self.robot, self.rng)
            except ValueError as exc:
                raise UsageError(str(exc)) from None
        self.reset_all()

    # ---------------------------------------------------------------------------- resets
    def reset_all(self, seed: int | None = None) -> np.ndarray:
        """Resets every env; returns the actor's observation (:meth:`observe`)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset(np.arange(self.num_envs))
        self.unstepped = True  # every env at its episode's first measurement
        return self.observe(np.ones(self.num_envs, bool))[1]

    def set_target_speed(self, speed, envs=None) -> None:
        """Commands a target speed (m/s) for the given envs (default all), now and at resets."""
        speed = check_target_speeds(speed, self.cfg.command.speed_range)
        envs = np.arange(self.num_envs) if envs is None else np.asarray(envs)
        if self._target_override is None:
            self._target_override = np.full(self.num_envs, np.nan)
        self._target_override[envs] = speed
        self.target_speed[envs] = speed

    def set_steer(self, lateral, yaw_rate, envs=None) -> None:
        """Commands a lateral speed (m/s, + = left) and a yaw rate (rad/s, + = left) for the given
        envs (default all), now and at resets; needs ``observation.steer`` unless both are 0."""
        lateral, yaw_rate = check_steer(lateral, yaw_rate)
        if not self.cfg.observation.steer and (np.any(lateral != 0) or np.any(yaw_rate != 0)):
            raise UsageError("this policy takes forward-speed commands only (observation.steer is off); "
                             "command a lateral speed and yaw rate of 0, or use a steering policy")
        envs = np.arange(self.num_envs) if envs is None else np.asarray(envs)
        if self._steer_override is None:
            self._steer_override = np.full((self.num_envs, 2), np.nan)
        self._steer_override[envs, 0] = lateral
        self._steer_override[envs, 1] = yaw_rate
        self.target_steer[envs] = self._steer_override[envs]

    def clear_target_speed(self) -> None:
        """Back to commands drawn from ``env.command`` at every reset."""
        self._target_override = None
        self._steer_override = None

    def draw_targets(self, envs: np.ndarray) -> np.ndarray:
        """Target speeds for ``envs`` from the env's generator (``env.command``; on uneven lanes
        up to ``Terrain.speed_max`` and at most ``Terrain.speed_cap``), or the ones
        :meth:`set_target_speed` fixed."""
        c = self.cfg.command
        lo, hi = c.speed_range
        v = self.rng.uniform(lo, hi, size=envs.size)
        top = hi if self.terrain is None else np.maximum(self.terrain.speed_max(envs, hi), lo)
        if hi > lo:  # a lane type's lower top: the same uniform draw, scaled into lo .. top (others: as drawn)
            v = np.where(top < hi, lo + (v - lo) * (top - lo) / (hi - lo), v)
        if c.slow_probability > 0:  # more slow walking than a uniform draw gives (draws as before at 0)
            slow = self.rng.uniform(*c.slow_range, size=envs.size)
            v = np.where(self.rng.uniform(size=envs.size) < c.slow_probability, np.clip(slow, lo, top), v)
        if c.zero_probability > 0:  # standing still is a command of its own, not a rare draw
            v = np.where(self.rng.uniform(size=envs.size) < c.zero_probability, 0.0, v)
        if self.terrain is not None:  # the uneven lanes' speed cap (before any fixed command: that is kept)
            v = np.minimum(v, self.terrain.speed_cap(envs, hi))
        if self._target_override is not None:
            fixed = self._target_override[envs]
            v = np.where(np.isnan(fixed), v, fixed)
        return v

    def draw_steer(self, envs: np.ndarray) -> np.ndarray:
        """Steering commands (envs, 2) (v_y,c, omega_c) from the env's generator (``env.command``:
        each drawn with its probability from its range, else 0), or the ones :meth:`set_steer`
        fixed. Draws nothing from the generator when the config does not steer (the forward-only
        draws stay as they were)."""
        c = self.cfg.command
        out = np.zeros((envs.size, 2))
        if c.steers:
            for j, (rng, p) in enumerate(((c.lateral_range, c.lateral_probability),
                                          (c.yaw_rate_range, c.yaw_rate_probability))):
                v = self.rng.uniform(*rng, size=envs.size)
                out[:, j] = np.where(self.rng.uniform(size=envs.size) < p, v, 0.0)
        if self._steer_override is not None:
            fixed = self._steer_override[envs]
            out = np.where(np.isnan(fixed), out, fixed)
        return out

    def reset_envs(self, envs: np.ndarray) -> None:
        """Starts a new episode in ``envs`` (indices): pose, target speed, controller, randomisation."""
        self._reset(np.asarray(envs))

    def _reset(self, envs: np.ndarray) -> None:
        if envs.size == 0:
            return
        r = self.robot
        qpos = np.tile(r.home_qpos, (envs.size, 1))
        qpos[:, r.qpos_adr] += self.rng.uniform(-1, 1, (envs.size, 12)) * self.cfg.episode.init_joint_noise
        self.physics.set_state(envs, qpos, np.zeros((envs.size, r.model.nv)))
        if self.terrain is not None:  # the start pad is flat at height 0: the pose stands as on the plane
            self.terrain.reset(envs, self.rng)
            self.terrain.start_x[envs] = self.state.base_pos[envs, 0]
        self.target_speed[envs] = self.draw_targets(envs)
        self.target_steer[envs] = self.draw_steer(envs)
        self.episode_length[envs] = 0
        self.prev_actions[envs] = 0.0
        self.prev_prev_actions[envs] = 0.0
        self.control.reset(envs, self.state.rpy[envs, 2])  # the IMU's yaw drift starts from 0 here too
        if self.sensor_model is not None:
            self.sensor_model.reset(envs, self.rng)
        if self.randomizer is not None:
            self.randomizer.resample(envs, self.rng, self.episode_length)
            self._fresh[envs] = True

    # ---------------------------------------------------------------------------- state
    @property
    def actions(self) -> np.ndarray:
        """(N, 14) the clipped actions of the last step."""
        return self.control.action

    @property
    def amplitude(self) -> np.ndarray:
        return self.control.amplitude

    @property
    def period(self) -> np.ndarray:
        return self.control.period

    @property
    def yaw0(self) -> np.ndarray:
        return self.control.yaw0

    def get_state(self) -> dict[str, np.ndarray | str]:
        """Everything that determines the future of the env (for checkpoints): physics rows,
        sensors, the controller, the per-env episode arrays and the generator (JSON)."""
        out: dict = {"physics_state": self.physics.state.copy(), "sensordata": self.physics.sensordata.copy()}
        out |= self.control.get_state()
        out |= {k: getattr(self, k).copy() for k in self.STATE_ARRAYS}
        out["rng"] = json.dumps(self.rng.bit_generator.state)
        if self.randomizer is not None:
            out |= self.randomizer.get_state() | {"fresh": self._fresh.copy()}
        if self.sensor_model is not None:
            out |= self.sensor_model.get_state()
        if self.terrain is not None:
            out |= self.terrain.get_state()
        return out

    def set_state(self, s: dict) -> None:
        """Restores :meth:`get_state`'s dict (arrays or tensors); the next step continues exactly.
        A dict that lacks a part of this env's state (an older hopftrack's, or another config's)
        is a UsageError naming it."""
        a = lambda v: np.asarray(v.numpy() if hasattr(v, "numpy") else v)  # noqa: E731
        missing = [k for k in self.get_state() if k not in s]
        if missing:
            raise UsageError(f"the saved env state lacks {', '.join(missing[:4])} (written by an older hopftrack or "
                             "for another env); start a new run, or fine-tune from it with --init_from")
        self.physics.state[:] = a(s["physics_state"])
        self.physics.sensordata[:] = a(s["sensordata"])
        self.control.set_state({k: a(s[k]) for k in self.control.get_state()})
        for k in self.STATE_ARRAYS:
            getattr(self, k)[:] = a(s[k])
        self.rng.bit_generator.state = json.loads(s["rng"])
        self.unstepped = False
        if self.randomizer is not None:
            self.randomizer.set_state(s, a)
            self._fresh[:] = a(s["fresh"])
        if self.sensor_model is not None:
            self.sensor_model.set_state(s, a)
        if self.terrain is not None:
            self.terrain.set_state(s, a)

    # ---------------------------------------------------------------------------- observation
    def reference_speed(self) -> np.ndarray:
        return self.control.reference_speed()

    def base_height(self) -> np.ndarray:
        """The trunk origin's height above the ground under it (m): above the plane, or above the
        terrain (:meth:`hopftrack.env.terrain.Terrain.height_at`)."""
        pos = self.state.base_pos
        return pos[:, 2] if self.terrain is None else pos[:, 2] - self.terrain.height_at(pos[:, :2])

    def true_state(self) -> dict[str, np.ndarray]:
        """The simulator's true trunk and joint state, per env (:data:`hopftrack.control.SENSORS`)."""
        st = self.state
        return {"base_linvel": st.base_linvel, "base_height": self.base_height(), "rpy": st.rpy,
                "base_angvel": st.base_angvel, "joint_pos": st.joint_pos, "joint_vel": st.joint_vel}

    def sensors(self) -> dict[str, np.ndarray]:
        """What the controller read at the last observation, per env: the sensor model's reading
        (:data:`hopftrack.control.ROBOT_SENSORS`) with ``env.sensors.estimator`` on, else the true
        state (:meth:`true_state`)."""
        return self.true_state() if self.sensor_model is None else self._readings

    @property
    def asymmetric(self) -> bool:
        """Whether the actor's observation differs from the clean one (the critic's)."""
        return self.randomizer is not None or self.sensor_model is not None

    def observation(self) -> np.ndarray:
        """The clean observation of the current state, from the true state (changes nothing)."""
        return self.control.observation(self.true_state(), self.target_speed, self.target_steer)

    def observe(self, fresh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The observation stage of a step: the controller's observation of the sensors,
        (clean: of the true state, the actor's: of the sensors through the estimator if any, with
        the randomisation's observation noise if any); the controller's terms measure from the
        actor's, their memory restarting in the ``fresh`` envs (just reset). :meth:`step` and
        :meth:`reset_all` end with it."""
        noise = None if self.randomizer is None else (lambda o: self.randomizer.noisy(o, self.rng))
        truth = self.true_state()
        if self.sensor_model is None:
            obs, actor = self.control.observe(truth, self.target_speed, fresh, noise, steer=self.target_steer)
        else:
            impulse = None if self.randomizer is None or self.unstepped else self.randomizer.impulse
            self._readings = self.sensor_model.read(self.rng, advance=not self.unstepped, impulse=impulse)
            obs, actor = self.control.observe(self._readings, self.target_speed, fresh, noise, truth=truth,
                                              steer=self.target_steer)
        self.obs[:], self.actor_obs[:] = obs, actor
        return obs, actor

    # ---------------------------------------------------------------------------- step stages
    def apply_action(self, action: np.ndarray) -> np.ndarray:
        """The action stage of a step: the controller's joint targets for ``action`` (N, 14), as
        they reach the servos (the randomisation's latency)."""
        self.prev_prev_actions[:] = self.prev_actions
        self.prev_actions[:] = self.control.action
        q = self.control.act(action)
        if self.randomizer is not None:  # latency: the targets of a few steps ago reach the servos
            q = self.randomizer.delay(q, self._fresh)
            self._fresh[:] = False
        return q

    def simulate(self, targets: np.ndarray) -> np.ndarray:
        """The physics stage of a step: one control step of MuJoCo (and the randomisation's
        pushes); returns the envs whose simulation broke."""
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
            v_lateral=st.base_linvel[:, 1], lateral_command=self.target_steer[:, 0],
            yaw_rate_command=self.target_steer[:, 1],
            pitch=rpy[:, 1], angvel=st.base_angvel,
            phase_stance=self.control.tg.stance(), foot_contact=st.foot_contact, thigh_contact=st.thigh_contact,
            action=self.actions,
            prev_action=self.prev_actions, prev_prev_action=self.prev_prev_actions, torque=st.torque)
        terms = reward_terms(inputs, self.cfg.reward)
        reward = total_reward(terms, self.cfg.reward.weights)
        return terms, np.where(broken, 0.0, reward)

    def _update_commands(self, ended: np.ndarray) -> None:
        k = self.cfg.command.resample_steps
        if k > 0:
            idx = np.flatnonzero((self.episode_length % k == 0) & ~ended)
            if idx.size:
                self.target_speed[idx] = self.draw_targets(idx)
                self.target_steer[idx] = self.draw_steer(idx)

    def _auto_reset(self, ended: np.ndarray, fell: np.ndarray, info: dict) -> None:
        done = np.flatnonzero(ended)
        if done.size:
            info["final_obs"] = self.observation()[done]
            info["final_envs"] = done
            if self.terrain is not None:  # the curriculum: how far the ending episodes walked
                walked = self.state.base_pos[done, 0] - self.terrain.start_x[done]
                left = np.maximum(self.cfg.episode.length - self.episode_length[done], 0) * self.dt
                self.terrain.update_levels(done, walked, fell[done], self.rng, self.target_speed[done] * left)
            self._reset(done)

    def step(self, action: np.ndarray):
        """Advances every env one control step. Returns obs, reward, terminated, truncated, info."""
        self.unstepped = False
        broken = self.simulate(self.apply_action(action))
        st = self.state
        v_r = st.base_linvel[:, 0]
        v_ref = self.reference_speed()
        rpy = st.rpy
        yaw_error = wrap_angle(rpy[:, 2] - self.yaw0)
        if self.terrain is None:
            rpy_ground = rpy
        else:  # roll and pitch relative to the ground's mean plane (a slope's lean costs nothing)
            grades = self.terrain.grades(st.base_pos[:, :2], rpy[:, 2])
            roll_g, pitch_g = self.terrain.tilt(grades)
            rpy_ground = rpy - np.stack([roll_g, pitch_g, np.zeros_like(roll_g)], axis=1)
        terms, reward = self._rewards(v_r, v_ref, rpy_ground, yaw_error, broken)
        fell = fallen(self.base_height(), rpy, st.body_contacts, self.cfg.episode.fall) & ~broken
        terminated = fell | broken
        truncated = (self.episode_length >= self.cfg.episode.length) & ~terminated
        if self.terrain is not None:  # leaving the lane ends the episode as a time-out
            self.terrain.commanded += self.target_speed * self.dt
            truncated |= self.terrain.off_lane(st.base_pos[:, :2]) & ~terminated
        info = {
            "reward_terms": terms,
            "v_robot": v_r.copy(),
            "v_target": self.target_speed.copy(),
            "v_lateral": st.base_linvel[:, 1].copy(),
            "yaw_rate": st.base_angvel[:, 2].copy(),
            "steer_target": self.target_steer.copy(),
            "v_ref": v_ref,
            "amplitude": self.amplitude.copy(),
            "period": self.period.copy(),
            "knee_lift": self.control.knee_lift.copy(),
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
        if self.terrain is not None:
            info["terrain_level"] = self.terrain.level.copy()
            info["v_ground"] = self.terrain.ground_speed(rpy[:, 2], self.physics.qvel[:, st.free_v:st.free_v + 3],
                                                         grades)
        self._auto_reset(terminated | truncated, fell | broken, info)
        obs, noisy = self.observe(terminated | truncated)
        if self.asymmetric:
            info["critic_obs"] = obs  # the clean observation, for an asymmetric critic
        if self.randomizer is not None:
            info["pushes"] = self.randomizer.pushes.copy()
        return noisy, reward, terminated, truncated, info

    def close(self) -> None:
        self.physics.close()


def make_env(cfg: EnvConfig, seed: int = 0, robot: Robot | None = None) -> LocomotionEnv:
    """The one way to build the environment from its config (training, evaluation, demo, play)."""
    return LocomotionEnv(cfg, robot=robot, seed=seed)
