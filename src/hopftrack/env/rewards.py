"""The paper's reward: each term a pure, vectorised function, and the registry that sums them.

``R = sum_k w_k r_k`` over the registry :data:`REWARD_TERMS` (name, formula, function), with
the signed weights of :class:`RewardWeights` (penalties negative); the defaults are the paper's:
``R = R_vel + 0.5 R_ori + 0.2 R_motion - 0.001 R_smooth - 0.2 R_balance - 0.00002 R_torque``
(and ours, off by default: ``R_roll`` and ``R_pitch``, the trunk's angles, ``R_yaw``, the
heading error, ``R_lateral``, the lateral-speed tracking of a steering command, and
``R_collision``, thighs touching the ground; with a yaw-rate command, ``R_ori`` tracks it).
Vectors are reduced with the L1 norm (sum of absolute values). The reward table of the docs
and docstrings is generated from the registry (:func:`reward_table`).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Literal

import numpy as np
from pydantic import Field

from hopftrack.config import Section

#: Floor on |v| in C = 1 / (2 |v|) (m/s): keeps C <= 5 when the robot stands still.
SPEED_FLOOR = 0.1


class RewardWeights(Section):
    """Signed weight of each reward term (the paper's; penalties negative)."""

    vel: float = Field(1.0, ge=-1e3, le=1e3)
    """weight of R_vel (velocity tracking, shaped)"""
    ori: float = Field(0.5, ge=-1e3, le=1e3)
    """weight of R_ori (yaw rate)"""
    motion: float = Field(0.2, ge=-1e3, le=1e3)
    """weight of R_motion (feet contacts follow the TG phase)"""
    smooth: float = Field(-0.001, ge=-1e3, le=1e3)
    """weight of R_smooth (action second difference)"""
    balance: float = Field(-0.2, ge=-1e3, le=1e3)
    """weight of R_balance (roll and pitch rates)"""
    torque: float = Field(-0.00002, ge=-1e3, le=1e3)
    """weight of R_torque (joint torques)"""
    roll: float = Field(0.0, ge=-1e3, le=1e3)
    """weight of R_roll (trunk roll angle; ours, 0 = the paper's reward)"""
    pitch: float = Field(0.0, ge=-1e3, le=1e3)
    """weight of R_pitch (trunk pitch angle; ours, 0 = the paper's reward)"""
    yaw: float = Field(0.0, ge=-1e3, le=1e3)
    """weight of R_yaw (heading error yaw - yaw0; ours, 0 = the paper's reward)"""
    lateral: float = Field(0.0, ge=-1e3, le=1e3)
    """weight of R_lateral (lateral-speed tracking; ours, for steering: 0 = the paper's reward)"""
    collision: float = Field(0.0, ge=-1e3, le=1e3)
    """weight of R_collision (thighs touching anything; ours, for uneven ground: 0 = the paper's reward)"""


#: Which speed sets C: "robot" is the paper's C = 1 / (2 |v_R|); "target" uses C = 1 / (2 |v_T|).
C_FROM = ("robot", "target")


class RewardConfig(Section):
    """The reward: the shaping switch (set by the training method), the velocity kernel, the
    yaw command, and the weights."""

    shaping: bool = True
    """R_vel with the paper's shaping factor (1 - |v_ref - v_R|); false: the original PMTG's"""
    c_from: Literal["robot", "target"] = "target"
    """speed that sets C in R_vel: target (ours, C = 1/(2|v_T|)) or robot (paper, C = 1/(2|v_R|))"""
    c_gain: float = Field(4.0, gt=0.0, le=1e3)
    """multiplies C of R_vel (1 = paper)"""
    tilt_limit: float | None = Field(None, gt=0.0, le=3.2)
    """rad at which R_roll and R_pitch stop growing (null: they never do): a lean is charged in
    full, a push's large tilt only up to the limit"""
    heading_gain: float = Field(1.0, ge=0.0, le=1e3)
    """yaw-rate command -k (yaw - yaw0) that holds the heading in R_ori (0 = paper's command 0)"""
    weights: RewardWeights = RewardWeights()


#: The paper's literal velocity kernel and yaw command (``train --paper-reward``).
PAPER_REWARD = {"c_from": "robot", "c_gain": 1.0, "heading_gain": 0.0}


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


def heading_yaw_rate_command(yaw_error, gain: float, limit: float = 1.0, yaw_rate=0.0):
    """Yaw-rate command that holds the heading reference (the episode's initial heading, turned by
    the steering command's yaw rate ``omega_c``):
    ``omega_cmd_z = omega_c + clip(-gain * (yaw - yaw0), -limit, limit)`` (gain 0 and no steering:
    the paper's 0)."""
    return yaw_rate + np.clip(-gain * yaw_error, -limit, limit)


def lateral_reward(v_lateral, lateral_command, scale: float = 10.0):
    """``R_lateral = exp(-k |v_y - v_y,c|)`` (``k`` 1/(m/s); 10: e^-1 at 0.1 m/s off): the lateral
    twin of R_vel's kernel, without its speed-dependent C (the lateral command crosses 0)."""
    return np.exp(-scale * np.abs(np.asarray(v_lateral) - lateral_command))


def motion_reward(phase_stance, foot_contact):
    """``R_motion = exp(-sum_i |I_phase_i - I_contact_i|)`` over the four feet."""
    return np.exp(-np.sum(np.abs(phase_stance - foot_contact), axis=-1))


def smoothness_penalty(action, prev_action, prev_prev_action):
    """``R_smooth = |a_{t-2} - 2 a_{t-1} + a_t|`` (L1 over the action vector)."""
    return np.sum(np.abs(prev_prev_action - 2.0 * prev_action + action), axis=-1)


def balance_penalty(roll_rate, pitch_rate):
    """``R_balance = |roll rate| + |pitch rate|``."""
    return np.abs(roll_rate) + np.abs(pitch_rate)


def tilt_penalty(angle, limit: float | None = None):
    """``R_roll = min(|roll|, l)``, ``R_pitch = min(|pitch|, l)`` (trunk angles, rad; no ``l``:
    ``|roll|``, ``|pitch|``): keep the trunk level, where ``R_balance`` only damps the rates (a
    constant lean costs it nothing). The limit ``l`` keeps the large tilt of a push from
    outweighing everything else while the robot recovers."""
    a = np.abs(angle)
    return a if limit is None else np.minimum(a, limit)


def heading_penalty(yaw_error):
    """``R_yaw = |yaw - yaw0|`` (rad, wrapped): the evaluation's yaw deviation itself. ``R_ori``
    charges the yaw *rate* through ``exp(-24 |omega_z - omega_cmd|)``, whose slope fades with its
    value; at a trot's in-stride yaw rates it averages only 0.06-0.35 (go1_track, 0.1-1.5 m/s;
    ``bench/yaw_composition.py``), out on the kernel's flat tail."""
    return np.abs(yaw_error)


def collision_penalty(thigh_contact):
    """``R_collision = sum_legs I_thigh`` (the number of thighs touching anything): legged_gym's
    collision penalty on the thighs, for ground where a thigh on an edge need not end the
    episode (``episode.fall.thigh_contact`` false)."""
    t = np.asarray(thigh_contact, dtype=np.float64)
    return t.sum(axis=-1) if t.ndim else t


def torque_penalty(torque):
    """``R_torque = |tau|`` (L1 over the joints)."""
    return np.sum(np.abs(torque), axis=-1)


@dataclasses.dataclass(frozen=True)
class RewardInputs:
    """What the reward terms read after a control step (arrays over envs)."""

    v_robot: np.ndarray  # trunk-frame forward speed v_R (m/s)
    v_target: np.ndarray  # v_T (m/s)
    v_ref: np.ndarray  # the TG's reference speed (m/s)
    yaw_error: np.ndarray  # yaw - yaw0 (rad; yaw0 the heading reference)
    roll: np.ndarray  # trunk roll (rad)
    pitch: np.ndarray  # trunk pitch (rad)
    angvel: np.ndarray  # (N, 3) trunk-frame angular velocity (rad/s)
    phase_stance: np.ndarray  # (N, 4) TG stance indicator
    foot_contact: np.ndarray  # (N, 4)
    action: np.ndarray  # (N, 14) a_t, a_{t-1}, a_{t-2}
    prev_action: np.ndarray
    prev_prev_action: np.ndarray
    torque: np.ndarray  # (N, 12) joint torques (N m)
    v_lateral: np.ndarray | float = 0.0  # trunk-frame lateral speed v_y (m/s)
    lateral_command: np.ndarray | float = 0.0  # v_y,c (m/s)
    yaw_rate_command: np.ndarray | float = 0.0  # omega_c (rad/s)
    thigh_contact: np.ndarray | float = 0.0  # (N, 4) 1 where a thigh touches anything


@dataclasses.dataclass(frozen=True)
class RewardTerm:
    name: str  # also the RewardWeights field
    formula: str  # for the generated docs
    compute: Callable[[RewardInputs, RewardConfig], np.ndarray]


REWARD_TERMS: tuple[RewardTerm, ...] = (
    RewardTerm("vel", "(1 - abs(v_ref - v_R)) exp(-C abs(v_R - v_T)); original PMTG: exp(-C abs(v_R - v_T)); "
               "C = c_gain / (2 max(abs(v), 0.1)), v = v_T (c_from target) or v_R (robot, paper)",
               lambda i, c: velocity_reward(i.v_robot, i.v_target, i.v_ref, c.shaping, c_from=c.c_from, c_gain=c.c_gain)),
    RewardTerm("ori", "exp(-24 abs(omega_z - omega_cmd)), omega_cmd = omega_c + clip(-heading_gain (yaw - yaw0), -1, 1) "
               "(omega_c: the yaw-rate command, 0 without steering)",
               lambda i, c: orientation_reward(i.angvel[:, 2], heading_yaw_rate_command(
                   i.yaw_error, c.heading_gain, yaw_rate=i.yaw_rate_command))),
    RewardTerm("motion", "exp(-sum_legs abs(I_phase - I_contact))",
               lambda i, c: motion_reward(i.phase_stance, i.foot_contact)),
    RewardTerm("smooth", "sum abs(a_{t-2} - 2 a_{t-1} + a_t)",
               lambda i, c: smoothness_penalty(i.action, i.prev_action, i.prev_prev_action)),
    RewardTerm("balance", "abs(roll rate) + abs(pitch rate)",
               lambda i, c: balance_penalty(i.angvel[:, 0], i.angvel[:, 1])),
    RewardTerm("torque", "sum abs(tau)", lambda i, c: torque_penalty(i.torque)),
    RewardTerm("roll", "min(abs(roll), tilt_limit) (trunk angle; ours, weight 0 = the paper's reward)",
               lambda i, c: tilt_penalty(i.roll, c.tilt_limit)),
    RewardTerm("pitch", "min(abs(pitch), tilt_limit) (trunk angle; ours, weight 0 = the paper's reward)",
               lambda i, c: tilt_penalty(i.pitch, c.tilt_limit)),
    RewardTerm("yaw", "abs(yaw - yaw0) (heading error; ours, weight 0 = the paper's reward)",
               lambda i, c: heading_penalty(i.yaw_error)),
    RewardTerm("lateral", "exp(-10 abs(v_y - v_y,c)) (lateral-speed tracking; ours, for steering, weight 0 = the paper's)",
               lambda i, c: lateral_reward(i.v_lateral, i.lateral_command)),
    RewardTerm("collision", "sum_legs I_thigh (thighs touching anything; ours, weight 0 = the paper's)",
               lambda i, c: collision_penalty(i.thigh_contact)),
)


def reward_terms(inputs: RewardInputs, cfg: RewardConfig) -> dict[str, np.ndarray]:
    """Every registered term, unweighted (``info["reward_terms"]``)."""
    return {t.name: t.compute(inputs, cfg) for t in REWARD_TERMS}


def total_reward(terms: dict, weights: RewardWeights = RewardWeights()):
    """``R = sum_k w_k r_k`` over the registry (signed weights)."""
    return sum(getattr(weights, t.name) * terms[t.name] for t in REWARD_TERMS)


def reward_table() -> str:
    """The reward as a Markdown table (term, definition, default weight), from the registry."""
    w = RewardWeights()
    rows = ["| term | definition | weight |", "|---|---|---|"]
    rows += [f"| {t.name} | {t.formula.replace('|', '&#124;')} | {getattr(w, t.name):g} |" for t in REWARD_TERMS]
    return "\n".join(rows) + "\n"
