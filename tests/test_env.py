"""The locomotion environment: rewards, mirror maps, Gymnasium interfaces, determinism, faults,
clipping, validation, episodes. Small batches, one or two threads, a few seconds each."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest

import hopftrack.env  # registers hopftrack/Go1Speed-v0
from hopftrack.env import rewards as R
from hopftrack.env.config import EnvConfig
from hopftrack.env.gym_env import Go1SpeedEnv, Go1SpeedVectorEnv
from hopftrack.env.locomotion import LocomotionEnv
from hopftrack.env.mirror import mirror_state
from hopftrack.env.observation import ACTION, ACTION_DIM, OBS_DIM, obs_slices
from hopftrack.errors import UsageError

S = obs_slices()


#: short names for the fields these tests set
PATHS = {"nthread": "physics.nthread", "episode_length": "episode.length",
         "init_joint_noise": "episode.init_joint_noise", "speed_range": "command.speed_range"}


def env_config(**kw) -> EnvConfig:
    kw.setdefault("num_envs", 2)
    kw.setdefault("nthread", 1)
    if "reward_mode" in kw:
        kw["reward.shaping"] = kw.pop("reward_mode") == "shaping"
    return EnvConfig().replace(**{PATHS.get(k, k): v for k, v in kw.items()})


def make_env(robot, seed=0, **kw):
    return LocomotionEnv(env_config(**kw), robot=robot, seed=seed)


def smooth_action(k: int, n: int = 1) -> np.ndarray:
    """A smooth, deterministic action sequence (row k), the same for every env."""
    t = k * 0.01
    a = np.zeros(ACTION_DIM)
    a[:12] = 0.3 * np.sin(2 * np.pi * (0.7 * t + np.arange(12) / 12))
    a[12] = 0.5 * np.sin(t)
    a[13] = 0.3 * np.cos(0.5 * t)
    return np.tile(a, (n, 1))


# ------------------------------------------------------------------------------- rewards
def test_paper_weights():
    w = R.RewardWeights()
    assert (w.vel, w.ori, w.motion, w.smooth, w.balance, w.torque) == (1.0, 0.5, 0.2, -0.001, -0.2, -0.00002)
    assert [t.name for t in R.REWARD_TERMS] == list(R.RewardWeights.model_fields)


def test_speed_scale_and_its_floor():
    assert R.SPEED_FLOOR == 0.1
    np.testing.assert_allclose(R.speed_scale(np.array([0.5, -0.4, 1.0])), [1.0, 1.25, 0.5])
    # |v_R| -> 0: C = 1 / (2 * 0.1) = 5, finite, the same for any |v_R| below the floor
    np.testing.assert_allclose(R.speed_scale(np.array([0.0, 0.05, -0.05, 0.1])), [5.0, 5.0, 5.0, 5.0])
    assert R.speed_scale(0.0, floor=0.25) == pytest.approx(2.0)


def test_velocity_reward_shaping_and_original():
    # v_R = 0.5 -> C = 1; |v_R - v_T| = 0.2; |v_ref - v_R| = 0.1
    assert R.velocity_reward(0.5, 0.7, 0.6, shaping=True) == pytest.approx(0.9 * np.exp(-0.2))
    assert R.velocity_reward(0.5, 0.7, 0.6, shaping=False) == pytest.approx(np.exp(-0.2))
    # original ignores v_ref entirely
    assert R.velocity_reward(0.5, 0.7, None, shaping=False) == pytest.approx(np.exp(-0.2))
    # standing still: C = 5 (floor), tracking exp(-5 * 0.7), shaping factor 1 - 0.6
    assert R.velocity_reward(0.0, 0.7, 0.6, shaping=True) == pytest.approx(0.4 * np.exp(-3.5))
    assert np.isfinite(R.velocity_reward(np.array([0.0, -0.0, 1e-300]), 0.7, 0.6)).all()
    # perfect tracking at v_ref: 1
    assert R.velocity_reward(0.8, 0.8, 0.8) == pytest.approx(1.0)
    # the shaping factor goes negative when v_ref is far from v_R (paper's formula, unclipped)
    assert R.velocity_reward(0.5, 0.5, 2.0) == pytest.approx(-0.5)
    # vectorised
    out = R.velocity_reward(np.array([0.5, 1.0]), np.array([0.7, 1.0]), np.array([0.6, 0.5]))
    np.testing.assert_allclose(out, [0.9 * np.exp(-0.2), 0.5])


def test_velocity_kernel_options_by_hand():
    # c_from="target": C = 1 / (2 |v_T|); c_gain multiplies C
    v_r, v_t, v_ref = 1.4, 0.4, 1.3
    assert R.velocity_reward(v_r, v_t, v_ref, True, c_from="target") == pytest.approx(
        (1 - 0.1) * np.exp(-1.0 / 0.8))
    assert R.velocity_reward(v_r, v_t, v_ref, False, c_from="target", c_gain=4.0) == pytest.approx(np.exp(-5.0))
    # the paper's C = 1/(2|v_R|) rewards running fast more than c_from="target" does
    assert R.velocity_reward(v_r, v_t, shaping=False) > R.velocity_reward(v_r, v_t, shaping=False, c_from="target")
    # heading hold: the command turns back toward the initial heading, clipped to +-1 rad/s
    np.testing.assert_allclose(R.heading_yaw_rate_command(np.array([0.2, -0.1, 3.0]), 2.0), [-0.4, 0.2, -1.0])
    assert R.heading_yaw_rate_command(0.3, 0.0) == 0.0


def test_other_terms_by_hand():
    assert R.orientation_reward(0.1) == pytest.approx(np.exp(-2.4))
    assert R.orientation_reward(-0.1) == pytest.approx(np.exp(-2.4))
    assert R.orientation_reward(0.1, 0.05) == pytest.approx(np.exp(-1.2))
    assert R.motion_reward(np.array([1, 0, 1, 0.0]), np.array([1, 1, 0, 0.0])) == pytest.approx(np.exp(-2))
    assert R.motion_reward(np.array([[1, 0, 0, 1.0]]), np.array([[1, 0, 0, 1.0]]))[0] == pytest.approx(1.0)
    a, a1, a2 = np.array([1.0, 0.5]), np.array([0.5, 0.0]), np.array([0.0, 0.0])
    assert R.smoothness_penalty(a, a1, a2) == pytest.approx(0.0 + 0.5)  # |0 - 1 + 1| + |0 - 0 + 0.5|
    assert R.smoothness_penalty(np.full(14, 0.3), np.full(14, 0.3), np.full(14, 0.3)) == pytest.approx(0.0)
    assert R.balance_penalty(-0.3, 0.2) == pytest.approx(0.5)
    assert R.torque_penalty(np.array([1.0, -2.0, 3.0])) == pytest.approx(6.0)
    assert R.tilt_penalty(np.array([0.1, -0.1])) == pytest.approx([0.1, 0.1])  # a lean either way
    assert R.tilt_penalty(np.array([0.03, -0.3]), 0.05) == pytest.approx([0.03, 0.05])  # a push's tilt capped
    assert R.heading_penalty(np.array([0.02, -0.05])) == pytest.approx([0.02, 0.05])  # off the heading either way


def test_total_reward_paper_weights():
    terms = {"vel": 0.8, "ori": 0.6, "motion": 0.4, "smooth": 2.0, "balance": 0.5, "torque": 100.0, "roll": 0.3, "pitch": 0.2,
             "yaw": 0.1, "lateral": 0.9, "collision": 2.0}
    # 0.8 + 0.5*0.6 + 0.2*0.4 - 0.001*2 - 0.2*0.5 - 0.00002*100
    assert R.total_reward(terms) == pytest.approx(0.8 + 0.3 + 0.08 - 0.002 - 0.1 - 0.002)
    w = R.RewardWeights(vel=2.0, ori=0.0, motion=0.0, smooth=0.0, balance=0.0, torque=0.0)
    assert R.total_reward(terms, w) == pytest.approx(1.6)
    w = R.RewardWeights(vel=0.0, ori=0.0, motion=0.0, smooth=-1.0, balance=0.0, torque=0.0)
    assert R.total_reward(terms, w) == pytest.approx(-2.0)
    assert R.RewardWeights().roll == R.RewardWeights().pitch == 0.0  # the paper's reward has no angle terms
    assert R.total_reward(terms | {"roll": 0.7}) == pytest.approx(R.total_reward(terms | {"roll": 0.0}))
    w = R.RewardWeights(roll=-2.0, pitch=-1.0)
    assert R.total_reward(terms) - R.total_reward(terms, w) == pytest.approx(2.0 * 0.3 + 1.0 * 0.2)
    assert R.RewardWeights().yaw == 0.0  # nor a heading term
    assert R.total_reward(terms) - R.total_reward(terms, R.RewardWeights(yaw=-10.0)) == pytest.approx(10.0 * 0.1)
    assert R.RewardWeights().lateral == 0.0  # nor lateral tracking (steering's)
    assert R.total_reward(terms, R.RewardWeights(lateral=0.5)) - R.total_reward(terms) == pytest.approx(0.45)
    assert R.RewardWeights().collision == 0.0  # nor a collision term (uneven ground's)
    assert R.total_reward(terms) - R.total_reward(terms, R.RewardWeights(collision=-0.5)) == pytest.approx(1.0)


def test_env_reward_is_the_weighted_sum_of_its_terms(robot):
    for mode in ("shaping", "original"):
        env = make_env(robot, reward_mode=mode)
        for k in range(5):
            _, reward, _, _, info = env.step(smooth_action(k, 2))
        t = info["reward_terms"]
        assert set(t) == {"vel", "ori", "motion", "smooth", "balance", "torque", "roll", "pitch", "yaw", "lateral",
                          "collision"}
        np.testing.assert_allclose(reward, R.total_reward(t), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(t["roll"], np.abs(info["roll"]))
        np.testing.assert_array_equal(t["pitch"], np.abs(info["pitch"]))
        np.testing.assert_array_equal(t["yaw"], np.abs(info["yaw"]))  # info's yaw is yaw - yaw0, wrapped
        c = env.cfg.reward
        expected_vel = R.velocity_reward(info["v_robot"], info["v_target"], info["v_ref"], mode == "shaping",
                                         c_from=c.c_from, c_gain=c.c_gain)
        np.testing.assert_allclose(t["vel"], expected_vel, rtol=0, atol=1e-12)
        env.close()


# ------------------------------------------------------------------------------- mirror maps
def test_mirror_maps_are_involutions(robot):
    env = make_env(robot, num_envs=1)
    m = env.mirror
    x = np.random.default_rng(0).normal(size=(7, OBS_DIM))
    a = np.random.default_rng(1).normal(size=(7, ACTION_DIM))
    np.testing.assert_array_equal(m.mirror_observation(m.mirror_observation(x)), x)
    np.testing.assert_array_equal(m.mirror_action(m.mirror_action(a)), a)
    assert not np.allclose(m.mirror_observation(x), x) and not np.allclose(m.mirror_action(a), a)
    # mirror_state too
    p, st = env.physics, env.state
    q, v = mirror_state(robot, *mirror_state(robot, p.qpos[0], p.qvel[0], st.free_q, st.free_v),
                        st.free_q, st.free_v)
    np.testing.assert_array_equal(q, p.qpos[0])
    np.testing.assert_array_equal(v, p.qvel[0])
    env.close()


def test_mirror_maps_on_torch_tensors(robot):
    torch = pytest.importorskip("torch")
    env = make_env(robot, num_envs=1)
    m = env.mirror
    x = np.random.default_rng(0).normal(size=(3, OBS_DIM))
    a = np.random.default_rng(1).normal(size=(3, ACTION_DIM))
    np.testing.assert_allclose(m.mirror_observation(torch.as_tensor(x)).numpy(), m.mirror_observation(x))
    np.testing.assert_allclose(m.mirror_action(torch.as_tensor(a)).numpy(), m.mirror_action(a))
    env.close()


def _mirror_env_into_row1(env):
    """Makes env row 1 the left/right mirror image of row 0: MuJoCo state, TG, yaw0, actions."""
    r, p, st = env.robot, env.physics, env.state
    qm, vm = mirror_state(r, p.qpos[0], p.qvel[0], st.free_q, st.free_v)
    # both rows through set_state, so both start from the same (zero) solver warm start
    p.set_state(np.array([0, 1]), np.stack([p.qpos[0].copy(), qm]), np.stack([p.qvel[0].copy(), vm]))
    lm = r.leg_mirror
    env.tg.x[1], env.tg.z[1] = env.tg.x[0][lm], env.tg.z[0][lm]
    env.tg.amplitude[1] = env.tg.amplitude[0]
    env.yaw0[1] = -env.yaw0[0]
    for name in ("actions", "prev_actions", "prev_prev_actions"):
        arr = getattr(env, name)
        arr[1] = env.mirror.mirror_action(arr[0])
    for name in ("amplitude", "period", "target_speed", "episode_length"):
        arr = getattr(env, name)
        arr[1] = arr[0]


def test_mirror_of_simulated_state_gives_mirror_of_observation_and_trajectory(robot):
    env = make_env(robot, seed=3, init_joint_noise=0.0)
    env.set_target_speed(0.6)
    for k in range(60):  # a walking, rolling, yawing state
        env.step(smooth_action(k, 2))
    obs0 = env.observation()[0]
    assert abs(obs0[S["rpy"]][0]) > 1e-3 and abs(obs0[S["base_linvel"]][1]) > 1e-4  # not trivially symmetric
    _mirror_env_into_row1(env)
    obs = env.observation()
    # Row 0 is unchanged by the rewrite except base_linvel: it is a velocimeter, and after
    # mj_step sensors hold the values of the *start* of the last substep (one 5 ms substep old);
    # set_state's mj_forward recomputes them at the current state.
    keep = np.ones(OBS_DIM, bool)
    keep[S["base_linvel"]] = False
    np.testing.assert_allclose(obs[0, keep], obs0[keep], rtol=0, atol=1e-12)
    assert np.abs(obs[0, S["base_linvel"]] - obs0[S["base_linvel"]]).max() < 0.1
    np.testing.assert_allclose(env.mirror.mirror_observation(obs[0]), obs[1], rtol=0, atol=1e-6)

    m, st = env.mirror, env.state
    worst = 0.0
    for k in range(60, 160):  # 1 s: the mirrored action sequence on the mirrored state
        a = smooth_action(k)[0]
        obs, reward, term, trunc, info = env.step(np.stack([a, m.mirror_action(a)]))
        assert not (term.any() or trunc.any())
        np.testing.assert_allclose(reward[1], reward[0], rtol=0, atol=1e-6)
        base, rpy, q = st.base_pos, st.rpy, st.joint_pos
        errs = [
            abs(base[1, 1] + base[0, 1]),  # y
            abs(rpy[1, 0] + rpy[0, 0]),  # roll
            abs(rpy[1, 2] + rpy[0, 2]),  # yaw
            np.abs(q[1] - robot.mirror_joints(q[0])).max(),
            np.abs(obs[1] - m.mirror_observation(obs[0])).max(),
        ]
        worst = max(worst, *errs)
    # the model is symmetric by construction and MuJoCo is deterministic: measured ~1e-14
    assert worst < 1e-6, worst
    assert abs(st.base_pos[0, 1]) > 1e-4  # the trajectory did go sideways (the test has teeth: errors ~1e-14)
    env.close()


# ------------------------------------------------------------------------------- gymnasium
@pytest.mark.slow
def test_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("hopftrack/Go1Speed-v0")
    with warnings.catch_warnings():
        # our observation bounds are (-inf, inf) on purpose; every other warning is an error
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value")
        check_env(env.unwrapped)
    env.close()


def test_gym_env_reset_options_step_and_final_obs():
    env = gymnasium.make("hopftrack/Go1Speed-v0", episode_length=5)
    assert env.observation_space.shape == (58,) and env.action_space.shape == (14,)
    obs, info = env.reset(seed=4, options={"target_speed": 0.5})
    assert obs.dtype == np.float64 and obs[S["target_speed"]][0] == 0.5 and info["v_target"] == 0.5
    a = np.full(14, 0.25, dtype=np.float32)
    for k in range(5):
        obs, reward, term, trunc, info = env.step(a)
        assert isinstance(reward, float) and set(info["reward_terms"]) == {
            "vel", "ori", "motion", "smooth", "balance", "torque", "roll", "pitch", "yaw", "lateral",
                          "collision"}
    assert trunc and not term and info["time_outs"]
    # the episode's last observation, not the next episode's first (whose previous action is 0)
    np.testing.assert_allclose(obs[S["prev_action"]], 0.25)
    assert obs[S["target_speed"]][0] == 0.5
    # without the option, v_T is drawn again
    speeds = {float(env.reset()[0][S["target_speed"]][0]) for _ in range(3)}
    lo, hi = env.unwrapped.config.command.speed_range
    assert len(speeds) == 3 and all(lo <= v <= hi for v in speeds)
    with pytest.raises(UsageError, match="outside the supported range"):
        env.reset(options={"target_speed": 3.0})
    with pytest.raises(UsageError, match="unknown reset option"):
        env.reset(options={"speed": 0.5})
    env.close()
    with pytest.raises(UsageError, match="unknown environment option"):
        Go1SpeedEnv(reward="shaping")


def test_gym_env_matches_locomotion_env(robot):
    g = Go1SpeedEnv()
    obs, _ = g.reset(seed=11)
    ref = LocomotionEnv(env_config(num_envs=1), robot=robot, seed=11)
    np.testing.assert_array_equal(obs, ref.observation()[0])
    for k in range(10):
        obs, reward, *_ = g.step(smooth_action(k)[0])
        o, r, *_ = ref.step(smooth_action(k))
        np.testing.assert_array_equal(obs, o[0])
        assert reward == r[0]
    g.close()
    ref.close()


def test_vector_env_same_step_autoreset(robot):
    vec = gymnasium.make_vec("hopftrack/Go1Speed-v0", num_envs=3, nthread=1, episode_length=5)
    assert isinstance(vec.unwrapped, Go1SpeedVectorEnv)
    assert vec.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    assert vec.single_observation_space.shape == (58,) and vec.observation_space.shape == (3, 58)
    assert vec.single_action_space.shape == (14,) and vec.action_space.shape == (3, 14)
    obs, info = vec.reset(seed=7, options={"target_speed": [0.3, 0.6, 0.9]})
    np.testing.assert_array_equal(obs[:, S["target_speed"].start], [0.3, 0.6, 0.9])
    a = np.full((3, 14), -0.5, dtype=np.float32)
    for k in range(4):
        obs, rew, term, trunc, infos = vec.step(a)
        assert "final_obs" not in infos and rew.shape == (3,)
    obs, rew, term, trunc, infos = vec.step(a)
    assert trunc.all() and not term.any()
    assert infos["_final_obs"].all() and infos["reward_terms"]["vel"].shape == (3,)
    for i in range(3):
        final = infos["final_obs"][i]
        np.testing.assert_allclose(final[S["prev_action"]], -0.5)  # last obs of the old episode
        np.testing.assert_array_equal(obs[i, S["prev_action"]], 0.0)  # first obs of the new one
        assert obs[i, S["target_speed"].start] == final[S["target_speed"].start]  # fixed v_T kept
    # seeding: the same numbers as LocomotionEnv(seed=7)
    ref = LocomotionEnv(env_config(num_envs=3, episode_length=5), robot=robot, seed=7)
    obs, _ = vec.reset(seed=7)
    np.testing.assert_array_equal(obs, ref.observation())
    vec.close()
    ref.close()


# ------------------------------------------------------------------------------- determinism
def _rollout(robot, nthread, steps=30, seed=5, n=4):
    env = make_env(robot, seed=seed, num_envs=n, nthread=nthread)
    rng = np.random.default_rng(123)
    out = [env.observation()]
    for _ in range(steps):
        out.append(env.step(rng.uniform(-1, 1, (n, ACTION_DIM)))[0])
    env.close()
    return np.stack(out)


def test_determinism_same_seed_and_threads(robot):
    a = _rollout(robot, 1)
    np.testing.assert_array_equal(a, _rollout(robot, 1))
    np.testing.assert_array_equal(a, _rollout(robot, 2))
    assert not np.array_equal(a, _rollout(robot, 1, seed=6))


# ------------------------------------------------------------------------------- faults
@pytest.mark.parametrize("where,value", [("qvel", np.nan), ("qpos", np.inf), ("qvel", 1e4)])
def test_broken_env_resets_alone(robot, where, value, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    n, env_a, env_b = 3, make_env(robot, num_envs=3), make_env(robot, num_envs=3)
    for k in range(5):
        env_a.step(smooth_action(k, n))
        env_b.step(smooth_action(k, n))
    getattr(env_b.physics, where)[1, 7] = value  # env_b.physics.state row 1
    oa, ra, ta, _, ia = env_a.step(smooth_action(5, n))
    ob, rb, tb, _, ib = env_b.step(smooth_action(5, n))
    assert ib["nan_resets"] == 1 and env_b.nan_resets == 1 and ia["nan_resets"] == 0
    assert tb.tolist() == [False, True, False] and not ib["fell"][1]
    assert rb[1] == 0.0 and np.isfinite(ob).all() and env_b.episode_length[1] == 0
    np.testing.assert_array_equal(ob[[0, 2]], oa[[0, 2]])
    np.testing.assert_array_equal(rb[[0, 2]], ra[[0, 2]])
    for k in range(6, 12):  # the others carry on exactly as without the fault
        oa = env_a.step(smooth_action(k, n))[0]
        ob = env_b.step(smooth_action(k, n))[0]
        np.testing.assert_array_equal(ob[[0, 2]], oa[[0, 2]])
    env_a.close()
    env_b.close()


# ------------------------------------------------------------------------------- inputs
def test_actions_outside_range_are_clipped(robot):
    env_a, env_b = make_env(robot), make_env(robot)
    rng = np.random.default_rng(2)
    for _ in range(10):
        a = rng.uniform(-3, 3, (2, ACTION_DIM))
        oa = env_a.step(a)[0]
        ob = env_b.step(np.clip(a, -1, 1))[0]
        np.testing.assert_array_equal(oa, ob)
    assert np.abs(oa[:, S["prev_action"]]).max() <= 1.0
    env_a.close()
    env_b.close()


def test_target_speed_range_and_config_validation(robot):
    env = make_env(robot)
    env.set_target_speed(0.7)
    np.testing.assert_array_equal(env.target_speed, 0.7)
    for bad in (1.6, -0.1, -0.5, np.nan):
        with pytest.raises(UsageError, match=r"outside the supported range 0-1\.5 m/s"):
            env.set_target_speed(bad)
    env.set_target_speed(0.0)  # standing still is a target
    paper = make_env(robot, speed_range=(0.2, 1.2))
    with pytest.raises(UsageError, match=r"outside the supported range 0\.2-1\.2 m/s"):
        paper.set_target_speed(0.1)
    paper.close()
    env.close()
    with pytest.raises(UsageError, match="unknown key 'reward_mode'"):
        EnvConfig.build({"reward_mode": "fancy"})
    with pytest.raises(UsageError, match="num_envs = 0"):
        EnvConfig.build({"num_envs": 0})
    with pytest.raises(UsageError, match="command.speed_range"):
        EnvConfig.build({"command": {"speed_range": [1.0, 0.5]}})
    with pytest.raises(UsageError):
        gymnasium.make("hopftrack/Go1Speed-v0", reward_mode="fancy")


# ------------------------------------------------------------------------------- episodes
def test_time_out_truncates_without_terminating(robot):
    env = make_env(robot, episode_length=20)
    for k in range(19):
        _, _, term, trunc, info = env.step(np.zeros((2, ACTION_DIM)))
        assert not term.any() and not trunc.any() and "final_obs" not in info
    obs, _, term, trunc, info = env.step(np.zeros((2, ACTION_DIM)))
    assert trunc.all() and info["time_outs"].all() and not term.any() and not info["fell"].any()
    assert info["final_obs"].shape == (2, OBS_DIM) and info["final_envs"].tolist() == [0, 1]
    np.testing.assert_array_equal(env.episode_length, 0)
    env.close()


def test_forced_fall_terminates_and_is_not_a_time_out(robot):
    env = make_env(robot)
    env.step(np.zeros((2, ACTION_DIM)))
    p, st = env.physics, env.state
    q, v = p.qpos.copy(), p.qvel.copy()
    roll = np.pi / 2  # on its side
    q[1, st.free_q + 3 : st.free_q + 7] = [np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0]
    p.set_state(np.array([1]), q[1:2], v[1:2])
    _, _, term, trunc, info = env.step(np.zeros((2, ACTION_DIM)))
    assert term.tolist() == [False, True] and info["fell"].tolist() == [False, True]
    assert not trunc.any() and not info["time_outs"].any() and info["nan_resets"] == 0
    assert abs(info["final_obs"][0, S["rpy"].start] - roll) < 0.3 and info["final_envs"].tolist() == [1]
    # too low also counts
    q = p.qpos.copy()
    q[0, st.free_q + 2] = 0.08
    p.set_state(np.array([0]), q[0:1], np.zeros((1, robot.model.nv)))
    _, _, term, trunc, info = env.step(np.zeros((2, ACTION_DIM)))
    assert term[0] and info["fell"][0] and not trunc[0]
    env.close()


# ------------------------------------------------------------------------------- metrics
def test_metrics_on_synthetic_series_by_hand():
    from hopftrack.env.metrics import run_metrics, tracking_error

    v = np.array([0.4, 0.6, 0.5, 0.3])
    np.testing.assert_allclose(tracking_error(v, 0.5), [0.1, 0.1, 0.0, 0.2])
    m = run_metrics(v, 0.5, yaw=[0.0, -0.2, 0.1, 0.1], roll=[0.01, -0.03, 0.0, 0.02], pitch=[0.0, 0.0, -0.05, 0.04])
    assert m["tracking_error"] == pytest.approx(0.1)  # (0.1 + 0.1 + 0 + 0.2) / 4
    assert m["mean_speed"] == pytest.approx(0.45) and m["mean_speed_error"] == pytest.approx(0.05)
    assert m["yaw_deviation"] == pytest.approx(0.1)  # (0 + 0.2 + 0.1 + 0.1) / 4
    assert m["max_yaw_deviation"] == pytest.approx(0.2)
    assert m["max_roll"] == pytest.approx(0.03) and m["max_pitch"] == pytest.approx(0.05)
    assert m["max_roll_after_start"] == m["max_roll"] and m["max_pitch_after_start"] == m["max_pitch"]
    m = run_metrics(v, 0.5, yaw=[0.0] * 4, roll=[0.01, -0.03, 0.0, 0.02], pitch=[0.0, 0.0, -0.05, 0.04], start_steps=2)
    assert m["max_roll_after_start"] == pytest.approx(0.02) and m["max_pitch_after_start"] == pytest.approx(0.05)
    assert m["max_roll"] == pytest.approx(0.03)  # the whole run still counts in max_roll
    m = run_metrics(v, 0.5, [0.0] * 4, [0.01, -0.03, 0.0, 0.02], [0.0] * 4, start_steps=9)  # shorter run: all
    assert m["max_roll_after_start"] == pytest.approx(0.03)
    # a run that oscillates around the target: zero mean-speed error, non-zero tracking error
    m = run_metrics([0.4, 0.6], 0.5, [0, 0], [0, 0], [0, 0])
    assert m["mean_speed_error"] == pytest.approx(0.0, abs=1e-12) and m["tracking_error"] == pytest.approx(0.1)


def test_env_info_tracking_error_is_the_metric(robot):
    from hopftrack.env.metrics import tracking_error

    env = make_env(robot)
    _, _, _, _, info = env.step(smooth_action(0, 2))
    np.testing.assert_array_equal(info["tracking_error"], tracking_error(info["v_robot"], info["v_target"]))
    env.close()


def test_action_layout_and_joint_targets(robot):
    from hopftrack.control import joint_targets
    from hopftrack.env.observation import ACTION, ACTION_LAYOUT

    assert sum(n for _, n, *_ in ACTION_LAYOUT) == ACTION_DIM == 14
    assert (ACTION["residual"], ACTION["tg_amplitude"], ACTION["tg_period"]) == (slice(0, 12), slice(12, 13), slice(13, 14))
    lo, hi = robot.nominal_joint_range()
    q = joint_targets(robot.nominal, np.zeros((1, 12)), np.ones((1, 12)), 0.1, lo, hi)
    np.testing.assert_allclose(q[0], np.clip(robot.nominal + 0.1, lo, hi))
    q = joint_targets(robot.nominal, np.full((1, 12), 50.0), np.zeros((1, 12)), 0.1, lo, hi)
    np.testing.assert_array_equal(q[0], hi)  # clipped to the joint range


def test_abduction_residual_scale_acts_on_the_ab_ad_joints_only_and_keeps_the_mirror(robot):
    """``env.action.abduction_residual_scale``: the hip ab/ad joints get their own rad per unit
    of residual (null: residual_scale, the old targets exactly); the env applies it; and the
    targets stay mirror-equivariant (the mirrored action gives the mirrored joint offsets)."""
    from hopftrack.env.config import ActionConfig
    from hopftrack.control import joint_targets
    from hopftrack.robot.model import JOINT_NAMES

    np.testing.assert_array_equal(ActionConfig().joint_residual_scales(), np.full(12, 0.1))
    scales = ActionConfig(residual_scale=0.1, abduction_residual_scale=0.4).joint_residual_scales()
    for name, s in zip(JOINT_NAMES, scales):
        assert s == (0.4 if name.endswith("_hip") else 0.1), (name, s)
    big = (-10.0, 10.0)
    a = np.random.default_rng(0).uniform(-1, 1, (5, 12))
    off = joint_targets(robot.nominal, np.zeros((5, 12)), a, scales, *big) - robot.nominal
    np.testing.assert_allclose(off, a * scales)
    mirrored = joint_targets(robot.nominal, np.zeros((5, 12)), a[:, robot.joint_mirror] * robot.joint_mirror_sign,
                             scales, *big) - robot.nominal
    np.testing.assert_allclose(mirrored, off[:, robot.joint_mirror] * robot.joint_mirror_sign, atol=1e-12)

    env = make_env(robot, num_envs=1, **{"action.abduction_residual_scale": 0.4})
    env.reset_all()
    act = np.zeros((1, ACTION_DIM))
    act[0, :12] = 0.5
    q_ab = env.apply_action(act)[0]
    env.close()
    env = make_env(robot, num_envs=1)
    env.reset_all()
    q_base = env.apply_action(act)[0]
    env.close()
    lo, hi = robot.nominal_joint_range()
    hips = np.array([n.endswith("_hip") for n in JOINT_NAMES])
    np.testing.assert_array_equal(q_ab[~hips], q_base[~hips])  # thigh and calf: unchanged
    np.testing.assert_allclose(q_ab[hips], np.clip(robot.nominal + 0.2, lo, hi)[hips])  # 0.5 x 0.4 rad
    assert np.all(q_ab[hips] > q_base[hips])


def test_foot_placement_steps_out_by_gain_times_measured_lateral_speed(robot):
    """``env.action.foot_placement_gain``: every hip ab/ad target gets gain * v_y of the last
    observation the actor got (thigh and calf untouched); 0 (the default) changes nothing; the
    capture-point gain 1/sqrt(g h) at the Go1's standing height is 0.58 rad per m/s."""
    from hopftrack.control.terms import lateral_foot_placement
    from hopftrack.env.observation import obs_slices
    from hopftrack.robot.model import ABAD_JOINTS

    assert abs(1.0 / np.sqrt(9.81 * robot.standing_height) - 0.58) < 0.02
    from hopftrack.control.terms import foot_placement_offsets

    z, held = np.array([[0.1, -0.1, 0.2, -0.3]]), np.array([[0.05, 0.0, -0.02, 0.0]])
    off, _ = foot_placement_offsets(np.array([[0.3]]), z, "all", held)
    np.testing.assert_array_equal(off, [[0.3, 0.3, 0.3, 0.3]])
    off, _ = foot_placement_offsets(np.array([[0.3]]), z, "swing", held)
    np.testing.assert_array_equal(off, [[0.0, 0.3, 0.0, 0.3]])  # stance legs (z > 0) untouched
    off, kept = foot_placement_offsets(np.array([[0.3]]), z, "swing_hold", held)
    np.testing.assert_array_equal(off, [[0.05, 0.3, -0.02, 0.3]])  # stance legs keep their touchdown value
    np.testing.assert_array_equal(kept, off)
    np.testing.assert_array_equal(lateral_foot_placement(np.array([-0.5, 0.0, 1.0]), 0.58), [-0.29, 0.0, 0.58])

    def targets(gain, v_y):
        env = make_env(robot, num_envs=1, **{"action.foot_placement_gain": gain})
        env.reset_all()
        qvel = np.zeros((1, robot.model.nv))
        qvel[0, 1] = v_y  # the trunk moving sideways (world y = trunk y at heading 0)
        env.physics.set_state([0], env.physics.qpos[:1].copy(), qvel)
        obs = env.observe(np.ones(1, bool))[1]  # the episode's first measurement
        measured = obs[0, obs_slices(env.obs_layout)["base_linvel"].start + 1]
        q = env.apply_action(np.zeros((1, ACTION_DIM)))[0]
        env.close()
        return q, measured

    q0, _ = targets(0.0, 0.8)
    q_still, _ = targets(0.58, 0.0)
    q_fp, v_y = targets(0.58, 0.8)
    np.testing.assert_array_equal(q_still, q0)  # no lateral speed: the targets of no feedback
    assert v_y > 0.5, v_y
    others = np.setdiff1d(np.arange(12), ABAD_JOINTS)
    np.testing.assert_array_equal(q_fp[others], q0[others])
    np.testing.assert_allclose(q_fp[list(ABAD_JOINTS)], q0[list(ABAD_JOINTS)] + 0.58 * v_y, atol=1e-12)


