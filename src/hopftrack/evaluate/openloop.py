"""The TG alone on the robot: no policy, no residuals. Measures how "computable" v_ref is.

Runs through :class:`~hopftrack.env.locomotion.LocomotionEnv` with a TG-only controller
(:func:`tg_only_action`): residuals zero, the TG actions that give the requested ``A_h'`` and
``T'`` in the env's TG box (``cfg.tg.scaling``). The amplitude ramps linearly from the box's
lowest value to ``A_h'`` over ``ramp_seconds`` so that the robot starts from standing.
"""

from __future__ import annotations

import numpy as np

from hopftrack.control import wrap_angle
from hopftrack.env.config import EnvConfig
from hopftrack.env.locomotion import make_env
from hopftrack.env.observation import ACTION, ACTION_DIM
from hopftrack.errors import UsageError
from hopftrack.robot import Robot
from hopftrack.tg import TGConfig, TGScaling


def check_tg_setting(tg: TGConfig, amplitude, period) -> None:
    """``A_h'`` and ``T'`` must lie in the TG box of ``tg.scaling`` (the bounds are in the message)."""
    box = tg.box
    (a_lo, a_hi), (t_lo, t_hi) = box.amplitude_range, box.period_range
    for name, v, lo, hi, unit in (("--amplitude", amplitude, a_lo, a_hi, "rad"), ("--period", period, t_lo, t_hi, "s")):
        v = np.asarray(v, float)
        if not np.all(np.isfinite(v)) or np.any(v < lo - 1e-9) or np.any(v > hi + 1e-9):
            raise UsageError(f"{name} {np.ravel(v)[0]:g}: must lie in the TG box of scaling {tg.scaling!r}, "
                             f"[{lo:g}, {hi:g}] {unit} (other boxes: --env.tg.scaling)")


def tg_only_action(box: TGScaling, amplitude, period, size: int = ACTION_DIM) -> np.ndarray:
    """The action (N, ``size``) with zero residuals whose TG parameters are ``amplitude``,
    ``period`` (a knee lift action, where the action has one, 0: the middle of its range)."""
    amplitude, period = np.broadcast_arrays(np.asarray(amplitude, float), np.asarray(period, float))
    a = np.zeros((amplitude.size, size))
    a[:, ACTION["tg_amplitude"]] = ((amplitude.ravel() - box.a0) / box.a1)[:, None]
    a[:, ACTION["tg_period"]] = ((period.ravel() - box.t0) / box.t1)[:, None]
    return a


def run_tg_alone(cfg: EnvConfig, amplitude, period, seconds: float = 10.0, ramp_seconds: float = 1.0,
                 score_from: float = 2.0, robot: Robot | None = None) -> dict[str, np.ndarray]:
    """Runs one open-loop gait per (amplitude, period) pair, all in one batch.

    Speeds are scored on ``[score_from, seconds]``, up to a fall. Returns arrays over the batch:
    ``v_ref``, ``v_measured`` (mean trunk-frame forward speed), ``v_displacement`` (world x
    displacement / time), ``fell``, ``fall_time``, ``yaw_drift`` (|yaw(end) - yaw(score_from)|,
    rad), ``mean_abs_roll``, ``mean_abs_pitch``.
    """
    amplitude, period = np.broadcast_arrays(np.atleast_1d(np.asarray(amplitude, float)),
                                            np.atleast_1d(np.asarray(period, float)))
    check_tg_setting(cfg.tg, amplitude, period)
    if seconds <= score_from:
        raise UsageError(f"seconds={seconds} must exceed the scoring start {score_from} s")
    n = amplitude.size
    env = make_env(cfg.replace(**{"num_envs": n, "episode.length": 10 ** 9, "episode.init_joint_noise": 0.0}),
                   robot=robot)
    box, st, dt = env.control.box, env.state, env.dt
    steps = int(round(seconds / dt))
    first = int(round(score_from / dt))
    alive = np.ones(n, bool)
    fall_time = np.full(n, np.nan)
    vx_sum, roll_sum, pitch_sum, count = (np.zeros(n) for _ in range(4))
    x0, yaw0, x_last, yaw_last = (np.zeros(n) for _ in range(4))
    for k in range(steps):
        ramp = min(1.0, (k + 1) * dt / ramp_seconds) if ramp_seconds > 0 else 1.0
        action = tg_only_action(box, box.a0 + ramp * (amplitude - box.a0), period, env.action_dim)
        _, _, terminated, _, info = env.step(action)
        down = alive & info["fell"]
        fall_time[down] = (k + 1) * dt
        alive &= ~terminated
        rpy = st.rpy
        if k + 1 == first:
            x0[:] = st.base_pos[:, 0]
            yaw0[:] = rpy[:, 2]
        if k + 1 > first:
            a = alive
            vx_sum[a] += info["v_robot"][a]
            roll_sum[a] += np.abs(info["roll"][a])
            pitch_sum[a] += np.abs(info["pitch"][a])
            count[a] += 1
            x_last[a] = st.base_pos[a, 0]
            yaw_last[a] = rpy[a, 2]
    v_ref = env.reference_speed()
    env.close()
    safe = np.maximum(count, 1)
    return {
        "amplitude": amplitude,
        "period": period,
        "v_ref": v_ref,
        "v_measured": vx_sum / safe,
        "v_displacement": (x_last - x0) / (safe * dt),
        "fell": ~alive,
        "fall_time": fall_time,
        "yaw_drift": np.abs(wrap_angle(yaw_last - yaw0)),
        "mean_abs_roll": roll_sum / safe,
        "mean_abs_pitch": pitch_sum / safe,
    }
