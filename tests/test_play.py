"""``hopftrack play`` and the ``human`` render mode: the overlay text, the display check, and,
where Xvfb is installed, the real viewer on a virtual X server (Ctrl-C, the window closing,
real-time pacing)."""

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from hopftrack.evaluate.play import SpeedMeter, overlay_text
from hopftrack.render import display_problem


def _free_x_display() -> str:
    n = 99
    while os.path.exists(f"/tmp/.X11-unix/X{n}") or os.path.exists(f"/tmp/.X{n}-lock"):
        n += 1
    return f":{n}"


def _env(**changes):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(changes)
    return env


def _cli(*args, env, timeout=120):
    return subprocess.run([sys.executable, "-m", "hopftrack.cli", *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


# ----------------------------------------------------------------------------- pure parts
def test_overlay_text_lines_up_labels_and_values():
    left, right = overlay_text(0.6, 0.5834, 0.61)
    assert left.split("\n") == ["target speed", "measured (1 s mean)", "TG v_ref", "",
                                "up/down: speed, R: reset"]
    assert right.split("\n") == ["0.60 m/s", "0.58 m/s", "0.61 m/s", "", ""]
    assert overlay_text(1.2, None)[1].split("\n")[:3] == ["1.20 m/s", "-", "-"]
    assert overlay_text(0.2, float("nan"), float("inf"))[1].split("\n")[1:3] == ["-", "-"]


def test_speed_meter_is_a_running_mean():
    m = SpeedMeter(3)
    assert m.mean is None
    for v in (1.0, 2.0, 3.0, 4.0):
        m.add(v)
    assert m.mean == pytest.approx(3.0)  # the last three
    m.clear()
    assert m.mean is None


def test_display_problem_opens_the_display(monkeypatch):
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("the display is probed on Linux only")
    assert display_problem() == "no display (DISPLAY / WAYLAND_DISPLAY unset)"
    display = _free_x_display()
    monkeypatch.setenv("DISPLAY", display)
    assert display_problem() == f"no display: cannot open X display '{display}' (no server answers)"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display is probed on Linux only")
def test_play_with_a_dead_display_is_one_line_exit_2():
    display = _free_x_display()
    r = _cli("play", env=_env(DISPLAY=display))
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert r.stderr.strip().splitlines() == [
        f"hopftrack play: error: no display: cannot open X display '{display}' (no server answers): the viewer "
        "needs one; use `hopftrack demo --video out.mp4` for an offscreen video instead"]
    assert r.stdout == ""


# ------------------------------------------------------------------------ under Xvfb
@pytest.fixture(scope="module")
def xvfb():
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb)")
    display = _free_x_display()
    proc = subprocess.Popen(["Xvfb", display, "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sock = f"/tmp/.X11-unix/X{display[1:]}"
    for _ in range(100):
        if os.path.exists(sock) or proc.poll() is not None:
            break
        time.sleep(0.1)
    if proc.poll() is not None:
        pytest.skip("Xvfb did not start")
    yield display
    proc.terminate()
    proc.wait(10)


def test_play_ctrl_c_closes_the_viewer_exit_130(xvfb):
    p = subprocess.Popen([sys.executable, "-m", "hopftrack.cli", "play"], env=_env(DISPLAY=xvfb),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()  # printed once the viewer is open
        assert "press Ctrl-C to quit" in line, (line, p.poll())
        time.sleep(1.0)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert err.strip().splitlines() == ["hopftrack play: interrupted: viewer closed"]


_CLOSE_AFTER_FRAMES = """
import sys, time
from hopftrack import render
shown = [0]
show = render.Viewer.show
def show_then_close(self, qpos, texts=None):
    shown[0] += 1
    if shown[0] == 50:
        self.handle.close()  # what closing the window does: the viewer stops running
    return show(self, qpos, texts)
render.Viewer.show = show_then_close
from hopftrack.evaluate.play import play
t = time.monotonic()
rc = play(None, seconds=60)
print(rc, shown[0], round(time.monotonic() - t, 1))
"""


def test_play_ends_with_exit_0_when_the_viewer_closes(xvfb):
    r = subprocess.run([sys.executable, "-c", _CLOSE_AFTER_FRAMES], env=_env(DISPLAY=xvfb), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rc, shown, seconds = r.stdout.strip().splitlines()[-1].split()
    assert rc == "0" and int(shown) in (50, 51) and float(seconds) < 30
    assert r.stderr == ""


_HUMAN = """
import time, numpy as np, gymnasium, hopftrack
env = gymnasium.make("hopftrack/Go1Speed-v0", render_mode="human")
assert env.unwrapped.metadata["render_modes"] == ["rgb_array", "human"]
env.reset(seed=0)
t = time.monotonic()
for _ in range(100):
    env.step(np.zeros(14, np.float32))
assert env.render() is None
print(round(time.monotonic() - t, 2))
env.close()
env.close()
"""


def test_human_mode_shows_the_viewer_in_real_time(xvfb):
    r = subprocess.run([sys.executable, "-c", _HUMAN], env=_env(DISPLAY=xvfb), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert float(r.stdout.split()[-1]) >= 0.95  # 100 steps of 10 ms, paced to real time
    assert r.stderr == ""
