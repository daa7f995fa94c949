"""Loaded artefacts validated as a whole (issue 28, items 2, 3 and 6): weights finite and of the
network's dtype and shape, config sections of the wrong type refused, unknown formats refused,
checkpoint scalars in range, export folders self-contained and equal to their ONNX graph, a NaN
action at run time a failure; and a property test that corrupts saved artefacts byte by byte."""

from __future__ import annotations

import json
import os
import random
import shutil

import numpy as np
import pytest
import torch

from hopftrack.errors import UsageError
from test_reliability import one_line

OBS = np.random.default_rng(0).normal(size=(8, 200)).astype(np.float32)  # cut to the policy's obs size


@pytest.fixture(scope="module")
def export_folder(export_dir):
    return export_dir


def actions(path):
    from hopftrack.learn.policy import load_policy

    p = load_policy(str(path))
    n = p.spec["observation"]["size"] if p.actor is None else p.actor.state_dict()["mlp.0.weight"].shape[1]
    return p(OBS[:, :n])


# ------------------------------------------------------------------------------ policy folders
def _rewrite_policy(src, dst, state=None, meta=None):
    """A copy of policy ``src`` with other weights or config, sealed again (digests match), so
    that only the value checks can refuse it."""
    from safetensors.torch import load_file, save

    from hopftrack.learn.checkpoint import seal

    shutil.copytree(src, dst)
    state = state if state is not None else load_file(os.path.join(src, "policy.safetensors"))
    data = save(state)
    (dst / "policy.safetensors").write_bytes(data)
    meta = meta if meta is not None else json.load(open(os.path.join(src, "config.json")))
    (dst / "config.json").write_text(json.dumps(seal(meta, data)))
    return dst


def _state(tiny_policy):
    from safetensors.torch import load_file

    return load_file(os.path.join(tiny_policy, "policy.safetensors"))


@pytest.mark.parametrize("how, match", [
    ("nan-first-layer", "NaN or inf"), ("nan-normaliser", "NaN or inf"), ("inf-bias", "NaN or inf"),
    ("fp16", "float16"), ("int", "int32"), ("wrong-shape", "the network needs"), ("extra", "unexpected tensor"),
])
def test_bad_weights_are_refused_in_one_line(how, match, tiny_policy, tmp_path, cli):
    s = _state(tiny_policy)
    if how == "nan-first-layer":
        s["mlp.0.weight"][0, 0] = float("nan")
    elif how == "nan-normaliser":
        s["obs_normalizer._mean"][0, 3] = float("nan")
    elif how == "inf-bias":
        s["mlp.0.bias"][1] = float("inf")
    elif how == "fp16":
        s = {k: v.half() if v.is_floating_point() else v for k, v in s.items()}
    elif how == "int":
        s["mlp.0.bias"] = s["mlp.0.bias"].int()
    elif how == "wrong-shape":
        s["mlp.0.bias"] = torch.zeros(s["mlp.0.bias"].shape[0] + 1)
    else:
        s["bogus"] = torch.zeros(1)
    d = _rewrite_policy(tiny_policy, tmp_path / how, state=s)
    line = one_line(cli("eval", "--policy", d, "--seconds", "0.1", "--speeds", "0.4"))
    assert match in line and str(d) in line
    demo = tmp_path / "demo"
    one_line(cli("demo", "--policy", d, "--out", demo, "--seconds-per-step", "0.1", "--eval-seconds", "0.1"))
    assert not demo.exists()  # no plots of a broken policy


@pytest.mark.parametrize("change, match", [
    ({"config": {"env": {"tg": "trot"}}}, "env.tg"),
    ({"config": {"env": 3}}, "env = 3"),
    ({"format": "hopftrack-policy-v9"}, "format 'hopftrack-policy-v9'"),
])
def test_bad_policy_config_is_refused_never_replaced_by_defaults(change, match, tiny_policy, tmp_path, cli):
    from hopftrack.config import deep_merge

    meta = json.load(open(os.path.join(tiny_policy, "config.json")))
    meta = deep_merge(meta, change)
    d = _rewrite_policy(tiny_policy, tmp_path / "p", meta=meta)
    if "format" in change:  # seal() writes today's format: put the unknown one back, digest and all
        m = json.load(open(d / "config.json"))
        (d / "config.json").write_text(json.dumps(m | change))
    assert match in one_line(cli("eval", "--policy", d, "--seconds", "0.1", "--speeds", "0.4"))


