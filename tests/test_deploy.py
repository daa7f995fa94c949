"""The deployable controller (``hopftrack export --out``): the folder, the NumPy + ONNX Runtime
runtime in the loop against the PyTorch policy, its imports, eval on the folder, bad folders."""

import filecmp
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

TARGET = 0.6


def _one_line_error(r):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert len(lines) == 1, r.stderr
    return lines[0]


def _runtime(folder):
    """The runtime package copied into ``folder`` (imported from there, not from hopftrack)."""
    import importlib

    sys.path.insert(0, folder)
    try:
        for m in [m for m in sys.modules if m.split(".")[0] == "hopftrack_runtime"]:
            del sys.modules[m]
        mod = importlib.import_module("hopftrack_runtime")
    finally:
        sys.path.remove(folder)
    assert os.path.dirname(mod.__file__) == os.path.join(folder, "hopftrack_runtime")
    return mod


def _env(policy):
    env = policy.make_env(**{"num_envs": 1, "episode.length": 10 ** 6, "episode.init_joint_noise": 0.0,
                             "physics.nthread": 1})
    env.set_target_speed([TARGET])
    return env


def test_export_folder_holds_the_contract(tiny_policy, export_dir):
    import onnx

    from hopftrack.deploy.export import runtime_sources
    from hopftrack.env.observation import ACTION_LAYOUT, OBS_LAYOUT
    from hopftrack.learn.policy import load_policy
    from hopftrack.robot import JOINT_NAMES
    from hopftrack.tg import gait_offsets

    assert sorted(os.listdir(export_dir)) == [".hopftrack", "actor.onnx", "controller.json", "hopftrack_runtime",
                                              "pyproject.toml"]
    assert not [p for p in os.listdir(os.path.dirname(export_dir)) if ".tmp-" in p or ".old-" in p]
    spec = json.load(open(os.path.join(export_dir, "controller.json")))
    policy = load_policy(tiny_policy)
    env = policy.make_env(num_envs=1)
    r, cfg = env.robot, policy.config.env
    assert spec["format"] == "hopftrack-controller-v2"
    assert [(x["name"], x["size"]) for x in spec["observation"]["layout"]] == [(n, k) for n, k, *_ in OBS_LAYOUT]
    assert [(x["name"], x["start"]) for x in spec["action"]["layout"]] == [("residual", 0), ("tg_amplitude", 12),
                                                                          ("tg_period", 13)]
    assert len(spec["action"]["layout"]) == len(ACTION_LAYOUT)
    c = spec["control"]
    assert c["robot"]["joint_order"] == list(JOINT_NAMES)
    np.testing.assert_array_equal(c["robot"]["nominal"], r.nominal)
    np.testing.assert_array_equal(c["robot"]["lower"], r.nominal_joint_range()[0])
    np.testing.assert_array_equal(spec["servo"]["torque_limits"], r.torque_limit())
    assert (spec["servo"]["kp"], spec["servo"]["kd"]) == (cfg.physics.kp, cfg.physics.kd)
    box = cfg.tg.box
    assert [c["tg"]["box"][k] for k in ("a0", "a1", "t0", "t1")] == [box.a0, box.a1, box.t0, box.t1]
    assert c["tg"]["rk4_substeps"] == cfg.tg.rk4_substeps and c["tg"]["beta"] == cfg.tg.beta
    assert c["tg"]["phase_offsets"] == list(gait_offsets(cfg.tg.gait))
    assert c["dt"] == 0.01 and c["speed_range"] == list(cfg.command.speed_range)
    assert set(c["terms"]) == ({"speed_error_ema"} if cfg.observation.speed_error_ema else set())
    assert not os.path.isabs(spec["source"]) and os.sep not in spec["source"]  # no machine paths
    assert spec["config"] == policy.config.to_dict()
    v = spec["verification"]
    assert v["onnx_vs_pytorch_max_abs_action"] <= 1e-5 and v["replay_max_abs_joint_target_rad"] <= 1e-4
    env.close()
    # the ONNX file carries the same contract in its metadata
    props = {p.key: json.loads(p.value) for p in onnx.load(os.path.join(export_dir, "actor.onnx")).metadata_props}
    assert props["observation"] == spec["observation"] and props["control"] == spec["control"]
    assert props["servo"] == spec["servo"] and props["config"] == spec["config"]
    # the runtime is hopftrack's controller package, every module copied as it is
    assert {"core.py", "terms.py", "runtime.py", "hopf.py", "__init__.py"} <= set(runtime_sources())
    for name, src in runtime_sources().items():
        assert filecmp.cmp(os.path.join(export_dir, "hopftrack_runtime", name), src, shallow=False), name


