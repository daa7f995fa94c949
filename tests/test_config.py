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
    # controller terms by name
    ("env.control.terms", {"nope": {}}), ("env.control.terms", {"speed_integral": {}}),
    ("env.control.terms", {"speed_integral": {"gain": -1.0}}), ("env.control.terms", {"speed_integral": {"gain": "x"}}),
    ("env.control.terms", {"speed_integral": {"gain": float("nan")}}), ("env.control.terms", {"speed_integral": 2}),
    ("env.control.terms", {"heading_turn": {"gain": 0.5, "bogus": 1}}), ("env.control.terms", "x"),
    ("env.control.terms", {"foot_placement": {"gain": 0.5, "legs": "front"}}),
    ("env.control.terms", {"speed_error_ema": {"taus": [0.2, float("inf")]}}),
    # a term whose field needs the robot's sensors; a switch's true / false given for a number
    ("env.observation.foot_force", 100.0), ("env.observation.foot_force", True), ("env.action.residual_scale", True),
    ("seed", False), ("policy.hidden_dims", [True, 64]), ("env.observation.speed_error_ema", [0.2, False]),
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


def test_replace_never_writes_into_the_values_it_is_given():
    """A section given as a value, then a dotted path into it: the caller's dict stays as it was
    (the evaluations' shared "randomization off" took each condition's settings before)."""
    from hopftrack.evaluate.protocol import EVALUATION_OFF

    off = {"randomization": {}}
    EnvConfig().replace(**off, **{"randomization.friction": (0.4, 0.4)})
    assert off == {"randomization": {}}
    before = dict(EVALUATION_OFF)
    for o in ({"randomization.friction": [0.4, 0.4]}, {"randomization.push_velocity": [1.0, 1.0]}):
        EnvConfig().replace(**(EVALUATION_OFF | o))
    assert EVALUATION_OFF == before and EVALUATION_OFF["randomization"] == {}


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
def test_help_all_shows_every_field_with_its_default_and_a_readable_type(cli):
    r = cli("train", "--help-all")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    for path, field in LEAVES:
        assert f"--{path.replace('_', '-')} " in text, path
        assert f"(default: {json.dumps(default_of(field))})" in text, path
    for raw in ("Literal[", "tuple[", " | None", "``", ":func:", ":class:"):
        assert raw not in text, raw


def test_short_help_lists_sections_and_help_section_shows_one(cli):
    short = cli("train", "--help")
    assert short.returncode == 0 and len(short.stdout.splitlines()) < 80
    assert "--method {original,shaping,symmetry,full}" in short.stdout and "--env.tg.beta" not in short.stdout
    assert " env.tg " in short.stdout and "--help-all" in short.stdout
    tg = cli("train", "--help", "env.tg")
    assert tg.returncode == 0 and "--env.tg.beta FLOAT" in tg.stdout and "--ppo.gamma" not in tg.stdout
    env = cli("train", "--help", "env")
    assert "--env.tg.beta" in env.stdout and "--env.reward.weights.vel" in env.stdout.replace("\n", " ")
    bad = cli("train", "--help", "env.t")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "env.tg" in bad.stderr
    top = cli("--help")
    assert top.returncode == 0 and "``" not in top.stdout and "train" in top.stdout


def test_kebab_and_underscore_spellings_are_the_same_flag():
    from hopftrack import cli as cli_mod

    p = cli_mod.build_parser()
    for argv in (["train", "--init-from", "x", "--env.tg.knee-amplitude", "0.3", "--paper-reward"],
                 ["train", "--init_from", "x", "--env.tg.knee_amplitude", "0.3", "--paper_reward"]):
        args = p.parse_args(cli_mod.normalise_flags(argv))
        assert cli_mod.config_overrides(args) == {"init_from": "x", "env.tg.knee_amplitude": 0.3}
        assert args.paper_reward
    demo = p.parse_args(cli_mod.normalise_flags(["demo", "--seconds_per_step", "2"]))
    assert demo.seconds_per_step == 2.0
    assert cli_mod.normalise_flags(["--a_b=c_d", "v_w", "--", "--e_f"]) == ["--a-b=c_d", "v_w", "--", "--e_f"]


def test_version(cli):
    r = cli("--version")
    assert r.returncode == 0 and r.stdout.startswith("hopftrack ")