def test_speed_error_averages_channel(robot):
    """env.observation.speed_error_ema: channels after the base layout, mirror-invariant, the
    moving average of v_T - v_x by hand, zero at a reset."""
    from hopftrack.env.observation import obs_slices

    env = make_env(robot, **{"observation.speed_error_ema": (0.2, 1.0)})
    assert env.obs_dim == OBS_DIM + 2
    s = obs_slices(env.obs_layout)
    obs = env.reset_all()
    assert np.all(obs[:, s["speed_error_ema"]] == 0)
    m = env.mirror
    x = np.random.default_rng(0).normal(size=(3, env.obs_dim))
    np.testing.assert_array_equal(m.mirror_observation(m.mirror_observation(x)), x)
    np.testing.assert_array_equal(m.mirror_observation(x)[:, -2:], x[:, -2:])  # kept under the mirror
    ema = np.zeros((2, 2))
    for k in range(30):
        obs, _, term, trunc, info = env.step(smooth_action(k, 2))
        err = info["v_target"] - info["v_robot"]
        ema = ema + (0.01 / np.array([0.2, 1.0])) * (err[:, None] - ema)
        np.testing.assert_allclose(obs[:, s["speed_error_ema"]], ema, atol=1e-12)
    env.reset_envs(np.array([0]))
    assert np.all(env.observation()[0, s["speed_error_ema"]] == 0)
    env.close()


