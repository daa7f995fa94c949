"""Steering: the lateral-speed and yaw-rate commands through the controller (the twist stride of
the TG, the turning heading reference), the env (draws, checks, rewards), the mirror maps, the
weights of a forward-only actor grown to the steering channels, and the runtime's command."""

import numpy as np
import pytest

from hopftrack.control.layout import STEER_CHANNELS, obs_layout
from hopftrack.control.terms import heading_reference_step, twist_strides
from hopftrack.env import rewards as R
from hopftrack.env.config import EnvConfig
from hopftrack.env.locomotion import LocomotionEnv
from hopftrack.errors import UsageError

STEER = {"observation.steer": True, "num_envs": 2, "physics.nthread": 1, "episode.init_joint_noise": 0.0,
         "episode.length": 10 ** 6}


def steer_env(robot, seed=0, **kw):
    return LocomotionEnv(EnvConfig().replace(**(STEER | kw)), robot=robot, seed=seed)


# ------------------------------------------------------------------------------- equations
def test_twist_strides_are_the_rigid_trunk_s_foot_velocities():
    """dA_i, L_i = k (foot velocity of the twist - v_x): (v + omega x r_i) minus the forward part."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.3, 0.3, (4, 2))
    for _ in range(5):
        vy, w, k = rng.uniform(-0.5, 0.5), rng.uniform(-2, 2), rng.uniform(0.1, 0.5)
        fore, side = twist_strides(np.array([vy]), np.array([w]), xy, np.array([k]))
        for i in range(4):
            foot_v = np.array([0.0, vy, 0.0]) + np.cross([0.0, 0.0, w], [xy[i, 0], xy[i, 1], 0.0])
            assert fore[0, i] == pytest.approx(k * foot_v[0]) and side[0, i] == pytest.approx(k * foot_v[1])


def test_twist_strides_turn_on_the_spot_front_against_rear_and_mirror():
    xy = np.array([[0.19, -0.1], [0.19, 0.1], [-0.19, -0.1], [-0.19, 0.1]])  # FR FL RR RL
    fore, side = twist_strides(np.array([0.0]), np.array([1.0]), xy, np.array([0.3]))
    assert side[0, 0] > 0 and side[0, 2] < 0 and side[0, 0] == pytest.approx(-side[0, 2])  # front left, rear right
    assert fore[0, 1] < 0 < fore[0, 0]  # the right side strides forward, the left back
    # mirror: negated command, legs swapped (FR<->FL, RR<->RL): fore kept, side negated
    fm, sm = twist_strides(np.array([-0.2]), np.array([-1.0]), xy, np.array([0.3]))
    f0, s0 = twist_strides(np.array([0.2]), np.array([1.0]), xy, np.array([0.3]))
    swap = [1, 0, 3, 2]
    np.testing.assert_allclose(fm, f0[:, swap])
    np.testing.assert_allclose(sm, -s0[:, swap])


def test_heading_reference_turns_at_the_command_and_wraps():
    ref = np.array([3.1])
    for _ in range(10):
        ref = heading_reference_step(ref, np.array([1.0]), 0.01)
    assert ref[0] == pytest.approx(3.2 - 2 * np.pi)


def test_orientation_reward_tracks_the_yaw_rate_command_and_lateral_reward():
    w = np.linspace(-2, 2, 401)
    r = R.orientation_reward(w, R.heading_yaw_rate_command(np.zeros_like(w), 1.0, yaw_rate=0.8))
    assert w[np.argmax(r)] == pytest.approx(0.8)
    assert R.heading_yaw_rate_command(np.array([0.3]), 1.0, yaw_rate=0.5)[0] == pytest.approx(0.2)
    assert R.lateral_reward(0.3, 0.3) == 1.0 and R.lateral_reward(0.2, 0.3) == pytest.approx(np.exp(-1.0))


# ------------------------------------------------------------------------------- layout, mirror
def test_steer_layout_adds_two_negated_channels_and_mirror_is_an_involution(robot):
    base, steer = obs_layout(), obs_layout(steer=True)
    assert [r[0] for r in steer[len(base):]] == list(STEER_CHANNELS)
    env = steer_env(robot, num_envs=1)
    assert env.obs_dim == sum(r[1] for r in base) + 2
    m = env.mirror
    x = np.random.default_rng(0).normal(size=(5, env.obs_dim))
    np.testing.assert_array_equal(m.mirror_observation(m.mirror_observation(x)), x)
    np.testing.assert_array_equal(m.mirror_observation(x)[:, -2:], -x[:, -2:])
    env.close()


def test_mirrored_state_and_command_give_the_mirrored_trajectory(robot):
    """Row 1 is row 0 mirrored (state, TG, heading reference, command); the mirrored actions then
    keep it the mirror image while the twist stride turns and side-steps both (~1e-14)."""
    env = steer_env(robot, seed=3)
    env.set_target_speed(0.4)
    env.set_steer([0.2, -0.2], [0.8, -0.8])
    rng = np.random.default_rng(1)
    acts = rng.uniform(-0.3, 0.3, (160, 14))
    acts[:, 12], acts[:, 13] = 0.4, 0.3
    for a in acts[:40]:
        env.step(np.stack([a, env.mirror.mirror_action(a)]))
    from test_env import _mirror_env_into_row1

    _mirror_env_into_row1(env)  # state, TG, heading reference, actions (the steer env has no other terms)
    st = env.state
    worst = 0.0
    for a in acts[40:]:
        obs, reward, *_ = env.step(np.stack([a, env.mirror.mirror_action(a)]))
        worst = max(worst, abs(st.rpy[1, 2] + st.rpy[0, 2]), abs(st.base_pos[1, 1] + st.base_pos[0, 1]),
                    np.abs(obs[1] - env.mirror.mirror_observation(obs[0])).max(), abs(reward[1] - reward[0]))
    assert worst < 1e-6, worst
    assert abs(st.rpy[0, 2]) > 0.3  # it did turn (the test has teeth)
    env.close()


# ------------------------------------------------------------------------------- the TG turns
def test_tg_alone_turns_on_the_spot_at_the_commanded_rate(robot):
    """The zero action (A_h' = 0: the TG stands) with a yaw-rate command: the twist stride steps
    the feet, front against rear, and the robot turns at about the command; without the stride
    (gain 0) it stands still."""
    rates = {}
    for gain in (1.0, 0.0):
        env = steer_env(robot, **{"action.steer_stride_gain": gain})
        env.set_target_speed(0.0)
        env.set_steer([0.0, 0.0], [1.0, -1.0])
        env.reset_all(0)
        w = []
        for t in range(400):
            info = env.step(np.zeros((2, 14)))[4]
            assert not info["fell"].any()
            if t >= 100:
                w.append(info["yaw_rate"])
        rates[gain] = np.mean(w, axis=0)
        env.close()
    assert rates[1.0][0] == pytest.approx(1.0, abs=0.15) and rates[1.0][1] == pytest.approx(-1.0, abs=0.15)
    assert np.abs(rates[0.0]).max() < 0.02


def test_heading_reference_follows_the_command_within_its_limit(robot):
    env = steer_env(robot, num_envs=1)
    env.set_target_speed(0.0)
    env.set_steer(0.0, 1.5)
    env.reset_all(0)
    yaw_ref = env.yaw0.copy()  # the reset's measurement held the start heading
    env.step(np.zeros((1, 14)))
    assert env.yaw0[0] == pytest.approx(yaw_ref[0] + 0.015, abs=1e-12)  # omega_c dt
    for _ in range(300):  # the TG turns at ~1 rad/s: the reference waits at 0.5 rad ahead
        obs = env.step(np.zeros((1, 14)))[0]
        assert abs(obs[0, env.control.slices["rpy"].start + 2]) <= 0.5 + 1.5 * 0.01 + 1e-9
    env.close()


# ------------------------------------------------------------------------------- env inputs
def test_steer_commands_are_checked(robot):
    env = steer_env(robot, num_envs=1)
    with pytest.raises(UsageError, match="yaw rate"):
        env.set_steer(0.0, 5.0)
    with pytest.raises(UsageError, match="lateral speed"):
        env.set_steer(float("nan"), 0.0)
    env.close()
    flat = LocomotionEnv(EnvConfig().replace(**{"num_envs": 1, "physics.nthread": 1}), robot=robot)
    with pytest.raises(UsageError, match="forward-speed commands only"):
        flat.set_steer(0.1, 0.0)
    flat.set_steer(0.0, 0.0)  # no steering is fine
    flat.close()
    with pytest.raises(ValueError, match="observation.steer"):
        EnvConfig().replace(**{"command.yaw_rate_range": (-1.0, 1.0), "command.yaw_rate_probability": 0.5})
    with pytest.raises(ValueError):
        EnvConfig().replace(**{"observation.steer": True, "command.lateral_range": (-3.0, 1.0)})


def test_steer_draws_cover_turning_on_the_spot_and_leave_forward_draws_alone(robot):
    kw = {"num_envs": 64, "command.zero_probability": 0.5}
    flat = LocomotionEnv(EnvConfig().replace(**(kw | {"physics.nthread": 1})), robot=robot, seed=5)
    steer = steer_env(robot, seed=5, **kw)  # steers with probability 0: the same forward draws
    np.testing.assert_array_equal(flat.target_speed, steer.target_speed)
    assert not steer.target_steer.any()
    flat.close(), steer.close()
    env = steer_env(robot, seed=5, **(kw | {"command.yaw_rate_range": (-1.5, 1.5), "command.yaw_rate_probability": 0.5,
                                          "command.lateral_range": (-0.4, 0.4), "command.lateral_probability": 0.5}))
    w, vy, vx = env.target_steer[:, 1], env.target_steer[:, 0], env.target_speed
    assert np.any((vx == 0) & (w != 0)) and np.any((vx == 0) & (vy != 0) & (w == 0)) and np.any((w != 0) & (vx > 0))
    assert np.abs(w).max() <= 1.5 and np.abs(vy).max() <= 0.4
    env.close()


# ------------------------------------------------------------------------------- fine-tuning
def test_grown_actor_acts_as_the_forward_only_one_whatever_the_new_channels():
    import torch

    from hopftrack.learn.config import PolicyNetConfig
    from hopftrack.learn.network import build_actor, grow_inputs

    old, new = obs_layout((0.2, 1.0)), obs_layout((0.2, 1.0), steer=True)
    torch.manual_seed(0)
    a0 = build_actor(PolicyNetConfig(), sum(r[1] for r in old), 14)
    a1 = build_actor(PolicyNetConfig(), sum(r[1] for r in new), 14)
    a0.obs_normalizer.train()
    x = torch.randn(64, sum(r[1] for r in old)) * 3 + 1
    a0.obs_normalizer(x)  # some running statistics
    a1.load_state_dict(grow_inputs(a0.state_dict(), old, new))
    a0.eval(), a1.eval()
    from hopftrack.learn.network import observation_td

    y = torch.randn(8, sum(r[1] for r in old))
    grown = torch.cat([y, torch.randn(8, 2)], dim=1)
    with torch.no_grad():
        np.testing.assert_allclose(a1(observation_td(grown)).numpy(), a0(observation_td(y)).numpy(), atol=1e-6)
    with pytest.raises(ValueError):
        grow_inputs(a0.state_dict(), new, old)


STEER_DRAWS = {"env.observation.steer": True, "env.command.yaw_rate_range": (-1.0, 1.0),
               "env.command.yaw_rate_probability": 0.5, "env.command.lateral_range": (-0.3, 0.3),
               "env.command.lateral_probability": 0.5, "env.reward.weights.lateral": 0.5}


def _fine_tune(tmp_path, source, anchor_weight, steps=None):
    """A tiny steering fine-tune of the forward-only ``source`` (its Trainer, trained and closed)."""
    from conftest import tiny_config
    from hopftrack.learn.trainer import Trainer

    extra = {"steps": steps} if steps else {}
    cfg = tiny_config(**STEER_DRAWS, **extra, init_from=source, **{"ppo.anchor_weight": anchor_weight,
                                                                   "ppo.learning_rate_min": 1e-3})
    t = Trainer(cfg, str(tmp_path / f"w{anchor_weight}"), quiet=True)
    try:
        t.train()
    finally:
        t.close()
    return t


def test_anchor_holds_the_fine_tuned_actor_to_its_source_where_the_command_is_zero(tmp_path, tiny_policy):
    """The anchor loss is exactly 0 at the fine-tuning's start (the grown actor ignores the new
    channels), does not read the command columns it zeroes, and a run with it ends closer to the
    source on command-0 observations than the same run without it."""
    import torch

    from hopftrack.learn.network import observation_td
    from hopftrack.learn.policy import load_policy

    source = load_policy(tiny_policy)
    held = _fine_tune(tmp_path, tiny_policy, 10.0, steps=6 * 16 * 8)
    free = _fine_tune(tmp_path, tiny_policy, 0.0, steps=6 * 16 * 8)
    reference, columns, weight, actions = held.alg.anchor
    assert free.alg.anchor is None and weight == 10.0 and actions == 14
    n = held.alg.actor.obs_dim
    assert sorted(columns.tolist()) == [n - 2, n - 1]  # lateral_command, yaw_rate_command
    torch.manual_seed(1)
    obs = torch.randn(256, n) * 0.5
    with torch.no_grad():
        assert float(held.alg.anchor_loss(reference, observation_td(obs))) == 0.0  # the grown source itself
        spun = obs.clone()
        spun[:, columns] = torch.randn(256, 2)
        a = float(held.alg.anchor_loss(held.alg.actor, observation_td(obs)))
        assert a == float(held.alg.anchor_loss(held.alg.actor, observation_td(spun)))
        zero = torch.cat([t.venv.get_observations()["policy"] for t in (held, free)])  # states the runs visited
        zero[:, columns] = 0.0
        base = torch.as_tensor(source(zero[:, :n - 2].numpy()), dtype=torch.float32)
        gap = {name: float((t.alg.actor(observation_td(zero)) - base).abs().sum(-1).mean()) for name, t in
               (("held", held), ("free", free))}
    assert 0 < gap["held"] < 0.5 * gap["free"], gap
    from hopftrack.learn.trainer import Trainer

    resumed = Trainer(held.cfg, str(tmp_path / "w10.0"), resume=True, quiet=True)  # the source, as at the start
    try:
        assert resumed.alg.anchor[2] == 10.0
        for k, v in reference.state_dict().items():
            assert torch.equal(v, resumed.alg.anchor[0].state_dict()[k]), k
    finally:
        resumed.close()


def test_anchor_needs_a_source_and_the_mirror_loss(cli, tmp_path, tiny_policy):
    r = cli("train", "--out", tmp_path / "a", "--ppo.anchor-weight", "1")
    assert r.returncode == 2 and "--init-from" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = cli("train", "--out", tmp_path / "b", "--init-from", tiny_policy, "--method", "shaping",
            "--ppo.anchor-weight", "1")
    assert r.returncode == 2 and "mirror loss" in r.stderr, r.stderr
    r = cli("train", "--out", tmp_path / "c", "--ppo.anchor-weight", "-1")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not any((tmp_path / d).exists() and any((tmp_path / d).iterdir()) for d in "abc")


def test_a_steering_policy_is_evaluated_without_steering_draws(steer_policy, tiny_policy):
    """The forward protocol (and every suite built on evaluation_env) commands v_y,c = omega_c = 0
    to a steering policy: the training's random steering draws are off. So go1_sense's actor grown
    to the steering inputs, in a steering policy's env, walks the protocol exactly as go1_sense."""
    from hopftrack.learn.network import build_actor, grow_inputs
    from hopftrack.learn.policy import Policy, load_policy
    from hopftrack.env.observation import ACTION_DIM, obs_dim
    from hopftrack.env.observation import obs_layout as layout_of
    from hopftrack.evaluate.protocol import evaluate, evaluation_run_env

    steer = load_policy(steer_policy)
    assert steer.config.env.command.steers  # it was trained with steering draws
    env = evaluation_run_env(steer, 4, 400)
    env.set_target_speed(np.full(4, 0.5))
    obs = env.reset_all()
    for _ in range(60):
        assert not env.target_steer.any()
        obs, *_ = env.step(steer(obs))
    env.close()
    source = load_policy(tiny_policy)
    actor = build_actor(steer.config.policy, obs_dim(steer.config.env), ACTION_DIM)
    actor.load_state_dict(grow_inputs(source.actor.state_dict(), layout_of(source.config.env),
                                      layout_of(steer.config.env)))
    grown = Policy(actor, steer.config, "grown")
    a, b = evaluate(source, speeds=(0.4, 1.0), seconds=3.0), evaluate(grown, speeds=(0.4, 1.0), seconds=3.0)
    for k in ("tracking_error", "yaw_deviation"):  # the same up to float32 rounding (the grown layer's sums)
        assert b[k] == pytest.approx(a[k], rel=1e-6, abs=1e-9), k


