"""The paper's reward (SPEC section 5): each term a pure, vectorised function.

``R = w_vel R_vel + w_ori R_ori + w_motion R_motion + R_aux`` with
``R_aux = -(w_smooth R_smooth + w_balance R_balance + w_torque R_torque)``;
the paper's weights are the defaults of :class:`RewardWeights`.
Vectors are reduced with the L1 norm (sum of absolute values).
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Floor on |v_R| in C = 1 / (2 |v_R|) (m/s): keeps C <= 5 when the robot stands still.
SPEED_FLOOR = 0.1


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    vel: float = 1.0
    ori: float = 0.5
    motion: float = 0.2
    smooth: float = 0.001
    balance: float = 0.2
    torque: float = 0.00002


def speed_scale(v_robot, floor: float = SPEED_FLOOR):
    """``C = 1 / (2 |v_R|)``, with ``|v_R|`` floored at ``floor`` (the |v_R| -> 0 guard)."""
    return 1.0 / (2.0 * np.maximum(np.abs(v_robot), floor))


#: Which speed sets C: "robot" is the paper's C = 1 / (2 |v_R|); "target" uses C = 1 / (2 |v_T|).
C_FROM = ("robot", "target")


def velocity_reward(v_robot, v_target, v_ref=None, shaping: bool = True, floor: float = SPEED_FLOOR,
                    c_from: str = "robot", c_gain: float = 1.0):
    """Velocity term.

    shaping: ``R_vel = (1 - |v_ref - v_R|) exp(-C |v_R - v_T|)`` (the paper's shaping reward);
    original PMTG: ``R_vel = exp(-C |v_R - v_T|)``; ``C = 1 / (2 |v_R|)`` (paper, ``c_from="robot"``)
    or ``C = 1 / (2 |v_T|)`` (``c_from="target"``: running faster no longer flattens the
    kernel, see docs/training.md); ``c_gain`` multiplies C (1 = the paper's).
    """
    c = c_gain * speed_scale(v_robot if c_from == "robot" else v_target, floor)
    tracking = np.exp(-c * np.abs(v_robot - v_target))
    if not shaping:
        return tracking
    return (1.0 - np.abs(v_ref - v_robot)) * tracking


def orientation_reward(yaw_rate, yaw_rate_command=0.0):
    """``R_ori = exp(-24 |omega_z - omega_cmd_z|)``."""
    return np.exp(-24.0 * np.abs(yaw_rate - yaw_rate_command))


def heading_yaw_rate_command(yaw_error, gain: float, limit: float = 1.0):
    """Yaw-rate command that holds the episode's initial heading:
    ``omega_cmd_z = clip(-gain * (yaw - yaw0), -limit, limit)`` (gain 0: the paper's 0)."""
    return np.clip(-gain * yaw_error, -limit, limit)


def motion_reward(phase_stance, foot_contact):
    """``R_motion = exp(-sum_i |I_phase_i - I_contact_i|)`` over the four feet."""
    return np.exp(-np.sum(np.abs(phase_stance - foot_contact), axis=-1))


def smoothness_penalty(action, prev_action, prev_prev_action):
    """``R_smooth = |a_{t-2} - 2 a_{t-1} + a_t|`` (L1 over the action vector)."""
    return np.sum(np.abs(prev_prev_action - 2.0 * prev_action + action), axis=-1)


def balance_penalty(roll_rate, pitch_rate):
    """``R_balance = |roll rate| + |pitch rate|``."""
    return np.abs(roll_rate) + np.abs(pitch_rate)


def torque_penalty(torque):
    """``R_torque = |tau|`` (L1 over the joints)."""
    return np.sum(np.abs(torque), axis=-1)


def total_reward(terms: dict, w: RewardWeights = RewardWeights()):
    """``R = R_vel + 0.5 R_ori + 0.2 R_motion + R_aux``,
    ``R_aux = -0.001 R_smooth - 0.2 R_balance - 0.00002 R_torque`` (paper's weights)."""
    aux = -(w.smooth * terms["smooth"] + w.balance * terms["balance"] + w.torque * terms["torque"])
    return w.vel * terms["vel"] + w.ori * terms["ori"] + w.motion * terms["motion"] + aux