def test_speed_integral_step_by_hand():
    """terms.speed_integral_step: integrates gain * dt * error inside the band, holds outside
    it, saturates at the limit, restarts at a new command (a jump larger than the band) and is 0
    for a stand command; commanded_speed = max(v_T + u, 0)."""
    from hopftrack.control.terms import commanded_speed, speed_integral_step

    step = lambda u, vt, vx, prev: float(speed_integral_step(u, vt, vx, prev, 0.01, 2.0, 0.3, 0.25))  # noqa: E731
    assert step(0.0, 1.0, 0.9, 1.0) == pytest.approx(0.002)  # 2 /s x 0.01 s x 0.1 m/s
    assert step(0.05, 1.0, 1.1, 1.0) == pytest.approx(0.048)  # too fast: the command comes down
    assert step(0.05, 1.0, 0.5, 1.0) == 0.05  # outside the band (a transient): held
    assert step(0.2999, 1.0, 0.8, 1.0) == 0.3  # saturates at the limit
    assert step(0.1, 0.3, 0.3, 1.0) == 0.0  # a new command starts from 0
    assert step(0.1, 1.1, 1.1, 1.0) == pytest.approx(0.1)  # a small change (a ramp) keeps u
    assert step(0.1, 0.0, 0.05, 0.0) == 0.0  # standing: never corrected
    assert commanded_speed(0.2, -0.3) == 0.0 and commanded_speed(1.0, 0.05) == pytest.approx(1.05)
    # a constant bias is removed: a plant that runs at 0.9 v_c converges to v_x = v_T
    u = 0.0
    for _ in range(3000):
        u = step(u, 1.0, 0.9 * (1.0 + u), 1.0)
    assert 0.9 * (1.0 + u) == pytest.approx(1.0, abs=1e-6)


