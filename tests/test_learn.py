"""Training and evaluation: a tiny run, resume = uninterrupted, symmetry loss, adaptive lr, eval JSON."""

import json
import os
import stat

import numpy as np
import pytest
import torch
from conftest import tiny_config

from hopftrack.errors import UsageError
from hopftrack.learn.trainer import EpisodeStats, Trainer


def _params(trainer):
    return torch.cat([p.detach().flatten() for p in trainer.alg.actor.parameters()]
                     + [p.detach().flatten() for p in trainer.alg.critic.parameters()])


def _train(out, resume=False, **kw):
    t = Trainer(tiny_config(method="full", seed=3, **kw), str(out), resume=resume, quiet=True)
    try:
        t.train()
        return t, _params(t), t.alg.learning_rate
    finally:
        t.close()


def test_tiny_training_runs_logs_and_checkpoints(tmp_path):
    t, _, _ = _train(tmp_path / "run", **{"env.episode.length": 6})  # episodes end within the run
    run = tmp_path / "run"
    assert (run / "checkpoint.pt").is_file()
    assert (run / "policy" / "policy.safetensors").is_file()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(run / "tb"))
    ea.Reload()
    tags = set(ea.Tags()["scalars"])
    wanted = {f"reward/{k}" for k in ("vel", "ori", "motion", "smooth", "balance", "torque", "roll", "pitch", "yaw", "total")}
    wanted |= {"tg/amplitude", "tg/period", "tg/v_ref", "track/tracking_error", "episode/falls", "hparam/tracking_error"}
    rsl_rl = {"Loss/value", "Loss/surrogate", "Loss/entropy", "Loss/symmetry", "Loss/kl", "Loss/learning_rate",
              "Policy/mean_std", "Perf/total_fps", "Perf/collection_time", "Perf/learning_time",
              "Train/mean_reward", "Train/mean_episode_length", "Train/mean_reward/time"}
    assert wanted | rsl_rl <= tags, (wanted | rsl_rl) - tags
    groups = {t.split("/")[0] for t in tags}  # one spelling per group (no loss/ beside Loss/)
    assert groups <= {"reward", "track", "tg", "episode", "eval", "hparam", "Loss", "Policy", "Perf", "Train"}, groups
    assert [e.step for e in ea.Scalars("Loss/value")] == [1, 2]  # x axis: iterations, as rsl_rl's
    hist = json.loads((run / "history.json").read_text())
    assert len(hist) == 2 and {"reward", "tracking_error", "samples_per_s"} <= set(hist[0])
    assert not list(run.glob("*.tmp*"))
    assert (run / "checkpoint.prev.pt").is_file()  # the previous generation is kept
    assert oct((run / "policy" / "policy.safetensors").stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


@pytest.mark.parametrize("kw", [{}, {"env.randomization.obs_noise": 1.0, "env.action.foot_placement_gain": 0.58,
                                     "env.action.foot_placement_tau": 0.03, "env.observation.speed_error_ema": [0.2]}],
                         ids=["plain", "noise-and-memory"])
def test_interrupted_and_resumed_run_equals_uninterrupted(tmp_path, kw):
    """Also with sensor noise and controller terms with memory: a resumed run's first
    observation is the saved state's, not a new measurement."""
    _, full, lr_full = _train(tmp_path / "a", steps=4 * 16 * 8, **kw)
    _train(tmp_path / "b", steps=2 * 16 * 8, **kw)  # "killed" after 2 iterations (checkpoint each)
    t, resumed, lr_resumed = _train(tmp_path / "b", resume=True, steps=4 * 16 * 8, **kw)
    assert t.iteration == 4
    assert lr_resumed == lr_full
    assert torch.equal(full, resumed)


def test_resume_without_checkpoint_and_existing_run_are_refused(tmp_path):
    with pytest.raises(UsageError, match="no checkpoint"):
        Trainer(tiny_config(), str(tmp_path / "x"), resume=True)
    assert not (tmp_path / "x").exists()
    _train(tmp_path / "y")
    with pytest.raises(UsageError, match="already holds a run"):
        Trainer(tiny_config(method="full", seed=3), str(tmp_path / "y"))
    with pytest.raises(UsageError, match="was trained with ppo.gamma"):
        Trainer(tiny_config(method="full", seed=3, **{"ppo.gamma": 0.9}), str(tmp_path / "y"), resume=True)


def test_init_from_starts_from_a_run_or_a_policy_and_refuses_what_does_not_fit(tmp_path, tiny_policy):
    """Fine-tuning (``init_from``): a run folder gives its checkpoint's actor and critic, a policy
    folder its actor (fresh critic); the env settings may differ (here the foot placement);
    networks of another shape are refused in one line, leaving no folder behind."""
    from hopftrack.learn.checkpoint import load_checkpoint

    src, _, _ = _train(tmp_path / "src")
    ck = load_checkpoint(str(tmp_path / "src" / "checkpoint.pt"))
    t = Trainer(tiny_config(method="full", seed=4, init_from=str(tmp_path / "src"),
                            **{"env.action.foot_placement_gain": 0.5}), str(tmp_path / "ft"), quiet=True)
    try:
        for k, v in ck["actor"].items():
            assert torch.equal(t.alg.actor.state_dict()[k], v), k
        for k, v in ck["critic"].items():
            assert torch.equal(t.alg.critic.state_dict()[k], v), k
        assert any("actor and critic" in n for n in t.notes)
    finally:
        t.close()
    fresh = Trainer(tiny_config(method="full", seed=4), str(tmp_path / "fresh"), quiet=True)
    t = Trainer(tiny_config(method="full", seed=4, init_from=tiny_policy), str(tmp_path / "ft2"), quiet=True)
    try:
        from hopftrack.learn.policy import load_policy

        want = load_policy(tiny_policy).actor.state_dict()
        assert all(torch.equal(t.alg.actor.state_dict()[k], v) for k, v in want.items())
        assert all(torch.equal(t.alg.critic.state_dict()[k], v) for k, v in fresh.alg.critic.state_dict().items())
    finally:
        t.close()
        fresh.close()
    with pytest.raises(UsageError, match="do not fit"):
        Trainer(tiny_config(method="full", init_from=str(tmp_path / "src"), **{"policy.hidden_dims": [8]}),
                str(tmp_path / "bad"), quiet=True)
    assert not (tmp_path / "bad").exists()
    with pytest.raises(UsageError, match="init_from: policy"):
        Trainer(tiny_config(init_from=str(tmp_path / "nothing")), str(tmp_path / "bad2"), quiet=True)
    assert not (tmp_path / "bad2").exists()


def test_critic_warmup_holds_the_actor_and_trains_the_critic(tmp_path, tiny_policy):
    """``ppo.critic_warmup_iterations``: in those first iterations the actor's weights (not its
    observation statistics, which the rollouts move) stay those it started with; the critic
    learns; after them the actor learns again."""
    from hopftrack.learn.policy import load_policy

    want = {k: v for k, v in load_policy(tiny_policy).actor.state_dict().items() if "normalizer" not in k}
    for warmup, held in ((2, True), (1, False)):
        t = Trainer(tiny_config(init_from=tiny_policy, **{"ppo.critic_warmup_iterations": warmup}),
                    str(tmp_path / f"w{warmup}"), quiet=True)
        critic0 = {k: v.clone() for k, v in t.alg.critic.state_dict().items()}
        try:
            t.train()  # two iterations
            got = t.alg.actor.state_dict()
            assert all(torch.equal(got[k], v) for k, v in want.items()) == held
            assert not all(torch.equal(t.alg.critic.state_dict()[k], v) for k, v in critic0.items())
        finally:
            t.close()


def test_symmetry_loss_zero_for_symmetric_policy_positive_otherwise(robot):
    from hopftrack.env.mirror import MirrorMaps
    from hopftrack.learn.ppo import symmetry_loss

    maps = MirrorMaps(robot)
    rng = np.random.default_rng(0)
    s = torch.as_tensor(rng.standard_normal((64, 58)), dtype=torch.float32)
    W = torch.as_tensor(rng.standard_normal((14, 58)), dtype=torch.float32)

    def asym(o):
        return torch.tanh(o @ W.T)

    def sym(o):  # symmetric by construction: pi(o) = (f(o) + psi_a f(psi_o o)) / 2
        return 0.5 * (asym(o) + maps.mirror_action(asym(maps.mirror_observation(o))))

    for pi, expect_zero in ((sym, True), (asym, False)):
        loss = symmetry_loss(pi(s), pi(maps.mirror_observation(s)), maps.mirror_action)
        assert (loss.item() < 1e-4) if expect_zero else (loss.item() > 1.0)


def test_adaptive_learning_rate_follows_kl(tmp_path):
    """rsl_rl's adaptive schedule: lr / 1.5 when KL > 2 desired, x 1.5 when KL < desired / 2."""
    t = Trainer(tiny_config(), str(tmp_path / "r"), quiet=True)
    try:
        alg = t.alg
        for target_kl, direction in ((1e-12, "down"), (1e3, "up")):
            alg.learning_rate = 1e-3
            for g in alg.optimizer.param_groups:
                g["lr"] = 1e-3
            alg.desired_kl = target_kl
            # collect one rollout, then update
            obs = t.venv.get_observations()
            with torch.inference_mode():
                for _ in range(t.cfg.ppo.num_steps_per_env):
                    obs, r, d, ex = t.venv.step(alg.act(obs))
                    alg.process_env_step(obs, r, d, ex)
                alg.compute_returns(obs)
            alg.update()
            assert (alg.learning_rate > 1e-3) if direction == "up" else (alg.learning_rate < 1e-3)
    finally:
        t.close()


def test_eval_on_tiny_budget_writes_json_with_protocol_keys(tmp_path, tiny_policy, cli):
    out = tmp_path / "eval.json"
    md = tmp_path / "eval.md"
    p = cli("eval", "--policy", tiny_policy, "--speeds", "0.2,1.2", "--seconds", "0.5", "--json", out,
            "--markdown", md)
    assert p.returncode == 0, p.stderr
    res = json.loads(out.read_text())
    keys = {"target", "tracking_error", "mean_speed_error", "yaw_deviation", "max_roll", "max_pitch",
            "max_yaw_deviation", "max_roll_after_start", "max_pitch_after_start", "fell", "amplitude", "period",
            "v_ref"}
    assert [r["target"] for r in res["speeds"]] == [0.2, 1.2]
    assert all(keys <= set(r) for r in res["speeds"])
    assert {"tracking_error", "yaw_deviation"} <= set(res)
    assert res["tracking_error"] == pytest.approx(np.mean([r["tracking_error"] for r in res["speeds"]]))
    assert "| 0.20 |" in md.read_text()


@pytest.fixture(scope="module")
def bad_checkpoints(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "truncated.pt").write_bytes(b"PK\x03\x04garbage")
    (d / "text.pt").write_text("not a checkpoint")
    torch.save({"hello": torch.zeros(2)}, d / "foreign.pt")
    torch.save(torch.nn.Linear(2, 2), d / "pickled_module.pt")  # needs code execution to load
    return d


@pytest.mark.parametrize("name", ["truncated.pt", "text.pt", "foreign.pt", "pickled_module.pt", "missing.pt"])
def test_bad_checkpoint_is_one_line_exit_2(bad_checkpoints, name, cli):
    p = cli("eval", "--policy", str(bad_checkpoints / name), "--seconds", "0.1")
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("args", [
    ("train", "--method", "magic", "--out", "/tmp/hopftrack-never"),
    ("train", "--steps", "-5", "--out", "/tmp/hopftrack-never"),
    ("train", "--steps", "0", "--out", "/tmp/hopftrack-never"),
    ("train", "--config", '{"bogus": 1}', "--out", "/tmp/hopftrack-never"),
    ("train", "--config", '{"env": {"reward": {"c_gain": -1}}}', "--out", "/tmp/hopftrack-never"),
    ("train", "--env.reward.c_gain", "Infinity", "--out", "/tmp/hopftrack-never"),
    ("train", "--config", "[1, 2]", "--out", "/tmp/hopftrack-never"),
    ("eval", "--speeds", "-0.4"),
    ("eval", "--speeds", "2.0"),
    ("eval", "--speeds", "fast"),
])
def test_bad_training_and_eval_input_is_one_line_exit_2(args, cli):
    p = cli(*args)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not os.path.exists("/tmp/hopftrack-never")


def test_paper_symmetry_compute_loss_slices_and_gradients(robot):
    """PaperSymmetry.compute_loss = sum_i |pi(s_i) - psi_a(pi(psi_o(s_i)))| on the first
    ``original_batch_size`` rows, gradients through both pi(s) and pi(psi_o(s)) (observations
    detached); reported without gradient when the mirror loss is off."""
    from types import SimpleNamespace

    from tensordict import TensorDict

    from hopftrack.env.mirror import MirrorMaps
    from hopftrack.learn.ppo import PaperSymmetry
    from hopftrack.learn.vecenv import mirror_augmentation

    maps = MirrorMaps(robot)
    venv = SimpleNamespace(env=SimpleNamespace(mirror=maps))
    torch.manual_seed(0)
    lin = torch.nn.Linear(58, 14)

    def actor(td):
        return torch.tanh(lin(td["policy"]))

    obs = torch.randn(6, 58, requires_grad=True)
    b = 4  # rows 4, 5 stand for augmented extras beyond the original batch: not part of the loss
    batch = SimpleNamespace(observations=TensorDict({"policy": obs, "critic": obs}, batch_size=[6]))
    sym = PaperSymmetry(env=venv, data_augmentation_func=mirror_augmentation, use_mirror_loss=True,
                        mirror_loss_coeff=0.001)
    loss = sym.compute_loss(actor, batch, b)
    with torch.no_grad():
        s = obs[:b]
        expected = (torch.tanh(lin(s)) - maps.mirror_action(torch.tanh(lin(maps.mirror_observation(s))))).abs().sum()
    assert loss.item() == pytest.approx(expected.item(), rel=1e-6)
    # gradient flows through both halves: check each half alone moves the loss
    loss.backward()
    assert lin.weight.grad is not None and lin.weight.grad.abs().sum() > 0
    assert obs.grad is None  # observations are detached
    g_both = lin.weight.grad.clone()
    lin.weight.grad = None
    (torch.tanh(lin(obs[:b].detach())) - maps.mirror_action(torch.tanh(lin(maps.mirror_observation(obs[:b].detach()))))
     .detach()).abs().sum().backward()
    assert not torch.allclose(lin.weight.grad, g_both)  # one side alone gives another gradient
    off = PaperSymmetry(env=venv, data_augmentation_func=mirror_augmentation, use_mirror_loss=False,
                        mirror_loss_coeff=0.0)
    batch = SimpleNamespace(observations=TensorDict({"policy": obs, "critic": obs}, batch_size=[6]))
    assert not off.compute_loss(actor, batch, b).requires_grad


@pytest.mark.slow
def test_periodic_evaluation_is_the_protocol_and_leaves_training_untouched(tmp_path):
    """runner.eval_every: the last point equals the protocol run on the saved policy, and a run
    with the evaluations trains exactly the weights of a run without them."""
    import json

    import torch
    from conftest import tiny_config

    from hopftrack.evaluate.protocol import evaluate
    from hopftrack.learn.policy import load_policy
    from hopftrack.learn.trainer import Trainer

    def train(cfg, out):
        t = Trainer(cfg, str(out), quiet=True, evaluate=evaluate)
        try:
            t.train()
        finally:
            t.close()
        return t

    with pytest.raises(UsageError, match="eval_every needs the evaluation protocol"):
        Trainer(tiny_config(**{"runner.eval_every": 1}), str(tmp_path / "none"), quiet=True)
    plain = train(tiny_config(), tmp_path / "plain")
    cfg = tiny_config(**{"runner.eval_every": 1, "runner.eval_speeds": [0.3, 0.9], "runner.eval_seconds": 0.5})
    evald = train(cfg, tmp_path / "eval")
    for a, b in zip(plain.alg.actor.state_dict().values(), evald.alg.actor.state_dict().values()):
        assert torch.equal(a, b)
    hist = json.load(open(tmp_path / "eval" / "history.json"))
    assert [("eval_tracking_error" in h) for h in hist] == [True] * len(hist)
    ref = evaluate(load_policy(str(tmp_path / "eval")), speeds=[0.3, 0.9], seconds=0.5)
    assert hist[-1]["eval_tracking_error"] == pytest.approx(ref["tracking_error"], abs=1e-12)
    assert hist[-1]["eval_per_speed"] == pytest.approx([s["tracking_error"] for s in ref["speeds"]], abs=1e-12)
    assert all("eval_tracking_error" not in h for h in json.load(open(tmp_path / "plain" / "history.json")))


def test_eval_speeds_must_be_commanded_speeds():
    from conftest import tiny_config

    from hopftrack.config import ConfigError

    with pytest.raises(ConfigError, match="outside env.command.speed_range"):
        tiny_config(**{"runner.eval_every": 5, "runner.eval_speeds": [1.4], "env.command.speed_range": [0.2, 1.2]})
    tiny_config(**{"runner.eval_every": 0, "runner.eval_speeds": [1.4], "env.command.speed_range": [0.2, 1.2]})


def test_configure_writes_the_same_weights_with_changed_env_settings(tiny_policy, tmp_path, cli):
    """`hopftrack configure`: a new policy folder with the source's weights byte for byte, the
    changed env settings in its tree (loaded back as such), the source and changes recorded;
    a change of the observation layout, a non-empty --out, no change, a bad value or a folder
    that is no policy: one line, exit 2, nothing written."""
    from hopftrack.learn.policy import load_policy

    out = tmp_path / "configured"
    r = cli("configure", "--policy", tiny_policy, "--out", out, "--env.command.speed_integral_gain", "2",
            "--env.action.heading_correction_tau", "0.1")
    assert r.returncode == 0, r.stderr
    with open(os.path.join(tiny_policy, "policy.safetensors"), "rb") as a, open(out / "policy.safetensors", "rb") as b:
        assert a.read() == b.read()
    p = load_policy(str(out))
    assert p.config.env.command.speed_integral_gain == 2.0 and p.config.env.action.heading_correction_tau == 0.1
    src = load_policy(tiny_policy)
    assert p.config.replace(**{"env.command.speed_integral_gain": 0.0, "env.action.heading_correction_tau": 0.0}) \
        == src.config
    with open(out / "config.json") as f:
        meta = json.load(f)
    assert meta["configured"]["changes"]["env.command.speed_integral_gain"] == [0.0, 2.0]
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o777 & ~umask  # not the private mode of a temp folder
    obs = np.random.default_rng(0).normal(size=(4, 58))
    np.testing.assert_array_equal(p(obs), src(obs))  # the same actor
    for args in (["--out", out, "--env.command.speed_integral_gain", "1"],  # --out not empty
                 ["--out", tmp_path / "x", "--env.observation.speed_error_ema", "[0.5]"],  # layout
                 ["--out", tmp_path / "x"],  # nothing to change
                 ["--out", tmp_path / "x", "--env.command.speed_integral_gain", "-1"],
                 ["--out", tmp_path / "x", "--policy", str(tmp_path), "--env.command.speed_integral_gain", "1"]):
        r = cli("configure", *([] if "--policy" in args else ["--policy", tiny_policy]), *args)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "x").exists()
    assert sorted(os.listdir(tmp_path)) == ["configured"]  # no temporary folder left behind


