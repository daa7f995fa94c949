"""What a Go1's hardware measures, simulated: the ``env.sensors`` section and :class:`SensorModel`.

Off by default (the actor then reads the simulator's true trunk state, as every policy before
this section did). With ``env.sensors.estimator`` on, each control step reads, per env, the
robot's sensors (:data:`hopftrack.control.layout.ROBOT_SENSORS`, unitree_legged_sdk 3.8's
``LowState``) with the errors below, and the controller's state estimator
(:mod:`hopftrack.control.estimator`) turns them into the trunk velocity and height the policy
sees; the critic, the rewards, the falls and every metric keep the true state.

==================  ====================================================================  ===========
sensor              model (per reading: white noise; per episode: drawn once at reset)    default
==================  ====================================================================  ===========
imu_quaternion      true orientation with roll / pitch errors (bias +-tilt_bias per        0.005 rad,
                    episode, white tilt_noise) and a yaw that drifts at a rate drawn        0.01 rad,
                    in +-yaw_drift per episode (no magnetometer)                            3e-4 rad/s
imu_gyroscope       true trunk angular velocity + bias (+-gyro_bias) + white gyro_noise     0.005, 0.01 rad/s
imu_accelerometer   MuJoCo's accelerometer at the trunk origin, the mean over the control   0.1, 0.1 m/s^2
                    step's physics steps (the IMU's low-pass), + bias (+-accel_bias)
                    + white accel_noise; a randomisation push (a velocity jump in
                    MuJoCo) reads as R^T dv / dt in its step
joint_pos           true angle + white joint_pos_noise, quantised to encoder_resolution     1e-3, 2.1e-5 rad
joint_vel           true velocity + white joint_vel_noise                                   0.1 rad/s
foot_force          |net contact force| x a gain drawn per foot in foot_force_scale,        [0.8, 1.2],
                    + an offset in +-foot_force_offset + white foot_force_noise, >= 0       5 N, 5 N
==================  ====================================================================  ===========

Where the defaults come from (docs/deploy.md, "Sensors"): the IMU figures are those of a
consumer MEMS IMU of the BMI088 class after the start-up calibration (gyro noise density
0.014 deg/s/sqrt(Hz), accelerometer 175 ug/sqrt(Hz): at 100 Hz about 0.002 rad/s and 0.02 m/s^2,
raised here 5x for the trot's vibration); the yaw drift (about 1 deg/min) is what Go1 users
report for the IMU's own fused yaw; the encoder resolution assumes a 15-bit motor-side encoder
behind the Go1's 9.1:1 gear; the foot sensors of a Go1 give uncalibrated, drifting readings,
hence the gain and offset per episode. All are randomised per episode in training by the draws
above; scale them all with ``env.sensors.scale``.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field, field_validator

from hopftrack.config import Section
from hopftrack.control.rotations import quat_to_rpy
from hopftrack.env.state import rotate_to_body


class SensorConfig(Section):
    """The robot's sensors and the state estimator (off by default: true trunk state)."""

    estimator: bool = False
    """the actor reads the robot's sensors (IMU, joint encoders, foot forces, with the errors
    below) through the controller's state estimator; off: the simulator's true trunk velocity
    and height (every policy before this setting)"""
    scale: float = Field(1.0, ge=0.0, le=10.0)
    """factor on every error below (0: perfect sensors, the estimator still runs)"""
    gyro_noise: float = Field(0.01, ge=0.0, le=1.0)
    """gyroscope white noise (rad/s, std per reading)"""
    gyro_bias: float = Field(0.005, ge=0.0, le=1.0)
    """gyroscope bias per episode, uniform in +-this (rad/s)"""
    accel_noise: float = Field(0.1, ge=0.0, le=10.0)
    """accelerometer white noise (m/s^2, std per reading)"""
    accel_bias: float = Field(0.1, ge=0.0, le=10.0)
    """accelerometer bias per episode, uniform in +-this per axis (m/s^2)"""
    tilt_noise: float = Field(0.005, ge=0.0, le=0.5)
    """roll / pitch white noise of the IMU's orientation (rad)"""
    tilt_bias: float = Field(0.01, ge=0.0, le=0.5)
    """roll / pitch error per episode, uniform in +-this (rad)"""
    yaw_drift: float = Field(3e-4, ge=0.0, le=0.1)
    """drift rate of the IMU's yaw per episode, uniform in +-this (rad/s)"""
    joint_pos_noise: float = Field(1e-3, ge=0.0, le=0.5)
    """encoder white noise (rad)"""
    encoder_resolution: float = Field(2.1e-5, ge=0.0, le=0.1)
    """encoder quantisation step (rad; 0: none)"""
    joint_vel_noise: float = Field(0.1, ge=0.0, le=10.0)
    """joint velocity white noise (rad/s)"""
    foot_force_scale: tuple[float, float] = (0.8, 1.2)
    """gain of each foot's force sensor per episode, uniform in [lo, hi]"""
    foot_force_offset: float = Field(5.0, ge=0.0, le=100.0)
    """offset of each foot's force sensor per episode, uniform in +-this (N)"""
    foot_force_noise: float = Field(5.0, ge=0.0, le=100.0)
    """foot force white noise (N)"""

    @field_validator("foot_force_scale")
    @classmethod
    def _gain_range(cls, v):
        lo, hi = v
        if not 0.1 <= lo <= hi <= 10.0:
            raise ValueError("need 0.1 <= low <= high <= 10")
        return v


