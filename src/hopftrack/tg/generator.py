"""The ``env.tg`` section (``TGConfig``) and ``HopfTG``: the controller's oscillators built from it,
with their parameters checked."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from hopftrack.config import Section
from hopftrack.errors import UsageError
from hopftrack.control.gaits import gait_offsets
from hopftrack.control.hopf import ALPHA, SHARPNESS
from hopftrack.control.oscillator import Oscillators
from hopftrack.control.params import SCALINGS, TGParams, TGScaling


class TGError(UsageError):
    """A TG parameter out of its domain (the CLI reports it in one line, exit 2)."""


class TGConfig(Section):
    """The trajectory generator: oscillator constants, gait, and the policy's TG parameter box."""

    beta: float = Field(0.5, gt=0.0, lt=1.0)
    """duty factor: stance fraction of the cycle"""
    knee_amplitude: float = Field(0.4, ge=0.0, le=1.5)
    """A_k (rad): peak knee flexion in swing (foot lift)"""
    gait: str = "trot"
    """phase offsets of the legs: a row of control/gaits.py (trot, pace, bound, walk)"""
    alpha: float = Field(ALPHA, gt=0.0, le=1e4)
    """convergence rate of the Hopf oscillator to its limit cycle"""
    sharpness: float = Field(SHARPNESS, gt=0.0, le=1e4)
    """a: sharpness of the stance/swing phase-velocity switch"""
    rk4_substeps: int = Field(2, ge=1, le=100)
    """RK4 substeps of the oscillator per control step"""
    scaling: str = "go1_tuned"
    """TG parameter box the policy's actions map into: go1_tuned (ours since the sweep, A_h' 0-0.36 rad), go1_wide (0-0.40 rad), go1 (the first
    shipped policy's, 0.08-0.35 rad) or paper (control/params.py)"""
    oscillator: Literal["unit", "amplitude"] = "unit"
    """radius of the Hopf limit cycle: unit (signals scaled by A_h', defined down to A_h' = 0) or
    amplitude (the paper's mu = A_h'^2)"""
    knee_lift_ramp: float = Field(0.05, ge=0.0, le=1.0)
    """A_h' (rad) below which the knee lift shrinks with the stride (0: always the full A_k)"""
    amplitude_range: tuple[float, float] | None = None
    """[low, high] of A_h' (rad) the policy's action maps to (null: the scaling's)"""
    period_range: tuple[float, float] | None = None
    """[low, high] of T' (s) the policy's action maps to (null: the scaling's)"""
    start_phase: float = Field(0.0, ge=0.0, lt=1.0)
    """cycle fraction FR is at when an episode starts (0: touch-down, every thigh at an end of
    its swing; beta / 2: one pair mid-stance, the other mid-swing, every thigh at the nominal)"""
    amplitude_rate: float = Field(0.0, ge=0.0, le=1e3)
    """largest change of A_h' per second (rad/s) the TG follows (0: none, the paper's)"""
    lift_range: tuple[float, float] | None = None
    """[low, high] of the knee lift A_k' (rad) a TG action of its own sets, ``A_k' = (low + high) / 2
    + (high - low) / 2 a`` (the action gains ``tg_lift``, the observation's prev_action with it;
    knee_amplitude is then unused); null: the fixed knee_amplitude, the paper's"""

    @field_validator("amplitude_range", "period_range")
    @classmethod
    def _box_range(cls, v, info):
        if v is None:
            return v
        amplitude = info.field_name == "amplitude_range"  # A_h' may start at 0 (standing); T' may not
        top = 1.0 if amplitude else 5.0
        low_ok = v[0] >= 0.0 if amplitude else v[0] > 0.0
        if not (low_ok and v[0] <= v[1] <= top):
            raise ValueError(f"need 0 {'<=' if amplitude else '<'} low <= high <= {top:g}")
        return v

    @field_validator("lift_range")
    @classmethod
    def _lift_range(cls, v):
        if v is not None and not 0.0 <= v[0] <= v[1] <= 1.5:
            raise ValueError("need 0 <= low <= high <= 1.5 rad")
        return v

    @field_validator("gait")
    @classmethod
    def _known_gait(cls, v: str) -> str:
        gait_offsets(v)  # ValueError naming the gaits
        return v

    @field_validator("scaling")
    @classmethod
    def _known_scaling(cls, v: str) -> str:
        if v not in SCALINGS:
            raise ValueError(f"choose one of {', '.join(SCALINGS)}")
        return v

    @property
    def params(self) -> TGParams:
        """The controller's TG parameters."""
        return TGParams(beta=self.beta, knee_amplitude=self.knee_amplitude,
                        phase_offsets=tuple(float(v) for v in gait_offsets(self.gait)), alpha=self.alpha,
                        sharpness=self.sharpness, rk4_substeps=self.rk4_substeps, unit=self.oscillator == "unit",
                        knee_lift_ramp=self.knee_lift_ramp, start_phase=self.start_phase, box=self.box,
                        lift_range=None if self.lift_range is None else tuple(float(v) for v in self.lift_range))

    @property
    def box(self) -> TGScaling:
        """The named scaling, with ``amplitude_range`` / ``period_range`` in place of its own."""
        s = SCALINGS[self.scaling]
        (a_lo, a_hi), (t_lo, t_hi) = self.amplitude_range or s.amplitude_range, self.period_range or s.period_range
        if self.amplitude_range is None and self.period_range is None:
            return s
        return TGScaling(a0=a_lo, a1=a_hi - a_lo, t0=t_lo, t1=t_hi - t_lo)


def check_tg_parameters(amplitude, period, allow_zero: bool = False) -> None:
    """Refuses amplitudes <= 0 (< 0 with ``allow_zero``: the unit-radius oscillator stands at 0)
    and periods <= 0 with a clear message."""
    a = np.asarray(amplitude)
    if np.any(~np.isfinite(a)) or np.any(a < 0) or (not allow_zero and np.any(a <= 0)):
        raise TGError(f"amplitude A_h must be {'>=' if allow_zero else '>'} 0 rad, got {np.min(amplitude)}")
    if np.any(~np.isfinite(period)) or np.any(np.asarray(period) <= 0):
        raise TGError(f"period T must be > 0 s, got {np.min(period)}")


class HopfTG(Oscillators):
    """The controller's oscillators (:class:`hopftrack.control.oscillator.Oscillators`) of a
    ``TGConfig``, refusing amplitudes and periods out of their domain (``TGError``)."""

    def __init__(self, num_envs: int, config: TGConfig = TGConfig()):
        super().__init__(num_envs, config.params)
        self.config = config

    def reset(self, amplitude, mask=None) -> None:
        check_tg_parameters(amplitude, 1.0, self.unit)
        super().reset(amplitude, mask)

    def step(self, amplitude, period, dt: float) -> None:
        check_tg_parameters(amplitude, period, self.unit)
        super().step(amplitude, period, dt)