def test_a_hand_edited_policy_config_is_refused(tiny_policy, tmp_path, cli):
    d = tmp_path / "p"
    shutil.copytree(tiny_policy, d)
    meta = json.load(open(d / "config.json"))
    meta["config"]["env"]["tg"]["beta"] = 0.7
    (d / "config.json").write_text(json.dumps(meta))
    assert "hopftrack configure" in one_line(cli("eval", "--policy", d, "--seconds", "0.1"))


def test_configure_writes_a_sealed_policy(tiny_policy, tmp_path):
    from hopftrack.learn.policy import configure_policy, load_policy

    configure_policy(tiny_policy, str(tmp_path / "c"), {"env.command.speed_integral_gain": 1.0})
    assert load_policy(str(tmp_path / "c")).config.env.command.speed_integral_gain == 1.0


# ------------------------------------------------------------------------------ checkpoints
def _resave(src, dst, **changes):
    """The checkpoint ``src`` with ``changes``, its digest computed again (so only the value
    checks refuse it)."""
    from hopftrack.learn.integrity import tree_digest

    data = torch.load(src, weights_only=True)
    data.pop("digest")
    data |= changes
    data["digest"] = tree_digest(data)
    torch.save(data, dst)


@pytest.mark.parametrize("changes, match", [
    ({"learning_rate": float("nan")}, "learning_rate nan"),
    ({"learning_rate": -1e-3}, "learning_rate -0.001"),
    ({"iteration": -1}, "iteration -1"),
    ({"iteration": 10 ** 15}, "iteration 1000000000000000"),
])
def test_checkpoint_scalars_out_of_range_are_refused(changes, match, tiny_policy, tmp_path, cli):
    run = tmp_path / "run"
    shutil.copytree(os.path.dirname(tiny_policy), run)
    _resave(run / "checkpoint.pt", run / "checkpoint.pt", **changes)
    os.remove(run / "checkpoint.prev.pt")
    assert match in one_line(cli("train", "--resume", "--out", run))
    assert match in one_line(cli("eval", "--policy", run / "checkpoint.pt", "--seconds", "0.1"))


def test_a_checkpoint_with_a_nan_weight_is_refused(tiny_policy, tmp_path):
    from hopftrack.learn.checkpoint import load_checkpoint

    ck = torch.load(os.path.join(os.path.dirname(tiny_policy), "checkpoint.pt"), weights_only=True)
    ck["critic"]["mlp.0.bias"][0] = float("nan")
    _resave(os.path.join(os.path.dirname(tiny_policy), "checkpoint.pt"), tmp_path / "c.pt", critic=ck["critic"])
    with pytest.raises(UsageError, match="critic"):
        load_checkpoint(str(tmp_path / "c.pt"))


# ------------------------------------------------------------------------------ export folders
def _edit_spec(export_folder, dst, edit):
    shutil.copytree(export_folder, dst)
    spec = json.load(open(dst / "controller.json"))
    edit(spec)
    (dst / "controller.json").write_text(json.dumps(spec))
    return dst


@pytest.mark.parametrize("how, match", [
    ("outside", "must be a file name inside"),
    ("symlink-out", "leads outside"),
    ("tg-nan", "is not a finite number"),
    ("other-config", "differs from the metadata"),
    ("huge-int", "not valid JSON"),
])
def test_an_export_folder_that_is_not_self_consistent_is_refused(how, match, export_folder, tmp_path, cli):
    def edit(spec):
        if how == "outside":
            spec["onnx"]["file"] = "../actor.onnx"
        elif how == "symlink-out":
            spec["onnx"]["file"] = "link.onnx"
        elif how == "tg-nan":
            box = spec["control"]["tg"] if "tg" in spec["control"] else spec["control"]
            key = next(k for k, v in box.items() if isinstance(v, float))
            box[key] = float("nan")
        elif how == "other-config":
            spec["config"]["env"]["tg"]["beta"] = 0.7

    d = _edit_spec(export_folder, tmp_path / "e", edit)
    if how == "symlink-out":
        shutil.copy(d / "actor.onnx", tmp_path / "elsewhere.onnx")
        (d / "link.onnx").symlink_to(tmp_path / "elsewhere.onnx")
    if how == "huge-int":
        (d / "controller.json").write_text('{"format": ' + "1" * 5000 + "}")
    assert match in one_line(cli("eval", "--policy", d, "--seconds", "0.1", "--speeds", "0.4"))


