"""The state estimator: the trunk's velocity and height from what a Go1 measures (IMU, joint
encoders, foot force sensors), a kinematic-inertial Kalman filter in the style of the MIT
Cheetah / Pronto leg odometry.

Per control step (period ``dt``), for each robot:

1. **Orientation** from the IMU quaternion ``q`` (w, x, y, z): ``R = R(q)`` (trunk -> world);
   roll, pitch, yaw by :func:`quat_to_rpy` (the yaw drifts as the IMU's does; the controller
   keeps the heading relative to the yaw at reset).
2. **Prediction** with the accelerometer's specific force ``f`` and the gyroscope's ``w``, both
   in the trunk frame: the trunk velocity ``v`` (trunk frame) and the accelerometer bias ``b``,

       v <- v + dt (f - b + R^T g - w x v),      b <- b,       g = (0, 0, -9.81) m/s^2.

3. **Leg odometry**: a foot on the ground does not move, so each stance foot i measures
   ``v_i = -(pdot_i + w x p_i)`` (``p_i``, ``pdot_i``: the foot's position and velocity relative
   to the trunk from the encoders, at the foot's lowest point: a sphere foot rolls,
   :class:`hopftrack.control.kinematics.LegKinematics`). The feet count with weights
   ``c_i = max(ramp(F_i, contact_force), ramp(min_j F_j, stand_force))`` of their force sensor
   readings ``F_i`` (``ramp(F, (lo, hi)) = clip((F - lo) / (hi - lo), 0, 1)``): a foot must
   carry about half the robot's weight to count while it trots (a lightly loaded foot, just
   down or about to lift, slides: in MuJoCo as on a floor), all four count when each carries a
   share (standing); the measurement is ``z = sum c_i v_i / C`` with variance
   ``sigma_leg^2 / C`` (``C = sum c_i``; no update when ``C < 0.5``).
4. **Update**: a Kalman filter on (v, b) per axis (x, y, z: the cross-axis terms of ``w x v``
   are kept in the prediction of the mean, left out of the covariance), process noise
   ``accel_noise^2 dt^2`` on v and ``bias_walk^2 dt`` on b, measurement ``z`` of v.
5. **Height** above the ground under the stance feet: ``h_i = -(R p_i)_z + r_foot``, and
   ``h <- h + dt (R v)_z``, then ``h <- h + (dt / height_tau) (sum c_i h_i / C - h)`` when
   ``C >= 0.5``.

At an episode's first measurement (``fresh``) v is the leg odometry's (0 without contact), b is
0 and h the feet's. The output is the trunk state the observation is made of
(:data:`hopftrack.control.layout.SENSORS`): ``base_linvel`` = v, ``base_height`` = h, ``rpy``,
``base_angvel`` = w, ``joint_pos``, ``joint_vel``.

Part of the controller core (``hopftrack.control``: NumPy only).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .kinematics import LegKinematics
from .rotations import cross, quat_to_rpy, world_z_in_trunk

GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class EstimatorParams:
    """The estimator's settings: process noise of the acceleration (m/s^2) and of the bias
    (m/s^2 per sqrt(s)), one foot's odometry noise (m/s), the force ramps that make a foot count
    as on the ground (N; ``hopftrack.env.control`` scales them to the robot's weight: 0.5-0.8
    and 0.1-0.2 m g), the height filter's time constant (s), the initial bias spread (m/s^2),
    and the leg chains (``hopftrack.robot.Robot.leg_chain``)."""

    legs: dict
    accel_noise: float = 1.0
    bias_walk: float = 0.1
    leg_noise: float = 0.2
    contact_force: tuple[float, float] = (62.0, 100.0)
    stand_force: tuple[float, float] = (12.0, 25.0)
    height_tau: float = 0.05
    bias_init: float = 0.3

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "EstimatorParams":
        d = dict(d)
        for k in ("contact_force", "stand_force"):
            d[k] = tuple(float(v) for v in d[k])
        p = cls(**d)
        if not (p.accel_noise > 0 and p.bias_walk >= 0 and p.leg_noise > 0 and p.height_tau > 0 and p.bias_init >= 0
                and all(0 <= lo < hi for lo, hi in (p.contact_force, p.stand_force))):
            raise ValueError(f"estimator settings out of range: {d | {'legs': '...'}}")
        return p


#: The estimator's state arrays per robot: name -> shape (the filter's mean and covariance).
STATE = {"est_v": (3,), "est_bias": (3,), "est_p_vv": (3,), "est_p_vb": (3,), "est_p_bb": (3,), "est_height": ()}


class StateEstimator:
    """The filter of the module docstring for N robots; its state lives in the controller core's
    ``state`` dict (:data:`STATE`), so that it is saved and restored with the rest."""

    def __init__(self, params: EstimatorParams, dt: float):
        self.p, self.dt = params, dt
        self.kin = LegKinematics(params.legs)

    def measure_legs(self, up, gyro, q, dq, force):
        """Leg odometry from the world's z axis in the trunk frame ``up`` (N, 3) (the third row of
        R), gyro, encoders and foot forces: (velocity measurement (N, 3), its weight C (N,),
        height measurement (N,))."""
        foot, foot_vel = self.kin.feet(q, dq, down=-up)
        ramp = lambda f, r: np.clip((f - r[0]) / (r[1] - r[0]), 0.0, 1.0)  # noqa: E731
        c = np.maximum(ramp(force, self.p.contact_force), ramp(force.min(axis=1, keepdims=True), self.p.stand_force))
        total = c.sum(axis=1)
        safe = np.maximum(total, 1e-9)[:, None]
        v_feet = -(foot_vel + cross(gyro[:, None, :], foot))
        v = np.einsum("nl,nli->ni", c, v_feet) / safe
        h_feet = -(up[:, None, :] * foot).sum(axis=2)
        w = np.where(total[:, None] > 1e-9, c, 1.0)  # no foot on the ground: the mean of the four
        h = (w * h_feet).sum(axis=1) / w.sum(axis=1)
        return v, total, h

    def update(self, state: dict, sensors: dict, fresh: np.ndarray) -> dict:
        """One step of the filter for ``sensors`` (name -> (N, size),
        :data:`hopftrack.control.layout.ROBOT_SENSORS`); ``fresh`` (N,) marks the robots whose
        episode starts with this measurement. Returns the trunk state (the SENSORS dict)."""
        p, dt = self.p, self.dt
        quat = np.asarray(sensors["imu_quaternion"], dtype=np.float64)
        quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        up = world_z_in_trunk(quat)  # the third row of R(q): what the filter needs of it
        gyro = np.asarray(sensors["imu_gyroscope"], dtype=np.float64)
        acc = np.asarray(sensors["imu_accelerometer"], dtype=np.float64)
        q, dq = np.asarray(sensors["joint_pos"], dtype=np.float64), np.asarray(sensors["joint_vel"], dtype=np.float64)
        v, b, h = state["est_v"], state["est_bias"], state["est_height"]
        pvv, pvb, pbb = state["est_p_vv"], state["est_p_vb"], state["est_p_bb"]
        # prediction
        v += dt * (acc - b - GRAVITY * up - cross(gyro, v))  # R^T g = -9.81 up
        h += dt * (up * v).sum(axis=1)
        pvv += -2.0 * dt * pvb + dt * dt * pbb + (p.accel_noise * dt) ** 2
        pvb -= dt * pbb
        pbb += p.bias_walk ** 2 * dt
        force = np.asarray(sensors["foot_force"], dtype=np.float64)
        z, weight, h_meas = self.measure_legs(up, gyro, q, dq, force)
        # the leg odometry's update
        on = weight >= 0.5
        r = np.where(on, p.leg_noise ** 2 / np.maximum(weight, 0.5), np.inf)[:, None]
        s = pvv + r
        kv, kb = pvv / s, pvb / s
        innovation = z - v
        v += kv * innovation
        b += kb * innovation
        pbb -= kb * pvb
        pvb *= 1.0 - kv
        pvv *= 1.0 - kv
        h += np.where(on, min(1.0, dt / p.height_tau) * (h_meas - h), 0.0)
        # an episode's first measurement: the legs' velocity and height, no bias
        if fresh.any():
            v[fresh] = np.where(on[fresh, None], z[fresh], 0.0)
            b[fresh] = 0.0
            h[fresh] = h_meas[fresh]
            pvv[fresh] = p.leg_noise ** 2
            pvb[fresh] = 0.0
            pbb[fresh] = p.bias_init ** 2
        return {"base_linvel": v.copy(), "base_height": h.copy(), "rpy": quat_to_rpy(quat), "base_angvel": gyro,
                "joint_pos": q, "joint_vel": dq}
