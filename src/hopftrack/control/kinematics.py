"""Leg kinematics: where each foot is, and how fast it moves, relative to the trunk, from the joint
encoders alone (the state estimator's leg odometry, :mod:`hopftrack.control.estimator`).

A leg is a chain trunk -> hip -> thigh -> calf body, one hinge joint each (the chain's numbers:
``hopftrack.robot.Robot.leg_chain``, kept in ``RobotParams.legs``). With ``T_k`` the fixed pose
of body k in its parent, ``c_k`` the joint's anchor and ``a_k`` its axis in body k, and ``q_k``
its angle, the pose of body k in the trunk frame is

    T_k' = T_{k-1}' T_k Tr(c_k) Rot(a_k, q_k) Tr(-c_k),        T_0' = identity,

the foot (the centre of the calf's sphere) is ``p = T_3' f``, and its velocity relative to the
trunk, in the trunk frame, is the sum over the joints of ``dq_k a_k' x (p - o_k')`` (``a_k'``,
``o_k'``: the joint's axis and anchor in the trunk frame).

Part of the controller core (``hopftrack.control``: NumPy only).
"""

from __future__ import annotations

import numpy as np

from .rotations import cross


def _skew(a: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) the cross-product matrices."""
    z = np.zeros(a.shape[:-1])
    return np.stack([np.stack([z, -a[..., 2], a[..., 1]], -1),
                     np.stack([a[..., 2], z, -a[..., 0]], -1),
                     np.stack([-a[..., 1], a[..., 0], z], -1)], -2)


class LegKinematics:
    """The four legs of one robot (the chain of :attr:`RobotParams.legs`), for N robots at once
    (4 x 4 homogeneous transforms, batched over robots and legs)."""

    def __init__(self, legs: dict):
        a = lambda k: np.asarray(legs[k], dtype=np.float64)  # noqa: E731
        body_pos, body_rot, anchor, axis = a("body_pos"), a("body_rot"), a("joint_pos"), a("axis")
        self.axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)  # (4, 3, 3): leg, joint, xyz
        self.foot = np.append(a("foot_pos"), np.ones((4, 1)), axis=1)  # (4, 4) homogeneous
        self.foot_radius = a("foot_radius")  # (4,)
        # T_k Tr(c_k) and Tr(-c_k) of each leg and joint, (4, 3, 4, 4), folded: between the joint
        # rotations stand the constants Tr(-c_{k-1}) T_k Tr(c_k); after the last, Tr(-c_2) f
        before = np.tile(np.eye(4), (4, 3, 1, 1))
        before[..., :3, :3] = body_rot
        before[..., :3, 3] = body_pos + np.einsum("lkij,lkj->lki", body_rot, anchor)
        after = np.tile(np.eye(4), (4, 3, 1, 1))
        after[..., :3, 3] = -anchor
        self._between = [before[:, 0]] + [after[:, k - 1] @ before[:, k] for k in (1, 2)]  # (4, 4, 4) each
        self._foot = (after[:, 2] @ self.foot[..., None])  # (4, 4, 1)
        # per joint the columns (axis, 0) and (0, 1): one product gives its axis and anchor
        self._axis_anchor = np.zeros((4, 3, 4, 2))
        self._axis_anchor[..., :3, 0] = self.axis
        self._axis_anchor[..., 3, 1] = 1.0
        self._k = _skew(self.axis)  # (4, 3, 3, 3)
        self._k2 = self._k @ self._k
        self._eye = np.eye(3)

    def feet(self, q: np.ndarray, dq: np.ndarray, down: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and velocities (N, 12), canonical order -> the foot positions and their
        velocities relative to the trunk, both in the trunk frame: (N, 4, 3) each. With ``down``
        (N, 3), the unit vector of gravity in the trunk frame, the points are the feet's lowest
        points (centre + radius x down: where a foot touches flat ground; a sphere that rolls
        has its centre moving and this point still), each moving with its calf."""
        n = q.shape[0]
        q, dq = q.reshape(n, 4, 3), dq.reshape(n, 4, 3)
        s, c = np.sin(q)[..., None, None], np.cos(q)[..., None, None]
        turn = np.zeros((n, 4, 3, 4, 4))
        turn[..., :3, :3] = self._eye + s * self._k + (1.0 - c) * self._k2  # Rodrigues: Rot(a_k, q_k)
        turn[..., 3, 3] = 1.0
        pose = self._between[0]
        frames = []
        for k in range(3):
            if k:
                pose = pose @ turn[:, :, k - 1] @ self._between[k]
            frames.append(pose @ self._axis_anchor[:, k])  # (n, 4, 4, 2): the joint's axis, anchor
        foot = (pose @ turn[:, :, 2] @ self._foot)[..., :3, 0]
        if down is not None:
            foot = foot + self.foot_radius[:, None] * down[:, None, :]
        vel = sum(dq[:, :, k, None] * cross(f[..., :3, 0], foot - f[..., :3, 1]) for k, f in enumerate(frames))
        return foot, vel
