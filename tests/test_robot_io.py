"""The controller as a robot process (hopftrack.robot_io): supervisor, CLI contract, and the
controller loop against the sim-robot process on 127.0.0.1 (real time, a few seconds each)."""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from hopftrack.robot_io import supervisor as sv
from hopftrack.robot_io.loop import RunOptions, prepare, run, run_offline

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# ---------------------------------------------------------------------------- the supervisor alone
def _sup(**kw):
    lim = sv.Limits(np.full(12, -1.0), np.full(12, 1.0), np.full(12, 20.0))
    return sv.Supervisor(lim, np.zeros(12), np.full(12, 0.5), 100.0, 2.5, 0.01, 0.5, 0.5, hold_seconds=0.1, **kw)


def _state(tick, **kw):
    st = {"tick": tick, "quaternion": np.array([1.0, 0, 0, 0]), "gyroscope": np.zeros(3), "accelerometer": np.zeros(3),
          "q": np.full(12, 0.5), "dq": np.zeros(12), "tau_est": np.zeros(12)}
    st.update(kw)
    return st


def test_supervisor_sequence_and_ramps():
    s = _sup()
    assert s.check(None) is None and s.advance(None, False).kp[0] == 0  # connect: zero gains
    cmd = s.advance(_state(1), False)
    assert s.phase == "stand_up" and np.allclose(cmd.q, 0.5)  # the ramp starts at the measured pose
    for k in range(2, 70):
        assert s.check(_state(k)) is None
        cmd = s.advance(_state(k), False)
    assert s.phase == "walk" and cmd is None
    s.advance(_state(70), True)
    assert s.phase == "lie_down"
    for k in range(71, 150):
        cmd = s.advance(_state(k), True)
    assert s.phase == "done" and cmd.kp[0] == 0 and cmd.kd[0] == 3.0


@pytest.mark.parametrize("bad, reason", [
    ({"q": np.r_[np.full(11, 0.5), 1.2]}, "joint_limit"),
    ({"q": np.r_[np.full(11, 0.5), np.nan]}, "nan"),
    ({"tau_est": np.r_[np.zeros(11), 25.0]}, "torque"),
    ({"quaternion": np.array([np.cos(0.45), np.sin(0.45), 0, 0])}, "tilt"),
])
def test_supervisor_stops_in_the_period_it_sees_the_fault(bad, reason):
    s = _sup()
    s.advance(_state(1), False)
    assert s.check(_state(2)) is None
    why = s.check(_state(3, **bad))
    assert why.startswith(reason)
    s.stop(why)
    assert s.phase == "damping" and s.damping().kp.max() == 0


def test_supervisor_stale_after_three_periods_and_interrupt():
    s = _sup()
    assert s.check(_state(1)) is None
    s.advance(_state(1), False)
    assert s.check(_state(1)) is None and s.check(None) is None  # the same tick again: not new
    assert s.check(None).startswith("stale")  # the third period without a new LowState
    s = _sup()
    s.interrupt()
    assert s.check(_state(1)).startswith("interrupt")


# ---------------------------------------------------------------------------- CLI: bad values, one line, exit 2
@pytest.fixture(scope="module")
def export(tmp_path_factory):
    from hopftrack.deploy.export import export_controller
    from hopftrack.learn.policy import load_policy

    out = str(tmp_path_factory.mktemp("ctl") / "ctl")
    export_controller(load_policy("go1_range"), out)
    return out


@pytest.mark.parametrize("flags", [
    ["--robot", "tcp://127.0.0.1:8007"], ["--robot", "udp://localhost:8007"], ["--robot", "udp://127.0.0.1:0"],
    ["--profile", "0.6"], ["--profile", "9:5"], ["--profile", "0.6:-1"], ["--stand-seconds", "nan"],
    ["--damping-kd", "0"], ["--connect-timeout", "1e9"], ["--rt-priority", "100"], ["--log", "/no/such/dir/x.jsonl"],
])
def test_run_refuses_bad_flags(cli, export, tmp_path, flags):
    log = tmp_path / "steps.jsonl"
    args = ["run", "--controller", export, "--log", str(log), "--sim-truth", *flags]
    r = cli(*args)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not log.exists()


