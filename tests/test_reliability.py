"""The reliability audit: every hostile input is one line and exit 2 before any work, no run is
lost after a crash, and a fuzz test of the whole command line."""

from __future__ import annotations

import errno
import json
import os
import signal

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import tiny_config

from hopftrack.errors import UsageError


def one_line(r, code=2):
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


@pytest.fixture
def no_work(monkeypatch):
    """Fails the test if the evaluation (the work) starts: bad paths must be refused before."""
    def boom(*a, **k):
        raise AssertionError("the work started before the inputs were checked")

    monkeypatch.setattr("hopftrack.evaluate.protocol.evaluate", boom)
    monkeypatch.setattr("hopftrack.evaluate.onnx_export.export_onnx", boom)


# ------------------------------------------------------------------------------- output paths
@pytest.mark.parametrize("flag,target", [
    ("--json", "FILE/x.json"), ("--markdown", "nodir/x.md"), ("--json", "DIR"), ("--markdown", "DIR/"),
])
def test_eval_output_paths_are_checked_before_the_evaluation(flag, target, cli, tmp_path, no_work):
    (tmp_path / "file").write_text("keep")
    (tmp_path / "dir").mkdir()
    target = target.replace("FILE", str(tmp_path / "file")).replace("DIR", str(tmp_path / "dir"))
    target = target.replace("nodir", str(tmp_path / "nodir"))
    before = sorted(os.listdir(tmp_path))
    one_line(cli("eval", "--seconds", "0.5", "--speeds", "0.4", flag, target))
    assert sorted(os.listdir(tmp_path)) == before and (tmp_path / "file").read_text() == "keep"


def test_export_to_an_existing_folder_is_refused(cli, tmp_path, no_work):
    (tmp_path / "a.onnx").mkdir()
    assert "folder" in one_line(cli("export", "--onnx", tmp_path / "a.onnx"))


@pytest.mark.parametrize("args", [
    ("eval", "--seconds", "inf"), ("eval", "--seconds", "1e-9"), ("eval", "--seconds", "1e12"),
    ("eval", "--seconds", "nan"), ("eval", "--speeds", "0.2,,0.4"), ("eval", "--speeds", ""),
    ("eval", "--speeds", ",".join(["0.5"] * 100)), ("demo", "--seconds-per-step", "inf"),
    ("demo", "--eval-seconds", "0"), ("demo", "--profile", ",".join(["0.5"] * 50), "--seconds-per-step", "3000"),
    ("play", "--speed", "nan"), ("train", "--seed", "-1"), ("train", "--seed", "1e20"), ("train", "--steps", "1e30"),
])
def test_numbers_are_checked_with_the_bound_in_the_message(args, cli, tmp_path, monkeypatch, no_work):
    monkeypatch.chdir(tmp_path)
    one_line(cli(*args))
    assert os.listdir(tmp_path) == []  # nothing created (no run folder, no MUJOCO_LOG.TXT)