def rpy_to_quat(rpy: np.ndarray) -> np.ndarray:
    """(..., 3) roll, pitch, yaw (ZYX) -> (..., 4) unit quaternions (w, x, y, z)."""
    h = 0.5 * np.asarray(rpy)
    cr, sr, cp, sp, cy, sy = np.cos(h[..., 0]), np.sin(h[..., 0]), np.cos(h[..., 1]), np.sin(h[..., 1]), \
        np.cos(h[..., 2]), np.sin(h[..., 2])
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=-1)


class SensorModel:
    """The sensor readings of a LocomotionEnv's batch (see the module table); its per-episode
    draws are its state (:meth:`get_state`)."""

    DRAWS = {"gyro_bias": (3,), "accel_bias": (3,), "tilt_bias": (2,), "yaw_rate": (), "yaw_offset": (),
             "force_scale": (4,), "force_offset": (4,)}

    def __init__(self, cfg: SensorConfig, physics, state, control_dt: float):
        self.cfg, self.physics, self.state, self.dt = cfg, physics, state, control_dt
        n = physics.num_envs
        self.p = {k: np.zeros((n, *shape)) for k, shape in self.DRAWS.items()}
        self.p["force_scale"][:] = 1.0
        sens = physics.robot.sensor
        self._acc, self._force = sens["accelerometer"], sens["foot_force"]

    def reset(self, envs: np.ndarray, rng: np.random.Generator) -> None:
        """New per-episode errors for ``envs``; the yaw drift starts from 0."""
        c, k, s = self.cfg, envs.size, self.cfg.scale
        sym = lambda half, shape: rng.uniform(-half * s, half * s, (k, *shape))  # noqa: E731
        self.p["gyro_bias"][envs] = sym(c.gyro_bias, (3,))
        self.p["accel_bias"][envs] = sym(c.accel_bias, (3,))
        self.p["tilt_bias"][envs] = sym(c.tilt_bias, (2,))
        self.p["yaw_rate"][envs] = sym(c.yaw_drift, ())
        self.p["yaw_offset"][envs] = 0.0
        lo, hi = c.foot_force_scale
        self.p["force_scale"][envs] = 1.0 + s * (rng.uniform(lo, hi, (k, 4)) - 1.0)
        self.p["force_offset"][envs] = sym(c.foot_force_offset, (4,))

    def read(self, rng: np.random.Generator, advance: bool, impulse=None) -> dict[str, np.ndarray]:
        """One reading of every sensor of every env (:data:`ROBOT_SENSORS`); ``advance`` moves the
        yaw drift on by one control step (False at a reset's first reading). ``impulse`` (N, 3):
        the world-frame velocity change the randomisation's pushes gave the trunks this step;
        a push sets the velocity without a force, so the accelerometer is given what a push
        delivered within the control step would make it read, ``R^T dv / dt``."""
        c, st, p, s = self.cfg, self.state, self.p, self.cfg.scale
        n = self.physics.num_envs
        white = lambda std, shape: rng.normal(0.0, std * s, (n, *shape)) if std * s > 0 else 0.0  # noqa: E731
        if advance:
            p["yaw_offset"] += p["yaw_rate"] * self.dt
        rpy = quat_to_rpy(st.base_quat)
        rpy[:, :2] += p["tilt_bias"] + white(c.tilt_noise, (2,))
        rpy[:, 2] += p["yaw_offset"]
        acc = self.physics.substep_sensordata[:, :, self._acc].mean(axis=1)
        if impulse is not None and impulse.any():
            acc = acc + rotate_to_body(st.base_quat, impulse) / self.dt
        q = st.joint_pos + white(c.joint_pos_noise, (12,))
        if c.encoder_resolution > 0:
            q = np.round(q / c.encoder_resolution) * c.encoder_resolution
        force = np.linalg.norm(self.physics.sensordata[:, self._force].reshape(n, 4, 3), axis=2)
        force = np.maximum(force * p["force_scale"] + p["force_offset"] + white(c.foot_force_noise, (4,)), 0.0)
        return {"imu_quaternion": rpy_to_quat(rpy),
                "imu_gyroscope": st.base_angvel + p["gyro_bias"] + white(c.gyro_noise, (3,)),
                "imu_accelerometer": acc + p["accel_bias"] + white(c.accel_noise, (3,)),
                "joint_pos": q, "joint_vel": st.joint_vel + white(c.joint_vel_noise, (12,)), "foot_force": force}

    def get_state(self) -> dict:
        return {f"sens_{k}": v.copy() for k, v in self.p.items()}

    def set_state(self, s: dict, arr) -> None:
        for k in self.p:
            self.p[k][:] = arr(s[f"sens_{k}"])