def test_speed_integral_correction_in_the_env(robot):
    """env.command.speed_integral_gain: the actor's target channel is v_T + u with u following
    the step rule from the measured speed, the reward and info keep v_T, u is 0 at a reset and
    the correction is part of the env's state; off (gain 0) the channel is v_T exactly."""
    from hopftrack.control.terms import speed_integral_step

    env = make_env(robot, **{"command.speed_integral_gain": 2.0, "observation.speed_error_ema": (0.2,)})
    s = obs_slices(env.obs_layout)
    env.set_target_speed([0.6, 1.0])
    obs = env.reset_all()
    np.testing.assert_array_equal(obs[:, s["target_speed"]][:, 0], [0.6, 1.0])
    u, prev, ema = np.zeros(2), np.array([0.6, 1.0]), np.zeros((2, 1))
    for k in range(60):
        if k == 30:
            env.set_target_speed([0.6, 0.2])  # a new command for the second env
        obs, _, _, _, info = env.step(smooth_action(k, 2))
        np.testing.assert_array_equal(info["v_target"], env.target_speed)  # metrics and reward: v_T
        u = speed_integral_step(u, env.target_speed, info["v_robot"], prev, 0.01, 2.0, 0.3, 0.25)
        prev = env.target_speed.copy()
        np.testing.assert_allclose(obs[:, s["target_speed"]][:, 0], env.target_speed + u, atol=1e-12)
        ema = ema + (0.01 / 0.2) * ((env.target_speed + u - info["v_robot"])[:, None] - ema)
        np.testing.assert_allclose(obs[:, s["speed_error_ema"]], ema, atol=1e-12)  # error of the commanded speed
    assert np.abs(u).max() > 1e-3  # it moved
    state = env.get_state()
    assert "speed_correction" in state
    env.reset_envs(np.array([0]))
    assert env.control.state["speed_correction"][0] == 0.0 and env.observation()[0, s["target_speed"].start] == env.target_speed[0]
    env.close()
    off = make_env(robot)
    off.set_target_speed([0.6, 1.0])
    off.reset_all()
    for k in range(5):
        obs = off.step(smooth_action(k, 2))[0]
    np.testing.assert_array_equal(obs[:, s["target_speed"].start], [0.6, 1.0])
    assert "speed_correction" not in off.get_state()
    off.close()


