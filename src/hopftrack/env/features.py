"""Observation features with memory, in plain NumPy (no other import: ``hopftrack export --out``
copies this file into the exported controller, so the robot computes them as the env does)."""

from __future__ import annotations

import numpy as np


def ema_step(ema, value, dt: float, taus):
    """Exponential moving averages of ``value`` with time constants ``taus`` (s):
    ``ema <- ema + (dt / tau) (value - ema)``; ``ema`` (..., len(taus)), ``value`` (...,)."""
    rate = dt / np.asarray(taus, dtype=np.float64)
    return ema + rate * (np.asarray(value, dtype=np.float64)[..., None] - ema)
