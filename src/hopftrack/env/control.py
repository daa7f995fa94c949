"""The controller's parameters from the configuration tree: the one place where config fields
become :class:`hopftrack.control.ControlParams` (the env runs the core with them, the export
writes them into ``controller.json``). A term of the controller is present when the config
field named in :data:`TERM_CONFIG` is set (non-zero, non-empty); docs/env.md's table of the
controller terms is generated from it.
"""

from __future__ import annotations

from hopftrack.control import ControlParams, RobotParams
from hopftrack.control.terms import TERMS
from hopftrack.env.config import CONTROL_HZ, EnvConfig
from hopftrack.robot import JOINT_NAMES, Robot


#: term -> (the config field that switches it on, env config -> the term's parameters)
TERM_CONFIG = {
    "speed_integral": ("command.speed_integral_gain", lambda c: {
        "gain": c.command.speed_integral_gain, "limit": c.command.speed_integral_limit,
        "band": c.command.speed_integral_band}),
    "speed_error_ema": ("observation.speed_error_ema", lambda c: {"taus": tuple(c.observation.speed_error_ema)}),
    "amplitude_rate": ("tg.amplitude_rate", lambda c: {"rate": c.tg.amplitude_rate}),
    "heading_stride": ("action.heading_correction_tau", lambda c: {"tau": c.action.heading_correction_tau}),
    "heading_turn": ("action.heading_turn_gain", lambda c: {"gain": c.action.heading_turn_gain}),
    "foot_placement": ("action.foot_placement_gain", lambda c: {
        "gain": c.action.foot_placement_gain, "tau": c.action.foot_placement_tau,
        "deadband": c.action.foot_placement_deadband, "legs": c.action.foot_placement_legs}),
}


def _field(cfg, path: str):
    for part in path.split("."):
        cfg = getattr(cfg, part)
    return cfg


def term_params(cfg: EnvConfig) -> dict:
    """Name -> parameters of the terms the config switches on (registry order)."""
    return {name: TERMS[name].Params(**TERM_CONFIG[name][1](cfg)) for name in TERMS
            if name in TERM_CONFIG and _field(cfg, TERM_CONFIG[name][0])}


def robot_params(robot: Robot) -> RobotParams:
    lo, hi = robot.nominal_joint_range()
    fl = lambda a: tuple(float(v) for v in a)  # noqa: E731
    return RobotParams(joint_order=tuple(JOINT_NAMES), nominal=fl(robot.nominal), lower=fl(lo), upper=fl(hi),
                       link_length=float(robot.link_length), theta0=float(robot.theta0),
                       thigh_sign=float(robot.thigh_sign), knee_sign=float(robot.knee_sign),
                       track_width=float(robot.track_width))


def control_params(cfg: EnvConfig, robot: Robot) -> ControlParams:
    """The controller of an env config on ``robot``."""
    return ControlParams(dt=1.0 / CONTROL_HZ, tg=cfg.tg.params, robot=robot_params(robot),
                         residual_scale=tuple(float(v) for v in cfg.action.joint_residual_scales()),
                         speed_range=tuple(float(v) for v in cfg.command.speed_range), terms=term_params(cfg))
