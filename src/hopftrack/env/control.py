"""The controller's parameters from the configuration tree: the one place where config fields
become :class:`hopftrack.control.ControlParams` (the env runs the core with them, the export
writes them into ``controller.json``), the state estimator's among them when
``env.sensors.estimator`` is on. A term of the controller is present when the config
field named in :data:`TERM_CONFIG` is set (non-zero, non-empty), or when ``env.control.terms``
names it with its parameters (the way for a term with no field of its own); docs/env.md's
table of the controller terms is generated from both.
"""

from __future__ import annotations

from hopftrack.control import ControlParams, EstimatorParams, RobotParams
from hopftrack.control.terms import TERMS, make_params
from hopftrack.env.config import CONTROL_HZ, TERM_CONFIG, EnvConfig
from hopftrack.robot import JOINT_NAMES, Robot
from hopftrack.robot.model import LEFT_LEGS, RobotError


def term_params(cfg: EnvConfig) -> dict:
    """Name -> parameters of the terms the config switches on, by their fields (TERM_CONFIG) or
    by name (``env.control.terms``), in the registry's order."""
    by_field = cfg.terms_by_field()
    out = {}
    for name in TERMS:
        if name in by_field:
            out[name] = TERMS[name].Params(**TERM_CONFIG[name][1](cfg))
        elif name in cfg.control.terms:
            out[name] = make_params(name, cfg.control.terms[name])
    return out


def robot_params(robot: Robot) -> RobotParams:
    lo, hi = robot.nominal_joint_range()
    fl = lambda a: tuple(float(v) for v in a)  # noqa: E731
    return RobotParams(joint_order=tuple(JOINT_NAMES), nominal=fl(robot.nominal), lower=fl(lo), upper=fl(hi),
                       link_length=float(robot.link_length), theta0=float(robot.theta0),
                       thigh_sign=float(robot.thigh_sign), knee_sign=float(robot.knee_sign),
                       track_width=float(robot.track_width), foot_xy=foot_xy(robot))


def foot_xy(robot: Robot) -> tuple[float, ...]:
    """The feet's nominal positions in the trunk frame, (x, y) per leg FR, FL, RR, RL (m): the hip's
    x, and half the track width to its side."""
    try:
        chain = robot.leg_chain()
    except RobotError:  # not a chain of three bodies: no steer term on this robot
        return ()
    out = []
    for (hip, *_), left in zip(chain["body_pos"], LEFT_LEGS):
        out += [float(hip[0]), (0.5 if left else -0.5) * float(robot.track_width)]
    return tuple(out)


def control_params(cfg: EnvConfig, robot: Robot) -> ControlParams:
    """The controller of an env config on ``robot``."""
    return ControlParams(dt=1.0 / CONTROL_HZ, tg=cfg.tg.params, robot=robot_params(robot),
                         residual_scale=tuple(float(v) for v in cfg.action.joint_residual_scales()),
                         speed_range=tuple(float(v) for v in cfg.command.speed_range), terms=term_params(cfg),
                         estimator=estimator_params(robot) if cfg.sensors.estimator else None)


def estimator_params(robot: Robot) -> EstimatorParams:
    """The state estimator on ``robot``: its legs, and the contact force ramps at 0.5-0.8 (a
    trotting foot) and 0.1-0.2 (every foot, standing) of its weight."""
    weight = float(robot.model.body_subtreemass[robot.trunk_body]) * 9.81
    return EstimatorParams(legs=robot.leg_chain(), contact_force=(0.5 * weight, 0.8 * weight),
                           stand_force=(0.1 * weight, 0.2 * weight))