def test_heading_stride_scale_by_hand_and_under_the_mirror(robot):
    """terms.heading_stride_scale: turned left (e > 0) the left legs stride longer (the robot
    turns right), k = W / (2 tau max(|v|, 0.1)), clipped to 1 +- 0.5; mirroring (e -> -e, sides
    swapped) mirrors the factors."""
    from hopftrack.control.terms import heading_stride_scale
    from hopftrack.robot.model import LEFT_LEGS, LEGS

    assert LEFT_LEGS == (False, True, False, True) and LEGS == ("FR", "FL", "RR", "RL")
    s = heading_stride_scale(0.02, 1.0, 0.1, 0.2, LEFT_LEGS)
    np.testing.assert_allclose(s, [0.98, 1.02, 0.98, 1.02])  # k = 0.2 / (2 x 0.1 x 1) = 1
    np.testing.assert_allclose(heading_stride_scale(0.02, 0.0, 0.1, 0.2, LEFT_LEGS), [0.8, 1.2, 0.8, 1.2])  # floor 0.1
    np.testing.assert_allclose(heading_stride_scale(1.0, 0.5, 0.1, 0.2, LEFT_LEGS), [0.5, 1.5, 0.5, 1.5])  # clipped
    e = np.array([0.03, -0.01])
    m = heading_stride_scale(-e, 0.6, 0.1, 0.2, LEFT_LEGS)
    np.testing.assert_allclose(m, heading_stride_scale(e, 0.6, 0.1, 0.2, LEFT_LEGS)[:, robot.leg_mirror])
    assert 0.15 < robot.track_width < 0.3  # our Go1: the feet 0.20 m apart