def test_dotted_flags_and_config_file_set_fields(cli, tmp_path, monkeypatch):
    from hopftrack import cli as cli_mod

    seen = {}

    class FakeTrainer:  # stop before training: we only check the tree the CLI builds
        def __init__(self, cfg, out, resume=False, evaluate=None, force=False, logger="tensorboard"):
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


# ------------------------------------------------------------------------------- presets: flat, named
def _raw_preset(name):
    from hopftrack.config import PRESETS_DIR

    with open(os.path.join(PRESETS_DIR, f"{name}.json")) as f:
        return json.load(f)


def test_presets_are_flat_one_base_at_most():
    """A preset extends at most one preset, and that one extends none: no chains to follow."""
    from hopftrack.config import presets

    for name in presets():
        base = _raw_preset(name).get("extends")
        if base is not None:
            assert base in presets() and "extends" not in _raw_preset(base), (name, base)


# each preset against the one it was built on before the presets were made flat: the fields it adds
PRESET_STEPS = [
    ("robust", "robust_fp", {"steps": (5_000_000, 2_000_000), "env.action.foot_placement_gain": (0.0, 0.58),
                             "env.action.foot_placement_tau": (0.0, 0.03),
                             "env.action.foot_placement_legs": ("all", "swing")}),
    ("robust_fp", "robust_track", {"env.randomization.latency_steps": ((0, 3), (0, 1)),
                                   "env.action.heading_correction_tau": (0.0, 0.1)}),
    ("robust_track", "robust_level", {"env.reward.weights.roll": (0.0, -3.0), "env.reward.weights.pitch": (0.0, -3.0)}),
    ("robust_level", "robust_range", {"env.tg.start_phase": (0.0, 0.25)}),
]


@pytest.mark.parametrize("base,preset,added", PRESET_STEPS, ids=[p for _, p, _ in PRESET_STEPS])
def test_each_flat_preset_is_its_predecessor_plus_its_own_fields(base, preset, added):
    """robust_range = robust_level + the trot started mid-stride, robust_level = robust_track + the
    trunk-angle terms, robust_track = robust_fp + latency 0-1 and the heading correction,
    robust_fp = robust + the swing-leg foot placement and a 2M budget: written out flat, each tree
    differs from its predecessor's in exactly these fields."""
    from hopftrack.config import load_config_text
    from hopftrack.learn.trainer import changed_fields

    a = TrainConfig.build(load_config_text(base), {})
    b = TrainConfig.build(load_config_text(preset), {})
    assert {p: (x, y) for p, x, y in changed_fields(a, b)} == added


def test_a_preset_extends_another_and_bad_extends_are_one_line(tmp_path, monkeypatch):
    """``"extends": PRESET``: the base preset's fields with the preset's own merged over them
    (robust_fp = robust + the foot placement + its budget); an unknown base, a circle or a chain
    deeper than one base is a ConfigError naming the problem. A file of one's own may extend any
    preset (that one's base included)."""
    from hopftrack import config as C
    from hopftrack.config import ConfigError, load_config_text

    robust, fp = load_config_text("robust"), load_config_text("robust_fp")
    assert fp["env"]["randomization"] == robust["env"]["randomization"] and fp["ppo"] == robust["ppo"]
    assert fp["env"]["action"]["foot_placement_legs"] == "swing" and fp["steps"] == 2_000_000
    assert "extends" not in fp
    mine = load_config_text('{"extends": "robust_range", "seed": 3}')
    assert mine == load_config_text("robust_range") | {"seed": 3}
    with pytest.raises(ConfigError, match="extends 'nope', which is not a preset"):
        load_config_text('{"extends": "nope"}')
    (tmp_path / "a.json").write_text('{"extends": "b"}')
    (tmp_path / "b.json").write_text('{"extends": "a"}')
    (tmp_path / "c.json").write_text('{"extends": "d", "seed": 1}')
    (tmp_path / "d.json").write_text('{"extends": "e", "seed": 2}')
    (tmp_path / "e.json").write_text('{"seed": 3}')
    monkeypatch.setattr(C, "PRESETS_DIR", str(tmp_path))
    with pytest.raises(ConfigError, match="in a circle"):
        load_config_text("a")
    with pytest.raises(ConfigError, match="preset 'c' extends 'd', which extends 'e'; a preset may extend only"):
        load_config_text("c")
    assert load_config_text("d") == {"seed": 2}


