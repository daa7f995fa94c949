"""hopftrack sweep on a local Ray cluster (tiny budget): result files, resume, bad input; and the
training changes the sweep searches or the speed work made: lr bounds, the mirror loss's reused
forward pass, torch threads per phase, the TG box fields."""

import json
import os

import pytest
import torch
from conftest import tiny_config

from hopftrack.errors import UsageError

#: 3 trials x 2 seeds of 2 tiny iterations, 0.3 s of protocol per target
TINY_SWEEP = ["--trials", "3", "--seeds", "2", "--steps", "256", "--env.num_envs", "16", "--ppo.num_steps_per_env", "8",
              "--ppo.num_learning_epochs", "2", "--policy.hidden_dims", "32,32", "--eval-seconds", "0.3",
              "--params", "ppo.desired_kl,ppo.num_mini_batches,env.reward.c_gain,policy.init_std"]


@pytest.mark.slow
def test_sweep_on_local_ray_writes_results_and_a_rerun_resumes(cli, tmp_path):
    from hopftrack.experiments.sweep import run_seed
    from hopftrack.experiments.sweep_space import base_point, plan_space, trial_config
    from hopftrack.learn.config import TrainConfig

    out = tmp_path / "sweep"
    r = cli("sweep", "--out", out, *TINY_SWEEP)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("trial ")]
    assert len(lines) == 3 and all("tracking error" in ln and "yaw" in ln for ln in lines)
    per_seed = [ln for ln in r.stdout.splitlines() if ln.startswith("  trial ") and "seed 0 (1/2)" in ln]
    assert len(per_seed) == 3  # a line as each trial's first seed is done
    res = json.loads((out / "sweep.json").read_text())
    assert res["trials_finished"] == 3 and not res["failed"] and not res["interrupted"]
    errors = [t["tracking_error"] for t in res["trials"]]
    assert errors == sorted(errors) and res["best"]["trial_id"] == res["trials"][0]["trial_id"]
    for t in res["trials"]:
        assert [s["seed"] for s in t["seeds"]] == [0, 1]
        assert all(s["env_steps"] == 256 for s in t["seeds"])  # exactly --steps
        assert t["tracking_error"] == pytest.approx(sum(s["tracking_error"] for s in t["seeds"]) / 2)
        assert len(t["per_speed"]) == 6 and "yaw_deviation" in t
        assert "runtime_resources" in t["code"]  # the worker ran the shipped package (runtime_env py_modules)
    base = TrainConfig.build({}, {"steps": 256, "env.num_envs": 16, "ppo.num_steps_per_env": 8,
                                  "ppo.num_learning_epochs": 2, "policy.hidden_dims": [32, 32]})
    space = plan_space(base, ["env.num_envs", "ppo.num_steps_per_env", "ppo.num_learning_epochs",
                              "policy.hidden_dims"], [p for p in TINY_SWEEP[-1].split(",")], [])
    by_params = {json.dumps(t["params"], sort_keys=True): t for t in res["trials"]}
    assert json.dumps(base_point(space, base), sort_keys=True) in by_params  # trial 1 = the base configuration
    assert set(res["importance"]) <= {p.name for p in space} and res["importance"]
    md = (out / "sweep.md").read_text()
    assert "## Best settings" in md and "## Parameter importance" in md and res["best"]["trial_id"] in md
    best_cfg = json.loads((out / "best_config.json").read_text())
    assert TrainConfig.build(best_cfg).ppo.desired_kl == res["best"]["params"]["ppo.desired_kl"]
    # what came back through Ray is what this process computes for the same seed
    worker = base.replace(**{"env.physics.nthread": 1, "runner.torch_threads": 1, "runner.save_every": 10 ** 9})
    here = run_seed(trial_config(worker, res["best"]["params"], 0), 0.3)
    assert here["tracking_error"] == res["best"]["seeds"][0]["tracking_error"]
    # the same command again: resumed, nothing retrained
    def trial_dirs():
        return sorted(d for d in os.listdir(out / "tune") if d.startswith("sweep_trial_"))

    before = trial_dirs()
    assert len(before) == 3
    # a planted pickle in Tune's folder is never unpickled: the rerun resumes from trials.json
    import pickle

    planted = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (open, (str(planted), "w"))

    for name in ("tuner.pkl", "trainable.pkl"):
        (out / "tune" / name).write_bytes(pickle.dumps(Payload()))
    again = cli("sweep", "--out", out, *TINY_SWEEP)
    assert not planted.exists()
    assert again.returncode == 0, again.stderr
    assert "3 of 3 trials already finished" in again.stdout
    assert not [ln for ln in again.stdout.splitlines() if ln.startswith("trial ")]
    assert trial_dirs() == before  # no new trial
    res2 = json.loads((out / "sweep.json").read_text())
    assert [t["trial_id"] for t in res2["trials"]] == [t["trial_id"] for t in res["trials"]]
    # another sweep in the same folder is refused, nothing touched
    other = cli("sweep", "--out", out, *TINY_SWEEP[:3], "3", *TINY_SWEEP[4:])  # --seeds 3
    assert other.returncode == 2 and "other settings" in other.stderr and len(other.stderr.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("args", [
    ("--trials", "0"),
    ("--seeds", "0"),
    ("--params", "nope"),
    ("--params", ""),
    ("--params", "ppo.desired_kl,,rollout"),
    ("--params", "ppo.desired_kl", "--ppo.desired_kl", "0.02"),  # searched and fixed
    ("--steps", "300", "--env.num_envs", "16", "--ppo.num_steps_per_env", "8"),  # not whole iterations
    ("--steps", "1000"),  # no rollout choice divides it
    ("--eval-seconds", "inf"),
    ("--out", "/proc/hopftrack-sweep"),
    ("--config", "{not json"),
    ("--config", '{"seed": 1}'),
    ("--ppo.learning_rate_min", "0.5"),
    ("--cpus-per-trial", "0"),
    ("--concurrency", "0"),
    ("--method", "magic"),
    ("--trials", "x"),
    ("--address", "127.0.0.1:1"),  # nothing listens there
    ("--address", "somewhere"),
])
def test_sweep_bad_input_is_one_line_exit_2_nothing_created(args, cli, tmp_path):
    out = tmp_path / "sweep"
    r = cli("sweep", "--out", out, "--steps", "16000", *args)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()


def test_plan_space_fixes_flagged_params_and_keeps_steps_exact():
    from hopftrack.experiments.sweep_space import ROLLOUTS, SPACE, plan_space, space_table, trial_config
    from hopftrack.learn.config import TrainConfig

    base = TrainConfig.build({})
    notes: list[str] = []
    space = plan_space(base, ["ppo.entropy_coef", "policy.hidden_dims"], None, notes)
    names = [p.name for p in space]
    assert "ppo.entropy_coef" not in names and "policy.width" not in names and "policy.depth" not in names
    assert len(notes) == 3 and len(space) == len(SPACE) - 3
    rollout = next(p for p in space if p.name == "rollout")
    assert rollout.choices == ROLLOUTS  # all divide 800,000
    for c in ROLLOUTS:  # every rollout x mini-batch choice trains exactly 800k steps
        for mb in next(p for p in space if p.name == "ppo.num_mini_batches").choices:
            cfg = trial_config(base, {"rollout": c, "ppo.num_mini_batches": mb}, 0)
            assert cfg.iterations * cfg.samples_per_iteration == 800_000
    small = plan_space(base.replace(steps=3200), [], ["rollout"], notes)
    assert small[0].choices == ("32x50", "64x25", "64x50", "128x25")  # 100x20 = 2000 does not divide 3200
    cfg = trial_config(base, {"policy.width": 64, "policy.depth": 3, "tg.amplitude_max": 0.42,
                              "tg.period_min": 0.2}, 5)
    assert cfg.policy.hidden_dims == (64, 64, 64) and cfg.seed == 5
    assert cfg.env.tg.box.amplitude_range[1] == pytest.approx(0.42)
    assert cfg.env.tg.box.period_range == pytest.approx((0.2, base.env.tg.box.period_range[1]))
    with pytest.raises(UsageError, match="fixed"):
        plan_space(base, ["env.reward"], ["env.reward.c_gain"], [])
    from hopftrack.experiments import sweep_space

    assert space_table() in sweep_space.__doc__, "the module's table: paste space_table()"
    doc = os.path.join(os.path.dirname(__file__), "..", "docs", "sweep.md")
    assert space_table() in open(doc).read(), "docs/sweep.md: paste hopftrack.experiments.sweep_space.space_table()"


# ----------------------------------------------------------------------------- learning-rate bounds
def _train(tmp, name, **kw):
    from hopftrack.learn.trainer import Trainer

    t = Trainer(tiny_config(method="full", seed=1, **kw), str(tmp / name), quiet=True)
    try:
        t.train()
    finally:
        t.close()
    return t, torch.cat([p.detach().flatten() for p in t.alg.actor.parameters()])


@pytest.mark.slow
def test_lr_bounds_our_rule_equals_rsl_rls_and_the_bounds_hold(tmp_path, monkeypatch):
    from hopftrack.learn import ppo

    steps = 6 * 16 * 8
    for kl in (0.3, 1e-6):  # the rate climbs to the ceiling / falls to the floor
        native, p_native = _train(tmp_path, f"n{kl}", steps=steps, **{"ppo.desired_kl": kl})
        monkeypatch.setattr(ppo.PMTGPPO, "RSL_RL_BOUNDS", None)  # our rule with rsl_rl's bounds
        ours, p_ours = _train(tmp_path, f"o{kl}", steps=steps, **{"ppo.desired_kl": kl})
        monkeypatch.undo()
        assert [h["learning_rate"] for h in ours.history] == [h["learning_rate"] for h in native.history]
        assert torch.equal(p_native, p_ours)
    t, _ = _train(tmp_path, "ceiling", steps=steps, **{"ppo.desired_kl": 0.3, "ppo.learning_rate_max": 1e-3})
    rates = [h["learning_rate"] for h in t.history]
    assert max(rates) == 1e-3 and rates[-1] == 1e-3
    t, _ = _train(tmp_path, "floor", steps=steps, **{"ppo.desired_kl": 1e-6, "ppo.learning_rate_min": 2e-4})
    rates = [h["learning_rate"] for h in t.history]
    assert min(rates) == 2e-4 and rates[-1] == 2e-4


def test_lr_bounds_are_validated():
    from hopftrack.config import ConfigError

    with pytest.raises(ConfigError, match="ppo.learning_rate_min=0.02 must not exceed ppo.learning_rate_max=0.01"):
        tiny_config(**{"ppo.learning_rate_min": 0.02})
    with pytest.raises(ConfigError, match="ppo.learning_rate_max"):
        tiny_config(**{"ppo.learning_rate_max": 0.0})


# ----------------------------------------------------------------------------- mirror loss, threads
def test_mirror_loss_reuses_the_ppo_forward_same_update(tmp_path, monkeypatch):
    """The reused forward runs the actor on b mirrored rows instead of 2b, and trains the same
    parameters as rsl_rl's two-halves forward up to float rounding."""
    from hopftrack.learn import ppo

    rows: dict[bool, list[int]] = {}
    params = {}
    for reuse in (False, True):
        monkeypatch.setattr(ppo.PaperSymmetry, "reuse_ppo_forward", reuse)
        seen: list[int] = []
        real = ppo.symmetry_loss
        monkeypatch.setattr(ppo, "symmetry_loss", lambda a, m, f, seen=seen, real=real: (seen.append(m.shape[0]), real(a, m, f))[1])
        from hopftrack.learn.trainer import Trainer

        t = Trainer(tiny_config(method="full", seed=2, steps=16 * 8), str(tmp_path / f"r{reuse}"), quiet=True)
        calls: list[int] = []
        hook = t.alg.actor.mlp.register_forward_hook(lambda m, i, o, calls=calls: calls.append(i[0].shape[0]))
        try:
            t.train()
        finally:
            hook.remove()
            t.close()
        rows[reuse] = calls
        params[reuse] = torch.cat([p.detach().flatten() for p in t.alg.actor.parameters()])
        assert seen and all(n == 64 for n in seen)  # 128 samples / 2 mini-batches: b = 64 mirrored rows
    # per mini-batch: PPO forward (64) + mirror forward, 128 (both halves) or 64 (mirrored half)
    assert sum(rows[False]) - sum(rows[True]) == 64 * 2 * 2  # 2 epochs x 2 mini-batches x 64 rows saved
    assert torch.allclose(params[False], params[True], atol=1e-6, rtol=0)


def test_torch_threads_auto_rule():
    from hopftrack.learn.trainer import torch_threads_for

    assert torch_threads_for(tiny_config(**{"runner.torch_threads": 3})) == (3, 3)
    spare = max(1, (os.cpu_count() or 1) - 1)  # auto leaves a core to the rest (1 update thread on 2 cores)
    assert torch_threads_for(tiny_config(**{"runner.torch_threads": None, "env.physics.nthread": 2})) == (1, min(2, spare))
    assert torch_threads_for(tiny_config(**{"runner.torch_threads": None, "env.physics.nthread": 64})) == (1, min(64, spare))
    assert torch_threads_for(tiny_config(**{"runner.torch_threads": None, "env.physics.nthread": 1})) == (1, 1)


# ----------------------------------------------------------------------------- the TG box
def test_tg_box_ranges_override_the_named_scaling():
    from hopftrack.config import ConfigError
    from hopftrack.learn.config import TrainConfig

    cfg = TrainConfig.build({}, {"env.tg.amplitude_range": [0.1, 0.42], "env.tg.period_range": [0.2, 0.45]})
    box = cfg.env.tg.box
    assert box.amplitude_range == pytest.approx((0.1, 0.42)) and box.period_range == pytest.approx((0.2, 0.45))
    assert box.amplitude(1.0) == pytest.approx(0.42) and box.period(0.0) == pytest.approx(0.2)
    from hopftrack.control.params import SCALINGS

    plain = TrainConfig.build({})

    assert plain.env.tg.box == SCALINGS[plain.env.tg.scaling]
    for path, bad in (("env.tg.amplitude_range", [0.3, 0.2]), ("env.tg.amplitude_range", [-0.1, 0.3]),
                      ("env.tg.period_range", [0.0, 0.4]), ("env.tg.period_range", [0.2, 9.0])):
        with pytest.raises(ConfigError, match=path.replace(".", r"\.")):
            TrainConfig.build({}, {path: bad})


def test_sweep_records_are_checked_before_a_resume(tmp_path):
    from hopftrack.experiments.sweep import RECORDS, load_records
    from hopftrack.experiments.sweep_space import Param

    space = [Param("ppo.desired_kl", "float", 0.001, 0.1, log=True), Param("ppo.num_mini_batches", "categorical",
                                                                          choices=(2, 4))]
    path = tmp_path / RECORDS
    good = {"trial_id": "a", "params": {"ppo.desired_kl": 0.01, "ppo.num_mini_batches": 4},
            "metrics": {"tracking_error": 0.05}}
    path.write_text(json.dumps([good]))
    assert load_records(str(path), space) == [good]
    for bad in ({**good, "params": {"ppo.desired_kl": 5.0, "ppo.num_mini_batches": 4}},
                {**good, "params": {"ppo.desired_kl": 0.01, "ppo.num_mini_batches": 3}},
                {**good, "metrics": {"tracking_error": "NaN"}}, {**good, "params": {}}, "x"):
        path.write_text(json.dumps([bad]))
        with pytest.raises(UsageError, match="not a record of this sweep"):
            load_records(str(path), space)
    path.write_text("{" + "1" * 5000)
    with pytest.raises(UsageError, match="unreadable"):
        load_records(str(path), space)
