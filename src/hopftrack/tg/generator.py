"""HopfTG: four Hopf oscillators per environment, turned into joint offsets for a robot."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from hopftrack.config import Section
from hopftrack.errors import UsageError
from hopftrack.tg.gaits import gait_offsets, initial_state
from hopftrack.tg.hopf import ALPHA, SHARPNESS, expected_contact, hopf_step, joint_offsets
from hopftrack.tg.params import SCALINGS, TGScaling


class TGError(UsageError):
    """A TG parameter out of its domain (the CLI reports it in one line, exit 2)."""


class TGConfig(Section):
    """The trajectory generator: oscillator constants, gait, and the policy's TG parameter box."""

    beta: float = Field(0.5, gt=0.0, lt=1.0)
    """duty factor: stance fraction of the cycle"""
    knee_amplitude: float = Field(0.4, ge=0.0, le=1.5)
    """A_k (rad): peak knee flexion in swing (foot lift)"""
    gait: str = "trot"
    """phase offsets of the legs: a row of tg/gaits.py (trot, pace, bound, walk)"""
    alpha: float = Field(ALPHA, gt=0.0, le=1e4)
    """convergence rate of the Hopf oscillator to its limit cycle"""
    sharpness: float = Field(SHARPNESS, gt=0.0, le=1e4)
    """a: sharpness of the stance/swing phase-velocity switch"""
    rk4_substeps: int = Field(2, ge=1, le=100)
    """RK4 substeps of the oscillator per control step"""
    scaling: str = "go1_tuned"
    """TG parameter box the policy's actions map into: go1_tuned (ours since the sweep, A_h' 0-0.36 rad), go1_wide (0-0.40 rad), go1 (the first
    shipped policy's, 0.08-0.35 rad) or paper (tg/params.py)"""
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


class HopfTG:
    """Oscillator state ``x, z`` of shape (num_envs, 4), legs FR, FL, RR, RL, and ``A_h'``."""

    def __init__(self, num_envs: int, config: TGConfig = TGConfig()):
        self.config = config
        self.unit = config.oscillator == "unit"
        self.num_envs = num_envs
        self.x = np.zeros((num_envs, 4))
        self.z = np.zeros((num_envs, 4))
        self.amplitude = np.zeros(num_envs)

    def _radius(self, amplitude: np.ndarray) -> np.ndarray:
        return np.ones_like(amplitude) if self.unit else amplitude

    def reset(self, amplitude, mask=None) -> None:
        """Puts the oscillators of the masked envs on the limit cycle at the gait's offsets."""
        amplitude = np.broadcast_to(np.asarray(amplitude, dtype=float), (self.num_envs,))
        check_tg_parameters(amplitude, 1.0, self.unit)
        mask = np.ones(self.num_envs, bool) if mask is None else np.asarray(mask, bool)
        x, z = initial_state(self.config.gait, self._radius(amplitude)[mask], self.config.beta, self.config.start_phase)
        self.x[mask], self.z[mask] = x, z
        self.amplitude[mask] = amplitude[mask]

    def step(self, amplitude, period, dt: float) -> None:
        """One control step with the TG parameters ``A_h`` (rad) and ``T`` (s) per env."""
        amplitude = np.broadcast_to(np.asarray(amplitude, dtype=float), (self.num_envs,))
        period = np.broadcast_to(np.asarray(period, dtype=float), (self.num_envs,))
        check_tg_parameters(amplitude, period, self.unit)
        c = self.config
        self.x, self.z = hopf_step(
            self.x, self.z, self._radius(amplitude)[:, None], period[:, None], c.beta, dt,
            c.rk4_substeps, c.alpha, c.sharpness,
        )
        self.amplitude = amplitude.copy()

    def joint_offsets(self, thigh_sign: float, knee_sign: float) -> np.ndarray:
        """Joint offsets (num_envs, 12) in canonical order: ab/ad 0, thigh, knee."""
        return joint_offsets(self.x, self.z, self.amplitude[:, None], self.config.knee_amplitude,
                             thigh_sign, knee_sign, self.unit, self._lift_ramp)

    @property
    def _lift_ramp(self) -> float:
        return self.config.knee_lift_ramp if self.unit else 0.0

    def phase_features(self) -> np.ndarray:
        """(num_envs, 8): cos and sin of each leg's oscillator angle, legs in canonical order."""
        angle = np.arctan2(self.z, self.x)
        return np.concatenate([np.cos(angle), np.sin(angle)], axis=1)

    def stance(self) -> np.ndarray:
        """(num_envs, 4) ``I_phase``: 1 where the TG expects the foot on the ground."""
        return expected_contact(self.z, self.amplitude[:, None], self._lift_ramp)

    def get_state(self) -> np.ndarray:
        return np.stack([self.x, self.z, np.repeat(self.amplitude[:, None], 4, 1)], -1).copy()

    def set_state(self, state: np.ndarray) -> None:
        self.x, self.z = state[..., 0].copy(), state[..., 1].copy()
        self.amplitude = state[:, 0, 2].copy()