@pytest.mark.slow
def test_range_suite_reports_the_maxima_with_and_without_the_start(tiny_policy):
    """`eval --suite range`: every row carries the maxima over the whole run and after the start,
    the latter never larger; the table shows both, and a step response for each ordered pair."""
    from hopftrack.evaluate.speed_range import range_suite, range_table
    from hopftrack.learn.policy import load_policy

    res = range_suite(load_policy(tiny_policy), seconds=2.5, hold=0.5)
    rows = res["protocol"]["speeds"]
    lo, hi = load_policy(tiny_policy).config.env.command.speed_range
    assert [r["target"] for r in rows] == [v for v in (round(0.1 * k, 1) for k in range(16)) if lo <= v <= hi]
    for r in rows:
        assert r["max_roll_after_start"] <= r["max_roll"] and r["max_pitch_after_start"] <= r["max_pitch"]
    table = range_table(res)
    assert "roll, pitch after 2 s" in table
    assert f"{rows[0]['max_roll_after_start']:.3f}, {rows[0]['max_pitch_after_start']:.3f}" in table
    n = len({s["from"] for s in res["steps"]})
    assert len(res["steps"]) == n * (n - 1)


def test_run_policy_records_the_reward_terms_asked_for(tiny_policy):
    """run_policy(reward_terms=...): the series "reward_NAME" are the env's unweighted terms; R_ori
    is exp(-24 |.|), so it lies in (0, 1]; unasked terms are not recorded."""
    import numpy as np

    from hopftrack.evaluate.protocol import run_policy
    from hopftrack.learn.policy import load_policy

    policy = load_policy(tiny_policy)
    s = run_policy(policy, np.array([0.4, 0.8]), 0.3, reward_terms=("ori", "yaw"))
    assert s["reward_ori"].shape == (30, 2) and np.all((s["reward_ori"] > 0) & (s["reward_ori"] <= 1))
    np.testing.assert_array_equal(s["reward_yaw"], np.abs(s["yaw"]))  # R_yaw = |yaw - yaw0|
    assert "reward_vel" not in s and "reward_ori" not in run_policy(policy, np.array([0.4]), 0.1)


