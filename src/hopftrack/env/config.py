"""The environment's configuration: one section per stage of the data flow.

``EnvConfig`` = ``physics`` (robot servos, timestep, threads) -> ``sensors`` (what the robot
measures, the state estimator: ``hopftrack.env.sensors``; off by default) -> ``tg`` (the trajectory
generator, ``hopftrack.tg``) -> ``action`` (residuals) -> ``command`` (target speeds) ->
``reward`` (``hopftrack.env.rewards``) -> ``observation`` (optional channels) -> ``control`` (the
controller's terms by name) -> ``episode`` (length, resets, falls), and
``randomization`` (``hopftrack.env.randomization``: dynamics, latency, noise, pushes; off by
default) and ``terrain`` (``hopftrack.env.terrain``: uneven ground and its curriculum; off by default). Every field's default, bounds and help are written once, here or in the section's
own module; docs/env.md's table of them is generated (``python -m hopftrack.docs``).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from hopftrack.config import Section, get_path
from hopftrack.control.layout import ROBOT_SENSORS, SENSORS
from hopftrack.control.terms import adds_channels, check_term_sensors, make_params
from hopftrack.env.randomization import RandomizationConfig
from hopftrack.env.rewards import RewardConfig
from hopftrack.env.sensors import SensorConfig
from hopftrack.env.terrain import TerrainConfig
from hopftrack.env.termination import FallCriteria
from hopftrack.robot.model import ABAD_JOINTS, KNEE_JOINTS, DEFAULT_KD, DEFAULT_KP, DEFAULT_TIMESTEP
from hopftrack.tg import TGConfig

#: Control rate of the policy and the TG (Hz): the one place it is written.
CONTROL_HZ = 100
#: Target speeds the shipped tooling supports (m/s): the one place the range is written
#: (0: stand still). The paper's range is 0.2-1.2.
SPEED_RANGE = (0.0, 1.5)
#: The steering commands the tooling supports (``observation.steer``): lateral speed (m/s, + = left)
#: and yaw rate (rad/s, + = turning left).
LATERAL_RANGE = (-0.5, 0.5)
YAW_RATE_RANGE = (-2.0, 2.0)


class PhysicsConfig(Section):
    """The simulated robot: position servos, MuJoCo timestep, threads, the broken-state guard."""

    kp: float = Field(DEFAULT_KP, gt=0.0, le=1e4)
    """servo stiffness (N m / rad)"""
    kd: float = Field(DEFAULT_KD, ge=0.0, le=1e3)
    """servo damping (N m s / rad)"""
    timestep: float = Field(DEFAULT_TIMESTEP, gt=0.0, le=0.01)
    """MuJoCo timestep (s); must divide the 10 ms control step"""
    nthread: int | None = Field(None, ge=1, le=256)
    """physics threads (null: min(2, cpu count))"""
    max_qvel: float = Field(200.0, gt=0.0, le=1e6)
    """|qvel| above this (or NaN) is a broken simulation: that env is reset"""
    friction: float | None = Field(None, gt=0.0, le=5.0)
    """ground sliding friction coefficient for every contact with the floor (null: the MJCF's, 0.8)"""

    @field_validator("timestep")
    @classmethod
    def _divides_control_step(cls, v: float) -> float:
        ratio = (1.0 / CONTROL_HZ) / v
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"must divide the control step {1.0 / CONTROL_HZ} s")
        return v


