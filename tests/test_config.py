"""The configuration tree: validation of every field (property-based), one-line errors, round trips,
old (v1) policies, the policy carrying its env, CLI flags generated from the tree."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hopftrack.config import ConfigError, Section, default_of, leaf_fields
from hopftrack.env.config import EnvConfig
from hopftrack.learn.config import TrainConfig, from_saved

LEAVES = list(leaf_fields(TrainConfig))
PATHS = [p for p, _ in LEAVES]

HOSTILE = st.one_of(
    st.just(float("nan")), st.just(float("inf")), st.just(-float("inf")), st.just(-1), st.just(0), st.just(-1e300),
    st.just(10 ** 30), st.just(""), st.just("x"), st.just("ab"), st.just([]), st.just([-5]), st.just([0]),
    st.just({}), st.just(None), st.just(True), st.just("Infinity"), st.just("nan"),
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-10 ** 12, max_value=10 ** 12),
    st.text(max_size=8), st.lists(st.integers(-10, 10 ** 6), max_size=4),
)


def _get(cfg, path):
    for k in path.split("."):
        cfg = getattr(cfg, k)
    return cfg


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(PATHS), value=HOSTILE)
def test_every_field_accepts_a_valid_value_or_names_itself_in_one_line(path, value):
    try:
        cfg = TrainConfig.build({}, {path: value})
    except ConfigError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith("config: ")
        assert path in msg or "num_mini_batches" in msg or "env.reward.shaping" in msg, msg
        return
    # accepted: the stored value is finite where numeric, and the tree round-trips exactly
    got = _get(cfg, path)
    for v in (got if isinstance(got, tuple) else (got,)):
        if isinstance(v, float):
            assert math.isfinite(v)
    assert TrainConfig.build(json.loads(cfg.to_json())) == cfg


@settings(max_examples=60, deadline=None)
@given(key=st.text(min_size=1, max_size=10).filter(lambda k: k not in TrainConfig.model_fields and "." not in k))
def test_unknown_key_lists_the_valid_keys(key):
    with pytest.raises(ConfigError) as e:
        TrainConfig.build({key: 1})
    msg = str(e.value)
    assert "unknown key" in msg and "method, seed, steps, init_from, env, ppo, policy, runner" in msg and "\n" not in msg


def test_unknown_nested_key_lists_that_sections_keys():
    with pytest.raises(ConfigError, match=r"unknown key 'env.tg.betta'; valid keys of env.tg: beta, knee_amplitude"):
        TrainConfig.build({"env": {"tg": {"betta": 0.5}}})


# the values an independent review found crashing or silently accepted (issue 8)
REVIEWED = [
    ("ppo.num_mini_batches", 0), ("runner.log_every", 0), ("env.physics.nthread", 0), ("env.physics.nthread", -1),
    ("env.physics.nthread", "x"), ("policy.hidden_dims", "ab"), ("policy.hidden_dims", []),
    ("policy.hidden_dims", [-5]), ("policy.hidden_dims", [0]), ("policy.init_std", float("nan")),
    ("ppo.max_grad_norm", float("nan")), ("ppo.desired_kl", "x"), ("env.reward.c_gain", float("inf")),
    ("env.action.residual_scale", float("nan")), ("ppo.clip_param", -1), ("ppo.num_learning_epochs", -1),
    ("seed", -1), ("seed", 1e20), ("runner.torch_threads", 0),
    # the foot placement, the ab/ad residual scale and fine-tuning (this project's later fields)
    ("env.action.abduction_residual_scale", float("nan")), ("env.action.abduction_residual_scale", -0.1),
    ("env.action.foot_placement_gain", float("inf")), ("env.action.foot_placement_gain", -0.5),
    ("env.action.foot_placement_gain", "x"), ("env.action.foot_placement_tau", 0.005),
    ("env.action.foot_placement_tau", float("nan")), ("env.action.foot_placement_legs", "front"),
    ("env.action.foot_placement_deadband", -1), ("init_from", 5),
    # the integral speed correction
    ("env.command.speed_integral_gain", -1.0), ("env.command.speed_integral_gain", float("nan")),
    ("env.command.speed_integral_limit", 2.0), ("env.command.speed_integral_band", 0.0),
    ("env.command.speed_integral_band", "x"),
    # the trunk-angle terms and the TG's start and amplitude rate
    ("env.reward.tilt_limit", 0.0), ("env.reward.tilt_limit", -0.1), ("env.reward.tilt_limit", float("nan")),
    ("env.reward.weights.roll", float("inf")), ("env.reward.weights.pitch", "x"),
    ("env.tg.start_phase", 1.0), ("env.tg.start_phase", -0.1), ("env.tg.amplitude_rate", -1.0),
    ("env.tg.amplitude_rate", float("nan")), ("env.command.slow_probability", 1.5),
    ("env.command.slow_probability", -0.1), ("env.command.slow_range", [0.3, 0.1]), ("env.command.slow_range", [0.0, 2.0]),
    ("env.tg.start_phase", float("nan")), ("env.tg.start_phase", float("inf")), ("env.tg.start_phase", "x"),
    ("env.tg.amplitude_rate", float("inf")), ("env.tg.amplitude_rate", "x"), ("env.reward.tilt_limit", float("inf")),
    ("env.reward.tilt_limit", "x"), ("env.reward.weights.roll", float("nan")), ("env.reward.weights.pitch", -float("inf")),
    ("env.reward.weights.yaw", float("nan")), ("env.reward.weights.yaw", "x"), ("env.reward.weights.yaw", -1e4),
    ("env.command.slow_probability", float("nan")), ("env.command.slow_probability", "x"),
    ("env.command.slow_range", [float("nan"), 0.1]), ("env.command.slow_range", "x"),
    # the heading correction
    ("env.action.heading_correction_tau", -0.1), ("env.action.heading_correction_tau", 0.005),
    ("env.action.heading_correction_tau", float("nan")), ("env.action.heading_correction_tau", "x"),
    ("env.action.heading_correction_tau", float("inf")), ("env.action.heading_turn_gain", -0.1),
    ("env.action.heading_turn_gain", 11.0), ("env.action.heading_turn_gain", float("nan")),
    ("env.action.heading_turn_gain", "x"), ("env.action.heading_turn_gain", float("inf")),
    ("env.reward.weights.yaw", float("inf")), ("env.command.speed_integral_gain", float("inf")),
    ("env.command.speed_integral_gain", "x"), ("env.command.speed_integral_limit", float("nan")),
    ("env.command.speed_integral_limit", -0.1), ("env.command.speed_integral_band", float("inf")),
]


@pytest.mark.parametrize("path,value", REVIEWED)
def test_reviewed_bad_values_are_refused(path, value):
    with pytest.raises(ConfigError, match=path.replace(".", r"\.")):
        TrainConfig.build({}, {path: value})


@pytest.mark.parametrize("path,value", REVIEWED)
def test_reviewed_bad_values_at_the_cli_exit_2_one_line_nothing_written(path, value, cli, tmp_path):
    out = tmp_path / "run"
    tree: dict = {}
    node = tree
    keys = path.split(".")
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    r = cli("train", "--out", out, "--config", json.dumps(tree))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and path in r.stderr
    assert not out.exists()
    flag = "nan" if isinstance(value, float) and math.isnan(value) else json.dumps(value) if not isinstance(value, str) else value
    r = cli("train", "--out", out, f"--{path}", flag)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()


def test_method_sets_shaping_and_a_contradiction_is_refused():
    assert TrainConfig.build({"method": "original"}).env.reward.shaping is False
    assert TrainConfig.build({"method": "symmetry"}).env.reward.shaping is False
    assert TrainConfig.build({"method": "shaping"}).env.reward.shaping is True
    with pytest.raises(ConfigError, match="contradicts method"):
        TrainConfig.build({"method": "original", "env": {"reward": {"shaping": True}}})


def test_minibatches_must_divide_the_batch():
    with pytest.raises(ConfigError, match="must divide"):
        TrainConfig.build({"ppo": {"num_mini_batches": 3}})


def test_replace_validates_and_keeps_the_rest():
    cfg = EnvConfig()
    new = cfg.replace(**{"tg.beta": 0.6, "num_envs": 3})
    assert new.tg.beta == 0.6 and new.num_envs == 3 and new.reward == cfg.reward
    with pytest.raises(ConfigError, match="tg.beta"):
        cfg.replace(**{"tg.beta": 1.0})
    with pytest.raises(Exception):
        cfg.num_envs = 5  # frozen


def test_every_section_forbids_unknown_keys_and_nan():
    for cls in Section.registry.values():
        assert cls.model_config["extra"] == "forbid" and cls.model_config["allow_inf_nan"] is False


# ------------------------------------------------------------------------------- policies carry their env
V1 = os.path.join(os.path.dirname(__file__), "data", "v1_policy_config.json")


def test_v1_policy_config_migrates_to_the_shipped_tree():
    from hopftrack.learn.policy import load_policy

    with open(V1) as f:
        v1 = json.load(f)
    migrated = from_saved(v1["train"], V1)
    assert migrated == load_policy("go1_full").config  # the shipped config.json is the v2 form of the same run
    assert migrated.env.reward.c_gain == 4.0 and migrated.env.tg.rk4_substeps == 2


def test_old_policy_folder_keeps_loading(tmp_path):
    import shutil

    from hopftrack.learn.policy import POLICIES_DIR, load_policy

    d = tmp_path / "old"
    d.mkdir()
    shutil.copy(os.path.join(POLICIES_DIR, "go1_full", "policy.safetensors"), d)
    shutil.copy(V1, d / "config.json")
    old, new = load_policy(str(d)), load_policy("go1_full")
    obs = np.random.default_rng(0).normal(size=(5, 58))
    np.testing.assert_array_equal(old(obs), new(obs))


def test_rebuilt_env_gives_the_training_envs_observation_for_the_same_state():
    """The env eval / demo / play / export rebuild from the shipped policy's config.json equals
    the env the trainer builds from the same tree (make_env(cfg.env)), observation for observation."""
    from hopftrack.env.locomotion import make_env
    from hopftrack.learn.policy import load_policy

    policy = load_policy()
    train_env = make_env(policy.config.env.replace(**{"num_envs": 4, "physics.nthread": 1}), seed=5)
    eval_env = policy.make_env(seed=9, **{"num_envs": 4, "physics.nthread": 1, "episode.init_joint_noise": 0.0})
    obs = train_env.observation()
    for _ in range(60):  # a walking state
        obs, *_ = train_env.step(policy(obs))
    eval_env.set_state(train_env.get_state())
    np.testing.assert_array_equal(eval_env.observation(), train_env.observation())
    a = policy(train_env.observation())
    o1, r1, *_ = train_env.step(a)
    o2, r2, *_ = eval_env.step(a)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    train_env.close(), eval_env.close()


# ------------------------------------------------------------------------------- the CLI from the tree
def test_help_shows_every_field_with_its_default(cli):
    r = cli("train", "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    for path, field in LEAVES:
        assert f"--{path}" in text, path
        assert f"(default: {json.dumps(default_of(field))})" in text, path


def test_version(cli):
    r = cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("hopftrack ")


def test_dotted_flags_and_config_file_set_fields(cli, tmp_path, monkeypatch):
    from hopftrack import cli as cli_mod

    seen = {}

    class FakeTrainer:  # stop before training: we only check the tree the CLI builds
        def __init__(self, cfg, out, resume=False):
            seen["cfg"] = cfg
            raise cli_mod.UsageError("stop")

    monkeypatch.setattr("hopftrack.learn.trainer.Trainer", FakeTrainer)
    f = tmp_path / "c.json"
    f.write_text(json.dumps({"ppo": {"gamma": 0.99}, "env": {"tg": {"beta": 0.55}}}))
    cli("train", "--out", tmp_path / "r", "--config", f, "--env.tg.knee-amplitude", "0.3",
        "--env.tg.beta=0.6", "--policy.hidden_dims", "64,64", "--num-envs", "32")
    cfg = seen["cfg"]
    assert cfg.ppo.gamma == 0.99 and cfg.env.tg.beta == 0.6 and cfg.env.tg.knee_amplitude == 0.3
    assert cfg.policy.hidden_dims == (64, 64) and cfg.env.num_envs == 32


# ------------------------------------------------------------------------------- docs from the code
def test_docs_env_md_tables_are_generated_from_the_code():
    from hopftrack import docs

    assert docs.main(["--check"]) == 0, "run `python -m hopftrack.docs`"


def test_the_robust_preset_reproduces_go1_robust():
    """`train --config robust` is how go1_robust was trained: the preset pins every setting whose
    default has moved since (the sweep's defaults), so the trees differ only in threads and
    bookkeeping (runner.*, env.physics.nthread)."""
    from hopftrack.config import load_config_text
    from hopftrack.learn.policy import DEFAULT_POLICY
    from hopftrack.learn.trainer import changed_fields

    with open(os.path.join(os.path.dirname(DEFAULT_POLICY), "go1_robust", "config.json")) as f:
        shipped = from_saved(json.load(f)["config"], "go1_robust")
    preset = TrainConfig.build(load_config_text("robust"), {})
    differ = [p for p, _, _ in changed_fields(shipped, preset)]
    assert all(p.startswith("runner.") or p == "env.physics.nthread" for p in differ), differ


def test_a_preset_extends_another_and_bad_extends_are_one_line(tmp_path, monkeypatch):
    """``"extends": PRESET``: the base preset's fields with the preset's own merged over them
    (robust_fp = robust + the foot placement + its budget); an unknown base or a circle is a
    ConfigError naming the problem."""
    from hopftrack import config as C
    from hopftrack.config import ConfigError, load_config_text

    robust, fp = load_config_text("robust"), load_config_text("robust_fp")
    assert fp["env"]["randomization"] == robust["env"]["randomization"] and fp["ppo"] == robust["ppo"]
    assert fp["env"]["action"]["foot_placement_legs"] == "swing" and fp["steps"] == 2_000_000
    assert "extends" not in fp
    with pytest.raises(ConfigError, match="extends 'nope', which is not a preset"):
        load_config_text('{"extends": "nope"}')
    (tmp_path / "a.json").write_text('{"extends": "b"}')
    (tmp_path / "b.json").write_text('{"extends": "a"}')
    monkeypatch.setattr(C, "PRESETS_DIR", str(tmp_path))
    with pytest.raises(ConfigError, match="in a circle"):
        load_config_text("a")


def test_the_robust_fp_preset_reproduces_go1_robust_fp():
    """go1_robust_fp is `train --config robust_fp --seed 2 --init_from RUN`, RUN a
    `--config robust --seed 2` run: the trees differ only in threads and bookkeeping."""
    from hopftrack.config import load_config_text
    from hopftrack.learn.policy import POLICIES_DIR
    from hopftrack.learn.trainer import changed_fields

    with open(os.path.join(POLICIES_DIR, "go1_robust_fp", "config.json")) as f:
        shipped = from_saved(json.load(f)["config"], "go1_robust_fp")
    preset = TrainConfig.build(load_config_text("robust_fp"), {"seed": 2, "init_from": shipped.init_from})
    differ = [p for p, _, _ in changed_fields(shipped, preset)]
    assert all(p.startswith("runner.") or p == "env.physics.nthread" for p in differ), differ
    assert shipped.env.action.foot_placement_legs == "swing" and shipped.init_from is not None


def _shipped_from_preset_and_configure(name: str, preset_name: str, seed: int, configured=None):
    """The shipped policy ``name`` against `train --config PRESET --seed SEED --init_from RUN`
    then `configure --env.command.speed_integral_gain 2` (and the fields of ``configured``, a
    dict path -> value): the trees may differ only in threads and bookkeeping, and config.json
    records the configured changes. Returns the shipped tree."""
    from hopftrack.config import load_config_text
    from hopftrack.learn.policy import POLICIES_DIR
    from hopftrack.learn.trainer import changed_fields

    with open(os.path.join(POLICIES_DIR, name, "config.json")) as f:
        meta = json.load(f)
    shipped = from_saved(meta["config"], name)
    changes = {"env.command.speed_integral_gain": 2.0} | (configured or {})
    assert meta["configured"]["changes"] == {k: [0.0, v] for k, v in changes.items()}
    preset = TrainConfig.build(load_config_text(preset_name), {"seed": seed, "init_from": shipped.init_from})
    preset = preset.replace(**changes)
    differ = [p for p, _, _ in changed_fields(shipped, preset)]
    assert all(p.startswith("runner.") or p == "env.physics.nthread" for p in differ), differ
    return shipped


def test_the_robust_range_preset_and_configure_reproduce_the_shipped_default_policy():
    """The default go1_range is `train --config robust_range --seed 7 --init_from RUN` (RUN a
    `--config robust --seed 1` run), then `configure --env.command.speed_integral_gain 2
    --env.action.heading_turn_gain 0.5`: robust_level (the trunk-angle terms) with the trot
    started mid-stride."""
    from hopftrack.learn.policy import DEFAULT_POLICY

    assert os.path.basename(DEFAULT_POLICY) == "go1_range"
    shipped = _shipped_from_preset_and_configure("go1_range", "robust_range", 7, {"env.action.heading_turn_gain": 0.5})
    assert shipped.init_from.endswith("robust-seed1")
    assert shipped.env.tg.start_phase == 0.25 and shipped.env.action.heading_correction_tau == 0.1
    w = shipped.env.reward.weights
    assert (w.roll, w.pitch, w.yaw) == (-3.0, -3.0, 0.0)


def test_the_robust_track_preset_and_configure_reproduce_go1_track():
    """go1_track (the default before go1_range) is `train --config robust_track --seed 6 --init_from
    RUN` (RUN a `--config robust --seed 0` run: go1_robust's), then `configure
    --env.command.speed_integral_gain 2`."""
    shipped = _shipped_from_preset_and_configure("go1_track", "robust_track", 6)
    assert shipped.env.randomization.latency_steps == (0, 1) and shipped.env.action.heading_correction_tau == 0.1
    w = shipped.env.reward.weights
    assert (w.roll, w.pitch) == (0.0, 0.0)


def test_the_robust_level_preset_and_configure_reproduce_go1_level():
    """go1_level is `train --config robust_level --seed 6 --init_from RUN` (RUN go1_robust's, as for
    go1_track), then the same configure; its reward has the trunk-angle terms."""
    shipped = _shipped_from_preset_and_configure("go1_level", "robust_level", 6)
    w = shipped.env.reward.weights
    assert (w.roll, w.pitch) == (-3.0, -3.0)
    track = _shipped_from_preset_and_configure("go1_track", "robust_track", 6)
    assert track.init_from == shipped.init_from
