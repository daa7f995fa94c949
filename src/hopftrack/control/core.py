"""The controller core: everything between the robot's sensors and its servos but the policy,
for N robots at once. ``LocomotionEnv`` runs it for its N envs, the exported runtime
(:mod:`hopftrack.control.runtime`) for one robot: the same code, the same numbers.

A control step is two calls around the policy:

1. :meth:`ControllerCore.observe`: sensor values + target speed -> the observation (the layout of
   :mod:`hopftrack.control.layout`), then the terms' ``observe`` hooks (their measurements, the
   commanded speed, the channels with memory);
2. :meth:`ControllerCore.act`: action -> joint targets: the action clipped to [-1, 1], the TG
   parameters ``A_h' = a0 + a1 |a_amp|``, ``T' = t0 + t1 |a_per|`` (the terms' ``amplitude``
   hooks) and, where the action has it, the knee lift ``A_k'`` (``TGParams.knee_lift``), one
   TG step, the TG's joint offsets (the terms' ``offsets`` hooks), then
   :func:`joint_targets`.

Its parameters are one plain :class:`ControlParams` (built from the config tree by
``hopftrack.env.control``, or read from an export's ``controller.json``); its state is the dict
``state`` of per-robot arrays plus the oscillators (:meth:`get_state` / :meth:`set_state`).

Part of the controller core (``hopftrack.control``: NumPy only).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .estimator import STATE as ESTIMATOR_STATE
from .estimator import EstimatorParams, StateEstimator
from .layout import ACTION, ROBOT_SENSORS, SENSORS, action_layout, layout_slices, obs_layout
from .oscillator import Oscillators
from .params import TGParams, clip, reference_speed
from .rotations import wrap_angle
from .terms import TERMS, check_term_sensors, make_params


def joint_targets(nominal, tg_offsets, residual, residual_scale, lower, upper):
    """``q* = clip(q_nominal + TG offsets + residual_scale * residual, joint range)`` (N, 12);
    ``residual_scale`` is one number or one per joint (12,)."""
    return clip(nominal + tg_offsets + residual_scale * residual, lower, upper)


@dataclasses.dataclass(frozen=True)
class RobotParams:
    """What the controller knows of the robot: joint order (per leg FR, FL, RR, RL: ab/ad, thigh,
    knee), nominal pose and joint range (rad), the TG's geometry (link length ``l``, ``theta0``,
    joint signs), the track width (m) and the feet's nominal positions in the trunk frame
    (``foot_xy``: x, y per leg, m; what the steer term needs; empty in older exports)."""

    joint_order: tuple[str, ...]
    nominal: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    link_length: float
    theta0: float
    thigh_sign: float
    knee_sign: float
    track_width: float
    foot_xy: tuple[float, ...] = ()

    def __post_init__(self):
        legs = [name.split("_")[0] for name in self.joint_order[::3]]
        object.__setattr__(self, "abad", [i for i, n in enumerate(self.joint_order) if n.endswith("_hip")])
        object.__setattr__(self, "thigh", [i for i, n in enumerate(self.joint_order) if n.endswith("_thigh")])
        object.__setattr__(self, "knee", [i for i, n in enumerate(self.joint_order) if n.endswith("_calf")])
        object.__setattr__(self, "left", tuple(leg[1] == "L" for leg in legs))
        object.__setattr__(self, "front", tuple(leg[0] == "F" for leg in legs))


@dataclasses.dataclass(frozen=True)
class ControlParams:
    """The controller's parameters: control period ``dt`` (s), TG, robot, residual scale per joint
    (rad per unit action), the supported target speeds (m/s), the terms that are present,
    name -> their parameters (:data:`hopftrack.control.terms.TERMS`), and the state estimator's
    (None: the controller reads the trunk state, :data:`SENSORS`, instead of the robot's
    sensors, :data:`ROBOT_SENSORS`)."""

    dt: float
    tg: TGParams
    robot: RobotParams
    residual_scale: tuple[float, ...]
    speed_range: tuple[float, float]
    terms: dict = dataclasses.field(default_factory=dict)
    estimator: EstimatorParams | None = None

    def __post_init__(self):
        check_term_sensors(self.terms, self.sensors, "turn the state estimator on (env.sensors.estimator)")

    def to_dict(self) -> dict:
        """Plain JSON values (controller.json's ``control``)."""
        d = dataclasses.asdict(self)
        d["terms"] = {name: dataclasses.asdict(p) for name, p in self.terms.items()}
        if self.tg.lift_range is None:
            del d["tg"]["lift_range"]  # as a controller without the lift action always wrote it
        if self.estimator is None:
            del d["estimator"]  # as a controller without one always wrote it
        return d

    @property
    def sensors(self) -> dict[str, int]:
        """What a control step reads: name -> size."""
        return dict(ROBOT_SENSORS if self.estimator is not None else SENSORS)

    @classmethod
    def from_dict(cls, d: dict) -> "ControlParams":
        """The inverse of :meth:`to_dict`; KeyError / TypeError / ValueError on a malformed dict."""
        robot = dict(d["robot"])
        for k in ("joint_order", "nominal", "lower", "upper", "foot_xy"):
            if k not in robot:
                continue
            robot[k] = tuple(robot[k])
        return cls(dt=float(d["dt"]), tg=TGParams.from_dict(d["tg"]), robot=RobotParams(**robot),
                   residual_scale=tuple(float(v) for v in d["residual_scale"]),
                   speed_range=tuple(float(v) for v in d["speed_range"]),
                   terms={name: make_params(name, p) for name, p in d["terms"].items()},
                   estimator=EstimatorParams.from_dict(d["estimator"]) if d.get("estimator") is not None else None)

    @property
    def action_layout(self) -> tuple:
        """The action layout: ACTION_LAYOUT, with the knee lift action where the TG has one."""
        return action_layout(self.tg.lift_action)

    @property
    def obs_layout(self) -> tuple:
        """The observation layout: OBS_LAYOUT (prev_action as long as the action) plus the
        channels of the terms."""
        rows = obs_layout(lift=self.tg.lift_action)
        for term in self.make_terms():
            rows += tuple(term.channels())
        return rows

    def make_terms(self) -> list:
        """The present terms, in the registry's order."""
        return [TERMS[name](self.terms[name]) for name in TERMS if name in self.terms]


class ControllerCore:
    """N robots: the TG's oscillators, the TG parameters and action of the last step, the heading
    reference ``yaw0``, and the terms' state."""

    def __init__(self, params: ControlParams, num_envs: int):
        self.params = p = params
        self.n = num_envs
        self.dt = p.dt
        self.robot = p.robot
        self.box = p.tg.box
        self.terms = p.make_terms()
        self.layout = p.obs_layout
        self.slices = layout_slices(self.layout)
        self.obs_dim = sum(row[1] for row in self.layout)
        self.action_dim = sum(row[1] for row in p.action_layout)
        self.tg = Oscillators(num_envs, p.tg)
        self._nominal = np.asarray(p.robot.nominal, dtype=np.float64)
        self._lower = np.asarray(p.robot.lower, dtype=np.float64)
        self._upper = np.asarray(p.robot.upper, dtype=np.float64)
        self._residual_scale = np.asarray(p.residual_scale, dtype=np.float64)
        self._command_term = next((t for t in self.terms if hasattr(t, "command")), None)
        self.state: dict[str, np.ndarray] = {"yaw0": np.zeros(num_envs), "period": np.zeros(num_envs),
                                             "actions": np.zeros((num_envs, self.action_dim))}
        for term in self.terms:
            for name, shape in term.state.items():
                self.state.setdefault(name, np.zeros((num_envs, *shape)))
        self.estimator = None if p.estimator is None else StateEstimator(p.estimator, p.dt)
        if self.estimator is not None:
            for name, shape in ESTIMATOR_STATE.items():
                self.state[name] = np.zeros((num_envs, *shape))
        self.trunk = None  # the trunk state of the last observation (the estimate, or the sensors')
        self.sensors = None  # the sensor values of the last observation (the terms that read the robot's)
        self.command = np.zeros(num_envs)  # v_c of the last observation
        # the knee lift A_k' of the last step (N,) (the TG's A_k where the action has no lift)
        self.knee_lift = np.full(num_envs, p.tg.knee_lift(0.0))
        self.steer = np.zeros((num_envs, 2))  # the steering command (v_y,c, omega_c) of the last observation

    # ---------------------------------------------------------------------------- state
    @property
    def action(self) -> np.ndarray:
        """(N, action_dim) the clipped action of the last step (the observation's prev_action)."""
        return self.state["actions"]

    @property
    def amplitude(self) -> np.ndarray:
        """(N,) A_h' of the last step (the TG runs with it)."""
        return self.tg.amplitude

    @property
    def period(self) -> np.ndarray:
        """(N,) T' of the last step."""
        return self.state["period"]

    @property
    def yaw0(self) -> np.ndarray:
        """(N,) the heading reference: the yaw at the episode's start."""
        return self.state["yaw0"]

    def reset(self, envs: np.ndarray, yaw) -> None:
        """Back to the start of an episode for robots ``envs`` (indices), ``yaw`` (rad) their yaw
        now (the new heading reference): the TG on its limit cycle at the gait's offsets with the
        zero action's A_h', T' (and knee lift), previous action 0, the terms' state 0."""
        s = self.state
        s["yaw0"][envs] = yaw
        s["actions"][envs] = 0.0
        s["period"][envs] = self.box.period(0.0)
        self.knee_lift[envs] = self.params.tg.knee_lift(0.0)
        amplitude = self.tg.amplitude.copy()
        amplitude[envs] = self.box.amplitude(0.0)
        mask = np.zeros(self.n, bool)
        mask[envs] = True
        self.tg.reset(amplitude, mask)
        for term in self.terms:
            term.reset(self, envs)

    def get_state(self) -> dict[str, np.ndarray]:
        return {"tg": self.tg.get_state()} | {k: v.copy() for k, v in self.state.items()}

    def set_state(self, s: dict) -> None:
        self.tg.set_state(np.asarray(s["tg"]))
        for k, v in self.state.items():
            v[:] = s[k]

    # ---------------------------------------------------------------------------- the step
    def reference_speed(self) -> np.ndarray:
        """(N,) v_ref of the TG parameters of the last step."""
        r = self.robot
        return reference_speed(self.amplitude, self.period, self.params.tg.beta, r.link_length, r.theta0)

    def observation(self, sensors: dict, target, steer=None) -> np.ndarray:
        """The observation (N, obs_dim) of ``sensors`` (name -> (N, size) arrays, absolute yaw;
        :data:`hopftrack.control.layout.SENSORS`) and the target speeds ``target`` (N,) (m/s),
        with the terms' channels as their state holds them; changes no state (``command``, the
        v_c it observes, and ``steer``, the steering command (N, 2) (v_y m/s, yaw rate rad/s;
        None: the last one), are kept for the terms of this step)."""
        s = self.slices
        if steer is not None:
            self.steer[:] = steer
        target = self.shaped_target(target)
        self.command = target if self._command_term is None else self._command_term.command(self, target)
        obs = np.empty((self.n, self.obs_dim))
        obs[:, s["base_linvel"]] = sensors["base_linvel"]
        obs[:, s["target_speed"]] = self.command[:, None]
        obs[:, s["reference_speed"]] = self.reference_speed()[:, None]
        obs[:, s["phase_cos"].start:s["phase_sin"].stop] = self.tg.phase_features()
        obs[:, s["base_height"]] = np.reshape(sensors["base_height"], (self.n, 1))
        rpy = np.array(sensors["rpy"], dtype=np.float64)
        rpy[:, 2] = wrap_angle(rpy[:, 2] - self.yaw0)
        obs[:, s["rpy"]] = rpy
        obs[:, s["base_angvel"]] = sensors["base_angvel"]
        obs[:, s["joint_pos"]] = sensors["joint_pos"] - self._nominal
        obs[:, s["joint_vel"]] = sensors["joint_vel"]
        obs[:, s["prev_action"]] = self.action
        for term in self.terms:
            term.write(self, obs)
        return obs

    def observe(self, sensors: dict, target, fresh, noise=None, truth=None, steer=None) -> tuple[np.ndarray, np.ndarray]:
        """The observation stage of a control step: the state estimator's step (if the controller
        has one: ``sensors`` are then the robot's, :data:`ROBOT_SENSORS`), the terms' ``prepare``
        hooks (the state of those that shape the target), :meth:`observation`, then the terms'
        ``observe`` hooks (their measurements, the commanded speed, the channels with memory);
        ``fresh`` (N,) marks the robots whose episode starts with this measurement. Simulation
        only: ``noise``, obs -> the actor's noisy copy, which the terms measure from; ``truth``,
        the true trunk state (:data:`SENSORS`) the clean observation (the critic's) is made of.
        ``steer`` (N, 2): the lateral-speed and yaw-rate commands (the steer term's; None: 0).
        Returns (clean, actor's)."""
        target = np.asarray(target, dtype=np.float64)
        fresh = np.asarray(fresh, bool)
        self.steer[:] = 0.0 if steer is None else steer
        self.sensors = sensors
        self.trunk = sensors if self.estimator is None else self.estimator.update(self.state, sensors, fresh)
        for term in self.terms:
            term.prepare(self, target, fresh)
        measured = self.observation(self.trunk, target)
        actor = measured if noise is None else noise(measured)
        obs = measured if truth is None else self.observation(truth, target)
        target = self.shaped_target(target)
        for term in self.terms:
            term.observe(self, actor, target, fresh, (obs, actor))
        return obs, actor

    def shaped_target(self, target) -> np.ndarray:
        """The target speeds (N,) as the terms that shape the command hand them on (``Term.shape``);
        the other terms and the observation work with these."""
        target = np.asarray(target, dtype=np.float64)
        for term in self.terms:
            target = term.shape(self, target)
        return target

    def act(self, action: np.ndarray) -> np.ndarray:
        """Action (N, action_dim) -> joint position targets (N, 12): clip (NaN -> 0), TG parameters,
        one TG step, the TG's offsets with the terms', :func:`joint_targets`."""
        a = np.asarray(action, dtype=float).reshape(self.n, self.action_dim)
        a = clip(np.where(a == a, a, 0.0), -1.0, 1.0)  # NaN -> 0 (an infinity clips to +-1)
        self.state["actions"][:] = a
        amplitude = self.box.amplitude(a[:, ACTION["tg_amplitude"]][:, 0])
        for term in self.terms:
            amplitude = term.amplitude(self, amplitude)
        self.state["period"][:] = self.box.period(a[:, ACTION["tg_period"]][:, 0])
        self.tg.step(amplitude, self.period, self.dt)
        lift = None
        if self.params.tg.lift_action:
            self.knee_lift[:] = self.params.tg.knee_lift(a[:, ACTION["tg_lift"]][:, 0])
            lift = self.knee_lift
        offsets = self.tg.joint_offsets(self.robot.thigh_sign, self.robot.knee_sign, lift)
        for term in self.terms:
            term.offsets(self, offsets)
        return joint_targets(self._nominal, offsets, a[:, ACTION["residual"]], self._residual_scale,
                             self._lower, self._upper)
