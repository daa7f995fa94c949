"""The TG's oscillators for N robots: four Hopf oscillators each (legs FR, FL, RR, RL), their
joint offsets, phase features and expected foot contacts.

Part of the controller core (``hopftrack.control``: NumPy only).
"""

from __future__ import annotations

import numpy as np

from .gaits import initial_state
from .hopf import expected_contact, hopf_step, joint_offsets
from .params import TGParams


class Oscillators:
    """Oscillator state ``x, z`` of shape (N, 4) and the ``A_h'`` (N,) of the last step."""

    def __init__(self, num_envs: int, params: TGParams):
        self.params = params
        self.unit = params.unit
        self.num_envs = num_envs
        self.x = np.zeros((num_envs, 4))
        self.z = np.zeros((num_envs, 4))
        self.amplitude = np.zeros(num_envs)

    def _per_robot(self, v) -> np.ndarray:
        """``v`` as an (N,) float array (one value broadcast to every robot)."""
        v = np.asarray(v, dtype=float)
        return v if v.shape == (self.num_envs,) else np.broadcast_to(v, (self.num_envs,))

    def _radius(self, amplitude: np.ndarray) -> np.ndarray:
        return np.ones_like(amplitude) if self.unit else amplitude

    def reset(self, amplitude, mask=None) -> None:
        """Puts the oscillators of the masked robots on the limit cycle at the gait's offsets
        (FR at cycle fraction ``start_phase``)."""
        amplitude = self._per_robot(amplitude)
        mask = np.ones(self.num_envs, bool) if mask is None else np.asarray(mask, bool)
        p = self.params
        x, z = initial_state(p.phase_offsets, self._radius(amplitude)[mask], p.beta, p.start_phase)
        self.x[mask], self.z[mask] = x, z
        self.amplitude[mask] = amplitude[mask]

    def step(self, amplitude, period, dt: float) -> None:
        """One control step with the TG parameters ``A_h'`` (rad) and ``T'`` (s) per robot."""
        amplitude, period = self._per_robot(amplitude), self._per_robot(period)
        p = self.params
        if self.num_envs == 1:
            # One robot (the exported runtime): the same hopf_step, one leg at a time on floats.
            # On 4-element arrays NumPy's cost per call is several times the arithmetic; the values
            # are bitwise those of the array form (tests/test_deploy.py).
            r, T = float(self._radius(amplitude)[0]), float(period[0])
            legs = [hopf_step(x, z, r, T, p.beta, dt, p.rk4_substeps, p.alpha, p.sharpness)
                    for x, z in zip(self.x[0].tolist(), self.z[0].tolist())]
            self.x = np.array([[float(leg[0]) for leg in legs]])
            self.z = np.array([[float(leg[1]) for leg in legs]])
        else:
            self.x, self.z = hopf_step(self.x, self.z, self._radius(amplitude)[:, None], period[:, None], p.beta, dt,
                                       p.rk4_substeps, p.alpha, p.sharpness)
        self.amplitude = amplitude.copy()

    def joint_offsets(self, thigh_sign: float, knee_sign: float, knee_amplitude=None) -> np.ndarray:
        """Joint offsets (N, 12) in canonical order: ab/ad 0, thigh, knee; ``knee_amplitude`` (N,)
        the knee lift per robot (None: the TG's ``A_k``)."""
        knee = self.params.knee_amplitude if knee_amplitude is None else np.asarray(knee_amplitude)[:, None]
        return joint_offsets(self.x, self.z, self.amplitude[:, None], knee, thigh_sign, knee_sign, self.unit,
                             self.params.lift_ramp)

    def phase_features(self) -> np.ndarray:
        """(N, 8): cos and sin of each leg's oscillator angle, legs in canonical order."""
        r = np.maximum(np.hypot(self.x, self.z), 1e-9)
        return np.concatenate([self.x / r, self.z / r], axis=1)

    def stance(self) -> np.ndarray:
        """(N, 4) ``I_phase``: 1 where the TG expects the foot on the ground."""
        return expected_contact(self.z, self.amplitude[:, None], self.params.lift_ramp)

    def get_state(self) -> np.ndarray:
        return np.stack([self.x, self.z, np.repeat(self.amplitude[:, None], 4, 1)], -1).copy()

    def set_state(self, state: np.ndarray) -> None:
        self.x, self.z = state[..., 0].copy(), state[..., 1].copy()
        self.amplitude = state[:, 0, 2].copy()