def test_heading_turn_offsets_by_hand_and_under_the_mirror(robot):
    """terms.heading_turn_offsets: turned left (e > 0) the swing legs' ab/ad go to
    -g e at the front and +g e at the rear (front feet land to the right: the robot turns right),
    stance legs 0, clipped to +-0.15 rad; mirroring (e -> -e, legs swapped, ab/ad negated)
    mirrors the offsets; one robot's row is the batch's row."""
    from hopftrack.control.terms import heading_turn_offsets
    from hopftrack.robot.model import FRONT_LEGS, LEGS

    assert FRONT_LEGS == (True, True, False, False) and LEGS == ("FR", "FL", "RR", "RL")
    swing = np.array([-0.5, -0.5, -0.5, -0.5])
    np.testing.assert_allclose(heading_turn_offsets(0.04, 0.5, FRONT_LEGS, swing), [-0.02, -0.02, 0.02, 0.02])
    z = np.array([-0.3, 0.4, 0.2, -0.1])  # FR and RL in swing
    np.testing.assert_allclose(heading_turn_offsets(0.04, 0.5, FRONT_LEGS, z), [-0.02, 0.0, 0.0, 0.02])
    np.testing.assert_allclose(heading_turn_offsets(1.0, 0.5, FRONT_LEGS, swing), [-0.15, -0.15, 0.15, 0.15])
    e = np.array([0.03, -0.08, 0.5])
    zz = np.array([[-0.3, 0.4, 0.2, -0.1], [0.1, -0.2, -0.3, 0.4], [-1.0, -1.0, 1.0, 1.0]])
    d = heading_turn_offsets(e, 0.7, FRONT_LEGS, zz)
    m = heading_turn_offsets(-e, 0.7, FRONT_LEGS, zz[:, robot.leg_mirror])
    np.testing.assert_array_equal(m, -d[:, robot.leg_mirror])
    for k in range(3):
        np.testing.assert_array_equal(heading_turn_offsets(float(e[k]), 0.7, FRONT_LEGS, zz[k]), d[k])


