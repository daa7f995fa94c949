"""Tracking metrics, defined once: the env's ``info``, the evaluation protocol and the demo use them.

=========================  ==================================================  =======
metric                     definition                                          unit
=========================  ==================================================  =======
tracking error (per step)  ``|v_x - v_T|`` (v_x: trunk-frame forward speed)     m/s
tracking error (run)       mean over the run of the per-step error              m/s
mean speed error           ``|mean v_x - v_T|``                                  m/s
yaw deviation              mean ``|yaw(t) - yaw(0)|``                            rad
max roll / pitch / yaw     max ``|roll|``, ``|pitch|``, ``|yaw - yaw(0)|``        rad
max roll / pitch after     the same, over the run without its first            rad
the start                  ``start_steps`` (the start from rest left out)
=========================  ==================================================  =======
"""

from __future__ import annotations

import numpy as np


def tracking_error(v_robot, v_target):
    """Per-step tracking error ``|v_x - v_T|`` (m/s)."""
    return np.abs(np.asarray(v_robot) - np.asarray(v_target))


def run_metrics(v_robot, v_target, yaw, roll, pitch, start_steps: int = 0) -> dict[str, float]:
    """The protocol's metrics of one run (1-D series over the steps that count); the "after the
    start" maxima leave out the first ``start_steps`` (all of the run if it is not longer)."""
    v_robot, yaw = np.asarray(v_robot, float), np.asarray(yaw, float)
    roll, pitch = np.abs(np.asarray(roll, float)), np.abs(np.asarray(pitch, float))
    late = slice(start_steps if start_steps < v_robot.size else 0, None)
    target = np.broadcast_to(np.asarray(v_target, float), v_robot.shape)
    return {
        "tracking_error": float(np.mean(tracking_error(v_robot, target))),
        "mean_speed_error": float(abs(np.mean(v_robot) - np.mean(target))),
        "mean_speed": float(np.mean(v_robot)),
        "yaw_deviation": float(np.mean(np.abs(yaw))),
        "max_roll": float(np.max(roll)),
        "max_pitch": float(np.max(pitch)),
        "max_yaw_deviation": float(np.max(np.abs(yaw))),
        "max_roll_after_start": float(np.max(roll[late])),
        "max_pitch_after_start": float(np.max(pitch[late])),
    }


def running_mean(v, window: int) -> np.ndarray:
    """Trailing mean over ``window`` samples (shorter at the start)."""
    v = np.asarray(v, float)
    c = np.cumsum(np.r_[0.0, v])
    idx = np.arange(1, v.size + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def recovery_time(v_robot, v_target, push_step: int, dt: float, window_s: float = 0.3, tol: float = 0.05,
                  alive=None) -> float | None:
    """Seconds from a push (applied before step ``push_step``) until the ``window_s`` running mean
    of ``v_robot`` is back within ``tol`` of ``v_target`` over a window that lies wholly after the
    push; None if it never is (or the robot falls first)."""
    v = np.asarray(v_robot, float)[push_step:]
    if alive is not None:
        a = np.asarray(alive, bool)[push_step:]
        v = v[: int(np.argmin(a)) if not a.all() else v.size]
    w = max(1, int(round(window_s / dt)))
    m = running_mean(v, w)[w - 1:]
    ok = np.flatnonzero(np.abs(m - v_target) <= tol)
    return None if ok.size == 0 else float((ok[0] + w) * dt)