@pytest.mark.slow
def test_runtime_in_the_loop_reproduces_the_pytorch_policy(tiny_policy, export_dir):
    """10 s at 0.6 m/s: the PyTorch policy through LocomotionEnv's step stages, and the same physics
    driven by the exported runtime fed only sensor values; same tracking error, same targets."""
    from hopftrack.deploy.export import sensors
    from hopftrack.env.metrics import tracking_error
    from hopftrack.learn.policy import load_policy

    policy, steps = load_policy(tiny_policy), 1000
    env = _env(policy)
    obs = env.reset_all()
    q_torch, v_torch = np.zeros((steps, 12)), np.zeros(steps)
    for k in range(steps):
        q = env.apply_action(policy(obs))
        env.simulate(q)
        obs = env.observation()
        q_torch[k], v_torch[k] = q[0], env.state.base_linvel[0, 0]
    env.close()

    ctl = _runtime(export_dir).Controller(export_dir)
    env = _env(policy)
    env.reset_all()
    ctl.reset(sensors(env))
    q_rt, v_rt = np.zeros((steps, 12)), np.zeros(steps)
    for k in range(steps):
        q_rt[k] = ctl.step(sensors(env), TARGET)
        env.physics.step(q_rt[k][None])  # only the physics: no env TG, observation or policy
        v_rt[k] = env.state.base_linvel[0, 0]
    env.close()

    err_torch = float(np.mean(tracking_error(v_torch, TARGET)))
    err_rt = float(np.mean(tracking_error(v_rt, TARGET)))
    assert abs(err_torch - err_rt) <= 1e-4, (err_torch, err_rt)
    diff = np.abs(q_torch - q_rt).max(axis=1)
    assert diff[:100].max() < 1e-5, diff[:100].max()  # first second: float32 ONNX vs PyTorch only
    assert diff.max() < 1e-3, diff.max()  # 10 s of contact dynamics amplify those 1e-7 differences
    assert np.ptp(q_rt[:, 1]) > 0.05  # the TG is swinging the thigh (A_h' = 0 would hold it near its nominal angle)


def _tg_variants():
    from hopftrack.tg import TGConfig

    out = [{}, {"tg.scaling": "paper", "tg.beta": 0.6, "tg.gait": "walk", "tg.knee_amplitude": 0.3},
           {"action.abduction_residual_scale": 0.4, "action.foot_placement_gain": 0.58},
           {"action.foot_placement_gain": 0.58, "action.foot_placement_tau": 0.03,
            "action.foot_placement_deadband": 0.05, "action.foot_placement_legs": "swing"},
           {"action.foot_placement_gain": 0.58, "action.foot_placement_legs": "swing_hold"},
           {"action.heading_correction_tau": 0.1, "action.foot_placement_gain": 0.58},
           {"action.heading_turn_gain": 0.5, "action.heading_correction_tau": 0.1, "action.foot_placement_gain": 0.58,
            "action.foot_placement_legs": "swing"},
           {"tg.amplitude_rate": 1.5, "tg.start_phase": 0.25},
           {"control.terms": {"command_rate": {"rate": 2.0}}, "command.speed_integral_gain": 2.0}]
    if "oscillator" in TGConfig.model_fields:  # both limit-cycle forms of HopfTG
        out += [{"tg.oscillator": "amplitude", "tg.scaling": "go1"},
                {"tg.oscillator": "unit", "tg.knee_lift_ramp": 0.3}]
    return out


