"""The env's view of the controller's layouts (``hopftrack.control.layout``): the observation
layout of an env config, and the mirror maps (psi_o, psi_a as index/sign maps) built from the
layouts and the robot."""

from __future__ import annotations

import numpy as np

from hopftrack.control import layout
from hopftrack.control.layout import (ACTION, ACTION_DIM, ACTION_LAYOUT, EXTRA_CHANNELS, OBS_DIM, OBS_LAYOUT,
                                      layout_slices)
from hopftrack.robot import Robot

__all__ = ["ACTION", "ACTION_DIM", "ACTION_LAYOUT", "EXTRA_CHANNELS", "OBS_DIM", "OBS_LAYOUT", "action_dim",
           "action_layout", "action_mirror_map", "obs_dim", "obs_layout", "obs_slices", "observation_mirror_map"]


def obs_layout(env=None) -> tuple:
    """The layout of an env's observation: OBS_LAYOUT (its prev_action as long as the action)
    plus the channels ``env`` (an ``EnvConfig``: its ``observation`` section) switches on."""
    if env is None:
        return layout.obs_layout()
    o = env.observation
    return layout.obs_layout(o.speed_error_ema, o.steer, o.foot_force is not None, env.tg.lift_range is not None)


def obs_dim(env=None) -> int:
    return sum(row[1] for row in obs_layout(env))


def action_layout(env=None) -> tuple:
    """The layout of an env's action: ACTION_LAYOUT, with the TG's knee lift where ``env.tg``
    has a ``lift_range``."""
    return layout.action_layout(env is not None and env.tg.lift_range is not None)


def action_dim(env=None) -> int:
    return sum(row[1] for row in action_layout(env))


def obs_slices(layout_rows=OBS_LAYOUT) -> dict[str, slice]:
    return layout_slices(layout_rows)


def action_mirror_map(robot: Robot, size: int = ACTION_DIM) -> tuple[np.ndarray, np.ndarray]:
    """(perm, sign) with ``psi_a(a) = a[perm] * sign`` for an action of ``size`` values (the TG
    actions after the residuals are kept)."""
    perm = np.arange(size)
    sign = np.ones(size)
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
    ap, asg = action_mirror_map(robot, s["prev_action"].stop - s["prev_action"].start)
    perm[s["prev_action"]] = s["prev_action"].start + ap
    sign[s["prev_action"]] = asg
    return perm, sign