def test_run_folder_and_policy_record_versions_commit_command_and_host(tmp_path):
    from hopftrack.runinfo import RUN_INFO, mujoco_mismatch, versions

    _train(tmp_path / "run")
    info = json.loads((tmp_path / "run" / RUN_INFO).read_text())
    (start,) = info["starts"]
    assert start["iteration"] == 0 and start["host"]["cpu_count"] == os.cpu_count() and start["command"]
    assert {"mujoco", "torch", "rsl-rl-lib", "numpy", "python"} <= set(start["versions"])
    assert start["git"] is None or len(start["git"]["commit"]) == 40
    _train(tmp_path / "run", resume=True, steps=256)  # a resumed run adds its start
    assert [s["iteration"] for s in json.loads((tmp_path / "run" / RUN_INFO).read_text())["starts"]] == [0, 2]
    policy = tmp_path / "run" / "policy"
    meta = json.loads((policy / "config.json").read_text())
    assert meta["versions"]["mujoco"] == versions()["mujoco"] and mujoco_mismatch(str(policy)) is None
    meta["versions"]["mujoco"] = "0.0.1"
    (policy / "config.json").write_text(json.dumps(meta))
    assert "trained with MuJoCo 0.0.1" in mujoco_mismatch(str(policy))
    assert mujoco_mismatch(str(tmp_path)) is None  # no config.json (or none recorded): nothing said


