"""The Hopf oscillator of the paper's trajectory generator, vectorised over (..., legs).

Every array argument broadcasts; the usual shape is (N envs, 4 legs). Stance is z > 0,
swing is z < 0.

Part of the controller core (``hopftrack.control``: NumPy only).
"""

from __future__ import annotations

import numpy as np

from .params import clip

#: The paper's convergence rate and phase-transition sharpness (docs/tg.md).
ALPHA = 100.0
SHARPNESS = 200.0


def _phase_velocities(period, beta):
    """``(omega_st, omega_sw) = (pi / (beta T), pi / ((1 - beta) T))``: the stance and swing phase
    velocities of :func:`hopf_omega`."""
    return np.pi / (beta * period), np.pi / ((1.0 - beta) * period)


def _omega(z, omega_st, omega_sw, half_a):
    s = 0.5 * (1.0 + np.tanh(half_a * z))  # = 1 / (exp(-a z) + 1), overflow-free
    return omega_st * s + omega_sw * (1.0 - s)


def _derivative(x, z, mu, omega_st, omega_sw, alpha, half_a):
    radial = alpha * (mu - (x * x + z * z))
    omega = _omega(z, omega_st, omega_sw, half_a)
    return radial * x - omega * z, radial * z + omega * x


def hopf_omega(z, period, beta, a=SHARPNESS):
    """Phase velocity of the oscillator.

    ``omega = omega_st / (exp(-a z) + 1) + omega_sw / (exp(a z) + 1)``, with
    ``omega_st = pi / (beta T)`` (stance, z > 0) and ``omega_sw = pi / ((1 - beta) T)`` (swing),
    so a stance lasts ``beta T`` and a swing ``(1 - beta) T``.
    """
    return _omega(z, *_phase_velocities(period, beta), 0.5 * a)


def hopf_derivative(x, z, amplitude, period, beta, alpha=ALPHA, a=SHARPNESS):
    """Right-hand side of the Hopf oscillator.

    ``x' = alpha (mu - r^2) x - omega z``, ``z' = alpha (mu - r^2) z + omega x``,
    ``mu = A_h^2``, ``r^2 = x^2 + z^2``: a stable limit cycle of radius ``A_h``.
    """
    return _derivative(x, z, amplitude * amplitude, *_phase_velocities(period, beta), alpha, 0.5 * a)


def hopf_step(x, z, amplitude, period, beta, dt, substeps=4, alpha=ALPHA, a=SHARPNESS):
    """Advances the oscillator by ``dt`` with ``substeps`` classical Runge-Kutta (RK4) steps of
    :func:`hopf_derivative`.

    The parameters are held constant over ``dt`` (one control step), so they may change from
    one call to the next without breaking the limit cycle (and what depends on them alone is
    computed once per call). Returns the new ``(x, z)``.
    """
    h = dt / substeps
    c = (amplitude * amplitude, *_phase_velocities(period, beta), alpha, 0.5 * a)
    for _ in range(substeps):
        k1x, k1z = _derivative(x, z, *c)
        k2x, k2z = _derivative(x + 0.5 * h * k1x, z + 0.5 * h * k1z, *c)
        k3x, k3z = _derivative(x + 0.5 * h * k2x, z + 0.5 * h * k2z, *c)
        k4x, k4z = _derivative(x + h * k3x, z + h * k3z, *c)
        x = x + h / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        z = z + h / 6.0 * (k1z + 2 * k2z + 2 * k3z + k4z)
    return x, z


def lift_scale(amplitude, lift_ramp):
    """Share of the knee lift used at thigh amplitude ``A_h``: ``clip(A_h / lift_ramp, 0, 1)``
    (1 when ``lift_ramp`` is 0): below ``lift_ramp`` the foot lift shrinks with the stride, so
    ``A_h = 0`` stands on four feet instead of stepping in place."""
    if lift_ramp <= 0:
        return 1.0
    return clip(np.asarray(amplitude, dtype=np.float64) / lift_ramp, 0.0, 1.0)


def joint_signals(x, z, amplitude, knee_amplitude, unit: bool = False, lift_ramp: float = 0.0):
    """The TG's joint signals (before the robot's joint signs are applied).

    Paper form (``unit=False``, oscillator radius ``A_h``): ``S_thigh = x``; ``S_knee = 0`` in
    stance (z > 0) and ``(A_k / A_h) |z|`` in swing (z < 0): a knee *flexion* that lifts the foot,
    peaking at ``A_k`` mid-swing. (The paper writes ``-(A_k / A_h) z`` for z < 0, the same
    magnitude; the sign that flexes the knee is the robot's ``knee_sign``.)

    Unit form (``unit=True``, the oscillator on the unit circle, ``mu = 1``): ``S_thigh = A_h x``
    and ``S_knee = A_k lift_scale(A_h) |z|`` in swing: the same signals on the limit cycle, and
    still defined at ``A_h = 0`` (standing), where the paper's form divides by zero.
    """
    if not unit:
        return x, (knee_amplitude / amplitude) * np.maximum(-z, 0.0)
    return amplitude * x, knee_amplitude * lift_scale(amplitude, lift_ramp) * np.maximum(-z, 0.0)


def joint_offsets(x, z, amplitude, knee_amplitude, thigh_sign, knee_sign, unit: bool = False,
                  lift_ramp: float = 0.0):
    """Joint offsets (..., 12) in canonical order (per leg: ab/ad 0, thigh, knee) from the
    oscillator states ``x, z`` (..., 4) and ``A_h`` (broadcasting against them): the robot's
    signs applied to :func:`joint_signals`."""
    thigh, knee = joint_signals(x, z, amplitude, knee_amplitude, unit, lift_ramp)
    out = np.zeros(np.shape(x) + (3,))
    out[..., 1] = thigh_sign * thigh
    out[..., 2] = knee_sign * knee
    return out.reshape(np.shape(x)[:-1] + (3 * np.shape(x)[-1],))


def expected_contact(z, amplitude, lift_ramp: float = 0.0):
    """``I_phase`` of R_motion: 1 in stance; in swing ``1 - lift_scale(A_h)`` (0 for a full lift,
    1 when the TG stands: the feet are expected on the ground)."""
    st = stance(z)
    if lift_ramp <= 0:
        return st
    return st + (1.0 - st) * (1.0 - lift_scale(amplitude, lift_ramp))


def stance(z):
    """Phase indicator ``I_phase``: 1 in stance (z > 0), 0 in swing."""
    return (z > 0.0).astype(np.float64)