# ------------------------------------------------------------------------------- recipes
def _shipped(name):
    from hopftrack.learn.policy import POLICIES_DIR

    with open(os.path.join(POLICIES_DIR, name, "config.json")) as f:
        meta = json.load(f)
    return meta, from_saved(meta["config"], name)


def test_every_shipped_policy_has_a_recipe():
    from hopftrack.learn.policy import DEFAULT_POLICY, shipped_policies
    from hopftrack.recipes import load_recipes

    assert sorted(load_recipes()) == shipped_policies()
    assert os.path.basename(DEFAULT_POLICY) == "go1_steer"


@pytest.mark.parametrize("name", ["go1_full", "go1_robust", "go1_robust_fp", "go1_track", "go1_level", "go1_range",
                                  "go1_sense", "go1_steer"])
def test_recipe_builds_the_shipped_policys_tree(name):
    """The recipe's last train step's tree (preset + method, seed, steps, overrides), with its
    configure step's env overrides applied, is the shipped config.json's tree, leaf for leaf,
    except ``init_from``: that names the recipe's step folder (DIR/<step>) where the shipped one
    names the run folder the step stands for (the step's ``was``). The shipped ``configured``
    record holds exactly the configure step's changes, made from the train step's run."""
    from hopftrack.learn.trainer import changed_fields
    from hopftrack.recipes import load_recipes, plan, previous, recipe_config

    recipes = load_recipes()
    meta, shipped = _shipped(name)
    built = recipe_config(recipes, name, "DIR")
    steps = plan(recipes, name)
    last_train = [s for s in steps if s.kind == "train"][-1]
    from_step = shipped.init_from is not None and last_train.init_from_policy is None
    assert [p for p, _, _ in changed_fields(shipped, built)] == (["init_from"] if from_step else [])
    if shipped.init_from is None:
        assert last_train.init_from is None and built.init_from is None
    elif last_train.init_from_policy is not None:  # a shipped policy's actor: the same name in both trees
        assert built.init_from == shipped.init_from == last_train.init_from_policy
    else:
        source = next(s for s in steps if (s.recipe, s.name) == last_train.init_from)
        assert built.init_from == os.path.join("DIR", source.name)
        assert source.was == shipped.init_from  # the runs/ folder the step stands for
    configure = [s for s in recipes[name].steps if s.kind == "configure"]
    if "configured" in meta:
        (step,) = configure
        got = {k: v[1] for k, v in meta["configured"]["changes"].items()}
        assert got == step.overrides
        assert meta["configured"]["from"] == previous(recipes, step).was
    else:
        assert not configure


def test_recipes_chain_into_each_other_as_recorded():
    """go1_track and go1_level start from go1_robust's own run (runs/robust-ema, go1_robust's
    eval.json names it); go1_range from a seed-1 and go1_robust_fp from a seed-2 robust run, which
    are not shipped (their commands are in the docs)."""
    from hopftrack.recipes import load_recipes, plan

    recipes = load_recipes()
    assert [s.name for s in plan(recipes, "go1_track")] == ["robust_s0", "track_s6", "track_outer"]
    assert [s.name for s in plan(recipes, "go1_level")] == ["robust_s0", "level_s6", "level_outer"]
    assert plan(recipes, "go1_track")[0] is recipes["go1_robust"].steps[0]
    assert [s.name for s in plan(recipes, "go1_range")] == ["robust_s1", "range_s7", "range_outer"]
    with open(os.path.join(os.path.dirname(__file__), "..", "src", "hopftrack", "policies", "go1_robust",
                           "eval.json")) as f:
        assert json.load(f)["policy"] == recipes["go1_robust"].steps[0].was + "/policy"


@pytest.mark.parametrize("name", ["go1_full", "go1_robust_fp", "go1_range"])
def test_dry_run_commands_build_the_recipes_trees(name, cli, tmp_path):
    """`recipe NAME --dry-run` prints commands that, given to `hopftrack train` / `configure`,
    make exactly the recipe's trees (parsed by the CLI's own parser, nothing trained)."""
    import shlex

    from hopftrack import cli as cli_mod
    from hopftrack.recipes import load_recipes, plan, step_configs

    recipes = load_recipes()
    steps = plan(recipes, name)
    out = str(tmp_path / "D")  # need not exist
    cfgs = step_configs(steps, out)
    r = cli("recipe", name, "--dry-run", "--out", out)
    assert r.returncode == 0, r.stderr
    commands = [ln for ln in r.stdout.splitlines() if ln.startswith("hopftrack ")]
    assert len(commands) == len(steps)
    for step, line in zip(steps, commands):
        args = cli_mod.build_parser().parse_args(cli_mod.normalise_flags(shlex.split(line)[1:]))
        if step.kind == "train":
            cfg, _ = cli_mod.train_config(args)
            assert cfg == cfgs[step.name] and args.out == f"{out}/{step.name}"
        else:
            assert args.command == "configure" and cli_mod.config_overrides(args) == step.overrides
            assert args.out == f"{out}/{step.name}"
    assert r.stdout.splitlines()[-1].startswith(f"# then {out}/policy: a copy of ")


