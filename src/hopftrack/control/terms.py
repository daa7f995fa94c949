"""The controller's terms: the outer loops and features with memory around the policy, as a
registry (like the reward registry): ``TERMS`` name -> term class. A controller runs the terms
its ``ControlParams.terms`` names, each with its parameters; a term that is not named is not
there (no 0-means-off numbers inside the core).

A term may keep per-robot state (``state``: name -> shape after the robot axis) and act through
these hooks of a control step (:class:`hopftrack.control.core.ControllerCore`), in this order:

* ``prepare(core, target, fresh)`` and ``shape(core, target)``: first, a term that shapes the
  target speed moves its state and hands the shaped target on (to the observation and the
  other terms);
* ``write(core, obs)``: its observation channels, from its state;
* ``observe(core, measured, target, fresh, outputs)``: after the observation is assembled (and,
  in simulation, the sensor noise added): ``measured`` is what the actor sees; a term reads
  its inputs from it and may write observation channels into every array of ``outputs``;
* ``command(core, target) -> v_c`` (one term at most, ``speed_integral``): the commanded speed
  the observation's ``target_speed`` channel holds (without such a term, the target itself);
* ``amplitude(core, amplitude)`` and ``offsets(core, offsets)``: while the action becomes joint
  targets, on the TG's A_h' before the TG step and on its joint offsets after it.

Each equation is a pure function below (array form: shapes (N, ...)), with the equation in its
docstring. Part of the controller core (``hopftrack.control``: NumPy only).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from .hopf import lift_scale
from .layout import STEER_CHANNELS, obs_layout
from .params import clip
from .rotations import wrap_angle


# ------------------------------------------------------------------------------------ equations
def ema_step(ema, value, dt: float, taus):
    """Exponential moving averages of ``value`` with time constants ``taus`` (s):
    ``ema <- ema + (dt / tau) (value - ema)``; ``ema`` (..., len(taus)), ``value`` (...,)."""
    rate = dt / np.asarray(taus, dtype=np.float64)
    return ema + rate * (np.asarray(value, dtype=np.float64)[..., None] - ema)


def lateral_foot_placement(v_lateral, gain: float, deadband: float = 0.0):
    """Hip ab/ad offset (rad, the same on every leg) that steps the feet out under a sideways
    motion, Raibert-style: ``delta_abad = gain * v_y``, ``v_y`` the measured lateral trunk speed
    (m/s, trunk frame, +y = left; a positive ab/ad angle moves every foot to +y).

    Capture point: a body moving sideways at ``v_y`` over a stance of height ``h`` stops over
    feet placed ``v_y sqrt(h / g)`` out; on a leg of length ``h`` that is an ab/ad angle of
    ``v_y / sqrt(g h)``, so ``gain = 1 / sqrt(g h)`` (0.58 rad per m/s at the Go1's 0.29 m).
    With a ``deadband`` (m/s) the speed is soft-thresholded first,
    ``sign(v_y) max(|v_y| - deadband, 0)``: the trot's own sway and the sensor noise leave the
    feet alone, a push does not. Mirror-equivariant: mirroring negates both ``v_y`` and the
    ab/ad angles."""
    v = np.asarray(v_lateral, dtype=np.float64)
    if deadband > 0.0:
        v = np.sign(v) * np.maximum(np.abs(v) - deadband, 0.0)
    return gain * v


def foot_placement_offsets(abad, z, legs: str, held):
    """The ab/ad offset of each leg (..., 4) from :func:`lateral_foot_placement`'s ``abad``
    (..., 1) and the TG states ``z`` (..., 4) after this step (z > 0: stance): ``all`` every
    leg; ``swing`` only the legs in swing; ``swing_hold`` the swing legs live and the stance legs
    the value of their last swing step (``held``, (..., 4), what this returns second: the
    held values to keep). Returns (offsets, held)."""
    if legs == "all":
        return np.broadcast_to(abad, np.shape(z)), held
    in_stance = np.asarray(z) > 0.0
    if legs == "swing":
        return np.where(in_stance, 0.0, abad), held
    held = np.where(in_stance, held, abad)
    return held, held


def speed_integral_step(correction, target, measured, previous_target, dt: float, gain: float, limit: float,
                        band: float):
    """One step of the integral speed correction (an outer loop around the policy, as a cruise
    control around an engine): the policy is commanded ``v_c = max(v_T + u, 0)``
    (:func:`commanded_speed`) instead of ``v_T``, with

        ``u <- clip(u + gain dt (v_T - v_x), -limit, limit)``  while ``|v_T - v_x| <= band``,

    ``v_x`` the measured forward speed (m/s). Outside the band (a start, a push, the transient
    after a new command) ``u`` is held (conditional integration: no wind-up). A new command
    (``|v_T - previous_target| > band``, ``previous_target`` the v_T of the last step) starts
    from ``u = 0``: the correction belongs to the speed it was found at. A stand command
    (``v_T = 0``) keeps ``u = 0``: the robot is commanded to stand as it is. It removes a
    policy's steady speed bias (a policy that runs 3 % slow is commanded 3 % more) and leaves
    its in-stride speed swing alone. ``gain`` 1/s, ``limit`` and ``band`` m/s."""
    target = np.asarray(target, dtype=np.float64)
    u = np.where(np.abs(target - previous_target) > band, 0.0, correction)
    err = target - np.asarray(measured, dtype=np.float64)
    u = np.where(np.abs(err) <= band, clip(u + gain * dt * err, -limit, limit), u)
    return np.where(target > 0.0, u, 0.0)


def commanded_speed(target, correction):
    """The speed the policy is commanded: ``v_c = max(v_T + u, 0)`` (``u``: :func:`speed_integral_step`)."""
    return np.maximum(np.asarray(target, dtype=np.float64) + correction, 0.0)


def amplitude_rate_limit(amplitude, previous, rate: float, dt: float):
    """The TG amplitude with a bounded rate: ``A_t = clip(A_policy, A_{t-1} - r dt, A_{t-1} + r dt)``
    (``r`` rad/s; ``A_{t-1}`` the amplitude the TG ran with in the last control step, the zero
    action's at a reset). The stride then grows from a stand over ``A / r`` seconds instead of
    at once: with the oscillators reset to the ends of their swing, a step in ``A`` would move
    every thigh target by ``A`` in one control step."""
    return clip(amplitude, previous - rate * dt, previous + rate * dt)


def command_ramp_step(ramp, target, rate: float, dt: float):
    """The target speed through a rate limit: ``v_r <- v_r + clip(v_T - v_r, -r dt, r dt)``
    (``r`` m/s^2): a step of the command becomes a ramp of slope ``r``, as a joystick filter
    does on a robot. ``v_r`` starts at 0 with the episode (the robot stands)."""
    return ramp + clip(np.asarray(target, dtype=np.float64) - ramp, -rate * dt, rate * dt)


def heading_turn_offsets(yaw_error, gain: float, front, stance, limit: float = 0.15):
    """Hip ab/ad offset of each leg (..., 4) that turns the robot back to its heading by where the
    swing feet land (a slow-walking complement to :func:`heading_stride_scale`):

        ``delta_front = -clip(g e, -l, l)``, ``delta_rear = +clip(g e, -l, l)``  on the legs in swing,

    0 on the legs in stance (``stance``: the TG's z > 0 after this step), ``e`` the measured yaw
    minus the episode's initial yaw (rad, + = turned left), ``g`` the gain (rad of ab/ad per rad),
    ``front`` (4,) marks the front legs. A positive ab/ad angle moves a foot to +y (left), so a
    robot turned left puts its front feet down to its right and its rear feet to its left; as
    the trunk moves over them it turns right. The turn comes from each step's placement, not
    from the stride's length, so it keeps its authority when the TG's amplitude is near 0 (slow
    walking), where the differential stride has almost none. Mirror-equivariant: mirroring
    negates ``e`` and the ab/ad angles and keeps front and rear."""
    d = clip(gain * np.asarray(yaw_error, dtype=np.float64), -limit, limit)[..., None]
    side = np.where(np.asarray(front, bool), -1.0, 1.0)
    return np.where(np.asarray(stance) > 0.0, 0.0, d * side)


def heading_stride_scale(yaw_error, speed, time_constant: float, track_width: float, left,
                         speed_floor: float = 0.1, max_change: float = 0.5):
    """Per-leg factor (..., 4) on the TG's thigh swing that steers the robot back to its heading
    by differential stride length (as a tracked vehicle steers): the legs of one side stride
    longer, those of the other shorter,

        ``s_left = 1 + k e``, ``s_right = 1 - k e``,  ``k = W / (2 tau max(|v|, speed_floor))``,

    ``e`` the measured yaw minus the episode's initial yaw (rad, + = turned left), ``v`` the
    target speed (m/s), ``W`` the track width (m), ``tau`` (s) the time constant. A side that
    strides ``1 +- k e`` times as far moves at ``v (1 +- k e)``, so the yaw rate is
    ``(v_right - v_left) / W = -2 k v e / W = -e / tau``: the heading error decays with time
    constant ``tau`` at every speed. Clipped to ``1 +- max_change``. ``left`` (4,) marks the
    left legs. Mirror-equivariant: mirroring negates ``e`` and swaps the sides."""
    k = track_width / (2.0 * time_constant * np.maximum(np.abs(np.asarray(speed, dtype=np.float64)), speed_floor))
    ke = clip(k * np.asarray(yaw_error, dtype=np.float64), -max_change, max_change)
    side = np.where(np.asarray(left, bool), 1.0, -1.0)
    return 1.0 + np.asarray(ke)[..., None] * side


def twist_strides(lateral, yaw_rate, foot_xy, k):
    """The TG's share of a commanded trunk twist (v_x, v_y, omega): per-leg stride amplitudes
    (fore-aft, lateral) (..., 4) on top of the policy's A_h', from the kinematics of a rigid
    trunk. A foot at ``(x_i, y_i)`` in the trunk frame moves with the twist at
    ``(v_x - omega y_i, v_y + omega x_i)``; beyond the forward ``v_x`` (the policy's A_h') that is

        ``dA_i = -k omega y_i``  (thigh, fore-aft)   and   ``L_i = k (v_y + omega x_i)``  (ab/ad, lateral),

    ``k = beta T' / (4 l cos(theta0))`` (rad per m/s): a stance of ``beta T'`` covers
    ``v beta T'`` of ground, and a thigh swing of ``+-A`` (knee at ``-2 theta0``) moves the foot
    ``4 l cos(theta0) sin(A) ~ 4 l cos(theta0) A`` fore-aft (:func:`reference_speed`), an ab/ad
    swing of ``+-L`` moves it ``2 h L`` sideways, ``h = 2 l cos(theta0)`` the hip-foot height.
    Turning on the spot is then the front feet stepping one way and the rear feet the other;
    turning while walking, the outer side striding longer. ``foot_xy`` (4, 2) the feet's
    nominal positions (m); ``lateral`` m/s, ``yaw_rate`` rad/s, ``k`` (...,). Mirror-equivariant:
    mirroring negates v_y, omega, y_i and the ab/ad angles and swaps the legs. Returns (dA, L)."""
    xy = np.asarray(foot_xy, dtype=np.float64)
    w = np.asarray(yaw_rate, dtype=np.float64)[..., None]
    k = np.asarray(k, dtype=np.float64)[..., None]
    fore = -k * w * xy[:, 1]
    side = k * (np.asarray(lateral, dtype=np.float64)[..., None] + w * xy[:, 0])
    return fore, side


def heading_reference_step(yaw0, yaw_rate, dt: float):
    """The heading the robot is to hold, moved by the yaw-rate command: ``psi_ref <- psi_ref + omega dt``
    (wrapped to [-pi, pi)); the observation's yaw channel is the yaw minus ``psi_ref``, so the
    heading terms and the policy hold the commanded heading, which turns at ``omega``."""
    return wrap_angle(np.asarray(yaw0, dtype=np.float64) + np.asarray(yaw_rate, dtype=np.float64) * dt)


# ------------------------------------------------------------------------------------ terms
class Term:
    """A term of the controller: its parameters (the dataclass ``Params``), its per-robot state
    and its hooks. Subclasses register with :func:`register`."""

    name: ClassVar[str]
    Params: ClassVar[type]
    #: per-robot state arrays: name -> shape after the robot axis (terms may share a name when
    #: they store the same measurement)
    state: ClassVar[dict[str, tuple[int, ...]]] = {}

    def __init__(self, params):
        self.p = params

    def channels(self) -> tuple:
        """Observation channels this term adds: (name, size, meaning, mirror rule) rows."""
        return ()

    def reset(self, core, envs: np.ndarray) -> None:
        for name in self.state:
            core.state[name][envs] = 0.0

    def prepare(self, core, target: np.ndarray, fresh: np.ndarray) -> None:
        """First in the observation stage: moves the state of a term that shapes the target."""

    def shape(self, core, target: np.ndarray) -> np.ndarray:
        """The target speeds as this term hands them on (from its state; changes nothing)."""
        return target

    def write(self, core, obs: np.ndarray) -> None:
        """Writes this term's observation channels, as its state holds them, into ``obs``."""

    def observe(self, core, measured: np.ndarray, target: np.ndarray, fresh: np.ndarray, outputs) -> None:
        """Measures from the actor's observation ``measured``; may rewrite channels in ``outputs``."""

    def amplitude(self, core, amplitude: np.ndarray) -> np.ndarray:
        return amplitude

    def offsets(self, core, offsets: np.ndarray) -> None:
        pass


#: The registry, in the order the terms run (the command ramp first, the speed correction
#: before the averages that read the command it makes; the heading stride scale before the
#: ab/ad offsets).
TERMS: dict[str, type[Term]] = {}


def register(cls: type[Term]) -> type[Term]:
    TERMS[cls.name] = cls
    return cls


def adds_channels(name: str) -> bool:
    """Whether term ``name`` adds observation channels (then only its config field switches it on:
    the policy's input size follows ``env.observation``)."""
    return TERMS[name].channels is not Term.channels


def check_term_sensors(names, sensors, fix: str, where: dict | None = None) -> None:
    """ValueError (one line ending in ``fix``) if a term of ``names`` reads a sensor (its class's
    ``sensors``) that ``sensors`` (the names the controller reads) lacks; ``where`` (term -> the
    setting that switched it on) starts the line with that setting."""
    for name in sorted(names):
        lacking = sorted(set(getattr(TERMS.get(name), "sensors", ())) - set(sensors))
        if lacking:
            at = f"{where[name]}: " if where and name in where else ""
            raise ValueError(f"{at}term {name} reads {', '.join(lacking)}, which only the robot's sensors give: {fix}")


def _check_value(where: str, value, kind):
    """``value`` as the field type ``kind`` (float, int, str or a tuple of floats), or ValueError."""
    kind = str(kind)
    if "tuple" in kind:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{where}: a list of numbers expected, got {value!r:.60}")
        return tuple(_check_value(where, v, "float") for v in value)
    if "str" in kind:
        if not isinstance(value, str):
            raise ValueError(f"{where}: a string expected, got {value!r:.60}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ValueError(f"{where}: a finite number expected, got {value!r:.60}")
    return float(value)


def make_params(name: str, values: dict):
    """The parameters of term ``name`` from plain values (a config's or controller.json's): the
    term must be registered, every key a field of its ``Params``, every value of the field's
    type and finite, and the ``Params``' own range checks pass; else ValueError (one line)."""
    if name not in TERMS:
        raise ValueError(f"unknown controller term {name!r}; known: {', '.join(TERMS)}")
    if not isinstance(values, dict):
        raise ValueError(f"term {name}: its parameters must be an object, got {values!r:.60}")
    cls = TERMS[name].Params
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(f"term {name}: unknown parameter(s) {', '.join(unknown)}; its parameters: {', '.join(fields)}")
    missing = [k for k, f in fields.items() if k not in values and f.default is dataclasses.MISSING]
    if missing:
        raise ValueError(f"term {name}: parameter(s) {', '.join(missing)} needed")
    return cls(**{k: _check_value(f"term {name}.{k}", v, fields[k].type) for k, v in values.items()})


@register
class CommandRate(Term):
    """The target speed rate-limited (`command_ramp_step`): the observation and the other terms
    see the ramp v_r instead of v_T; v_r starts from 0 at an episode's start."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        rate: float
        """largest change of the commanded speed (m/s^2)"""

        def __post_init__(self):
            if not 0 < self.rate <= 100:
                raise ValueError("term command_rate: need 0 < rate <= 100 m/s^2")

    name = "command_rate"
    state = {"command_ramp": ()}

    def prepare(self, core, target, fresh):
        ramp = core.state["command_ramp"]
        ramp[fresh] = 0.0  # an episode's first measurement: one step up from the stand
        ramp[:] = command_ramp_step(ramp, target, self.p.rate, core.dt)

    def shape(self, core, target):
        return core.state["command_ramp"].copy()


@register
class SpeedIntegral(Term):
    """The integral speed correction of the command (:func:`speed_integral_step`)."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        gain: float
        """1/s"""
        limit: float = 0.3
        """largest |u| (m/s)"""
        band: float = 0.25
        """|v_T - v_x| (m/s) within which u integrates"""

        def __post_init__(self):
            if not (self.gain > 0 and self.limit >= 0 and self.band > 0):
                raise ValueError("term speed_integral: need gain > 0, limit >= 0, band > 0")

    name = "speed_integral"
    state = {"speed_correction": (), "speed_correction_target": ()}

    def command(self, core, target):
        return commanded_speed(target, core.state["speed_correction"])

    def observe(self, core, measured, target, fresh, outputs):
        s, p = core.state, self.p
        moving = ~fresh
        u = speed_integral_step(s["speed_correction"], target, measured[:, core.slices["base_linvel"].start],
                                s["speed_correction_target"], core.dt, p.gain, p.limit, p.band)
        s["speed_correction"][moving] = u[moving]  # an episode's first measurement starts from u = 0
        s["speed_correction_target"][:] = target
        core.command = self.command(core, target)
        for o in outputs:
            o[:, core.slices["target_speed"].start] = core.command


@register
class SpeedErrorEma(Term):
    """Observation channels: moving averages of the measured speed error ``v_c - v_x``
    (:func:`ema_step`), one per time constant, moved from every measurement after the first."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        taus: tuple[float, ...]
        """time constants (s)"""

        def __post_init__(self):
            if not (1 <= len(self.taus) <= 4 and all(0.01 <= t <= 100.0 for t in self.taus)):
                raise ValueError("term speed_error_ema: need 1-4 time constants in 0.01..100 s")

    name = "speed_error_ema"

    def __init__(self, params):
        super().__init__(type(params)(tuple(float(t) for t in params.taus)))
        self.state = {"speed_error_ema": (len(self.p.taus),)}

    def channels(self):
        return obs_layout(self.p.taus)[-1:]

    def write(self, core, obs):
        obs[:, core.slices["speed_error_ema"]] = core.state["speed_error_ema"]

    def observe(self, core, measured, target, fresh, outputs):
        ema = core.state["speed_error_ema"]
        err = core.command - measured[:, core.slices["base_linvel"].start]
        moving = ~fresh
        ema[moving] = ema_step(ema[moving], err[moving], core.dt, self.p.taus)
        for o in outputs:
            o[:, core.slices["speed_error_ema"]] = ema


@register
class AmplitudeRate(Term):
    """The rate limit of the TG amplitude (:func:`amplitude_rate_limit`)."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        rate: float
        """rad/s"""

        def __post_init__(self):
            if not self.rate > 0:
                raise ValueError("term amplitude_rate: need rate > 0")

    name = "amplitude_rate"

    def amplitude(self, core, amplitude):
        return amplitude_rate_limit(amplitude, core.tg.amplitude, self.p.rate, core.dt)


class _Heading(Term):
    """Shared by the heading terms: the measured yaw - yaw0 of the actor's observation."""

    def observe(self, core, measured, target, fresh, outputs):
        core.state["measured_yaw_error"][:] = measured[:, core.slices["rpy"].start + 2]


@register
class HeadingStride(_Heading):
    """The heading correction by differential stride (:func:`heading_stride_scale`), from the
    measured yaw error and the v_T of the last observation."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        tau: float
        """time constant (s)"""

        def __post_init__(self):
            if not self.tau > 0:
                raise ValueError("term heading_stride: need tau > 0")

    name = "heading_stride"
    state = {"measured_yaw_error": (), "heading_speed": ()}

    def observe(self, core, measured, target, fresh, outputs):
        super().observe(core, measured, target, fresh, outputs)
        core.state["heading_speed"][:] = target

    def offsets(self, core, offsets):
        r = core.robot
        offsets[:, r.thigh] *= heading_stride_scale(core.state["measured_yaw_error"], core.state["heading_speed"],
                                                    self.p.tau, r.track_width, r.left)


@register
class HeadingTurn(_Heading):
    """The heading turn by the swing feet's ab/ad (:func:`heading_turn_offsets`)."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        gain: float
        """rad of ab/ad per rad of yaw error"""
        limit: float = 0.15
        """largest |offset| (rad)"""

        def __post_init__(self):
            if not (self.gain > 0 and self.limit >= 0):
                raise ValueError("term heading_turn: need gain > 0, limit >= 0")

    name = "heading_turn"
    state = {"measured_yaw_error": ()}

    def offsets(self, core, offsets):
        r = core.robot
        offsets[:, r.abad] += heading_turn_offsets(core.state["measured_yaw_error"], self.p.gain, r.front,
                                                   core.tg.z, self.p.limit)


@register
class FootPlacement(Term):
    """The capture-point foot placement (:func:`lateral_foot_placement`,
    :func:`foot_placement_offsets`) from the measured lateral speed minus the commanded one
    (0 without steering), averaged over ``tau``."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        gain: float
        """rad of ab/ad per m/s"""
        tau: float = 0.0
        """time constant (s) of the moving average of v_y (0: the last measurement)"""
        deadband: float = 0.0
        """m/s"""
        legs: str = "all"
        """all, swing or swing_hold"""

        def __post_init__(self):
            if not (self.gain > 0 and self.tau >= 0 and self.deadband >= 0 and self.legs in ("all", "swing", "swing_hold")):
                raise ValueError("term foot_placement: need gain > 0, tau >= 0, deadband >= 0, legs all, swing or swing_hold")

    name = "foot_placement"
    state = {"measured_lateral_speed": (), "foot_placement_held": (4,)}

    def observe(self, core, measured, target, fresh, outputs):
        v_y = measured[:, core.slices["base_linvel"].start + 1] - core.steer[:, 0]  # 0 without steering
        v = core.state["measured_lateral_speed"]
        if self.p.tau > 0.0:  # a moving average, restarted at an episode's first measurement
            v_y = np.where(fresh, v_y, ema_step(v[:, None], v_y, core.dt, (self.p.tau,))[:, 0])
        v[:] = v_y

    def offsets(self, core, offsets):
        p, held = self.p, core.state["foot_placement_held"]
        abad = lateral_foot_placement(core.state["measured_lateral_speed"], p.gain, p.deadband)[:, None]
        abad, held[:] = foot_placement_offsets(abad, core.tg.z, p.legs, held)
        offsets[:, core.robot.abad] += abad


@register
class Steer(Term):
    """Steering: the lateral-speed and yaw-rate commands (``core.steer``: (N, 2) v_y,c, omega_c)
    as observation channels; the heading reference moved by omega_c (:func:`heading_reference_step`;
    the heading terms then hold the turning heading), kept within ``heading_limit`` of the
    measured yaw (no wind-up when the robot cannot turn as fast, or is pushed round); and the
    TG's stride for the twist (:func:`twist_strides`, times ``gain``), with the knee lift of the
    largest per-leg stride, so a robot commanded to turn or side-step on the spot steps."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        gain: float = 1.0
        """share of the kinematic twist stride the TG adds (0: the policy's residuals alone)"""
        heading_limit: float = 0.5
        """largest |yaw - heading reference| (rad) the reference lets build up"""
        lateral_limit: float = 0.5
        """largest |v_y,c| (m/s) the controller takes (a robot's command is clipped to it)"""
        yaw_rate_limit: float = 2.0
        """largest |omega_c| (rad/s) the controller takes"""

        def __post_init__(self):
            if not (0 <= self.gain <= 3 and 0 < self.heading_limit <= 3.2 and self.lateral_limit >= 0
                    and self.yaw_rate_limit >= 0):
                raise ValueError("term steer: need 0 <= gain <= 3, 0 < heading_limit <= 3.2, limits >= 0")

    name = "steer"

    def __init__(self, params):
        super().__init__(params)
        self._xy = None  # the feet's nominal (x, y) (4, 2), from the robot at the first step

    def channels(self):
        return obs_layout(steer=True)[-len(STEER_CHANNELS):]

    def reset(self, core, envs):
        core.steer[envs] = 0.0

    def prepare(self, core, target, fresh):
        moving = ~fresh  # an episode's first measurement holds the heading it starts with
        core.state["yaw0"][moving] = heading_reference_step(core.yaw0[moving], core.steer[moving, 1], core.dt)

    def write(self, core, obs):
        s = core.slices
        obs[:, s["lateral_command"]] = core.steer[:, :1]
        obs[:, s["yaw_rate_command"]] = core.steer[:, 1:]

    def observe(self, core, measured, target, fresh, outputs):
        e = measured[:, core.slices["rpy"].start + 2]
        lim = self.p.heading_limit
        core.state["yaw0"][:] += e - clip(e, -lim, lim)  # the reference waits for the robot

    def offsets(self, core, offsets):
        r, tg = core.robot, core.params.tg
        k = self.p.gain * tg.beta * core.period / (4.0 * r.link_length * np.cos(r.theta0))
        if self._xy is None:
            self._xy = np.reshape(np.asarray(r.foot_xy, dtype=np.float64), (4, 2))
        fore, side = twist_strides(core.steer[:, 0], core.steer[:, 1], self._xy, k)
        x = core.tg.x
        offsets[:, r.thigh] += r.thigh_sign * fore * x
        offsets[:, r.abad] += side * x
        if tg.lift_ramp > 0:  # lift the feet for the largest stride of each leg, not only the policy's A_h'
            amp = core.amplitude[:, None]
            extra = lift_scale(np.hypot(amp + fore, side), tg.lift_ramp) - lift_scale(amp, tg.lift_ramp)
            offsets[:, r.knee] += (r.knee_sign * core.knee_lift[:, None] * np.maximum(extra, 0.0)
                                   * np.maximum(-core.tg.z, 0.0))


def stumble_trigger(stumbled, x, z, force, threshold: float, start: float, end: float):
    """The stumble corrective reflex's per-leg state (..., 4): a swing leg (``z < 0``) whose foot
    force exceeds ``threshold`` (N) between the swing's ``start`` and ``end`` (the unit phase's
    ``x / r``: -1 at lift-off, 0 mid-swing, 1 touchdown; a foot still unloading just after
    lift-off, or landing early on higher ground at the swing's end, is no stumble) has stumbled
    (1) until its stance begins (``z >= 0``: 0). ``x, z`` the oscillator states."""
    r = np.maximum(np.hypot(x, z), 1e-9)
    u = x / r
    hit = (z < 0.0) & (u > start) & (u < end) & (np.asarray(force, dtype=np.float64) > threshold)
    return np.where(z >= 0.0, 0.0, np.maximum(stumbled, hit.astype(np.float64)))


@register
class StumbleReflex(Term):
    """The stumble corrective reflex of blind walking machines (a swing foot that meets an
    obstacle is lifted higher, as in cats and CPG walkers): :func:`stumble_trigger` from the
    robot's foot force sensors, then, for the rest of that swing, an extra knee flexion
    ``knee (hold + (1 - hold) |z| / r)`` on top of the TG's lift. Reads ``foot_force``: needs
    the state estimator's sensors."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        knee: float = 0.4
        """extra knee flexion (rad) of a stumbled leg (its peak at mid-swing when hold is 0)"""
        force: float = 25.0
        """foot force (N) that counts as a contact in swing"""
        start: float = -0.7
        """the swing's part where a contact triggers it: from the unit phase's x / r = start (-1 lift-off, 0 mid-swing)"""
        end: float = 0.6
        """... to x / r = end (1 touchdown)"""
        hold: float = 1.0
        """1: the extra flexion held until touchdown (the foot lands on what it met with it); 0: shaped
        as the TG's lift, |z| / r (the foot comes back down before it is past the obstacle)"""

        def __post_init__(self):
            if not (0 < self.knee <= 1.5 and self.force > 0 and -1 <= self.start < self.end <= 1 and 0 <= self.hold <= 1):
                raise ValueError("term stumble_reflex: need 0 < knee <= 1.5 rad, force > 0 N, -1 <= start < end <= 1, "
                                 "0 <= hold <= 1")

    name = "stumble_reflex"
    state = {"stumbled": (4,)}
    sensors = ("foot_force",)

    def prepare(self, core, target, fresh):
        st = core.state["stumbled"]
        st[fresh] = 0.0
        force = core.sensors["foot_force"]
        st[:] = stumble_trigger(st, core.tg.x, core.tg.z, force, self.p.force, self.p.start, self.p.end)

    def offsets(self, core, offsets):
        r = core.robot
        x, z = core.tg.x, core.tg.z
        swing = np.maximum(-z, 0.0) / np.maximum(np.hypot(x, z), 1e-9)
        swing = (self.p.hold + (1.0 - self.p.hold) * swing) * (z < 0.0)  # this step's TG phase: none once it lands
        offsets[:, r.knee] += r.knee_sign * self.p.knee * core.state["stumbled"] * swing


#: The foot force channels' upper clip (units of ``scale``).
FOOT_FORCE_CLIP = 3.0


def foot_force_channels(force, scale: float):
    """The foot force observation channels (..., 4): ``clip(F_i / scale, 0, 3)`` of the force
    sensor readings ``F_i`` (N); a trotting Go1 foot carries about 60-120 N, an impact's spike
    is clipped."""
    return clip(np.asarray(force, dtype=np.float64) / scale, 0.0, FOOT_FORCE_CLIP)


@register
class FootForce(Term):
    """Observation channels: the robot's foot force sensors (:func:`foot_force_channels`), per
    leg. With the TG's phase in the observation, a load on a swing foot (it met a riser) or none
    on a stance foot (the ground fell away) is visible in one step, a blind robot's touch. Reads
    ``foot_force``: needs the state estimator's sensors."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        scale: float = 100.0
        """N per unit of the channel"""

        def __post_init__(self):
            if not 1.0 <= self.scale <= 1000.0:
                raise ValueError("term foot_force: need 1 <= scale <= 1000 N")

    name = "foot_force"
    state = {"foot_force": (4,)}
    sensors = ("foot_force",)

    def channels(self):
        return obs_layout(foot_force=True)[-1:]

    def prepare(self, core, target, fresh):
        core.state["foot_force"][:] = foot_force_channels(core.sensors["foot_force"], self.p.scale)

    def write(self, core, obs):
        obs[:, core.slices["foot_force"]] = core.state["foot_force"]
