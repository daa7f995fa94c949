"""The robot's sensors and the state estimator: leg kinematics against MuJoCo, the quaternion
helpers, the estimator's physics (free fall, standing, walking), the sensor model's errors, a
checkpoint round trip, and the exported controller on the robot's sensors."""

import mujoco
import numpy as np
import pytest

from hopftrack.control.kinematics import LegKinematics
from hopftrack.control.rotations import quat_to_rpy, world_z_in_trunk
from hopftrack.env.sensors import rpy_to_quat

LEGS = ("FR", "FL", "RR", "RL")


def _random_pose(robot, rng, k):
    lo, hi = robot.nominal_joint_range()
    return rng.uniform(lo, hi, (k, 12)), rng.normal(0.0, 3.0, (k, 12))


def test_leg_kinematics_put_the_feet_where_mujoco_does(robot):
    m, d = robot.model, mujoco.MjData(robot.model)
    kin = LegKinematics(robot.leg_chain())
    rng = np.random.default_rng(0)
    q, dq = _random_pose(robot, rng, 6)
    foot, vel = kin.feet(q, dq)
    feet = [m.geom(f"{leg}_foot").id for leg in LEGS]
    for i in range(len(q)):
        d.qpos[:] = robot.home_qpos
        quat = rng.normal(size=4)
        d.qpos[3:7] = quat / np.linalg.norm(quat)
        d.qpos[robot.qpos_adr] = q[i]
        d.qvel[:] = 0.0
        d.qvel[robot.qvel_adr] = dq[i]
        mujoco.mj_forward(m, d)
        rot = d.xmat[robot.trunk_body].reshape(3, 3)
        np.testing.assert_allclose(foot[i], (d.geom_xpos[feet] - d.xpos[robot.trunk_body]) @ rot, atol=1e-12)
        for leg, g in enumerate(feet):  # the foot's velocity with the trunk at rest: MuJoCo's, in the trunk frame
            v = np.zeros(6)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_GEOM, g, v, 0)
            np.testing.assert_allclose(vel[i, leg], rot.T @ v[3:], atol=1e-9)


def test_the_lowest_point_of_a_foot_moves_with_its_calf(robot):
    """With ``down``, the point is the sphere's centre + r down, moving as a point of the calf:
    v_centre + w_calf x (r down) (a rolling sphere's contact point)."""
    m, d = robot.model, mujoco.MjData(robot.model)
    kin = LegKinematics(robot.leg_chain())
    q, dq = _random_pose(robot, np.random.default_rng(1), 3)
    down = np.tile([0.0, 0.0, -1.0], (3, 1))
    centre, v_centre = kin.feet(q, dq)
    low, vel = kin.feet(q, dq, down=down)
    np.testing.assert_allclose(low - centre, down[:, None, :] * kin.foot_radius[None, :, None], atol=1e-15)
    for i in range(3):
        d.qpos[:] = robot.home_qpos
        d.qpos[robot.qpos_adr] = q[i]
        d.qvel[:] = 0.0
        d.qvel[robot.qvel_adr] = dq[i]
        mujoco.mj_forward(m, d)
        rot = d.xmat[robot.trunk_body].reshape(3, 3)
        for leg in range(4):
            v = np.zeros(6)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, m.geom(f"{LEGS[leg]}_foot").bodyid[0], v, 0)
            expected = v_centre[i, leg] + np.cross(rot.T @ v[:3], low[i, leg] - centre[i, leg])
            np.testing.assert_allclose(vel[i, leg], expected, atol=1e-9)


def test_quaternions_euler_angles_and_the_rotation_matrix_agree():
    rng = np.random.default_rng(2)
    rpy = rng.uniform([-1.0, -1.2, -3.0], [1.0, 1.2, 3.0], (50, 3))
    q = rpy_to_quat(rpy)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_to_rpy(q), rpy, atol=1e-9)
    r, p, y = rpy.T
    rx = np.array([[[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]] for a in r])
    ry = np.array([[[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]] for a in p])
    rz = np.array([[[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]] for a in y])
    np.testing.assert_allclose(world_z_in_trunk(q), (rz @ ry @ rx)[:, 2, :], atol=1e-12)