@pytest.mark.parametrize("how", ["input-name", "output-shape"])
def test_an_onnx_graph_unlike_controller_json_is_one_line(how, export_folder, tmp_path, cli):
    import onnx

    from hopftrack.deploy.export import file_sha256

    d = tmp_path / "e"
    shutil.copytree(export_folder, d)
    model = onnx.load(str(d / "actor.onnx"))
    spec = json.load(open(d / "controller.json"))
    if how == "input-name":
        spec["onnx"]["input"] = "observations"  # controller.json and its metadata agree, the graph does not
    else:
        spec["action"]["size"] = 13
    onnx.helper.set_model_props(model, {k: json.dumps(v) for k, v in spec.items() if k != "verification"})
    onnx.save(model, str(d / "actor.onnx"))
    spec["verification"]["actor_sha256"] = file_sha256(str(d / "actor.onnx"))
    (d / "controller.json").write_text(json.dumps(spec))
    line = one_line(cli("eval", "--policy", d, "--seconds", "0.1", "--speeds", "0.4"))
    assert "the graph's" in line or "sizes" in line


def test_init_from_an_export_folder_is_one_line(export_folder, cli, tmp_path):
    line = one_line(cli("train", "--out", tmp_path / "r", "--init_from", export_folder, "--steps", "128",
                        "--env.num_envs", "16", "--ppo.num_steps_per_env", "8", "--ppo.num_mini_batches", "2",
                        "--policy.hidden_dims", "32,32"))
    assert "export (ONNX)" in line and not (tmp_path / "r").exists()


# ------------------------------------------------------------------------------ NaN actions at run time
def test_a_nan_action_stops_the_episode_and_is_a_failure_in_every_metric(tiny_policy, capsys):
    from hopftrack.evaluate.protocol import evaluate
    from hopftrack.learn.policy import load_policy

    policy = load_policy(tiny_policy)
    real = policy.__call__

    class Broken(type(policy)):
        def __call__(self, obs):
            a = real(obs)
            a[1, 3] = np.nan  # the second target's env only
            return a

    policy.__class__ = Broken
    res = evaluate(policy, speeds=[0.4, 0.6], seconds=0.2)
    bad, good = res["speeds"][1], res["speeds"][0]
    assert bad["fell"] and bad["policy_failed"] and np.isnan(bad["tracking_error"]) and np.isnan(bad["yaw_deviation"])
    assert np.isfinite(good["tracking_error"]) and not good.get("policy_failed")
    assert res["falls"] >= 1 and res["policy_failures"] == 1 and np.isnan(res["tracking_error"])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NaN or inf action" in err[0] and "0.6 m/s" in err[0]


# ------------------------------------------------------------------------------ property: random corruption
def _flip(path, rng):
    data = bytearray(open(path, "rb").read())
    i = rng.randrange(len(data))
    data[i] ^= rng.randrange(1, 256)
    open(path, "wb").write(bytes(data))
    return i


def _corruption_cases(n):
    return list(range(n))


@pytest.mark.parametrize("artefact", ["policy", "checkpoint", "export"])
def test_random_byte_corruption_is_refused_or_changes_nothing(artefact, tiny_policy, export_folder, tmp_path):
    """Flips one random byte (seeds 0..N-1) of a saved artefact's files; loading it must be a
    one-line refusal (UsageError) or give exactly the original actions, never other numbers."""
    from hopftrack.learn.checkpoint import load_checkpoint

    src = {"policy": tiny_policy, "checkpoint": os.path.join(os.path.dirname(tiny_policy), "checkpoint.pt"),
           "export": export_folder}[artefact]
    files = {"policy": ["policy.safetensors", "config.json"], "checkpoint": [""],
             "export": ["controller.json", "actor.onnx"]}[artefact]
    want = actions(src)
    outcomes = {"refused": 0, "same": 0}
    for seed in range(30):
        rng = random.Random(seed)
        d = tmp_path / f"{artefact}-{seed}"
        if artefact == "checkpoint":
            shutil.copy(src, d)
            target = d
        else:
            shutil.copytree(src, d)
            target = d / files[seed % len(files)]
        at = _flip(target, rng)
        try:
            if artefact == "checkpoint":
                load_checkpoint(str(d))
            got = actions(d)
        except UsageError as exc:
            assert "\n" not in str(exc) and str(exc), (seed, at)
            outcomes["refused"] += 1
            continue
        assert np.array_equal(got, want), f"seed {seed}: byte {at} of {target} changed the actions silently"
        outcomes["same"] += 1
    assert outcomes["refused"] > 0
