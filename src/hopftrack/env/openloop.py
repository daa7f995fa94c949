"""The TG alone on the robot: no policy, no residuals. Measures how "computable" v_ref is."""

from __future__ import annotations

import numpy as np

from hopftrack.env.physics import BatchedPhysics
from hopftrack.env.state import RobotState, wrap_angle
from hopftrack.env.termination import fallen
from hopftrack.robot import CONTROL_DT, Robot
from hopftrack.tg import HopfTG, TGConfig, reference_speed
from hopftrack.tg.generator import check_tg_parameters


def run_open_loop(
    robot: Robot,
    amplitude,
    period,
    tg_config: TGConfig = TGConfig(),
    seconds: float = 10.0,
    ramp_seconds: float = 1.0,
    score_from: float = 2.0,
    nthread: int | None = None,
) -> dict[str, np.ndarray]:
    """Runs one open-loop trot per (amplitude, period) pair, all in one batch.

    Joint target = nominal + ramp(t) * TG offsets, with ``ramp`` rising linearly from 0 to 1
    over ``ramp_seconds``. Speeds are scored on ``[score_from, seconds]``, up to a fall.
    Returns arrays over the batch: ``v_ref``, ``v_measured`` (mean trunk-frame forward
    speed), ``v_displacement`` (world x displacement / time), ``fell``, ``fall_time``,
    ``yaw_drift`` (|yaw(end) - yaw(score_from)|, rad), ``mean_abs_roll``, ``mean_abs_pitch``.
    """
    amplitude, period = np.broadcast_arrays(np.atleast_1d(np.asarray(amplitude, float)),
                                            np.atleast_1d(np.asarray(period, float)))
    check_tg_parameters(amplitude, period)
    tg_config = tg_config.validate()
    if seconds <= score_from:
        raise ValueError(f"seconds={seconds} must exceed the scoring start {score_from} s")
    n = amplitude.size
    physics = BatchedPhysics(robot, n, nthread)
    st = RobotState(physics)
    physics.set_state(np.arange(n), np.tile(robot.home_qpos, (n, 1)), np.zeros((n, robot.model.nv)))
    tg = HopfTG(n, tg_config)
    tg.reset(amplitude)

    steps = int(round(seconds / CONTROL_DT))
    first = int(round(score_from / CONTROL_DT))
    alive = np.ones(n, bool)
    fall_time = np.full(n, np.nan)
    vx_sum = np.zeros(n)
    roll_sum = np.zeros(n)
    pitch_sum = np.zeros(n)
    count = np.zeros(n)
    x0 = np.zeros(n)
    yaw0 = np.zeros(n)
    x_last = np.zeros(n)
    yaw_last = np.zeros(n)
    for k in range(steps):
        tg.step(amplitude, period, CONTROL_DT)
        ramp = min(1.0, (k + 1) * CONTROL_DT / ramp_seconds) if ramp_seconds > 0 else 1.0
        targets = robot.nominal + ramp * tg.joint_offsets(robot.thigh_sign, robot.knee_sign)
        physics.step(targets)
        rpy = st.rpy
        down = alive & fallen(st.base_pos[:, 2], rpy, st.body_contact)
        fall_time[down] = (k + 1) * CONTROL_DT
        alive &= ~down
        if k + 1 == first:
            x0[:] = st.base_pos[:, 0]
            yaw0[:] = rpy[:, 2]
        if k + 1 > first:
            a = alive
            vx_sum[a] += st.base_linvel[a, 0]
            roll_sum[a] += np.abs(rpy[a, 0])
            pitch_sum[a] += np.abs(rpy[a, 1])
            count[a] += 1
            x_last[a] = st.base_pos[a, 0]
            yaw_last[a] = rpy[a, 2]
    physics.close()
    safe = np.maximum(count, 1)
    return {
        "amplitude": amplitude,
        "period": period,
        "v_ref": reference_speed(amplitude, period, tg_config.beta, robot.link_length, robot.theta0),
        "v_measured": vx_sum / safe,
        "v_displacement": (x_last - x0) / (safe * CONTROL_DT),
        "fell": ~alive,
        "fall_time": fall_time,
        "yaw_drift": np.abs(wrap_angle(yaw_last - yaw0)),
        "mean_abs_roll": roll_sum / safe,
        "mean_abs_pitch": pitch_sum / safe,
    }