def _stored_means_match_actor(trainer) -> list[tuple[int, bool]]:
    """Wraps ``trainer._update``: before each update, whether the rollout's stored action means
    are the learner's actor's now (the data came from the policy the update starts from)."""
    seen, update = [], trainer._update

    def checked(*args):
        st = trainer.alg.storage
        with torch.inference_mode():
            mean = trainer.alg.actor(st.observations[0], stochastic_output=False)
        seen.append((trainer.iteration, torch.equal(mean, st.distribution_params[0][0])))
        return update(*args)

    trainer._update = checked
    return seen


@pytest.mark.parametrize("overlap", [False, True])
def test_overlap_updates_on_the_rollout_of_the_policy_before_the_last_update(tmp_path, overlap):
    """ppo.overlap: the rollout an update learns from was collected while the previous update
    ran, by the policy from before it; except after a checkpoint (the pipeline drains: every
    3rd iteration here) and at the start. Without it, always by the policy being updated."""
    t = Trainer(tiny_config(seed=3, steps=7 * 16 * 8, **{"ppo.overlap": overlap, "runner.save_every": 3}),
                str(tmp_path / "r"), quiet=True)
    try:
        seen = _stored_means_match_actor(t)
        t.train()
    finally:
        t.close()
    fresh = [it for it, same in seen if same]
    assert [it for it, _ in seen] == list(range(7))
    assert fresh == (list(range(7)) if not overlap else [0, 3, 6])  # iterations 0, 3, 6 start after a drain