@pytest.mark.parametrize("tg", _tg_variants(), ids=lambda d: ",".join(f"{k}={v}" for k, v in d.items()).replace(" ", "") or "policy")
def test_runtime_observation_and_targets_are_the_env_s_bit_for_bit(tiny_policy, export_dir, tmp_path, tg):
    """Same actions (random, some outside [-1, 1], a NaN) -> the same joint targets, TG state and
    observations (built from the sensor values alone), exactly; for the policy's TG settings and
    others (the runtime reads them from controller.json)."""
    from types import SimpleNamespace

    from hopftrack.deploy.export import controller_spec, sensors
    from hopftrack.learn.policy import load_policy

    policy = load_policy(tiny_policy)
    folder = export_dir
    if tg:
        cfg = policy.config.replace(**{f"env.{k}": v for k, v in tg.items()})
        policy = SimpleNamespace(config=cfg, source=tiny_policy, make_env=lambda **kw: _make(cfg, kw))
        folder = str(tmp_path / "variant")
        shutil.copytree(export_dir, folder)
        with open(os.path.join(folder, "controller.json"), "w") as f:
            json.dump(controller_spec(policy), f)
    env = _env(policy)
    env.reset_all()
    ctl = _runtime(folder).Controller(folder)
    ctl.reset(sensors(env))
    actions = np.random.default_rng(3).uniform(-1.3, 1.3, (300, 14)) * 0.3
    actions[7, 2], actions[9, 12], actions[11, 13] = np.nan, 1.5, -2.0
    actions[20:40, 12] = 0.0  # the smallest amplitude of the box (0 in the go1_wide box)
    for a in actions:
        # the observation stage: what the actor gets (and the terms' measurements)
        np.testing.assert_array_equal(ctl.observation(sensors(env), TARGET), env.observe(env.episode_length == 0)[1][0])
        q = env.apply_action(a[None])
        np.testing.assert_array_equal(ctl.apply(a), q[0])
        env.simulate(q)
    np.testing.assert_array_equal(ctl.x, env.tg.x[0])
    assert ctl.reference_speed() == env.reference_speed()[0]
    env.close()


def _make(cfg, changes):
    from hopftrack.env.locomotion import make_env

    return make_env(cfg.env.replace(**changes))


_ISOLATED = r"""
import importlib.abc, json, sys
BLOCKED = {"torch", "mujoco", "rsl_rl", "hopftrack", "pydantic", "tensordict", "gymnasium", "onnx"}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"blocked: {name}")
sys.meta_path.insert(0, Block())
folder = sys.argv[1]
sys.path.insert(0, folder)
from hopftrack_runtime import Controller
s = json.loads(sys.argv[2])
ctl = Controller(folder)
ctl.reset(s)
q = [ctl.step(s, 0.6).tolist() for _ in range(3)]
loaded = sorted({m.split(".")[0] for m in sys.modules})
print(json.dumps({"q": q, "loaded": loaded}))
"""


@pytest.mark.slow
def test_export_folder_installs_as_a_package(export_dir, tmp_path):
    """``pip install DIR`` works: the folder's pyproject.toml builds a wheel of hopftrack_runtime
    holding every module of the controller package, depending on NumPy and ONNX Runtime only."""
    import subprocess
    import sys
    import zipfile

    from hopftrack.deploy.export import runtime_sources

    folder = tmp_path / "export"
    shutil.copytree(export_dir, folder)
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(folder),
                        "-w", str(tmp_path / "wheel")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (wheel,) = (tmp_path / "wheel").iterdir()
    z = zipfile.ZipFile(wheel)
    assert {f"hopftrack_runtime/{name}" for name in runtime_sources()} <= set(z.namelist())
    meta = z.read(next(n for n in z.namelist() if n.endswith("METADATA"))).decode()
    assert sorted(line.split(":", 1)[1].strip() for line in meta.splitlines() if line.startswith("Requires-Dist")) \
        == ["numpy", "onnxruntime"]


def test_runtime_needs_only_numpy_and_onnxruntime(export_dir):
    standing = {"base_linvel": [0.01, 0, 0], "base_height": 0.29, "rpy": [0.0, 0.01, 0.3],
                "base_angvel": [0, 0, 0], "joint_pos": [0.1, 0.9, -1.8, -0.1, 0.9, -1.8] * 2, "joint_vel": [0.0] * 12}
    r = subprocess.run([sys.executable, "-I", "-c", _ISOLATED, export_dir, json.dumps(standing)],
                       capture_output=True, text=True, timeout=60, cwd="/")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    heavy = {"torch", "mujoco", "rsl_rl", "hopftrack", "pydantic", "tensordict", "gymnasium", "onnx"}
    assert not heavy & set(out["loaded"]), out["loaded"]
    assert {"numpy", "onnxruntime", "hopftrack_runtime"} <= set(out["loaded"])
    ctl = _runtime(export_dir).Controller(export_dir)  # same numbers in this process
    ctl.reset(standing)
    np.testing.assert_array_equal(out["q"], [ctl.step(standing, 0.6) for _ in range(3)])


