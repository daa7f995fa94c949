"""The observation and action layouts, defined once; their mirror maps are derived from them.

======  ====  =====================================================  =========================
index   size  quantity                                               under left/right mirror
======  ====  =====================================================  =========================
0-2     3     base linear velocity, trunk frame (vx, vy, vz) [m/s]   vy negated
3       1     target speed v_T [m/s]                                 kept
4       1     reference speed v_ref of the TG [m/s]                  kept
5-8     4     cos of each leg's TG phase (FR, FL, RR, RL)            legs swapped
9-12    4     sin of each leg's TG phase                             legs swapped
13      1     base height [m]                                        kept
14-16   3     roll, pitch, yaw - yaw at episode start [rad]          roll, yaw negated
17-19   3     base angular velocity, trunk frame [rad/s]             x and z negated
20-31   12    joint positions - nominal pose [rad]                   legs swapped, ab/ad negated
32-43   12    joint velocities [rad/s]                               legs swapped, ab/ad negated
44-57   14    previous action                                        see action layout
======  ====  =====================================================  =========================

======  ====  =====================================================  =========================
action  size  quantity (each in [-1, 1], clipped)                    under left/right mirror
======  ====  =====================================================  =========================
0-11    12    joint residuals, canonical joint order, x residual_scale  legs swapped, ab/ad negated
12      1     TG amplitude action: A_h' = a0 + a1 |a|                 kept
13      1     TG period action: T' = t0 + t1 |a|                      kept
======  ====  =====================================================  =========================
"""

from __future__ import annotations

import numpy as np

from hopftrack.robot import Robot

OBS_LAYOUT = (
    ("base_linvel", 3),
    ("target_speed", 1),
    ("reference_speed", 1),
    ("phase_cos", 4),
    ("phase_sin", 4),
    ("base_height", 1),
    ("rpy", 3),
    ("base_angvel", 3),
    ("joint_pos", 12),
    ("joint_vel", 12),
    ("prev_action", 14),
)
ACTION_LAYOUT = (
    ("residual", 12),
    ("tg_amplitude", 1),
    ("tg_period", 1),
)
OBS_DIM = sum(n for _, n in OBS_LAYOUT)
ACTION_DIM = sum(n for _, n in ACTION_LAYOUT)


def layout_slices(layout) -> dict[str, slice]:
    out, i = {}, 0
    for name, n in layout:
        out[name] = slice(i, i + n)
        i += n
    return out


def obs_slices() -> dict[str, slice]:
    return layout_slices(OBS_LAYOUT)


#: Slices of the action vector by name (``a[:, ACTION["tg_amplitude"]]``).
ACTION = layout_slices(ACTION_LAYOUT)


def action_mirror_map(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """(perm, sign) with ``psi_a(a) = a[perm] * sign``."""
    perm = np.arange(ACTION_DIM)
    sign = np.ones(ACTION_DIM)
    res = ACTION["residual"]
    perm[res] = res.start + robot.joint_mirror
    sign[res] = robot.joint_mirror_sign
    return perm, sign


def observation_mirror_map(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """(perm, sign) with ``psi_o(o) = o[perm] * sign``, built from OBS_LAYOUT and the robot."""
    s = obs_slices()
    perm = np.arange(OBS_DIM)
    sign = np.ones(OBS_DIM)
    lin, ang, rpy = s["base_linvel"].start, s["base_angvel"].start, s["rpy"].start
    sign[[lin + 1, ang + 0, ang + 2, rpy + 0, rpy + 2]] = -1.0
    for name in ("phase_cos", "phase_sin"):
        perm[s[name]] = s[name].start + robot.leg_mirror
    for name in ("joint_pos", "joint_vel"):
        perm[s[name]] = s[name].start + robot.joint_mirror
        sign[s[name]] = robot.joint_mirror_sign
    ap, asg = action_mirror_map(robot)
    perm[s["prev_action"]] = s["prev_action"].start + ap
    sign[s["prev_action"]] = asg
    return perm, sign
