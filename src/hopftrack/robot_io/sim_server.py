"""``hopftrack sim-robot``: :class:`SimRobot` stepping in real time behind a UDP port on 127.0.0.1.

Each physics step (5 ms) the server takes the newest valid LowCmd that arrived (614 bytes, head,
level flag and CRC checked; anything else is counted as ``rejected`` and ignored), steps the
physics under it, and sends one LowState (807 bytes) to the address the last valid LowCmd came
from. Until the first LowCmd the motors are off and nothing is sent. The clock is the wall clock:
a step that starts more than two steps late resets the schedule (counted as ``slips``).

Disturbances and faults (``--push``, ``--payload``, ``--fault``) act at simulated times:

| `--fault KIND@T` | from time T (s) on |
|---|---|
| `freeze` | the clock stops: no physics steps, the last LowState is sent again (same tick) |
| `silence` | no LowState is sent at all (the process stays up) |
| `nan` | every LowState's quaternion and joint angles are NaN |
| `joint` | motor 2 (FR knee) reports 1.0 rad beyond its upper limit (an encoder fault) |
| `torque` | motor 2 reports tauEst 60 N m (over its 35.55 N m limit) |
| `drop` | the next 4 LowStates (20 ms) are not sent (lost packets; then as before) |

Events go to ``--events FILE`` (JSON lines: ``{"t": sim time, "event": ...}``): ``first_cmd``,
``fault``, ``push``, ``damping`` (the first LowCmd with Kp = 0 on every motor after a servo
command), ``fell``, and ``exit`` with the counters.
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import socket
import sys
import time

import numpy as np

from hopftrack.errors import UsageError
from hopftrack.robot_io import wire

FAULTS = ("freeze", "silence", "nan", "joint", "torque", "drop")
HOST = "127.0.0.1"


@dataclasses.dataclass
class ServerOptions:
    port: int = 8007
    seconds: float | None = None
    start: str = "lying"
    start_noise: float = 0.0
    seed: int = 0
    payload: float = 0.0
    pushes: list = dataclasses.field(default_factory=list)  # (t, vx, vy)
    faults: list = dataclasses.field(default_factory=list)  # (kind, t)
    events: str | None = None
    viewer: bool = False


def parse_push(text: str) -> tuple[float, float, float]:
    """``VX,VY@T`` -> (T, VX, VY); UsageError otherwise."""
    try:
        v, t = text.split("@")
        vx, vy = (float(x) for x in v.split(","))
        t = float(t)
    except ValueError:
        raise UsageError(f"--push {text!r}: expected VX,VY@T (m/s, m/s, s), e.g. 0,1.0@5") from None
    if not all(math.isfinite(x) for x in (vx, vy, t)) or t < 0 or math.hypot(vx, vy) > 5.0:
        raise UsageError(f"--push {text!r}: T must be >= 0 and the push at most 5 m/s")
    return t, vx, vy


def parse_fault(text: str) -> tuple[str, float]:
    """``KIND@T`` -> (KIND, T); UsageError otherwise."""
    kind, _, t = text.partition("@")
    try:
        t = float(t)
    except ValueError:
        t = float("nan")
    if kind not in FAULTS or not (math.isfinite(t) and t >= 0):
        raise UsageError(f"--fault {text!r}: expected KIND@T with KIND one of {', '.join(FAULTS)} and T >= 0 s")
    return kind, t


def check_options(o: ServerOptions) -> ServerOptions:
    if not 1 <= o.port <= 65535:
        raise UsageError(f"--port {o.port}: must be in 1..65535")
    if o.seconds is not None and not (math.isfinite(o.seconds) and 0 < o.seconds <= 86400):
        raise UsageError(f"--seconds {o.seconds:g}: must be in (0, 86400]")
    if not (math.isfinite(o.start_noise) and 0 <= o.start_noise <= 0.3):
        raise UsageError(f"--start-noise {o.start_noise:g}: must be in [0, 0.3] rad")
    if not (math.isfinite(o.payload) and -3 <= o.payload <= 10):
        raise UsageError(f"--payload {o.payload:g}: must be in [-3, 10] kg")
    return o


class _Events:
    def __init__(self, path: str | None):
        self.f = open(path, "w", encoding="utf-8") if path else None  # noqa: SIM115 - closed in close()

    def __call__(self, t: float, event: str, **kw) -> None:
        if self.f:
            self.f.write(json.dumps({"t": round(t, 4), "event": event, **kw}) + "\n")
            self.f.flush()

    def close(self):
        if self.f:
            self.f.close()


def serve(o: ServerOptions, ready=None) -> dict:
    """Runs the sim-robot for ``o.seconds`` of wall-clock time (None: until SIGINT / SIGTERM); returns the counters."""
    from hopftrack.robot_io.sim_robot import SimRobot

    sim = SimRobot(o.start, o.seed, o.payload, o.start_noise)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((HOST, o.port))
    except OSError as exc:
        sock.close()
        raise OSError(f"cannot bind udp://{HOST}:{o.port} ({exc.strerror or exc})") from None
    sock.setblocking(False)
    events = _Events(o.events)
    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    viewer = None
    if o.viewer:
        import mujoco.viewer

        viewer = mujoco.viewer.launch_passive(sim.model, sim.data)
    n = {"steps": 0, "states_sent": 0, "cmds": 0, "rejected": 0, "slips": 0, "dropped": 0}
    pushes = sorted(o.pushes)
    faults = sorted(o.faults, key=lambda f: f[1])
    active: set[str] = set()
    client, last_bytes, drop_left, servo_seen, damping_seen, fell = None, None, 0, False, False, False
    first = True
    dt = sim.dt
    if ready is not None:
        ready()
    print(f"sim-robot: udp://{HOST}:{o.port}, physics {1000 * dt:g} ms, start {o.start}; waiting for LowCmd",
          file=sys.stderr, flush=True)
    next_t = t_start = time.perf_counter()
    last_view = 0.0
    try:
        while not stop["flag"] and (o.seconds is None or time.perf_counter() - t_start < o.seconds):
            # the newest valid LowCmd
            newest = None
            while True:
                try:
                    data, addr = sock.recvfrom(2048)
                except (BlockingIOError, InterruptedError):
                    break
                try:
                    newest = wire.motor_commands(wire.parse(data, wire.LOW_CMD))
                    client = addr
                    n["cmds"] += 1
                except wire.WireError:
                    n["rejected"] += 1
            if newest is not None:
                if first:
                    events(sim.time, "first_cmd")
                    first = False
                sim.command(newest)
                servo = bool(np.any(newest["kp"] > 0))
                if servo:
                    servo_seen = True
                elif servo_seen and not damping_seen and np.any(newest["kd"] > 0):
                    damping_seen = True
                    events(sim.time, "damping", kd=float(newest["kd"].max()))
            while faults and faults[0][1] <= sim.time:
                kind, _ = faults.pop(0)
                active.add(kind)
                events(sim.time, "fault", kind=kind)
                if kind == "drop":
                    drop_left = 4
                    active.discard("drop")
            while pushes and pushes[0][0] <= sim.time:
                t, vx, vy = pushes.pop(0)
                sim.push(vx, vy)
                events(sim.time, "push", vx=vx, vy=vy)
            if "freeze" not in active:
                sim.step()
                n["steps"] += 1
                if not fell and sim.fallen():
                    fell = True
                    events(sim.time, "fell")
                msg = sim.low_state()
                if "nan" in active:
                    msg["imu"]["quaternion"] = np.nan
                    msg["motorState"]["q"][:12] = np.nan
                if "joint" in active:
                    msg["motorState"]["q"][2] = sim.robot.model.jnt_range[sim.robot.model.actuator_trnid[sim.aid[2], 0], 1] + 1.0
                if "torque" in active:
                    msg["motorState"]["tauEst"][2] = wire.fixed(60.0, wire.TAU_EST_SCALE)
                last_bytes = wire.seal(msg)
            if client is not None and last_bytes is not None and "silence" not in active:
                if drop_left:
                    drop_left -= 1
                    n["dropped"] += 1
                else:
                    try:
                        sock.sendto(last_bytes, client)
                        n["states_sent"] += 1
                    except OSError:
                        pass
            if viewer is not None and time.perf_counter() - last_view > 1 / 30:
                if not viewer.is_running():
                    break
                viewer.sync()
                last_view = time.perf_counter()
            next_t += dt
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -2 * dt:
                n["slips"] += 1
                next_t = time.perf_counter()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sock.close()
        events(sim.time, "exit", **n, fell=fell)
        events.close()
        if viewer is not None:
            viewer.close()
    n["fell"] = fell
    n["seconds"] = sim.time
    return n
