"""Reading the robot's state out of batched MuJoCo arrays (all vectorised over envs)."""

from __future__ import annotations

import numpy as np

from hopftrack.control.rotations import cross, quat_to_rpy
from hopftrack.env.physics import BatchedPhysics
from hopftrack.robot.model import CONTACT_BODIES, LEGS

#: Columns of the thighs in ``RobotState.body_contacts`` (FR, FL, RR, RL).
THIGH_COLUMNS = [CONTACT_BODIES.index(f"{leg}_thigh") for leg in LEGS]


def rotate_to_body(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Expresses world vectors v (..., 3) in the frame of unit quaternions q (..., 4): R(q)^T v."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * cross(u, v)
    return v - w * t + cross(u, t)


class RobotState:
    """Named views of the batched state the env, rewards and evaluation read."""

    def __init__(self, physics: BatchedPhysics):
        self.p = physics
        r = physics.robot
        self.robot = r
        self.free_q = int(physics.model.jnt_qposadr[physics.model.body_jntadr[r.trunk_body]])
        self.free_v = int(physics.model.jnt_dofadr[physics.model.body_jntadr[r.trunk_body]])

    @property
    def base_pos(self):
        return self.p.qpos[:, self.free_q : self.free_q + 3]

    @property
    def base_quat(self):
        return self.p.qpos[:, self.free_q + 3 : self.free_q + 7]

    @property
    def rpy(self):
        return quat_to_rpy(self.base_quat)

    @property
    def base_linvel(self):
        """Trunk linear velocity in the trunk frame: the free joint's world-frame linear velocity
        rotated into the trunk frame (state at the end of the step; MuJoCo's velocimeter sensor
        would hold the value from the start of the last substep)."""
        return rotate_to_body(self.base_quat, self.p.qvel[:, self.free_v : self.free_v + 3])

    @property
    def base_angvel(self):
        """Trunk angular velocity in the trunk frame (a free joint's qvel[3:6] is local)."""
        return self.p.qvel[:, self.free_v + 3 : self.free_v + 6]

    @property
    def joint_pos(self):
        return self.p.qpos[:, self.robot.qpos_adr]

    @property
    def joint_vel(self):
        return self.p.qvel[:, self.robot.qvel_adr]

    @property
    def foot_contact(self):
        return (self.p.sensordata[:, self.robot.sensor["foot_contact"]] > 0).astype(np.float64)

    @property
    def body_contacts(self):
        """(N, 9) bool: each body of ``CONTACT_BODIES`` (trunk, then hip and thigh per leg) touching anything."""
        return self.p.sensordata[:, self.robot.sensor["body_contact"]] > 0

    @property
    def body_contact(self):
        return np.any(self.body_contacts, axis=1)

    @property
    def thigh_contact(self):
        """(N, 4) 1.0 where a leg's thigh touches anything (FR, FL, RR, RL)."""
        return self.body_contacts[:, THIGH_COLUMNS].astype(np.float64)

    @property
    def torque(self):
        return self.p.sensordata[:, self.robot.sensor["torque"]]