@pytest.mark.slow
def test_heading_turn_restores_the_heading_where_the_stride_is_too_short_to_steer(robot):
    """env.action.heading_turn_gain: the TG alone in slow walking (A_h' ~ 0.01 rad) is turned
    0.1 rad by a yaw-rate kick; the stride-length correction (tau 0.1 s) cannot bring it back
    (its authority is the stride's length), the foot-placement turn (gain 0.5) does. Only the
    swing legs' ab/ad targets change."""
    def run(gain, tau):
        env = make_env(robot, num_envs=2, init_joint_noise=0.0, episode_length=10 ** 6,
                       **{"action.heading_turn_gain": gain, "action.heading_correction_tau": tau})
        env.set_target_speed([0.1, 0.1])
        env.reset_all()
        a = np.zeros((2, ACTION_DIM))
        a[:, 12], a[:, 13] = 0.03, 0.3
        yaw = []
        for k in range(500):
            if k == 50:  # the kick: +-3 rad/s of yaw rate
                qpos, qvel = env.physics.qpos.copy(), env.physics.qvel.copy()
                qvel[:, 5] += [3.0, -3.0]
                env.physics.set_state(np.arange(2), qpos, qvel)
            _, _, term, _, info = env.step(a)
            assert not term.any()
            yaw.append(info["yaw"].copy())
        env.close()
        return np.abs(np.array(yaw)[300:]).mean(axis=0)

    off, stride, turn = run(0.0, 0.0), run(0.0, 0.1), run(0.5, 0.0)
    assert np.all(off > 0.08) and np.all(stride > 0.08), (off, stride)  # turned, and it stays turned
    assert np.all(turn < 0.3 * stride), (turn, stride)
    env = make_env(robot, num_envs=2, **{"action.heading_turn_gain": 0.5})
    env.reset_all()
    env.control.state["measured_yaw_error"][:] = 0.05
    ref = make_env(robot, num_envs=2)
    ref.reset_all()
    a = smooth_action(0, 2)
    q, q0 = env.apply_action(a), ref.apply_action(a)
    swing_abad = [3 * leg for leg in range(4) if env.tg.z[0, leg] <= 0.0]
    assert swing_abad and len(swing_abad) < 4
    others = [i for i in range(12) if i not in swing_abad]
    np.testing.assert_array_equal(q[:, others], q0[:, others])
    assert np.all(np.abs(q[:, swing_abad] - q0[:, swing_abad]) > 1e-3)
    env.close()
    ref.close()


@pytest.mark.slow
def test_heading_correction_holds_the_heading_against_a_turning_disturbance(robot):
    """env.action.heading_correction_tau: the TG alone with a residual that turns the robot
    (one front ab/ad pushed) drifts off its heading; with the correction (tau 0.1 s) the mean
    |yaw - yaw0| over the last 2 s of 4 s is less than half as large, and only the thigh
    targets change."""
    def run(tau):
        env = make_env(robot, num_envs=3, init_joint_noise=0.0, episode_length=10 ** 6,
                       **{"action.heading_correction_tau": tau})
        env.set_target_speed([0.5, 0.5, 0.5])
        env.reset_all()
        a = np.zeros((3, ACTION_DIM))
        a[:, 12], a[:, 13] = 0.6, 0.3
        a[1, 0], a[2, 3] = 0.5, -0.5  # FR / FL ab/ad residuals: turning disturbances
        yaw = []
        for _ in range(400):
            _, _, term, _, info = env.step(a)
            assert not term.any()
            yaw.append(info["yaw"].copy())
        env.close()
        return np.abs(np.array(yaw)[200:]).mean(axis=0)

    off, on = run(0.0), run(0.1)
    assert off[1] > 0.05 and off[2] > 0.05, off  # the disturbance turns the robot
    assert np.all(on[1:] < 0.5 * off[1:]), (on, off)
    env = make_env(robot, **{"action.heading_correction_tau": 0.1})
    env.reset_all()
    env.control.state["measured_yaw_error"][:] = 0.05
    ref = make_env(robot)
    ref.reset_all()
    a = smooth_action(0, 2)
    a[:, 12] = 0.8
    q, q0 = env.apply_action(a), ref.apply_action(a)
    thigh = [1, 4, 7, 10]
    others = [i for i in range(12) if i not in thigh]
    np.testing.assert_array_equal(q[:, others], q0[:, others])
    assert np.abs(q[:, thigh] - q0[:, thigh]).max() > 1e-4
    env.close()
    ref.close()