def test_runtime_checks_its_inputs_and_safety(export_dir):
    rt = _runtime(export_dir)
    ctl = rt.Controller(export_dir)
    s = {"base_linvel": [0.0] * 3, "base_height": 0.29, "rpy": [0.0] * 3, "base_angvel": [0.0] * 3,
         "joint_pos": list(ctl.params.robot.nominal), "joint_vel": [0.0] * 12}
    ctl.reset(s)
    q = ctl.step(s, 0.6)
    assert q.shape == (12,) and np.all(q >= ctl.params.robot.lower) and np.all(q <= ctl.params.robot.upper)
    assert ctl.observation(s, 5.0)[3] == 5.0 and ctl.steps == 1
    ctl.reset(s)
    fast = ctl.step(s, 5.0)  # clipped to the policy's supported range
    ctl.reset(s)
    np.testing.assert_array_equal(fast, ctl.step(s, ctl.speed_range[1]))
    with pytest.raises(rt.ControllerError, match="NaN"):
        ctl.step(s | {"joint_vel": [np.nan] * 12}, 0.6)
    with pytest.raises(rt.ControllerError, match="11 values, expected 12"):
        ctl.step(s | {"joint_pos": [0.0] * 11}, 0.6)
    with pytest.raises(rt.ControllerError, match="finite"):
        ctl.step(s, float("nan"))
    assert ctl.fallen(s) is None
    assert "height" in ctl.fallen(s | {"base_height": 0.1})
    assert "pitch" in ctl.fallen(s | {"rpy": [0.0, -0.9, 0.0]})
    np.testing.assert_array_equal(ctl.stand_targets(), ctl.params.robot.nominal)


@pytest.mark.slow
def test_eval_on_the_export_gives_the_pytorch_numbers(tiny_policy, export_dir, tmp_path, cli):
    from hopftrack.learn.policy import ExportedPolicy
    from hopftrack.learn.policy import load_policy

    res = {}
    for name, p in (("torch", tiny_policy), ("onnx", export_dir)):
        r = cli("eval", "--policy", p, "--speeds", "0.4,1.0", "--seconds", "3", "--json", tmp_path / f"{name}.json")
        assert r.returncode == 0, r.stderr
        res[name] = json.load(open(tmp_path / f"{name}.json"))
    assert res["onnx"]["policy"] == export_dir and res["onnx"]["method"] == res["torch"]["method"]
    for a, b in zip(res["torch"]["speeds"], res["onnx"]["speeds"]):
        for key in ("tracking_error", "yaw_deviation", "mean_speed", "amplitude", "period"):
            assert abs(a[key] - b[key]) <= 1e-4, (key, a[key], b[key])
    exported = load_policy(export_dir)
    assert isinstance(exported, ExportedPolicy)
    assert exported.config == load_policy(tiny_policy).config
    assert exported.env_config(num_envs=3).num_envs == 3


@pytest.mark.slow
def test_demo_runs_the_export(export_dir, tmp_path, cli):
    r = cli("demo", "--policy", export_dir, "--out", tmp_path / "demo", "--profile", "0.4,0.8",
            "--seconds-per-step", "0.5", "--eval-seconds", "0.2")
    assert r.returncode == 0, r.stderr
    assert json.load(open(tmp_path / "demo" / "eval.json"))["policy"] == export_dir


def _broken(export_dir, tmp_path, how):
    d = str(tmp_path / how)
    shutil.copytree(export_dir, d)
    spec = os.path.join(d, "controller.json")
    if how == "no-controller":
        os.remove(spec)
    elif how == "corrupt-json":
        with open(spec, "w") as f:
            f.write('{"format": "hopftrack-controller-v1", "observ')
    elif how == "wrong-format":
        with open(spec, "w") as f:
            json.dump({"format": "something-else"}, f)
    elif how == "no-config":
        data = json.load(open(spec))
        del data["config"]
        json.dump(data, open(spec, "w"))
    elif how == "no-actor":
        os.remove(os.path.join(d, "actor.onnx"))
    elif how in ("garbage-actor", "swapped-actor"):
        with open(os.path.join(d, "actor.onnx"), "wb") as f:
            f.write(b"not an onnx model")
        if how == "garbage-actor":  # an export without the digest (older): the model itself is checked
            data = json.load(open(spec))
            del data["verification"]["actor_sha256"]
            json.dump(data, open(spec, "w"))
    return d