class ActionConfig(Section):
    """How the policy's joint residuals enter the joint targets."""

    residual_scale: float = Field(0.1, ge=0.0, le=1.0)
    """rad per unit of residual action"""
    abduction_residual_scale: float | None = Field(None, ge=0.0, le=1.0)
    """rad per unit of residual action on the four hip ab/ad joints (null: residual_scale). The TG
    moves only thigh and knee, so the ab/ad residual is all the policy has to step sideways: a
    1 m/s sideways push needs a ~0.17 m wider stance (capture point v sqrt(h / g) at h = 0.3 m),
    ~0.5 rad of ab/ad, where 0.1 rad gives 3 cm (docs/robustness.md)"""
    knee_residual_scale: float | None = Field(None, ge=0.0, le=1.0)
    """rad per unit of residual action on the four knee joints (null: residual_scale). The TG's
    swing lifts the foot by its fixed knee flexion A_k (0.4 rad, about 7 cm); 0.1 rad of residual
    adds about 2 cm, too little to lift a foot over a 10 cm riser (docs/terrain.md). A policy
    fine-tuned from one with another scale starts acting as its source did
    (``learn.network.rescale_residuals``)"""

    foot_placement_gain: float = Field(0.0, ge=0.0, le=3.0)
    """rad of hip ab/ad per m/s of measured lateral trunk speed, added to the ab/ad targets of
    the legs ``foot_placement_legs`` names: the capture-point foot placement
    (``terms.lateral_foot_placement``; 1/sqrt(g h) = 0.58 for the Go1). 0: off (the paper's)"""

    foot_placement_tau: float = Field(0.0, ge=0.0, le=1.0)
    """time constant (s) of the moving average of the measured v_y that the foot placement uses
    (0: the raw measurement; else at least the control step, 0.01 s)"""

    foot_placement_legs: Literal["all", "swing", "swing_hold"] = "all"
    """which legs the foot placement moves: all four; only those the TG has in swing (z < 0:
    Raibert's foot placement; the stance legs are left to the policy); or swing_hold: in swing,
    and through the next stance the offset the foot landed with (it stays where it was put)"""
    foot_placement_deadband: float = Field(0.0, ge=0.0, le=2.0)
    """lateral speed (m/s) the foot placement ignores (soft threshold; 0: none)"""
    heading_correction_tau: float = Field(0.0, ge=0.0, le=10.0)
    """time constant (s) of the heading correction by differential stride length: the TG's thigh
    swing of the legs on one side x (1 + k e), the other x (1 - k e), e the measured yaw error
    (``terms.heading_stride_scale``); 0: off (the paper's)"""

    steer_stride_gain: float = Field(1.0, ge=0.0, le=3.0)
    """with ``observation.steer``: share of the kinematic stride of the commanded twist that the TG
    adds (``terms.twist_strides``: per-leg ab/ad and differential thigh swing); 0: the steering is
    left to the policy's residuals"""
    heading_turn_gain: float = Field(0.0, ge=0.0, le=10.0)
    """rad of hip ab/ad per rad of measured yaw error on the swing legs, front legs against the
    rear ones, that steers the robot back to its heading by where its feet land
    (``terms.heading_turn_offsets``; it keeps working where the TG's stride is too short for
    the heading correction, in slow walking); 0: off (the paper's)"""

    @field_validator("foot_placement_tau", "heading_correction_tau")
    @classmethod
    def _tau(cls, v: float) -> float:
        if 0.0 < v < 1.0 / CONTROL_HZ:
            raise ValueError(f"must be 0 or at least the control step {1.0 / CONTROL_HZ} s")
        return v

    def joint_residual_scales(self) -> np.ndarray:
        """(12,) rad per unit of residual action, canonical joint order (ab/ad, thigh, calf per leg)."""
        scales = np.full(12, self.residual_scale)
        if self.abduction_residual_scale is not None:
            scales[list(ABAD_JOINTS)] = self.abduction_residual_scale
        if self.knee_residual_scale is not None:
            scales[list(KNEE_JOINTS)] = self.knee_residual_scale
        return scales


