"""The observation and action layouts, defined once (name, size, quantity, mirror rule); the
slices, the mirror maps and the doc tables (``hopftrack.env.tables``, docs/env.md) derive from them.
"""

from __future__ import annotations

import numpy as np

from hopftrack.robot import Robot

OBS_LAYOUT = (
    ("base_linvel", 3, "base linear velocity, trunk frame (vx, vy, vz) [m/s]", "vy negated"),
    ("target_speed", 1, "commanded speed: v_T, or v_T + u with the integral speed correction (command.speed_integral_gain) [m/s]", "kept"),
    ("reference_speed", 1, "reference speed v_ref of the TG [m/s]", "kept"),
    ("phase_cos", 4, "cos of each leg's TG phase (FR, FL, RR, RL)", "legs swapped"),
    ("phase_sin", 4, "sin of each leg's TG phase", "legs swapped"),
    ("base_height", 1, "base height [m]", "kept"),
    ("rpy", 3, "roll, pitch, yaw - yaw at episode start [rad]", "roll, yaw negated"),
    ("base_angvel", 3, "base angular velocity, trunk frame [rad/s]", "x and z negated"),
    ("joint_pos", 12, "joint positions - nominal pose [rad]", "legs swapped, ab/ad negated"),
    ("joint_vel", 12, "joint velocities [rad/s]", "legs swapped, ab/ad negated"),
    ("prev_action", 14, "previous action", "as the action"),
)
#: Optional channels appended after OBS_LAYOUT (``env.observation``): name -> (meaning, mirror rule).
EXTRA_CHANNELS = {
    "speed_error_ema": ("moving averages of the measured v_c - v_x (v_c: the target_speed channel), one per time constant [m/s]", "kept"),
}
ACTION_LAYOUT = (
    ("residual", 12, "joint residuals, canonical joint order, x residual_scale [rad]", "legs swapped, ab/ad negated"),
    ("tg_amplitude", 1, "TG amplitude action: A_h' = a0 + a1 abs(a)", "kept"),
    ("tg_period", 1, "TG period action: T' = t0 + t1 abs(a)", "kept"),
)
OBS_DIM = sum(row[1] for row in OBS_LAYOUT)
ACTION_DIM = sum(row[1] for row in ACTION_LAYOUT)


def layout_slices(layout) -> dict[str, slice]:
    out, i = {}, 0
    for name, n, *_ in layout:
        out[name] = slice(i, i + n)
        i += n
    return out


def obs_layout(observation=None) -> tuple:
    """The layout of an env's observation: OBS_LAYOUT plus the channels ``observation``
    (an ``ObservationConfig``) switches on."""
    extra = ()
    if observation is not None and observation.speed_error_ema:
        what, mirror = EXTRA_CHANNELS["speed_error_ema"]
        extra += (("speed_error_ema", len(observation.speed_error_ema), what, mirror),)
    return OBS_LAYOUT + extra


def obs_dim(observation=None) -> int:
    return sum(row[1] for row in obs_layout(observation))


def obs_slices(layout=OBS_LAYOUT) -> dict[str, slice]:
    return layout_slices(layout)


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


def observation_mirror_map(robot: Robot, layout=OBS_LAYOUT) -> tuple[np.ndarray, np.ndarray]:
    """(perm, sign) with ``psi_o(o) = o[perm] * sign``, built from the layout and the robot
    (the optional channels are forward-speed errors: kept)."""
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
    ap, asg = action_mirror_map(robot)
    perm[s["prev_action"]] = s["prev_action"].start + ap
    sign[s["prev_action"]] = asg
    return perm, sign
