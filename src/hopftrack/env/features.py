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
    if isinstance(v_lateral, float):  # one robot: the same arithmetic on floats
        v = v_lateral
        if deadband > 0.0:
            v = (1.0 if v > 0.0 else -1.0 if v < 0.0 else 0.0) * max(abs(v) - deadband, 0.0)
        return gain * v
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
    its in-stride speed swing alone. Arrays or floats; ``gain`` 1/s, ``limit`` and ``band`` m/s."""
    if isinstance(target, float) and isinstance(measured, float):  # one robot: the same arithmetic on floats
        u = 0.0 if abs(target - previous_target) > band else correction
        err = target - measured
        if abs(err) <= band:
            u = min(max(u + gain * dt * err, -limit), limit)
        return u if target > 0.0 else 0.0
    target = np.asarray(target, dtype=np.float64)
    u = np.where(np.abs(target - previous_target) > band, 0.0, correction)
    err = target - np.asarray(measured, dtype=np.float64)
    u = np.where(np.abs(err) <= band, np.clip(u + gain * dt * err, -limit, limit), u)
    return np.where(target > 0.0, u, 0.0)


def amplitude_rate_limit(amplitude, previous, rate: float, dt: float):
    """The TG amplitude with a bounded rate: ``A_t = clip(A_policy, A_{t-1} - r dt, A_{t-1} + r dt)``
    (``r`` rad/s; ``A_{t-1}`` the amplitude the TG ran with in the last control step, the zero
    action's at a reset). The stride then grows from a stand over ``A / r`` seconds instead of
    at once: with the oscillators reset to the ends of their swing, a step in ``A`` would move
    every thigh target by ``A`` in one control step."""
    if isinstance(amplitude, float):
        return min(max(amplitude, previous - rate * dt), previous + rate * dt)
    return np.clip(amplitude, previous - rate * dt, previous + rate * dt)


def commanded_speed(target, correction):
    """The speed the policy is commanded: ``v_c = max(v_T + u, 0)`` (``u``: :func:`speed_integral_step`)."""
    if isinstance(target, float):
        return max(target + correction, 0.0)
    return np.maximum(np.asarray(target, dtype=np.float64) + correction, 0.0)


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
    if isinstance(yaw_error, float):  # one robot: the same arithmetic on floats
        d = min(max(gain * yaw_error, -limit), limit)
        return np.array([0.0 if st else (-d if is_front else d) for is_front, st in zip(front, stance > 0.0)])
    d = np.clip(gain * np.asarray(yaw_error, dtype=np.float64), -limit, limit)[..., None]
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
    if isinstance(yaw_error, float) and isinstance(speed, float):  # one robot: the same arithmetic on floats
        k = track_width / (2.0 * time_constant * max(abs(speed), speed_floor))
        ke = min(max(k * yaw_error, -max_change), max_change)
        return np.array([1.0 + ke * (1.0 if is_left else -1.0) for is_left in left])
    k = track_width / (2.0 * time_constant * np.maximum(np.abs(np.asarray(speed, dtype=np.float64)), speed_floor))
    ke = np.clip(k * np.asarray(yaw_error, dtype=np.float64), -max_change, max_change)
    side = np.where(np.asarray(left, bool), 1.0, -1.0)
    return 1.0 + np.asarray(ke)[..., None] * side
