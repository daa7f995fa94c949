"""Mirror maps psi_o (observations) and psi_a (actions): left <-> right reflection.

Both are ``x[..., perm] * sign`` with (perm, sign) derived from the robot's index/sign maps and
the observation layout (hopftrack.env.observation); they work on NumPy arrays and torch tensors.
Each is an involution (tests). :func:`mirror_state` reflects a MuJoCo state, for the test that
mirroring the simulated state gives the mirrored observation.
"""

from __future__ import annotations

import numpy as np

from hopftrack.env.observation import OBS_LAYOUT, action_mirror_map, obs_slices, observation_mirror_map
from hopftrack.robot import Robot


class MirrorMaps:
    def __init__(self, robot: Robot, layout=None):
        self.robot = robot
        self.obs_perm, self.obs_sign = observation_mirror_map(robot, layout or OBS_LAYOUT)
        prev = obs_slices(layout or OBS_LAYOUT)["prev_action"]  # the observation holds the action
        self.act_perm, self.act_sign = action_mirror_map(robot, prev.stop - prev.start)
        self._torch = {}

    def _apply(self, x, perm, sign):
        if isinstance(x, np.ndarray):
            return x[..., perm] * sign
        import torch

        key = (id(perm), x.device, x.dtype)
        if key not in self._torch:
            self._torch[key] = (torch.as_tensor(perm, device=x.device),
                                torch.as_tensor(sign, device=x.device, dtype=x.dtype))
        p, s = self._torch[key]
        return x[..., p] * s

    def mirror_observation(self, obs):
        """psi_o: swap left/right legs, negate lateral and roll/yaw quantities and ab/ad joints."""
        return self._apply(obs, self.obs_perm, self.obs_sign)

    def mirror_action(self, action):
        """psi_a: swap left/right residuals, negate ab/ad residuals, keep the TG actions."""
        return self._apply(action, self.act_perm, self.act_sign)


def mirror_state(robot: Robot, qpos: np.ndarray, qvel: np.ndarray, free_q: int, free_v: int):
    """Reflects MuJoCo states (..., nq), (..., nv) through the x-z plane (y -> -y)."""
    qpos, qvel = qpos.copy(), qvel.copy()
    qpos[..., free_q + 1] *= -1.0  # y
    w, x, y, z = (qpos[..., free_q + 3 + i].copy() for i in range(4))
    qpos[..., free_q + 3], qpos[..., free_q + 4] = w, -x
    qpos[..., free_q + 5], qpos[..., free_q + 6] = y, -z
    qvel[..., free_v + 1] *= -1.0  # world vy
    qvel[..., free_v + 3] *= -1.0  # local wx
    qvel[..., free_v + 5] *= -1.0  # local wz
    qpos[..., robot.qpos_adr] = robot.mirror_joints(qpos[..., robot.qpos_adr])
    qvel[..., robot.qvel_adr] = robot.mirror_joints(qvel[..., robot.qvel_adr])
    return qpos, qvel