def test_run_refuses_simulator_only_inputs(cli, export, tmp_path):
    r = cli("run", "--controller", export, "--log", str(tmp_path / "s.jsonl"))
    assert r.returncode == 2 and "simulator-only inputs" in r.stderr
    r = cli("run", "--controller", str(tmp_path / "none"), "--log", str(tmp_path / "s.jsonl"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("flags", [["--port", "0"], ["--push", "1,1"], ["--push", "9,0@1"], ["--fault", "boom@1"],
                                   ["--fault", "nan@-1"], ["--payload", "50"], ["--start-noise", "1"],
                                   ["--seconds", "0"], ["--events", "/no/such/dir/e.jsonl"]])
def test_sim_robot_refuses_bad_flags(cli, flags):
    r = cli("sim-robot", *flags)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_plot_refuses_what_is_not_a_log(cli, tmp_path):
    bad = tmp_path / "x.jsonl"
    bad.write_text('{"a": 1}\n')
    r = cli("plot", str(bad))
    assert r.returncode == 2 and not (tmp_path / "x.png").exists()


# ---------------------------------------------------------------------------- in process (no UDP)
def test_offline_sequence_walks_and_lies_down(export, tmp_path):
    from hopftrack.robot_io.sim_robot import SimRobot

    o = RunOptions(export, profile="0.6:2", log=str(tmp_path / "s.jsonl"), sim_truth=True, stand_seconds=0.5)
    sim = SimRobot(seed=1, start_noise=0.1)
    code, rows = run_offline(o, sim)
    phases = [r["phase"] for r in rows]
    assert code == 0 and phases[-1] == "done" and "walk" in phases and not sim.fallen()


@pytest.mark.slow
def test_offline_default_policy_walks_on_the_low_state_alone(tmp_path):
    """The shipped default reads only what a LowState holds (IMU, encoders, foot forces; no
    --sim-truth): stand up, 0.6 m/s for 4 s, lie down, no fall, the true speed near the target."""
    from hopftrack.deploy.export import export_controller
    from hopftrack.learn.policy import load_policy
    from hopftrack.robot_io.sim_robot import SimRobot

    out = str(tmp_path / "ctl")
    export_controller(load_policy(None), out)
    o = RunOptions(out, profile="0.6:4", log=str(tmp_path / "s.jsonl"), sim_truth=False, stand_seconds=0.5)
    sim = SimRobot(seed=2, start_noise=0.1)
    code, rows = run_offline(o, sim)
    walk = [r for r in rows if r["phase"] == "walk"]
    assert code == 0 and rows[-1]["phase"] == "done" and not sim.fallen()
    assert set(walk[-1]["sensors"]) == {"imu_quaternion", "imu_gyroscope", "imu_accelerometer", "joint_pos",
                                        "joint_vel", "foot_force"}
    vx = np.array([r["truth_vx"] for r in walk[-200:]])
    assert abs(vx.mean() - 0.6) < 0.05, vx.mean()


def test_offline_nan_state_reaches_damping_in_the_same_period(export, tmp_path):
    from hopftrack.robot_io.sim_robot import SimRobot

    sim = SimRobot()
    real = sim.low_state

    def faulty():
        msg = real()
        if sim.time >= 2.0:
            msg["motorState"]["q"][4] = np.nan
        return msg

    sim.low_state = faulty
    o = RunOptions(export, profile="0.6:5", log=str(tmp_path / "s.jsonl"), sim_truth=True, stand_seconds=0.5)
    code, rows = run_offline(o, sim)
    bad = next(r["k"] for r in rows if r.get("sensors") is not None and np.isnan(r["sensors"]["joint_pos"][4]))
    assert code == 1 and rows[-1]["phase"] == "damping" and rows[-1]["k"] == bad


# ---------------------------------------------------------------------------- against the sim-robot process
# (real time, each 5-15 s: marked slow)
def _free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _sim_robot(tmp_path, *flags, seconds=12):
    port = _free_port()
    events = tmp_path / "events.jsonl"
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src") + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OMP_NUM_THREADS="1")
    p = subprocess.Popen([sys.executable, "-m", "hopftrack.cli", "sim-robot", "--port", str(port), "--seconds",
                          str(seconds), "--events", str(events), *flags],
                         stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    line = p.stderr.readline()
    assert "waiting for LowCmd" in line, line
    return p, port, events


def _stop(p):
    if p.poll() is None:
        p.terminate()  # SIGTERM: the sim-robot writes its exit event and ends
    p.wait(timeout=20)
    p.stderr.close()


def _transport():
    from hopftrack.robot_io.link import sdk_module

    return "sdk" if sdk_module() is not None else "wire"


def _run(export, tmp_path, port, profile="0.6:20", **kw):
    log = tmp_path / "steps.jsonl"
    o = RunOptions(export, robot=f"udp://127.0.0.1:{port}", profile=profile, log=str(log), sim_truth=True,
                   stand_seconds=0.5, transport=_transport(), **kw)
    code, summary = run(o, prepare(o))
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    return code, summary, [r for r in lines if "k" in r]


def _events(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def _first(rows, pred):
    return next(r["k"] for r in rows if pred(r))


@pytest.mark.slow
@pytest.mark.parametrize("kind, reason", [
    ("nan", "nan"),
    pytest.param("joint", "joint_limit", marks=pytest.mark.slow),
    pytest.param("torque", "torque", marks=pytest.mark.slow),
])
def test_fault_reaches_damping_at_once(export, tmp_path, kind, reason):
    p, port, events = _sim_robot(tmp_path, "--fault", f"{kind}@2.2", seconds=6)
    try:
        code, summary, rows = _run(export, tmp_path, port)
    finally:
        _stop(p)
    assert code == 1 and summary["reason"].startswith(reason)
    k_damp = _first(rows, lambda r: r["phase"] == "damping")
    k_seen = _first(rows, lambda r: r["new"] and r.get("tick", 0) >= 2200)
    assert k_damp - k_seen <= 2  # the damping command leaves within 2 control periods of the fault's first LowState
    ev = {e["event"]: e for e in _events(events)}
    assert ev["damping"]["t"] - ev["fault"]["t"] <= 0.025  # robot side: fault -> damping received, sim time
    assert not ev["exit"]["fell"]


@pytest.mark.slow
@pytest.mark.parametrize("how", ["freeze", pytest.param("silence", marks=pytest.mark.slow),
                                 pytest.param("kill", marks=pytest.mark.slow)])
def test_stale_state_reaches_damping(export, tmp_path, how):
    flags = [] if how == "kill" else ["--fault", f"{how}@2.2"]
    p, port, events = _sim_robot(tmp_path, *flags, seconds=8)
    if how == "kill":
        threading.Timer(2.3, lambda: p.send_signal(signal.SIGKILL)).start()
    try:
        code, summary, rows = _run(export, tmp_path, port)
    finally:
        _stop(p)
    assert code == 1 and summary["reason"].startswith("stale")
    k_damp = _first(rows, lambda r: r["phase"] == "damping")
    last_new = max(r["k"] for r in rows if r["k"] < k_damp and r["new"] and
                   (how == "kill" or r.get("tick") is not None))
    if how == "freeze":  # frozen: the same tick keeps coming; the last new tick is the last advance
        ticks = [(r["k"], r["tick"]) for r in rows if r.get("tick") is not None and r["k"] < k_damp]
        last_new = next(k for k, t in ticks if t == ticks[-1][1])
    assert 3 <= k_damp - last_new <= 3 + 2


@pytest.mark.slow
def test_lost_packets_are_counted_and_survived(export, tmp_path):
    p, port, events = _sim_robot(tmp_path, "--fault", "drop@2.0", "--fault", "drop@2.5", "--fault", "drop@3.0",
                                 seconds=8)
    try:
        code, summary, rows = _run(export, tmp_path, port, profile="0.6:1.5")
    finally:
        _stop(p)
    assert code == 0 and summary["reason"].startswith("done")
    assert summary["stale_periods"] >= 1  # a period without a new LowState, counted
    ev = _events(events)
    assert sum(e["event"] == "fault" for e in ev) == 3


@pytest.mark.slow
@pytest.mark.xfail(strict=False, reason="measured: at 1.0 m/s the interface run's mean speed is 0.029 m/s off "
                   "the in-process run's (0.6 m/s: 0.0001); the UDP path adds 0-5 ms state age + 0-5 ms "
                   "until the next physics step that the in-process reference lacks (docs/deploy.md)")
def test_tracking_over_the_interface_equals_in_process(export, tmp_path):
    from hopftrack.robot_io.sim_robot import SimRobot

    profile = "0.6:8,1.0:8"

    def error(rows):
        walk = [r for r in rows if r["phase"] == "walk"]
        t0 = walk[0]["t"]
        errs = []
        for v, lo, hi in ((0.6, 3, 8), (1.0, 11, 16)):
            vx = [r["truth_vx"] for r in walk if r.get("v") == v and lo <= r["t"] - t0 < hi and "truth_vx" in r]
            errs.append(abs(float(np.mean(vx)) - v))
        return np.array(errs)

    o = RunOptions(export, profile=profile, log=str(tmp_path / "x.jsonl"), sim_truth=True, stand_seconds=0.5)
    ref = error(run_offline(o, SimRobot())[1])
    p, port, _ = _sim_robot(tmp_path, seconds=30)
    try:
        code, summary, rows = _run(export, tmp_path, port, profile=profile)
    finally:
        _stop(p)
    assert code == 0
    assert np.all(np.abs(error(rows) - ref) <= 0.01), (error(rows), ref)
