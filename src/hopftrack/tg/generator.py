"""HopfTG: four Hopf oscillators per environment, turned into joint offsets for a robot."""

from __future__ import annotations

import numpy as np
from pydantic import Field, field_validator

from hopftrack.config import Section
from hopftrack.errors import UsageError
from hopftrack.tg.gaits import gait_offsets, initial_state
from hopftrack.tg.hopf import ALPHA, SHARPNESS, hopf_step, joint_offsets, stance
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
    scaling: str = "go1"
    """TG parameter box the policy's actions map into: go1 (ours) or paper (tg/params.py)"""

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
        return SCALINGS[self.scaling]


def check_tg_parameters(amplitude, period) -> None:
    """Refuses amplitudes <= 0 and periods <= 0 with a clear message."""
    if np.any(~np.isfinite(amplitude)) or np.any(np.asarray(amplitude) <= 0):
        raise TGError(f"amplitude A_h must be > 0 rad, got {np.min(amplitude)}")
    if np.any(~np.isfinite(period)) or np.any(np.asarray(period) <= 0):
        raise TGError(f"period T must be > 0 s, got {np.min(period)}")


class HopfTG:
    """Oscillator state ``x, z`` of shape (num_envs, 4), legs FR, FL, RR, RL."""

    def __init__(self, num_envs: int, config: TGConfig = TGConfig()):
        self.config = config
        self.num_envs = num_envs
        self.x = np.zeros((num_envs, 4))
        self.z = np.zeros((num_envs, 4))
        self.amplitude = np.zeros(num_envs)

    def reset(self, amplitude, mask=None) -> None:
        """Puts the oscillators of the masked envs on the limit cycle at the gait's offsets."""
        amplitude = np.broadcast_to(np.asarray(amplitude, dtype=float), (self.num_envs,))
        check_tg_parameters(amplitude, 1.0)
        mask = np.ones(self.num_envs, bool) if mask is None else np.asarray(mask, bool)
        x, z = initial_state(self.config.gait, amplitude[mask], self.config.beta)
        self.x[mask], self.z[mask] = x, z
        self.amplitude[mask] = amplitude[mask]

    def step(self, amplitude, period, dt: float) -> None:
        """One control step with the TG parameters ``A_h`` (rad) and ``T`` (s) per env."""
        amplitude = np.broadcast_to(np.asarray(amplitude, dtype=float), (self.num_envs,))
        period = np.broadcast_to(np.asarray(period, dtype=float), (self.num_envs,))
        check_tg_parameters(amplitude, period)
        c = self.config
        self.x, self.z = hopf_step(
            self.x, self.z, amplitude[:, None], period[:, None], c.beta, dt,
            c.rk4_substeps, c.alpha, c.sharpness,
        )
        self.amplitude = amplitude.copy()

    def joint_offsets(self, thigh_sign: float, knee_sign: float) -> np.ndarray:
        """Joint offsets (num_envs, 12) in canonical order: ab/ad 0, thigh, knee."""
        return joint_offsets(self.x, self.z, self.amplitude[:, None], self.config.knee_amplitude,
                             thigh_sign, knee_sign)

    def phase_features(self) -> np.ndarray:
        """(num_envs, 8): cos and sin of each leg's oscillator angle, legs in canonical order."""
        angle = np.arctan2(self.z, self.x)
        return np.concatenate([np.cos(angle), np.sin(angle)], axis=1)

    def stance(self) -> np.ndarray:
        """(num_envs, 4) 1 where the TG says the leg is in stance."""
        return stance(self.z)

    def get_state(self) -> np.ndarray:
        return np.stack([self.x, self.z, np.repeat(self.amplitude[:, None], 4, 1)], -1).copy()

    def set_state(self, state: np.ndarray) -> None:
        self.x, self.z = state[..., 0].copy(), state[..., 1].copy()
        self.amplitude = state[:, 0, 2].copy()