def test_amplitude_rate_bounds_each_change_of_the_tg_amplitude(robot):
    """env.tg.amplitude_rate r: A_h' moves by at most r dt per control step, from the zero
    action's value at a reset, and follows the policy exactly once it has caught up; 0 leaves the
    action's value (the paper's TG). Scalars and arrays give the same values."""
    from hopftrack.control.terms import amplitude_rate_limit

    assert amplitude_rate_limit(0.3, 0.0, 1.5, 0.01) == pytest.approx(0.015)
    assert amplitude_rate_limit(0.0, 0.3, 1.5, 0.01) == pytest.approx(0.285)
    assert amplitude_rate_limit(0.101, 0.1, 1.5, 0.01) == 0.101
    for a, p in [(0.3, 0.0), (0.0, 0.3), (0.2, 0.19), (0.05, 0.2)]:
        assert amplitude_rate_limit(a, p, 1.5, 0.01) == float(amplitude_rate_limit(np.array([a]), np.array([p]), 1.5, 0.01)[0])
    rate = 1.5
    free, limited = make_env(robot, num_envs=2), make_env(robot, num_envs=2, **{"tg.amplitude_rate": rate})
    a = np.zeros((2, ACTION_DIM))
    a[:, ACTION["tg_amplitude"].start] = [1.0, 0.4]  # a jump to a long stride from the stand
    previous = limited.amplitude.copy()
    wanted = free.control.box.amplitude(a[:, ACTION["tg_amplitude"].start])
    for k in range(60):
        _, _, _, _, fi = free.step(a)
        _, _, _, _, li = limited.step(a)
        np.testing.assert_array_equal(fi["amplitude"], wanted)
        assert np.all(np.abs(li["amplitude"] - previous) <= rate * limited.dt + 1e-12)
        previous = li["amplitude"]
    np.testing.assert_array_equal(li["amplitude"], wanted)  # caught up: A_max / (r dt) < 60 steps


def test_target_draws_stand_and_slow_shares(robot):
    """env.command: zero_probability of the draws are v_T = 0; slow_probability of the moving
    draws are uniform in slow_range; slow_probability 0 draws exactly as before (same stream)."""
    env = make_env(robot, num_envs=2, **{"command.zero_probability": 0.1, "command.slow_probability": 0.3,
                                         "command.speed_range": (0.0, 1.5)})
    idx = np.arange(20000) % 2
    v = np.concatenate([env.draw_targets(idx[:2]) for _ in range(10000)])
    assert np.all((v >= 0.0) & (v <= 1.5))
    assert abs(np.mean(v == 0.0) - 0.1) < 0.01
    moving = v[v > 0]
    slow_share = np.mean(moving <= 0.2)  # uniform alone: 0.2 / 1.5 = 0.133; with 30 % slow: 0.3 + 0.7 * 0.133
    assert abs(slow_share - (0.3 + 0.7 * 0.2 / 1.5)) < 0.02
    plain = make_env(robot, num_envs=2, seed=5, **{"command.zero_probability": 0.1})
    rng = np.random.default_rng()
    rng.bit_generator.state = plain.rng.bit_generator.state
    got = plain.draw_targets(np.arange(2))
    lo, hi = plain.cfg.command.speed_range
    want = rng.uniform(lo, hi, size=2)
    want = np.where(rng.uniform(size=2) < 0.1, 0.0, want)
    np.testing.assert_array_equal(got, want)


def test_a_term_named_in_env_control_terms_is_the_term_its_field_switches_on(robot):
    """``env.control.terms`` names a controller term with its parameters: the same controller,
    bit for bit, as the field that switches the term on; naming a term its field also switches
    on is refused in one line."""
    from hopftrack.config import ConfigError

    by_field = make_env(robot, **{"command.speed_integral_gain": 2.0, "action.heading_turn_gain": 0.5})
    by_name = make_env(robot, **{"control.terms": {"speed_integral": {"gain": 2.0}, "heading_turn": {"gain": 0.5}}})
    assert [t.name for t in by_name.control.terms] == ["speed_integral", "heading_turn"]
    obs_a, obs_b = by_field.reset_all(), by_name.reset_all()
    for k in range(60):
        np.testing.assert_array_equal(obs_a, obs_b)
        a = smooth_action(k, 2)
        obs_a, obs_b = by_field.step(a)[0], by_name.step(a)[0]
    with pytest.raises(ConfigError, match="already switches on"):
        env_config(**{"command.speed_integral_gain": 2.0, "control.terms": {"speed_integral": {"gain": 1.0}}})
    by_field.close(), by_name.close()


def test_command_rate_ramps_the_commanded_speed_from_the_stand(robot):
    """The command_rate term: the commanded speed (observation channel target_speed) starts from 0
    at the episode's start and moves toward v_T by at most rate x dt per step, up and down; the
    env's target and its rewards stay v_T's."""
    from hopftrack.control.terms import command_ramp_step

    np.testing.assert_allclose(command_ramp_step(np.array([0.0, 1.0, 0.5]), [1.2, 0.2, 0.51], 2.0, 0.01),
                               [0.02, 0.98, 0.51])
    env = make_env(robot, **{"control.terms": {"command_rate": {"rate": 2.0}}})
    env.set_target_speed([1.2, 0.4])
    obs = env.reset_all()
    i = obs_slices(env.obs_layout)["target_speed"].start
    seen = [obs[:, i]]
    for k in range(150):
        if k == 100:
            env.set_target_speed([0.2, 0.4])
        obs, _, term, _, info = env.step(smooth_action(k, 2))
        assert not term.any()
        seen.append(obs[:, i])
    seen = np.array(seen)
    np.testing.assert_allclose(seen[0], [0.02, 0.02])  # the first measurement: one step up from 0
    assert np.all(np.abs(np.diff(seen, axis=0)) <= 2.0 * 0.01 + 1e-12)
    assert seen[60, 0] == pytest.approx(1.2) and seen[25, 1] == pytest.approx(0.4)  # reached, then held
    assert seen[-1, 0] == pytest.approx(1.2 - 0.02 * 50)  # ramping down toward 0.2
    np.testing.assert_array_equal(info["v_target"], [0.2, 0.4])
    env.close()