# ------------------------------------------------------------------------------- CLI, export
@pytest.fixture(scope="module")
def steer_policy(tmp_path_factory):
    """A tiny steering policy (two iterations, the steering draws on)."""
    from conftest import tiny_config
    from hopftrack.learn.trainer import Trainer

    out = tmp_path_factory.mktemp("steer")
    cfg = tiny_config(**{"env.observation.steer": True, "env.command.yaw_rate_range": (-1.0, 1.0),
                         "env.command.yaw_rate_probability": 0.5, "env.command.lateral_range": (-0.3, 0.3),
                         "env.command.lateral_probability": 0.5, "env.reward.weights.lateral": 0.5})
    t = Trainer(cfg, str(out), quiet=True)
    try:
        t.train()
    finally:
        t.close()
    return str(out / "policy")


def _one_line(r):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, r.stderr)
    return lines[0]


def test_steer_suite_and_path_demo_refuse_a_forward_only_policy(cli, tmp_path, tiny_policy):
    assert "forward-speed commands only" in _one_line(cli("eval", "--policy", tiny_policy, "--suite", "steer"))
    out = tmp_path / "demo"
    assert "forward-speed commands only" in _one_line(cli("demo", "--policy", tiny_policy, "--out", out, "--path", "course"))
    assert "unknown course" in _one_line(cli("demo", "--policy", tiny_policy, "--out", out, "--path", "maze"))
    assert not out.exists()  # nothing written