@pytest.mark.parametrize("how, match", [
    ("no-controller", "no controller.json"),
    ("corrupt-json", "not valid JSON"),
    ("wrong-format", "format 'something-else'"),
    ("no-config", "lacks 'config'"),
    ("no-actor", "has no actor.onnx"),
    ("garbage-actor", "not a loadable ONNX model"),
    ("swapped-actor", "is not the actor exported with controller.json"),
])
def test_bad_export_folder_is_one_line_exit_2(export_dir, tmp_path, cli, how, match):
    d = _broken(export_dir, tmp_path, how)
    line = _one_line_error(cli("eval", "--policy", d, "--seconds", "0.1"))
    assert match in line and "Traceback" not in line


def test_bare_onnx_file_points_at_export_out(export_dir, cli):
    line = _one_line_error(cli("eval", "--policy", os.path.join(export_dir, "actor.onnx"), "--seconds", "0.1"))
    assert "bare ONNX" in line and "export --out" in line


def test_export_out_refuses_and_replaces(tiny_policy, export_dir, tmp_path, cli):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    line = _one_line_error(cli("export", "--policy", tiny_policy, "--out", busy))
    assert "not empty" in line and (busy / "notes.txt").read_text() == "mine"
    assert "not allowed with" in _one_line_error(cli("export", "--out", busy, "--onnx", tmp_path / "a.onnx"))
    assert "already an export" in _one_line_error(cli("export", "--policy", export_dir, "--out", tmp_path / "x"))
    # a previous export is replaced; an empty folder is used
    again = tmp_path / "again"
    shutil.copytree(export_dir, again)
    (again / "stale.txt").write_text("old")
    r = cli("export", "--policy", tiny_policy, "--out", again)
    assert r.returncode == 0, r.stderr
    assert "runtime vs env" in r.stdout
    assert sorted(os.listdir(again)) == [".hopftrack", "actor.onnx", "controller.json", "hopftrack_runtime",
                                         "pyproject.toml"]
    # a folder of someone else's that holds a controller.json is not an export: refused, nothing touched
    foreign = tmp_path / "foreign"
    (foreign / "src").mkdir(parents=True)
    (foreign / "controller.json").write_text("{}")
    (foreign / "src" / "main.c").write_text("int main;")
    assert "not written by hopftrack" in _one_line_error(cli("export", "--policy", tiny_policy, "--out", foreign))
    # --force writes the export's files into it and deletes nothing
    assert cli("export", "--policy", tiny_policy, "--out", foreign, "--force").returncode == 0
    assert (foreign / "src" / "main.c").read_text() == "int main;" and (foreign / "actor.onnx").is_file()
    assert not (foreign / ".hopftrack").exists()  # still not ours: never replaced whole
    (tmp_path / "empty").mkdir()
    assert cli("export", "--policy", tiny_policy, "--out", tmp_path / "empty").returncode == 0
    assert not [p for p in os.listdir(tmp_path) if ".tmp-" in p or ".old-" in p]


def test_runtime_speed_error_averages_are_the_env_s(tiny_policy, export_dir, tmp_path):
    """With env.observation.speed_error_ema on, the runtime keeps the same moving averages of the
    speed error as the env (updated from every measurement after the first), bit for bit."""
    from types import SimpleNamespace

    from hopftrack.deploy.export import controller_spec, sensors
    from hopftrack.learn.policy import load_policy

    cfg = load_policy(tiny_policy).config.replace(**{"env.observation.speed_error_ema": [0.2, 1.0]})
    policy = SimpleNamespace(config=cfg, source=tiny_policy, make_env=lambda **kw: _make(cfg, kw))
    folder = str(tmp_path / "ema")
    shutil.copytree(export_dir, folder)
    with open(os.path.join(folder, "controller.json"), "w") as f:
        json.dump(controller_spec(policy), f)
    env = _env(policy)
    assert env.obs_dim == 60
    obs = env.reset_all()[0]
    ctl = _runtime(folder).Controller(folder)
    ctl.reset(sensors(env))
    actions = np.random.default_rng(5).uniform(-1, 1, (200, 14)) * 0.4
    for a in actions:
        np.testing.assert_array_equal(ctl.observation(sensors(env), TARGET), obs)
        ctl.apply(a)
        obs = env.step(a[None])[0][0]
    assert np.abs(obs[-2:]).max() > 0.01  # the averages moved
    env.close()