def _sensor_env(**changes):
    from hopftrack.env.config import EnvConfig
    from hopftrack.env.locomotion import make_env

    cfg = EnvConfig().replace(**({"num_envs": 2, "physics.nthread": 1, "sensors.estimator": True,
                                  "episode.init_joint_noise": 0.0} | changes))
    return make_env(cfg, seed=3)


def test_the_estimate_falls_freely_with_the_accelerometer_when_no_foot_touches():
    """Off the ground the filter has only the IMU: v_z follows -g t (perfect sensors)."""
    env = _sensor_env(**{"sensors.scale": 0.0})
    env.physics.qpos[:, 2] += 1.0  # lift both robots 1 m: no contact
    env.physics.set_state(np.arange(2), env.physics.qpos.copy(), np.zeros_like(env.physics.qvel))
    env.observe(np.ones(2, bool))
    assert np.all(env.control.state["est_v"] == 0.0)
    for _ in range(30):
        env.simulate(env.apply_action(np.zeros((2, 14))))
        env.observe(np.zeros(2, bool))
    true_vz = env.true_state()["base_linvel"][:, 2]
    assert true_vz[0] < -2.5  # 0.3 s of free fall
    np.testing.assert_allclose(env.control.trunk["base_linvel"][:, 2], true_vz, atol=0.03)


def test_a_standing_robot_is_estimated_at_rest_at_its_height():
    """Noisy sensors (default errors), standing on four feet for 2 s: |v| stays small, the height
    is the true one within a centimetre (leg kinematics, flat ground)."""
    env = _sensor_env()
    env.set_target_speed([0.0, 0.0])
    env.reset_all()
    a = np.zeros((2, 14))  # the smallest TG amplitude, a0
    worst = 0.0
    for k in range(200):
        env.step(a)
        if k > 20:
            worst = max(worst, float(np.abs(env.control.trunk["base_linvel"][:, :2] - env.true_state()["base_linvel"][:, :2]).max()))
    assert worst < 0.08
    np.testing.assert_allclose(env.control.trunk["base_height"], env.true_state()["base_height"], atol=0.01)