class CommandConfig(Section):
    """Target speeds v_T: drawn per episode, optionally redrawn mid-episode."""

    speed_range: tuple[float, float] = SPEED_RANGE
    """range v_T is drawn from, uniformly (m/s)"""
    resample_steps: int = Field(0, ge=0, le=10 ** 9)
    """> 0: draw a new v_T every this many control steps mid-episode"""
    zero_probability: float = Field(0.0, ge=0.0, le=1.0)
    """share of the draws that are v_T = 0 (stand still) instead of uniform in speed_range"""
    slow_probability: float = Field(0.0, ge=0.0, le=1.0)
    """share of the moving draws that are uniform in slow_range instead (0: none, the old draw)"""
    slow_range: tuple[float, float] = (0.0, 0.2)
    """range (m/s) of the slow draws: slow walking is where a policy's gait changes"""
    lateral_range: tuple[float, float] = (0.0, 0.0)
    """range (m/s, + = left) of the lateral-speed command v_y,c, drawn uniformly (needs observation.steer)"""
    lateral_probability: float = Field(0.0, ge=0.0, le=1.0)
    """share of the draws with a lateral command from lateral_range (the others: v_y,c = 0)"""
    yaw_rate_range: tuple[float, float] = (0.0, 0.0)
    """range (rad/s, + = left) of the yaw-rate command omega_c, drawn uniformly (needs observation.steer)"""
    yaw_rate_probability: float = Field(0.0, ge=0.0, le=1.0)
    """share of the draws with a yaw-rate command from yaw_rate_range (the others: omega_c = 0); with
    a v_T = 0 draw (zero_probability) that is turning on the spot"""
    speed_integral_gain: float = Field(0.0, ge=0.0, le=100.0)
    """1/s: integral correction of the command the policy sees, v_c = v_T + u,
    du/dt = gain (v_T - v_x) (``terms.speed_integral_step``; 0: off, the paper's)"""
    speed_integral_limit: float = Field(0.3, ge=0.0, le=1.5)
    """largest |u| (m/s) of the integral correction"""
    speed_integral_band: float = Field(0.25, gt=0.0, le=1.5)
    """the integral correction only moves while |v_T - v_x| is at most this (m/s): no wind-up in transients"""

    @field_validator("speed_range", "slow_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        return _ordered_range(v, SPEED_RANGE, "m/s")

    @field_validator("lateral_range")
    @classmethod
    def _lateral(cls, v: tuple[float, float]) -> tuple[float, float]:
        return _ordered_range(v, LATERAL_RANGE, "m/s")

    @field_validator("yaw_rate_range")
    @classmethod
    def _yaw_rate(cls, v: tuple[float, float]) -> tuple[float, float]:
        return _ordered_range(v, YAW_RATE_RANGE, "rad/s")

    @property
    def steers(self) -> bool:
        """Whether the draws include steering commands."""
        return (self.lateral_probability > 0 and self.lateral_range != (0.0, 0.0)) or \
            (self.yaw_rate_probability > 0 and self.yaw_rate_range != (0.0, 0.0))


def _ordered_range(v: tuple[float, float], limits: tuple[float, float], unit: str) -> tuple[float, float]:
    lo, hi = v
    if not limits[0] - 1e-9 <= lo <= hi <= limits[1] + 1e-9:
        raise ValueError(f"need {limits[0]:g} <= low <= high <= {limits[1]:g} {unit}")
    return v


class ObservationConfig(Section):
    """Optional observation channels (appended after the base layout; off by default)."""

    speed_error_ema: tuple[float, ...] = Field((), max_length=4)
    """time constants (s) of moving averages of the measured speed error v_T - v_x, one channel each
    (e.g. [0.2, 1.0]: a filtered error and a persistent one); empty: none"""

    steer: bool = False
    """the steering commands: the lateral-speed and yaw-rate command channels, and the controller's
    steer term (the heading reference turns with the yaw-rate command; the TG strides for the
    commanded twist, ``action.steer_stride_gain``); false: forward speed only (the paper's task)"""

    foot_force: float | None = Field(None, ge=1.0, le=1000.0)
    """N per unit: the robot's foot force sensors as four channels, reading / this clipped to 0..3
    (e.g. 100; a trotting foot carries 60-120 N; needs sensors.estimator); null: none"""

    @field_validator("speed_error_ema")
    @classmethod
    def _taus(cls, v):
        if any(not 0.01 <= t <= 100.0 for t in v):
            raise ValueError("every time constant must be in 0.01..100 s")
        return v


class ControlConfig(Section):
    """The controller's terms given by name (``hopftrack.control.terms.TERMS``), besides those the
    fields of ``action``, ``command``, ``observation`` and ``tg`` switch on."""

    terms: dict[str, dict[str, Any]] = {}
    """term name -> its parameters, e.g. {"command_rate": {"rate": 2.0}} (docs/env.md lists the
    terms); a term named here must not also be switched on by its field"""

    @field_validator("terms")
    @classmethod
    def _known_terms(cls, v):
        for name, params in v.items():
            make_params(name, params)  # ValueError: one line naming the term and what is wrong
        return v


class EpisodeConfig(Section):
    """Episodes: length, the reset pose, falls."""

    length: int = Field(1000, ge=1, le=10 ** 9)
    """control steps before truncation (1000 = 10 s)"""
    init_joint_noise: float = Field(0.02, ge=0.0, le=0.5)
    """rad, uniform, added to the nominal pose at reset"""
    fall: FallCriteria = FallCriteria()


#: term -> (the config field that switches it on, env config -> the term's parameters)
TERM_CONFIG = {
    "speed_integral": ("command.speed_integral_gain", lambda c: {
        "gain": c.command.speed_integral_gain, "limit": c.command.speed_integral_limit,
        "band": c.command.speed_integral_band}),
    "speed_error_ema": ("observation.speed_error_ema", lambda c: {"taus": tuple(c.observation.speed_error_ema)}),
    "amplitude_rate": ("tg.amplitude_rate", lambda c: {"rate": c.tg.amplitude_rate}),
    "heading_stride": ("action.heading_correction_tau", lambda c: {"tau": c.action.heading_correction_tau}),
    "heading_turn": ("action.heading_turn_gain", lambda c: {"gain": c.action.heading_turn_gain}),
    "foot_force": ("observation.foot_force", lambda c: {"scale": c.observation.foot_force}),
    "steer": ("observation.steer", lambda c: {"gain": c.action.steer_stride_gain, "lateral_limit": LATERAL_RANGE[1],
                                              "yaw_rate_limit": YAW_RATE_RANGE[1]}),
    "foot_placement": ("action.foot_placement_gain", lambda c: {
        "gain": c.action.foot_placement_gain, "tau": c.action.foot_placement_tau,
        "deadband": c.action.foot_placement_deadband, "legs": c.action.foot_placement_legs}),
}


class EnvConfig(Section):
    """The locomotion environment (``hopftrack.env.make_env``)."""

    num_envs: int = Field(64, ge=1, le=65536)
    """environments stepped together"""
    physics: PhysicsConfig = PhysicsConfig()
    sensors: SensorConfig = SensorConfig()
    tg: TGConfig = TGConfig()
    action: ActionConfig = ActionConfig()
    command: CommandConfig = CommandConfig()
    reward: RewardConfig = RewardConfig()
    observation: ObservationConfig = ObservationConfig()
    control: ControlConfig = ControlConfig()
    episode: EpisodeConfig = EpisodeConfig()
    randomization: RandomizationConfig = RandomizationConfig()
    terrain: TerrainConfig = TerrainConfig()

    @model_validator(mode="after")
    def _steer_channels(self):
        if self.command.steers and not self.observation.steer:
            raise ValueError("command.lateral_range / yaw_rate_range draw steering commands the policy cannot see; "
                             "set observation.steer true")
        return self

    @model_validator(mode="after")
    def _term_sensors(self):
        where = {name: "env.control.terms" for name in self.control.terms}
        where.update({name: f"env.{TERM_CONFIG[name][0]}" for name in self.terms_by_field()})
        check_term_sensors(set(where), ROBOT_SENSORS if self.sensors.estimator else SENSORS,
                           "set env.sensors.estimator true", where)
        return self

    @model_validator(mode="after")
    def _each_term_once(self):
        both = sorted(self.terms_by_field() & set(self.control.terms))
        if both:
            raise ValueError(f"control.terms names {both[0]}, which {TERM_CONFIG[both[0]][0]} already switches on; "
                             "set one of the two")
        return self

    @model_validator(mode="after")
    def _channels_by_field(self):
        for name in self.control.terms:
            if name in TERM_CONFIG and adds_channels(name):
                raise ValueError(f"control.terms names {name}, which adds observation channels: switch it on by "
                                 f"{TERM_CONFIG[name][0]} instead (the policy's inputs follow env.observation)")
        return self

    def terms_by_field(self) -> set[str]:
        """The controller terms this config's fields switch on (``TERM_CONFIG``)."""
        return {name for name, (path, _) in TERM_CONFIG.items() if get_path(self, path)}
