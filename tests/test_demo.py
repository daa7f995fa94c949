"""Demo, plots, video, play and ONNX export, on a tiny policy trained here (module fixture)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

PNG = b"\x89PNG\r\n\x1a\n"


def _one_line_error(r):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


@pytest.mark.slow
def test_demo_runs_and_writes_plots_and_eval(tiny_policy, tmp_path, cli):
    out = tmp_path / "demo"
    r = cli("demo", "--policy", tiny_policy, "--out", str(out), "--profile", "0.2,0.6",
             "--seconds-per-step", "0.5", "--eval-seconds", "0.5")
    assert r.returncode == 0, r.stderr
    assert "| **mean** |" in r.stdout and "tracking error" in r.stdout
    for name in ("speed.png", "attitude.png", "gait.png", "tg_params.png"):
        data = (out / name).read_bytes()
        assert data[:8] == PNG and len(data) > 5000, name
    result = json.loads((out / "eval.json").read_text())
    assert [row["target"] for row in result["speeds"]] == [0.2, 0.4, 0.6, 0.8, 1.0, 1.2]
    assert result["steps"] == 50
    prof = json.loads((out / "profile.json").read_text())
    assert [s["target"] for s in prof["segments"]] == [0.2, 0.6]
    assert prof["transient_s"] == 0.25  # segments shorter than 2 s: half the segment is skipped
    assert (out / "eval.md").read_text().startswith("| target")
    assert not [f for f in os.listdir(out) if ".tmp" in f]


def test_segment_errors_skip_the_transient():
    from hopftrack.evaluate.demo import profile_schedule, segment_errors

    sched = profile_schedule([0.2, 1.0], 2.0)
    assert sched(0.0)[0] == 0.2 and sched(1.99)[0] == 0.2 and sched(2.0)[0] == 1.0 and sched(9.0)[0] == 1.0
    steps = 400
    v = np.where(np.arange(steps) < 200, 0.2, 1.0)[:, None]
    v_robot = v.copy()
    v_robot[200:300] = 0.0  # the first 1 s after the step is a transient, not scored
    series = {"v_robot": v_robot, "alive": np.ones((steps, 1), bool)}
    rows = segment_errors(series, [0.2, 1.0], 2.0)
    assert rows[0]["tracking_error"] == pytest.approx(0.0) and rows[1]["tracking_error"] == pytest.approx(0.0)
    assert rows[1]["scored_from_s"] == pytest.approx(3.0)


def _gl_available() -> bool:
    from hopftrack.evaluate.video import BACKENDS, _probe

    want = os.environ.get("MUJOCO_GL")
    return any(_probe(b) for b in ((want,) if want else BACKENDS))


@pytest.mark.slow
def test_video_has_the_expected_frames(tiny_policy, tmp_path, cli):
    if not _gl_available():
        pytest.skip("no offscreen OpenGL backend (EGL or OSMesa) can create a MuJoCo renderer here")
    import imageio.v2 as imageio

    video = tmp_path / "v" / "run.mp4"
    video.parent.mkdir()
    r = cli("demo", "--policy", tiny_policy, "--out", str(tmp_path / "d"), "--profile", "0.4,0.8",
             "--seconds-per-step", "0.5", "--eval-seconds", "0.1", "--video", str(video))
    assert r.returncode == 0, r.stderr
    reader = imageio.get_reader(str(video))
    try:
        assert reader.count_frames() == 30  # 2 x 0.5 s at 30 fps
        frame = reader.get_data(0)
        assert frame.shape == (360, 640, 3) and frame.std() > 5  # a picture, not a blank frame
    finally:
        reader.close()
    assert not list(video.parent.glob("*.tmp*"))


def test_frame_steps():
    from hopftrack.evaluate.video import frame_steps

    ks = frame_steps(100, 0.01, 30)
    assert len(ks) == 30 and ks[0] == 2 and ks[-1] == 99 and ks == sorted(ks)


@pytest.mark.slow
def test_onnx_matches_pytorch(tiny_policy, tmp_path, cli):
    from hopftrack.evaluate.onnx_export import export_onnx, record_observations, torch_actions, verify
    from hopftrack.learn.policy import load_policy

    path = str(tmp_path / "p.onnx")
    r = cli("export", "--policy", tiny_policy, "--onnx", path)
    assert r.returncode == 0, r.stderr
    assert "max abs difference" in r.stdout
    policy = load_policy(tiny_policy)
    obs = record_observations(policy)
    assert obs.shape == (200, 58)
    assert verify(policy, path, obs) <= 1e-5
    # the observation normaliser is part of the graph: a policy with other statistics differs
    norm = policy.actor.obs_normalizer
    assert float(norm.std.sub(1).abs().max()) > 1e-3  # trained statistics, not the identity
    stats = norm.state_dict()  # rsl_rl's normaliser statistics, through the public state-dict API
    stats["_mean"] += 1.0
    norm.load_state_dict(stats)
    assert np.abs(torch_actions(policy, obs) - policy(obs)).max() == 0
    assert verify(policy, path, obs) > 1e-3
    export_onnx(policy, path)
    assert verify(policy, path, obs) <= 1e-5


def test_export_mismatch_is_one_line_exit_2(tiny_policy, tmp_path, monkeypatch, capsys):
    from hopftrack import cli
    from hopftrack.evaluate import onnx_export

    monkeypatch.setattr(onnx_export, "verify", lambda policy, path: 0.5)
    assert cli.main(["export", "--policy", tiny_policy, "--onnx", str(tmp_path / "p.onnx")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "differ" in err[0]


@pytest.mark.parametrize("args, match", [
    (["demo", "--policy", "/nonexistent/policy"], "does not exist"),
    (["demo", "--profile", "0.2,-0.4"], "outside the supported range"),
    (["demo", "--out", "/proc/x"], "--out"),
    (["export", "--policy", "/nonexistent/policy", "--onnx", "OUT.onnx"], "does not exist"),
])
def test_bad_input_is_one_line_exit_2(tiny_policy, tmp_path, args, match, cli):
    args = [a.replace("OUT", str(tmp_path / "o")) for a in args]
    if args[0] == "demo":
        if "--policy" not in args:
            args += ["--policy", tiny_policy]
        if "--out" not in args:
            args += ["--out", str(tmp_path / "out")]
        args += ["--seconds-per-step", "0.2", "--eval-seconds", "0.1"]
    line = _one_line_error(cli(*args))
    assert match in line


def test_play_without_display_is_one_line_exit_2(tiny_policy, cli, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    r = cli("play", "--policy", tiny_policy)
    if sys.platform.startswith("linux"):
        assert "no display" in _one_line_error(r)


_SELECT = """
import os, sys
from hopftrack.errors import UsageError
from hopftrack.evaluate import video
ok = set(sys.argv[1:])
video._probe = lambda backend: backend in ok
try:
    print(video.select_gl_backend(), os.environ.get("MUJOCO_GL"), "mujoco" in sys.modules)
except UsageError as exc:
    print("UsageError", exc)
"""


@pytest.mark.parametrize("working, expected", [
    (["egl", "osmesa"], "egl egl False"),
    (["osmesa"], "osmesa osmesa False"),  # EGL fails: OSMesa
    ([], "UsageError --video: no offscreen OpenGL backend"),
])
def test_gl_backend_falls_back_from_egl_to_osmesa(working, expected):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    r = subprocess.run([sys.executable, "-c", _SELECT, *working], capture_output=True, text=True, env=env, timeout=60)
    assert r.stdout.startswith(expected), (r.stdout, r.stderr)