def test_export_of_a_steering_policy_replays_its_turning_run_and_checks_commands(steer_policy, tmp_path, cli):
    """The export's replay check runs the steering command (turning and side-stepping) through the
    runtime against the env; the runtime clips a command to the supported ranges and refuses a
    malformed one, and a forward-only export refuses to steer."""
    import sys

    out = tmp_path / "export"
    r = cli("export", "--policy", steer_policy, "--out", out)
    assert r.returncode == 0, r.stderr
    sys.path.insert(0, str(out))
    try:
        from hopftrack_runtime import Controller
        from hopftrack_runtime.runtime import ControllerError
    finally:
        sys.path.remove(str(out))
    ctl = Controller(str(out))
    assert ctl.command((0.5, 0.1, 9.0)) == (0.5, (0.1, 2.0)) and ctl.command(0.7) == (0.7, (0.0, 0.0))
    for bad in ((0.5, 0.1), (0.5, float("nan"), 0.0), "fast"):
        with pytest.raises(ControllerError):
            ctl.command(bad)
    ctl.core.params.terms.pop("steer")
    ctl.steer_limits = (0.0, 0.0)
    with pytest.raises(ControllerError, match="forward-speed commands only"):
        ctl.command((0.5, 0.0, 0.5))


@pytest.mark.slow
def test_steer_suite_runs_and_scores(steer_policy, tmp_path):
    """The suite on a tiny policy with one of the robust conditions (it does not steer well: the
    numbers are not checked, the structure, the table and the plot are)."""
    from hopftrack.evaluate.robustness import CONDITIONS
    from hopftrack.evaluate.steer import plot_tracks, steer_suite, steer_table
    from hopftrack.learn.policy import load_policy

    parts = []
    res = steer_suite(load_policy(steer_policy), seconds=4.0, conditions=[CONDITIONS[0], CONDITIONS[3]],
                      workers=2, progress=lambda part, rows: parts.append((part, len(rows))))
    assert len(res["grid"]) == 29 and len(res["paths"]) == 4 and len(res["conditions"]) == 4
    assert parts == [("grid", 29), ("steps", 7), ("spot", 2), ("paths", 4), ("condition", 4)]  # nominal: the paths
    alone = steer_suite(load_policy(steer_policy), seconds=4.0, conditions=[CONDITIONS[0], CONDITIONS[3]], workers=1)
    np.testing.assert_equal(res, alone)  # the parts on two processes: the numbers of one
    assert {"yaw_rate_error", "lateral_error", "cross_track_rms", "spot_drift", "conditions_falls"} <= set(res["summary"])
    assert "payload +3 kg" in steer_table(res)
    png = plot_tracks(res["tracks"], str(tmp_path / "s.png"))
    assert (tmp_path / "s.png").stat().st_size > 10_000 and png.endswith("s.png")