def test_recipe_cli_lists_and_refuses_bad_input_in_one_line(cli, tmp_path):
    from hopftrack.recipes import load_recipes

    r = cli("recipe", "--list")
    assert r.returncode == 0
    for name in load_recipes():
        assert any(line.startswith(name + " ") for line in r.stdout.splitlines()), name
    assert "robust_s1 -> range_s7 -> range_outer" in r.stdout
    f = tmp_path / "file"
    f.write_text("x")
    for argv, msg in [(("recipe", "nope", "--out", tmp_path / "o"), "unknown recipe 'nope'"),
                      (("recipe",), "give a recipe name"),
                      (("recipe", "go1_full"), "give --out DIR"),
                      (("recipe", "go1_full", "--out", f), "is a file, not a folder"),
                      (("recipe", "go1_full", "--out", f / "sub"), "so the folder cannot be created"),
                      (("recipe", "go1_full", "--out", tmp_path / "o", "--threads", "0"), "--threads 0"),
                      (("recipe", "--list", "go1_full"), "--list takes no recipe name")]:
        r = cli(*argv)
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1, (argv, r.stderr)
    assert not (tmp_path / "o").exists()


BAD_RECIPES = [
    ({"r": {"about": "", "steps": []}}, "non-empty list"),
    ({"r": {"steps": [{"name": "a", "configure": {"env.command.speed_integral_gain": 2}}]}}, "needs an earlier step"),
    ({"r": {"steps": [{"name": "a", "train": {"preset": "nope", "seed": 0, "steps": 1}}]}}, "'nope' is not a preset"),
    ({"r": {"steps": [{"name": "a", "train": {"preset": "robust", "seed": 0, "steps": 1, "init_from": "b"}}]}},
     "not an earlier step of r"),
    ({"r": {"steps": [{"name": "a", "train": {"preset": "robust", "seed": 0, "steps": 1, "init_from": "runs/x"}}]}},
     "not an earlier step"),
    ({"r": {"steps": [{"name": "a", "train": {"preset": "robust", "seed": -1, "steps": 1}}]}}, "seed must be"),
    ({"r": {"steps": [{"name": "a", "train": {"preset": "robust", "seed": 0, "steps": 1, "overrides": {"seed": 2}}}]}},
     "give seed as the train step's own key"),
    ({"r": {"steps": [{"name": "policy", "train": {"preset": "robust", "seed": 0, "steps": 1}}]}}, "and not 'policy'"),
    ({"r": {"steps": [{"name": "a", "train": {"preset": "robust", "seed": 0, "steps": 1}}]},
      "s": {"steps": [{"name": "a", "train": {"preset": "robust", "seed": 0, "steps": 1}}]}}, "already a step of r"),
    ({"r": {"steps": [{"name": "a", "train": {"preset": "robust", "seed": 0, "steps": 1, "init_from": "s:b"}}]},
      "s": {"steps": [{"name": "b", "train": {"preset": "robust", "seed": 0, "steps": 1, "init_from": "r:a"}}]}},
     "in a circle"),
    ({"r": {"steps": [{"name": "a", "train": {"preset": "robust", "seed": 0, "steps": 1, "init_from": "s:b"}}]}},
     "s:b is not a train step"),
    ({"r": {"steps": [{"name": "a", "train": {"preset": "robust", "seed": 0, "steps": 1}},
                      {"name": "b", "configure": {"ppo.gamma": 0.9}}]}}, "env settings"),
]


@pytest.mark.parametrize("data,msg", BAD_RECIPES)
def test_bad_recipe_data_is_one_line(data, msg):
    from hopftrack.recipes import parse_recipes

    with pytest.raises(ConfigError) as e:
        parse_recipes(data)
    assert msg in str(e.value) and "\n" not in str(e.value), str(e.value)


