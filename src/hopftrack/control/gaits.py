"""Gaits as a table of per-leg phase offsets (fractions of a cycle), legs FR, FL, RR, RL.

A new gait is a new row, not new code. The offset is the fraction of the period by which a
leg lags FR; the oscillator state that realises it is :func:`initial_state`.

Part of the controller core (``hopftrack.control``: NumPy only).
"""

from __future__ import annotations

import numpy as np

GAITS: dict[str, tuple[float, float, float, float]] = {
    "trot": (0.0, 0.5, 0.5, 0.0),  # diagonal pairs in phase
    "pace": (0.0, 0.5, 0.0, 0.5),  # lateral pairs in phase
    "bound": (0.0, 0.0, 0.5, 0.5),  # front pair, then rear pair
    "walk": (0.0, 0.5, 0.75, 0.25),  # four-beat: FR, RL, FL, RR
}


def gait_offsets(gait: str) -> np.ndarray:
    if gait not in GAITS:
        raise ValueError(f"unknown gait {gait!r}; choose one of {', '.join(GAITS)}")
    return np.asarray(GAITS[gait], dtype=np.float64)


def phase_angle(cycle_fraction, beta):
    """Oscillator angle at a given fraction of the cycle, starting at touch-down.

    Stance (angle 0 to pi) lasts ``beta`` of the cycle, swing (pi to 2 pi) the rest, as the
    oscillator's two phase velocities make it do.
    """
    c = np.mod(cycle_fraction, 1.0)
    return np.where(c < beta, np.pi * c / beta, np.pi + np.pi * (c - beta) / (1.0 - beta))


def initial_state(gait, amplitude, beta, start: float = 0.0):
    """Oscillator states (x, z) on the limit cycle for the gait, shape (..., 4) each: leg i at
    cycle fraction ``start + offset_i`` (``start`` 0: FR at touch-down).

    ``gait``: a name of :data:`GAITS` or the four phase offsets themselves (an exported
    controller carries the offsets, not the table)."""
    offsets = gait_offsets(gait) if isinstance(gait, str) else np.asarray(gait, dtype=np.float64)
    theta = phase_angle(offsets + start, beta)
    amplitude = np.asarray(amplitude, dtype=np.float64)[..., None]
    return amplitude * np.cos(theta), amplitude * np.sin(theta)
