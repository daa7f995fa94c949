"""Our Go1 model: its figures, its symmetry, standing, and the TG alone walking on it."""

import json

import mujoco
import numpy as np
import pytest

from hopftrack.env.config import EnvConfig
from hopftrack.evaluate.openloop import run_tg_alone
from hopftrack.env.physics import BatchedPhysics
from hopftrack.env.state import RobotState
from hopftrack.robot import JOINT_NAMES, RobotError, default_xml, load_robot
from hopftrack.tg import reference_speed

#: Trunk height band when standing on the nominal pose (trunk origin, m).
STAND_BAND = (0.26, 0.31)


def test_model_matches_published_figures(robot):
    m = robot.model
    assert m.nu == 12 and robot.qpos_adr.size == 12
    assert sum(m.body_mass) == pytest.approx(12.743, abs=0.01)
    np.testing.assert_allclose(robot.torque_limit(), np.tile([23.7, 23.7, 35.55], 4))
    lo, hi = robot.nominal_joint_range()
    np.testing.assert_allclose(lo, np.tile([-0.863, -0.686, -2.818], 4))
    np.testing.assert_allclose(hi, np.tile([0.863, 4.501, -0.888], 4))
    # the thigh-to-calf and calf-to-foot offsets are the link length l
    assert robot.link_length == pytest.approx(abs(m.body("FR_calf").pos[2]))
    # kp / kd applied to every servo
    np.testing.assert_allclose(m.actuator_gainprm[robot.actuator, 0], robot.kp)
    np.testing.assert_allclose(m.actuator_biasprm[robot.actuator, 2], -robot.kd)


def test_model_is_mirror_symmetric(robot):
    """Left bodies are the mirror images of right ones: the mirror loss relies on it."""
    m = robot.model
    M = np.diag([1.0, -1.0, 1.0])
    for leg, other in (("FR", "FL"), ("RR", "RL")):
        for part in ("hip", "thigh", "calf"):
            a, b = m.body(f"{leg}_{part}"), m.body(f"{other}_{part}")
            assert a.mass == pytest.approx(b.mass)
            np.testing.assert_allclose(a.pos, M @ b.pos, atol=1e-12)
            np.testing.assert_allclose(a.ipos, M @ b.ipos, atol=1e-12)
            Ia = _inertia(a)
            Ib = _inertia(b)
            np.testing.assert_allclose(Ia, M @ Ib @ M, atol=1e-9)
    assert m.body("trunk").ipos[1] == 0.0


def _inertia(body):
    w, x, y, z = body.iquat
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return R @ np.diag(body.inertia) @ R.T


def test_mirror_index_maps_are_involutions(robot):
    lm, jm = robot.leg_mirror, robot.joint_mirror
    np.testing.assert_array_equal(lm[lm], np.arange(4))
    np.testing.assert_array_equal(jm[jm], np.arange(12))
    q = np.random.default_rng(0).standard_normal((5, 12))
    np.testing.assert_allclose(robot.mirror_joints(robot.mirror_joints(q)), q)
    # FR hip <-> FL hip with a sign flip: the nominal pose is symmetric
    np.testing.assert_allclose(robot.mirror_joints(robot.nominal), robot.nominal)
    assert [JOINT_NAMES[i] for i in jm[:3]] == ["FL_hip", "FL_thigh", "FL_calf"]


def test_robot_stands_five_seconds_on_its_nominal_pose(robot):
    ph = BatchedPhysics(robot, 1, nthread=1)
    st = RobotState(ph)
    ph.set_state([0], robot.home_qpos[None], np.zeros((1, robot.model.nv)))
    heights = []
    for _ in range(500):
        ph.step(robot.nominal[None])
        heights.append(st.base_pos[0, 2])
        assert not st.body_contact[0]
    heights = np.array(heights)
    assert STAND_BAND[0] < heights[100:].min() and heights[100:].max() < STAND_BAND[1]
    assert np.all(st.foot_contact[0] == 1.0)
    assert np.abs(st.rpy[0, :2]).max() < 0.05
    ph.close()