def test_overlapped_run_is_deterministic_and_resumes_exactly(tmp_path):
    kw = {"ppo.overlap": True, "runner.save_every": 3}
    _, full, lr_full = _train(tmp_path / "a", steps=6 * 16 * 8, **kw)
    _, again, _ = _train(tmp_path / "b", steps=6 * 16 * 8, **kw)
    assert torch.equal(full, again)  # the two threads share no random stream
    _train(tmp_path / "c", steps=3 * 16 * 8, **kw)  # "killed" after the checkpoint of iteration 3
    t, resumed, lr_resumed = _train(tmp_path / "c", resume=True, steps=6 * 16 * 8, **kw)
    assert t.iteration == 6 and lr_resumed == lr_full
    assert torch.equal(full, resumed)
    _, sequential, _ = _train(tmp_path / "d", steps=6 * 16 * 8, **{"runner.save_every": 3})
    assert not torch.equal(full, sequential)


def test_decouple_behavior_makes_the_policy_now_proximal_and_weighs_advantages(tmp_path):
    """Decoupled PPO: after the actor moved away from the one that acted, the stored log-probs
    and distribution are the actor's now and each advantage is scaled by min(1, pi_now / pi_acted);
    with the actor that acted, nothing changes (up to float rounding)."""
    t = Trainer(tiny_config(seed=5), str(tmp_path / "r"), quiet=True)
    try:
        alg = t.alg
        t._collect(alg, t.venv.get_observations(), EpisodeStats())
        st = alg.storage
        old_lp, old_adv = st.actions_log_prob.clone(), st.advantages.clone()
        same = alg.decouple_behavior()
        assert same["behavior_weight"] == pytest.approx(1.0, abs=1e-5)
        assert torch.allclose(st.actions_log_prob, old_lp, atol=1e-5) and torch.allclose(st.advantages, old_adv, atol=1e-5)
        with torch.no_grad():
            for p in alg.actor.parameters():
                p.add_(0.05 * torch.randn_like(p))  # "the update ran meanwhile"
        acted_lp, acted_adv = st.actions_log_prob.clone(), st.advantages.clone()
        out = alg.decouple_behavior()
        with torch.inference_mode():
            obs = st.observations.flatten(0, 1)
            mean = alg.actor(obs)
            std = alg.actor.distribution.std_param
            now = torch.distributions.Normal(mean, std).log_prob(st.actions.flatten(0, 1)).sum(-1)
        assert torch.allclose(st.actions_log_prob.flatten(), now, atol=1e-4)
        assert torch.allclose(st.distribution_params[0].flatten(0, 1), mean)
        w = torch.exp(now - acted_lp.flatten()).clamp(max=1.0)
        assert torch.allclose(st.advantages.flatten(), acted_adv.flatten() * w, atol=1e-5)
        assert 0.0 < out["behavior_weight"] < 1.0 and 0.0 < out["behavior_truncated"] < 1.0
    finally:
        t.close()