def test_play_steering_keys_and_overlay():
    from hopftrack.evaluate.play import KEY_A, KEY_D, KEY_LEFT, KEY_RIGHT, KEY_SPACE, overlay_text, steer_key

    lat, w = 0.0, 0.0
    for key in (KEY_LEFT, KEY_LEFT, KEY_A):
        lat, w = steer_key(key, lat, w, (0.4, 1.5))
    assert (lat, w) == (0.1, 0.5)
    for _ in range(10):
        lat, w = steer_key(KEY_RIGHT, lat, w, (0.4, 1.5))
        lat, w = steer_key(KEY_D, lat, w, (0.4, 1.5))
    assert (lat, w) == (-0.4, -1.5)  # clipped to the policy's ranges
    assert steer_key(KEY_SPACE, lat, w, (0.4, 1.5)) == (0.0, 0.0)
    left, right = overlay_text(0.5, 0.49, 0.52, (0.1, -0.5))
    assert len(left.split("\n")) == len(right.split("\n")) and "-0.50 rad/s" in right and "left/right" in left
    assert "left/right" not in overlay_text(0.5, 0.49, 0.52)[0]


def test_gym_env_takes_the_steering_command_as_reset_options():
    import gymnasium

    import hopftrack.env  # noqa: F401  (registers the env)

    env = gymnasium.make("hopftrack/Go1Speed-v0", **{"observation.steer": True}, episode_length=5)
    obs, _ = env.reset(seed=1, options={"target_speed": 0.3, "yaw_rate": -0.7})
    assert obs.shape == (60,) and obs[-2] == 0.0 and obs[-1] == -0.7
    obs, *_, info = env.step(np.zeros(14, dtype=np.float32))
    assert info["steer_target"].tolist() == [0.0, -0.7]
    with pytest.raises(UsageError, match="yaw rate"):
        env.reset(options={"yaw_rate": 9.0})
    env.close()
    flat = gymnasium.make("hopftrack/Go1Speed-v0", episode_length=5)
    with pytest.raises(UsageError, match="forward-speed commands only"):
        flat.reset(options={"lateral_speed": 0.2})
    flat.close()


def test_steer_inputs_of_the_wrong_type_are_one_usage_error(robot):
    env = steer_env(robot, num_envs=1)
    with pytest.raises(UsageError, match="a number"):
        env.set_steer("left", 0.0)
    env.close()