def test_tg_nonsense_parameters_write_no_mujoco_log(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for args in (("--amplitude", "1e9", "--period", "0.3"), ("--amplitude", "0.2", "--period", "1e-9"),
                 ("--amplitude", "0.2", "--period", "0.3", "--knee-amplitude", "nan")):
        line = one_line(cli("tg", *args))
        assert "must" in line
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------------- loaded files
@pytest.fixture(scope="module")
def bad_files(tmp_path_factory, tiny_policy):
    from hopftrack.learn.checkpoint import FORMAT

    d = tmp_path_factory.mktemp("badfiles")
    run = os.path.dirname(tiny_policy)
    good = torch.load(os.path.join(run, "checkpoint.pt"), weights_only=True)
    torch.save({"format": FORMAT}, d / "no_config.pt")
    torch.save(good | {"config": "{not json"}, d / "bad_config.pt")
    torch.save(good | {"config": {"method": "magic"}}, d / "bad_method.pt")
    torch.save({k: v for k, v in good.items() if k != "env"}, d / "no_env.pt")
    torch.save(good | {"env": "nope"}, d / "bad_env.pt")
    (d / "text.pt").write_text("hello")
    for name, meta in (("unknown_method", {"train": {"method": "magic"}}), ("no_config", {"obs_dim": 58}),
                       ("not_json", None), ("wrong_dims", None)):
        p = d / name
        p.mkdir()
        (p / "policy.safetensors").write_bytes(open(os.path.join(tiny_policy, "policy.safetensors"), "rb").read())
        if name == "not_json":
            (p / "config.json").write_text("{oops")
        elif name == "wrong_dims":
            cfg = json.load(open(os.path.join(tiny_policy, "config.json")))
            (p / "config.json").write_text(json.dumps(cfg | {"obs_dim": 60}))
        else:
            (p / "config.json").write_text(json.dumps(meta))
    return d


BAD = ["no_config.pt", "bad_config.pt", "bad_method.pt", "no_env.pt", "bad_env.pt", "text.pt",
       "unknown_method", "no_config", "not_json", "wrong_dims"]


@pytest.mark.parametrize("name", BAD)
@pytest.mark.parametrize("command", ["eval", "export", "demo"])
def test_a_malformed_policy_or_checkpoint_is_one_line_naming_the_file(bad_files, name, command, cli, tmp_path):
    args = {"eval": ["--seconds", "0.1"], "export": ["--onnx", str(tmp_path / "a.onnx")],
            "demo": ["--out", str(tmp_path / "demo"), "--seconds-per-step", "0.1", "--eval-seconds", "0.1"]}[command]
    line = one_line(cli(command, "--policy", bad_files / name, *args))
    assert str(bad_files / name) in line or name in line
    assert not (tmp_path / "demo").exists() and not (tmp_path / "a.onnx").exists()


@pytest.mark.parametrize("name", ["no_config.pt", "bad_config.pt", "bad_method.pt", "no_env.pt", "bad_env.pt", "text.pt"])
def test_resume_from_a_malformed_checkpoint_is_one_line(bad_files, name, cli, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes((bad_files / name).read_bytes())
    one_line(cli("train", "--resume", "--out", run))


# ------------------------------------------------------------------------------- full disks
@pytest.fixture
def full_disk(monkeypatch):
    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", no_space)


def test_disk_full_during_eval_keeps_the_old_file_and_leaves_no_tmp(cli, tmp_path, tiny_policy, full_disk):
    out = tmp_path / "e.json"
    out.write_text("old")
    line = one_line(cli("eval", "--policy", tiny_policy, "--seconds", "0.1", "--speeds", "0.4", "--json", out), 1)
    assert "No space left" in line and str(out) in line
    assert out.read_text() == "old" and os.listdir(tmp_path) == ["e.json"]


def test_disk_full_during_train_is_one_line_without_tmp_files(cli, tmp_path, full_disk):
    run = tmp_path / "run"
    r = cli("train", "--out", run, "--steps", "128", "--env.num_envs", "16", "--ppo.num_steps_per_env", "8",
            "--ppo.num_mini_batches", "2", "--policy.hidden_dims", "16", "--runner.torch_threads", "1",
            "--env.physics.nthread", "1")
    assert "No space left" in one_line(r, 1)  # the machine, not the input: exit 1
    assert not [f for _, _, fs in os.walk(run) for f in fs if ".tmp" in f]


def test_disk_full_during_demo_is_one_line(cli, tmp_path, tiny_policy, full_disk):
    r = cli("demo", "--policy", tiny_policy, "--out", tmp_path / "d", "--profile", "0.4",
            "--seconds-per-step", "0.2", "--eval-seconds", "0.1")
    assert "No space left" in one_line(r, 1)
    assert not [f for f in os.listdir(tmp_path / "d") if ".tmp" in f]


def test_disk_full_during_export_is_one_line(cli, tmp_path, tiny_policy, monkeypatch):
    import torch.onnx

    def no_space(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch.onnx, "export", no_space)
    assert "No space left" in one_line(cli("export", "--policy", tiny_policy, "--onnx", tmp_path / "a.onnx"), 1)
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------------- resume
def _tiny_run(out, steps=2 * 16 * 8):
    from hopftrack.learn.trainer import Trainer

    t = Trainer(tiny_config(steps=steps), str(out), quiet=True)
    try:
        t.train()
    finally:
        t.close()


def test_resume_keeps_the_runs_steps_and_settings_unless_given(cli, tmp_path):
    run = tmp_path / "run"
    _tiny_run(run, steps=3 * 16 * 8)
    saved = json.loads((run / "config.json").read_text())
    r = cli("train", "--resume", "--out", run)
    assert r.returncode == 0, r.stderr
    assert json.loads((run / "config.json").read_text()) == saved  # not retargeted to 800k
    r = cli("train", "--resume", "--out", run, "--steps", str(4 * 16 * 8))
    assert r.returncode == 0 and "changed steps 384 -> 512" in r.stderr
    assert json.loads((run / "policy" / "config.json").read_text())["iteration"] == 4
    line = one_line(cli("train", "--resume", "--out", run, "--num-envs", "8"))
    assert "env.num_envs" in line and "keeps its settings" in line


def test_resume_repairs_a_stale_policy(tmp_path, cli):
    run = tmp_path / "run"
    _tiny_run(run)
    meta = json.loads((run / "policy" / "config.json").read_text())
    (run / "policy" / "config.json").write_text(json.dumps(meta | {"iteration": 1}))  # a kill before the export
    (run / "policy" / "policy.safetensors").write_bytes(b"stale")
    r = cli("train", "--resume", "--out", run)
    assert r.returncode == 0, r.stderr
    assert json.loads((run / "policy" / "config.json").read_text())["iteration"] == 2
    from hopftrack.learn.policy import load_policy

    load_policy(str(run))  # loads again


def test_a_truncated_newest_checkpoint_falls_back_to_the_previous_generation(tmp_path, cli):
    run = tmp_path / "run"
    _tiny_run(run)  # checkpoints after iterations 1 and 2 (save_every 1): prev = iteration 1
    data = (run / "checkpoint.pt").read_bytes()
    (run / "checkpoint.pt").write_bytes(data[: len(data) // 2])
    r = cli("train", "--resume", "--out", run, "--steps", str(3 * 16 * 8))
    assert r.returncode == 0, r.stderr
    assert "previous generation at iteration 1 (1 iteration(s) lost)" in r.stderr
    assert json.loads((run / "policy" / "config.json").read_text())["iteration"] == 3


def test_sigterm_in_the_ablation_driver_raises_so_ray_is_shut_down():
    from hopftrack.experiments.ablation import interrupts_raise

    import time

    previous = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        with interrupts_raise():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
    assert signal.getsignal(signal.SIGTERM) is previous


# ------------------------------------------------------------------------------- fuzz
VOCAB = {
    "eval": ["--policy", "--speeds", "--seconds", "--json", "--markdown"],
    "train": ["--method", "--seed", "--steps", "--out", "--resume", "--config", "--paper-reward", "--num-envs",
              "--env.tg.beta", "--ppo.gamma", "--policy.hidden_dims", "--runner.save_every", "--env.bogus"],
    "demo": ["--policy", "--out", "--profile", "--seconds-per-step", "--eval-seconds", "--video"],
    "export": ["--policy", "--onnx"],
    "tg": ["--amplitude", "--period", "--seconds", "--json", "--beta", "--gait", "--env.tg.scaling", "--robot"],
    "ablate": ["--seeds", "--methods", "--out", "--eval-seconds", "--config", "--results", "--steps",
               "--cpus-per-trial", "--rerun-changed"],
    "play": ["--policy", "--speed"],
}
VALUES = ["0", "-1", "0.4", "1e9", "nan", "inf", "-inf", "", ",", "0.2,,0.4", "x", "full", "magic", "{}", "[1]",
          '{"ppo": {"gamma": 2}}', "trot", "paper", "TMP/out", "TMP/f.json", "TMP/nodir/f.md", "TMP", "README.md/x",
          "original,full", "32", "0.6,1.0", "--help", "-"]


@st.composite
def argv(draw):
    cmd = draw(st.sampled_from(sorted(VOCAB)))
    out = [cmd]
    for _ in range(draw(st.integers(0, 5))):
        out.append(draw(st.sampled_from(VOCAB[cmd])))
        if draw(st.booleans()):
            out.append(draw(st.sampled_from(VALUES)))
    return out


@pytest.fixture
def stub_work(monkeypatch):
    """The fuzz test checks the command line, not the long work behind it: the functions that
    simulate, train or start Ray return at once after their inputs passed validation."""
    import hopftrack.evaluate.demo as demo
    import hopftrack.evaluate.openloop as openloop
    import hopftrack.evaluate.play as play
    import hopftrack.evaluate.protocol as protocol
    import hopftrack.experiments.ablation as ablation
    import hopftrack.learn.trainer as trainer

    def stop(*a, **k):
        raise UsageError("stub: the work would start here")

    monkeypatch.setattr(protocol, "evaluate", stop)
    monkeypatch.setattr(demo, "run_demo", stop)
    monkeypatch.setattr(openloop, "run_tg_alone", stop)
    monkeypatch.setattr(play, "play", stop)
    monkeypatch.setattr(ablation, "run_ablation", stop)
    monkeypatch.setattr(trainer.Trainer, "__init__", lambda self, *a, **k: stop())
    monkeypatch.setattr("hopftrack.evaluate.onnx_export.export_onnx", stop)


@pytest.mark.slow
@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(args=argv())
def test_fuzz_the_command_line(args, cli, tmp_path, monkeypatch, stub_work):
    work = tmp_path / "fuzz"
    work.mkdir(exist_ok=True)
    monkeypatch.chdir(work)
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    before = set(os.listdir(repo))
    args = [a.replace("TMP", str(work)) for a in args]
    r = cli(*args)
    assert r.returncode in (0, 2), (args, r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, (args, r.stderr)
    if r.returncode == 2:
        assert len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
    assert set(os.listdir(repo)) == before, args  # nothing written outside the test's folder


# ------------------------------------------------------------------------------- issue 28: the remaining tracebacks
BIG = "1" * 5000


@pytest.mark.parametrize("args", [
    ("train", "--seed", BIG), ("train", "--config", '{"seed": %s}' % BIG), ("tg", "--amplitude", BIG, "--period", "0.3"),
    ("eval", "--seconds", BIG), ("sweep", "--trials", BIG), ("ablate", "--seeds", BIG),
    ("train", "--env.tg.beta", BIG),
])
def test_integers_of_5000_digits_are_one_line(args, cli, tmp_path, monkeypatch, no_work):
    monkeypatch.chdir(tmp_path)
    assert len(one_line(cli(*args))) < 400
    assert os.listdir(tmp_path) == []


def test_a_bogus_mujoco_gl_is_one_line_exit_1(cli, monkeypatch, no_work):
    monkeypatch.setenv("MUJOCO_GL", "bogus")
    for args in (("eval", "--seconds", "0.1"), ("demo",), ("tg", "--amplitude", "0.2", "--period", "0.3")):
        assert "MUJOCO_GL='bogus'" in one_line(cli(*args), 1)


def test_out_of_memory_is_one_line_exit_1(cli, tmp_path, monkeypatch):
    def no_memory(*a, **k):
        raise RuntimeError("[enforce fail at alloc_cpu.cpp:117] data. DefaultCPUAllocator: can't allocate memory")

    monkeypatch.setattr("hopftrack.learn.trainer.make_env", no_memory)
    assert "out of memory" in one_line(cli("train", "--out", tmp_path / "r", "--steps", "128"), 1)


@pytest.mark.parametrize("address, match", [
    ("not an address", "give auto, HOST:PORT"), ("localhost:0", "give auto"), ("127.0.0.1:1", "nothing answers"),
])
def test_ray_addresses_are_checked_up_front(address, match, cli, tmp_path, monkeypatch):
    monkeypatch.setattr("hopftrack.experiments.raycluster.CONNECT_TIMEOUT_S", 0.5)
    for cmd in ("ablate", "sweep"):
        line = one_line(cli(cmd, "--out", tmp_path / cmd, "--seeds", "1", "--address", address))
        assert match in line
    monkeypatch.setenv("RAY_ADDRESS", address)
    assert "RAY_ADDRESS" in one_line(cli("ablate", "--out", tmp_path / "a", "--seeds", "1"))
    assert not os.listdir(tmp_path)


def test_ablate_config_naming_the_method_is_refused_not_ignored(cli, tmp_path):
    line = one_line(cli("ablate", "--out", tmp_path / "a", "--config", '{"method": "original"}'))
    assert "--methods" in line and not (tmp_path / "a").exists()


@pytest.mark.parametrize("value, match", [
    ("5", "neither a JSON object"), ("not json", "neither a JSON object"), ("[1, 2]", "neither a JSON object"),
    ('{"FR_hip": "a"', "not valid JSON"), ('{"XX_hip": "a"}', "unknown joint 'XX_hip'"),
    ('{"FR_hip": {"nested": 1}}', "each value must be"), ('{"FR_hip": 3}', "each value must be"),
    ('{"FR_hip": "a"}', "lacks"), ("", "give a JSON object"),
])
def test_joint_map_is_validated_before_any_work(value, match, cli, no_work):
    assert match in one_line(cli("eval", "--robot", "robot.xml", "--joint-map", value, "--seconds", "0.1"))


def test_joint_map_without_robot_is_refused(cli, no_work):
    assert "belongs to --robot" in one_line(cli("eval", "--joint-map", "{}"))


def test_a_closed_stdout_is_exit_1_not_a_lost_table(cli, monkeypatch, no_work):
    import sys

    monkeypatch.setattr(sys, "stdout", None)
    assert "stdout is closed" in one_line(cli("eval", "--seconds", "0.1"), 1)


def test_disk_full_in_training_starts_its_own_line(tmp_path, capsys, full_disk):
    """The progress bar is cleared before the error, so the message is not glued to it."""
    from hopftrack import cli as _cli

    code = _cli.main(["train", "--out", str(tmp_path / "run"), "--steps", "128", "--env.num_envs", "16",
                      "--ppo.num_steps_per_env", "8", "--ppo.num_mini_batches", "2", "--policy.hidden_dims", "16",
                      "--runner.torch_threads", "1", "--env.physics.nthread", "1"])
    err = capsys.readouterr().err
    assert code == 1 and "\rhopftrack train: error:" in err or "\nhopftrack train: error:" in err or \
        err.startswith("hopftrack train: error:")


def test_a_port_that_accepts_but_is_not_ray_is_refused_fast(cli, tmp_path, monkeypatch):
    import socket
    import time

    monkeypatch.setattr("hopftrack.experiments.raycluster.CONNECT_TIMEOUT_S", 0.5)
    with socket.socket() as server:  # accepts (the kernel's backlog), never answers
        server.bind(("127.0.0.1", 0))
        server.listen(4)
        t0 = time.monotonic()
        line = one_line(cli("ablate", "--out", tmp_path / "a", "--seeds", "1",
                            "--address", f"127.0.0.1:{server.getsockname()[1]}"))
    assert "not a Ray cluster" in line and time.monotonic() - t0 < 5 and not os.listdir(tmp_path)
