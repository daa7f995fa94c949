"""The env's view of the controller's layouts (``hopftrack.control.layout``): the observation
layout of an env config, and the mirror maps (psi_o, psi_a as index/sign maps) built from the
layouts and the robot."""

from __future__ import annotations

import numpy as np

from hopftrack.control import layout
from hopftrack.control.layout import (ACTION, ACTION_DIM, ACTION_LAYOUT, EXTRA_CHANNELS, OBS_DIM, OBS_LAYOUT,
                                      layout_slices)
from hopftrack.robot import Robot

__all__ = ["ACTION", "ACTION_DIM", "ACTION_LAYOUT", "EXTRA_CHANNELS", "OBS_DIM", "OBS_LAYOUT", "action_mirror_map",
           "obs_dim", "obs_layout", "obs_slices", "observation_mirror_map"]


def obs_layout(observation=None) -> tuple:
    """The layout of an env's observation: OBS_LAYOUT plus the channels ``observation``
    (an ``ObservationConfig``) switches on."""
    if observation is None:
        return layout.obs_layout()
    return layout.obs_layout(observation.speed_error_ema, observation.steer, observation.foot_force is not None)


def obs_dim(observation=None) -> int:
    return sum(row[1] for row in obs_layout(observation))


def obs_slices(layout_rows=OBS_LAYOUT) -> dict[str, slice]:
    return layout_slices(layout_rows)


def action_mirror_map(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """(perm, sign) with ``psi_a(a) = a[perm] * sign``."""
    perm = np.arange(ACTION_DIM)
    sign = np.ones(ACTION_DIM)
    res = ACTION["residual"]
    perm[res] = res.start + robot.joint_mirror
    sign[res] = robot.joint_mirror_sign
    return perm, sign


def observation_mirror_map(robot: Robot, layout=OBS_LAYOUT) -> tuple[np.ndarray, np.ndarray]:
    """(perm, sign) with ``psi_o(o) = o[perm] * sign``, built from the layout and the robot
    (a row whose mirror rule is "negated", as the steering commands, changes sign; one whose
    rule is "legs swapped", as the foot forces, has its legs swapped; the other optional
    channels, forward-speed errors, are kept)."""
    s = obs_slices(layout)
    n = sum(row[1] for row in layout)
    perm = np.arange(n)
    sign = np.ones(n)
    lin, ang, rpy = s["base_linvel"].start, s["base_angvel"].start, s["rpy"].start
    sign[[lin + 1, ang + 0, ang + 2, rpy + 0, rpy + 2]] = -1.0
    for name in ("phase_cos", "phase_sin"):
        perm[s[name]] = s[name].start + robot.leg_mirror
    for name in ("joint_pos", "joint_vel"):
        perm[s[name]] = s[name].start + robot.joint_mirror
        sign[s[name]] = robot.joint_mirror_sign
    for name, size, _, rule in layout:
        if rule == "negated":
            sign[s[name]] = -1.0
        elif rule == "legs swapped" and size == 4:
            perm[s[name]] = s[name].start + robot.leg_mirror
    ap, asg = action_mirror_map(robot)
    perm[s["prev_action"]] = s["prev_action"].start + ap
    sign[s["prev_action"]] = asg
    return perm, sign
