"""Features computed from the measurements, in plain NumPy (no other import: ``hopftrack export
--out`` copies this file into the exported controller, so the robot computes them as the env
does): observation features with memory, and the lateral foot-placement feedback."""

from __future__ import annotations

import numpy as np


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