def _tiny_recipes():
    from conftest import TINY

    from hopftrack.recipes import parse_recipes

    ov = {k: v for k, v in TINY.items() if k != "steps"}
    return parse_recipes({"tiny": {"about": "two tiny trainings and a configure", "steps": [
        {"name": "a", "train": {"preset": "go1_full", "seed": 3, "steps": TINY["steps"], "overrides": ov}},
        {"name": "b", "train": {"preset": "go1_full", "seed": 4, "steps": TINY["steps"], "overrides": ov,
                                "init_from": "a"}},
        {"name": "c", "configure": {"env.command.speed_integral_gain": 2.0}}]}})


def _weights(folder):
    from safetensors.numpy import load_file

    return load_file(os.path.join(folder, "policy.safetensors"))


@pytest.mark.slow
def test_recipe_runs_its_steps_resumes_a_killed_one_and_skips_finished_ones(tmp_path, monkeypatch):
    """A tiny recipe (train, fine-tune from it, configure) run whole, and run again after a kill
    in its second step: the killed step resumes from its checkpoint, the finished one is skipped,
    and the final policy (DIR/policy, the configure step's) has the same weights as the
    uninterrupted run's; a third run trains nothing. A step folder holding a run of other
    settings is refused in one line, before anything is trained."""
    from hopftrack.learn import trainer as T
    from hopftrack.learn.policy import load_policy
    from hopftrack.recipes import run_recipe

    recipes = _tiny_recipes()
    whole = tmp_path / "whole"
    assert run_recipe(recipes, "tiny", str(whole), log=lambda m: None) == str(whole / "policy")
    assert load_policy(str(whole / "policy")).config.env.command.speed_integral_gain == 2.0
    assert load_policy(str(whole / "policy")).config.init_from == str(whole / "a")
    ref = _weights(whole / "policy")
    assert set(ref) and all(np.array_equal(ref[k], _weights(whole / "c")[k]) for k in ref)

    killed = tmp_path / "killed"
    save, calls = T.Trainer.save, []

    def save_then_kill(self):
        save(self)
        calls.append(self.out_dir)
        if self.out_dir.endswith("/b"):
            raise KeyboardInterrupt

    monkeypatch.setattr(T.Trainer, "save", save_then_kill)
    with pytest.raises(KeyboardInterrupt):
        run_recipe(recipes, "tiny", str(killed), log=lambda m: None)
    monkeypatch.setattr(T.Trainer, "save", save)
    assert not (killed / "policy").exists()
    from hopftrack.recipes import dry_run

    shown = dry_run(recipes, "tiny", str(killed))
    assert "# 1. a: done: skipped" in shown and "# 2. b: started (iteration 1 of 2): resumes" in shown
    assert f"--out {killed / 'b'} --resume" in shown and "# 3. c\n" in shown
    logs = []
    run_recipe(recipes, "tiny", str(killed), log=logs.append)
    assert "a: done before, skipped" in logs[0] and "--resume" in logs[1] and "iteration 1 of 2" in logs[1]
    got = _weights(killed / "policy")
    assert all(np.array_equal(ref[k], got[k]) for k in ref)

    monkeypatch.setattr(T.Trainer, "train", lambda self: pytest.fail("a finished recipe trains nothing"))
    logs.clear()
    monkeypatch.chdir(tmp_path)  # DIR spelt relative: the same steps
    run_recipe(recipes, "tiny", "killed", log=logs.append)
    assert all("skipped" in line for line in logs) and len(logs) == 3

    from hopftrack.errors import UsageError
    from hopftrack.recipes import parse_recipes

    other = parse_recipes({"tiny": {"steps": [
        {"name": "a", "train": {"preset": "go1_full", "seed": 5, "steps": 256, "overrides": {}}}]}})
    before = sorted(os.listdir(killed / "a"))
    with pytest.raises(UsageError, match=r"holds a run with seed=3, not the recipe's 5; give another --out"):
        run_recipe(other, "tiny", str(killed), log=lambda m: None)
    assert sorted(os.listdir(killed / "a")) == before


def test_docs_training_md_holds_the_generated_recipes_table():
    from hopftrack.recipes import load_recipes, markdown_table

    with open(os.path.join(os.path.dirname(__file__), "..", "docs", "training.md")) as f:
        assert markdown_table(load_recipes()) in f.read(), "paste `hopftrack recipe --list --markdown` into docs/training.md"