def test_runtime_speed_integral_correction_is_the_env_s(tiny_policy, export_dir, tmp_path):
    """With env.command.speed_integral_gain on (and the speed-error averages, which then average
    the commanded speed's error), the runtime commands the actor the same v_T + u as the env, bit
    for bit, through a change of command; an export whose terms do not name it runs without it."""
    from types import SimpleNamespace

    from hopftrack.deploy.export import controller_spec, sensors
    from hopftrack.learn.policy import load_policy

    cfg = load_policy(tiny_policy).config.replace(**{"env.observation.speed_error_ema": [0.2, 1.0],
                                                     "env.command.speed_integral_gain": 3.0,
                                                     "env.command.speed_integral_band": 0.5})
    policy = SimpleNamespace(config=cfg, source=tiny_policy, make_env=lambda **kw: _make(cfg, kw))
    folder = str(tmp_path / "integral")
    shutil.copytree(export_dir, folder)
    spec = controller_spec(policy)
    assert spec["control"]["terms"]["speed_integral"] == {"gain": 3.0, "limit": 0.3, "band": 0.5}
    with open(os.path.join(folder, "controller.json"), "w") as f:
        json.dump(spec, f)
    env = _env(policy)
    obs = env.reset_all()[0]
    ctl = _runtime(folder).Controller(folder)
    ctl.reset(sensors(env))
    actions = np.random.default_rng(6).uniform(-1, 1, (200, 14)) * 0.4
    target, seen = TARGET, []
    for k, a in enumerate(actions):
        np.testing.assert_array_equal(ctl.observation(sensors(env), target), obs, err_msg=f"step {k}")
        seen.append(obs[env.control.slices["target_speed"].start])
        ctl.apply(a)
        if k == 120:  # a new command, in the env's observation from the end of this step on
            target = 0.0  # standing: u back to 0
            env.set_target_speed([target])
        obs = env.step(a[None])[0][0]
    seen = np.array(seen)
    assert np.abs(seen[:120] - TARGET).max() > 1e-3 and seen[-1] == 0.0  # corrected; then a stand
    del spec["control"]["terms"]["speed_integral"]  # a term that is not named is not there
    with open(os.path.join(folder, "controller.json"), "w") as f:
        json.dump(spec, f)
    assert [t.name for t in _runtime(folder).Controller(folder).core.terms] == ["speed_error_ema"]
    env.close()


@pytest.mark.slow
def test_export_of_a_policy_with_every_outer_loop_passes_its_replay_check(tiny_policy, tmp_path, cli):
    """The export's own check (the runtime fed the env's sensors, step by step) follows the env's
    step stages, the memory features included: a policy with the foot placement, the heading
    correction and the integral speed correction exports (it failed before the replay moved
    them), and its folder evaluates as the policy does."""
    src = tmp_path / "loops"
    r = cli("configure", "--policy", tiny_policy, "--out", src, "--env.command.speed_integral_gain", "2",
            "--env.action.heading_correction_tau", "0.1", "--env.action.foot_placement_gain", "0.58",
            "--env.action.foot_placement_legs", "swing", "--env.tg.amplitude_rate", "1.5",
            "--env.action.heading_turn_gain", "0.5")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "export"
    r = cli("export", "--policy", src, "--out", out)
    assert r.returncode == 0, r.stderr
    spec = json.load(open(out / "controller.json"))
    assert spec["verification"]["replay_max_abs_joint_target_rad"] <= 1e-4
    a = cli("eval", "--policy", src, "--speeds", "0.6", "--seconds", "3", "--json", tmp_path / "a.json")
    b = cli("eval", "--policy", out, "--speeds", "0.6", "--seconds", "3", "--json", tmp_path / "b.json")
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    ea, eb = (json.load(open(tmp_path / f))["speeds"][0]["tracking_error"] for f in ("a.json", "b.json"))
    assert abs(ea - eb) < 1e-3, (ea, eb)