def test_the_sensor_model_errors_are_what_the_config_says():
    env = _sensor_env(**{"num_envs": 64, "sensors.gyro_noise": 0.0, "sensors.accel_noise": 0.0,
                         "sensors.tilt_noise": 0.0, "sensors.joint_pos_noise": 0.0, "sensors.yaw_drift": 0.01,
                         "sensors.encoder_resolution": 0.01})
    model = env.sensor_model
    s = env.sensors()
    np.testing.assert_allclose(s["imu_gyroscope"] - env.true_state()["base_angvel"], model.p["gyro_bias"], atol=1e-12)
    assert np.all(np.abs(model.p["gyro_bias"]) <= 0.005) and np.abs(model.p["gyro_bias"]).max() > 0.003
    q = s["joint_pos"] / 0.01
    np.testing.assert_allclose(q, np.round(q), atol=1e-9)  # quantised to the encoder's step
    assert np.all(s["foot_force"] >= 0.0)
    yaw0 = quat_to_rpy(s["imu_quaternion"])[:, 2] - env.true_state()["rpy"][:, 2]
    for _ in range(50):
        env.step(np.zeros((64, 14)))
    live = env.episode_length == 50
    drift = quat_to_rpy(env.sensors()["imu_quaternion"])[:, 2] - env.true_state()["rpy"][:, 2] - yaw0
    drift = (drift + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(drift[live], (model.p["yaw_rate"] * 0.5)[live], atol=1e-9)  # 50 steps of 10 ms


def test_a_run_with_sensors_resumes_exactly_from_its_state():
    a = _sensor_env()
    rng = np.random.default_rng(4)
    for _ in range(10):
        a.step(rng.uniform(-1, 1, (2, 14)))
    b = _sensor_env()
    b.set_state(a.get_state())
    actions = rng.uniform(-1, 1, (20, 2, 14))
    for x in actions:
        oa, ob = a.step(x)[0], b.step(x)[0]
        np.testing.assert_array_equal(oa, ob)


def test_the_critic_sees_the_true_state_and_the_actor_the_estimate():
    env = _sensor_env(**{"sensors.scale": 3.0})
    assert env.asymmetric
    for _ in range(20):
        obs, _, _, _, info = env.step(np.zeros((2, 14)))
    s = env.control.slices["base_linvel"]
    np.testing.assert_array_equal(info["critic_obs"], env.observation())
    np.testing.assert_array_equal(info["critic_obs"][:, s], env.true_state()["base_linvel"])
    np.testing.assert_array_equal(obs[:, s], env.control.trunk["base_linvel"])


def test_estimator_settings_out_of_range_are_refused():
    from hopftrack.control.estimator import EstimatorParams

    with pytest.raises(ValueError):
        EstimatorParams.from_dict({"legs": {}, "contact_force": [50, 10], "stand_force": [1, 2]})


@pytest.mark.slow
def test_the_estimate_follows_a_walking_robot():
    """The default policy walks at 0.6 m/s on the estimator (default sensor errors, 6 s): after
    the first second the estimated v_x is within 0.03 m/s of the true one on average, RMS 0.05."""
    from hopftrack.evaluate.protocol import evaluation_env, run_policy
    from hopftrack.learn.policy import load_policy

    policy = load_policy("go1_range")
    est, true = [], []

    def record(k, env):
        est.append(env.control.trunk["base_linvel"][:, 0].copy())
        true.append(env.true_state()["base_linvel"][:, 0].copy())

    cfg = evaluation_env(policy, **{"sensors.estimator": True, "physics.nthread": 1})
    series = run_policy(policy, np.array([0.6]), 6.0, env_cfg=cfg, on_step=record)
    err = (np.array(est) - np.array(true))[100:, 0]
    assert series["alive"].all()
    assert abs(err.mean()) < 0.03 and np.sqrt((err ** 2).mean()) < 0.05, (err.mean(), np.sqrt((err ** 2).mean()))


def test_a_push_shows_on_the_accelerometer_and_in_the_estimate():
    """The randomisation's push sets the trunk velocity without a force; the sensor model gives
    the accelerometer R^T dv / dt for that step, so the estimate follows the jump at once."""
    env = _sensor_env(**{"sensors.scale": 0.0, "randomization.push_velocity": [1.0, 1.0],
                         "randomization.push_interval": [0.2, 0.2], "randomization.push_direction": "lateral"})
    a = np.zeros((2, 14))
    for _ in range(20):
        env.step(a)
    before = env.control.trunk["base_linvel"][:, 1].copy()
    env.step(a)  # the first push: due after 20 steps (0.2 s)
    assert np.all(env.randomizer.pushes == 1)
    jump = env.control.trunk["base_linvel"][:, 1] - before
    true = env.true_state()["base_linvel"][:, 1]
    assert np.all(np.abs(jump) > 0.7)
    np.testing.assert_allclose(env.control.trunk["base_linvel"][:, 1], true, atol=0.15)


@pytest.mark.slow
def test_the_default_export_reads_the_robots_sensors_only(tmp_path):
    """The default's export (go1_steer: go1_sense's actor taught to steer): controller.json carries the estimator, the step reads exactly the
    LowState's fields, a missing one is a ControllerError naming it, and a NaN one too."""
    import json

    from hopftrack.control import ROBOT_SENSORS, Controller, ControllerError
    from hopftrack.deploy.export import export_controller, sensors
    from hopftrack.learn.policy import load_policy

    out = str(tmp_path / "ctl")
    policy = load_policy(None)
    export_controller(policy, out)
    with open(tmp_path / "ctl" / "controller.json") as f:
        spec = json.load(f)
    assert spec["control"]["estimator"]["legs"]["foot_radius"] and set(spec["sensors"]) == set(ROBOT_SENSORS)
    ctl = Controller(out)
    assert ctl.sensor_sizes == ROBOT_SENSORS
    env = policy.make_env(**{"num_envs": 1, "physics.nthread": 1})
    env.reset_all()
    s = sensors(env)
    ctl.reset(s)
    assert ctl.step(s, 0.6).shape == (12,)
    with pytest.raises(ControllerError, match="foot_force"):
        ctl.step({k: v for k, v in s.items() if k != "foot_force"}, 0.6)
    with pytest.raises(ControllerError, match="NaN"):
        ctl.step(s | {"imu_gyroscope": np.array([np.nan, 0.0, 0.0])}, 0.6)