@pytest.mark.slow
def test_tg_alone_walks_forward_ten_seconds_without_falling(robot):
    res = run_tg_alone(EnvConfig(), 0.22, 0.35, seconds=10.0, robot=robot)
    assert not res["fell"][0]
    assert res["v_measured"][0] > 0.7 * res["v_ref"][0] > 0.3
    assert res["v_displacement"][0] > 0.5 * res["v_ref"][0]
    assert res["yaw_drift"][0] < 0.2
    assert res["v_ref"][0] == pytest.approx(reference_speed(0.22, 0.35, 0.5, 0.213, 0.9))


def test_another_mjcf_loads_by_path_with_a_joint_map(tmp_path):
    """A quadruped whose joints are named differently loads through a joint-name map."""
    text = open(default_xml()).read()
    names = {n: f"j{i}" for i, n in enumerate(JOINT_NAMES)}
    for canon, new in names.items():
        text = text.replace(f'"{canon}_joint"', f'"{new}"')
    p = tmp_path / "renamed.xml"
    p.write_text(text)
    with pytest.raises(RobotError):
        load_robot(p)  # default map does not fit
    r = load_robot(p, names)
    ours = load_robot()
    np.testing.assert_array_equal(r.qpos_adr, ours.qpos_adr)
    assert r.model.nsensordata == ours.model.nsensordata


def test_missing_robot_file_is_a_clear_error(tmp_path):
    with pytest.raises(RobotError, match="does not exist"):
        load_robot(tmp_path / "nope.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(RobotError, match="cannot parse"):
        load_robot(bad)


def test_cli_tg_json_has_the_speed_keys(cli):
    out = cli("tg", "--amplitude", "0.25", "--period", "0.35", "--seconds", "4", "--json")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert {"v_ref", "v_measured", "fell"} <= set(res)
    assert res["v_measured"] > 0


@pytest.mark.parametrize("args", [
    ("--amplitude", "0.2", "--period", "0.3", "--env.tg.beta", "1.5"),
    ("--amplitude", "0.2", "--period", "0"),
    ("--amplitude", "0.2", "--period", "-0.3"),
    ("--amplitude", "-0.2", "--period", "0.3"),
    ("--amplitude", "0.2", "--period", "0.3", "--beta", "1.5"),
    ("--amplitude", "0.2", "--period", "0.3", "--beta", "0"),
    ("--amplitude", "0.2", "--period", "0.3", "--gait", "gallop"),
    ("--amplitude", "0.2", "--period", "0.3", "--robot", "/nonexistent.xml"),
    ("--amplitude", "zero", "--period", "0.3"),
    ("--amplitude", "1e9", "--period", "0.3"),
    ("--amplitude", "0.2", "--period", "1e-9"),
    ("--amplitude", "0.2", "--period", "0.3", "--knee-amplitude", "nan"),
    ("--amplitude", "0.2", "--period", "0.3", "--seconds", "nan"),
    ("--amplitude", "0.2", "--period", "0.3", "--seconds", "inf"),
    ("--amplitude", "0.2", "--period", "0.3", "--env.tg.betta", "0.5"),
])
def test_cli_tg_bad_input_is_one_line_exit_2(args, cli):
    out = cli("tg", *args)
    assert out.returncode == 2
    assert "unknown key 'env'" not in out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert out.stdout == ""


def test_base_velocity_is_the_velocimeter_at_the_end_of_the_step(robot):
    """RobotState.base_linvel = R^T v_world equals MuJoCo's velocimeter recomputed on the state."""
    ph = BatchedPhysics(robot, 3, nthread=1)
    st = RobotState(ph)
    ph.set_state(np.arange(3), np.tile(robot.home_qpos, (3, 1)), np.zeros((3, robot.model.nv)))
    rng = np.random.default_rng(1)
    for _ in range(120):
        ph.step(robot.nominal + 0.3 * rng.uniform(-1, 1, (3, 12)))
    d = mujoco.MjData(robot.model)
    for k in range(3):
        d.qpos[:], d.qvel[:] = ph.qpos[k], ph.qvel[k]
        mujoco.mj_forward(robot.model, d)
        np.testing.assert_allclose(st.base_linvel[k], d.sensordata[robot.sensor["base_linvel"]], atol=1e-12)
    ph.close()
