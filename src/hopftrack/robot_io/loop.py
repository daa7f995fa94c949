"""``hopftrack run``: the exported controller in a real-time loop at its control rate against a
robot's low-level UDP interface, under the :class:`~hopftrack.robot_io.supervisor.Supervisor`.

One control period (``control.dt`` of the export, 10 ms):

1. sleep until the period's scheduled start (``t0 + k dt``; the last 0.3 ms spun);
2. take the newest LowState that arrived (``link.poll``);
3. the supervisor's checks, then its phase: in ``walk`` the controller's ``observation`` ->
   ``policy`` -> ``apply`` (``step`` in three parts, to log them); ``reset`` on entering it;
4. send the LowCmd; log the period.

A period that wakes more than 20 % of a period late, or sends after the next period's start, is
counted (``late``, ``misses``); the schedule is not shifted (the next period catches up).

Exit codes: 0 the sequence ended (lying down), 1 a damping stop (the reason is printed in one
line) or no LowState within ``connect_timeout``, 130 Ctrl-C (after the damping command).
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import sys
import time

import numpy as np

from hopftrack.errors import UsageError


@dataclasses.dataclass
class RunOptions:
    controller: str
    robot: str = "udp://127.0.0.1:8007"
    profile: str = "0.6:10,0:2"
    log: str = "steps.jsonl"
    transport: str = "auto"
    sim_truth: bool = False
    stand_seconds: float = 2.0
    lie_seconds: float = 2.0
    damping_kd: float = 3.0
    connect_timeout: float = 2.0
    rt_priority: int = 0


def _in(value: float, flag: str, lo: float, hi: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise UsageError(f"{flag} {value!r}: must be a number in [{lo:g}, {hi:g}]")


def prepare(o: RunOptions):
    """Everything checked and loaded before anything is written or sent: (ctl, adapter, speeds, host, port)."""
    from hopftrack.files import writable_file
    from hopftrack.robot_io import link, sensors, speeds

    host, port = link.parse_robot(o.robot)
    _in(o.stand_seconds, "--stand-seconds", 0.5, 30.0)
    _in(o.lie_seconds, "--lie-seconds", 0.5, 30.0)
    _in(o.damping_kd, "--damping-kd", 0.1, 20.0)
    _in(o.connect_timeout, "--connect-timeout", 0.05, 60.0)
    if not (isinstance(o.rt_priority, int) and 0 <= o.rt_priority <= 99):
        raise UsageError(f"--rt-priority {o.rt_priority!r}: must be an integer in 0..99 (0: the normal scheduler)")
    if o.transport not in ("auto", "sdk", "wire"):
        raise UsageError(f"--transport {o.transport!r}: one of auto, sdk, wire")
    if o.transport == "sdk" and link.sdk_module() is None:
        raise UsageError("--transport sdk: the Go1 SDK (unitree-legged-sdk 3.8) is not installed")
    writable_file(o.log, "--log")
    ctl = load_controller(o.controller)
    adapt = sensors.adapter(ctl, o.sim_truth)
    lo, hi = (float(v) for v in ctl.speed_range)
    source = speeds.StdinSpeeds((lo, hi)) if o.profile == "-" else speeds.Profile(speeds.parse_profile(o.profile, (lo, hi)))
    return ctl, adapt, source, host, port


def load_controller(folder: str):
    """The export's ``Controller`` (this tree's runtime); ControllerError -> UsageError."""
    from hopftrack.control.runtime import Controller, ControllerError

    if not isinstance(folder, str) or not os.path.isdir(folder):
        raise UsageError(f"--controller {folder!r}: no such folder (write one with `hopftrack export --out DIR`)")
    try:
        return Controller(folder)
    except ControllerError as exc:
        raise UsageError(f"--controller: {exc}") from None


def _limits(ctl):
    from hopftrack.robot_io.supervisor import Limits

    r, spec = ctl.params.robot, ctl.spec
    return Limits(np.asarray(r.lower, float), np.asarray(r.upper, float),
                  np.asarray(spec["servo"]["torque_limits"], float),
                  max_tilt=min(float(ctl.fall.get("max_roll", 0.8)), float(ctl.fall.get("max_pitch", 0.8))))


def _estimate_slice(ctl):
    start = 0
    for row in ctl.spec.get("observation", {}).get("layout", []):
        if row.get("name") in ("base_linvel", "linvel_estimate", "base_linvel_estimate"):
            return slice(int(row["start"]), int(row["start"]) + int(row["size"]))
        start += int(row.get("size", 0))
    return None


def _sleep_until(target: float) -> None:
    delay = target - time.perf_counter() - 0.0003
    if delay > 0:
        time.sleep(delay)
    while time.perf_counter() < target:
        pass


class Session:
    """One control period's decisions, without I/O or clock: ``period(st) -> (command or None, row)``.
    The real-time :func:`run` and the in-process :func:`run_offline` both drive it."""

    def __init__(self, ctl, adapt, source, o: RunOptions):
        from hopftrack.robot_io.sim_robot import LYING
        from hopftrack.robot_io.supervisor import Supervisor

        self.ctl, self.adapt, self.source = ctl, adapt, source
        self.dt = float(ctl.dt)
        kp, kd = float(ctl.spec["servo"]["kp"]), float(ctl.spec["servo"]["kd"])
        self.sup = Supervisor(_limits(ctl), ctl.params.robot.nominal, LYING, kp, kd, self.dt, o.stand_seconds,
                              o.lie_seconds, damping_kd=o.damping_kd)
        self.est = _estimate_slice(ctl)
        self.t_walk, self.last_s = 0.0, None

    def period(self, st: dict | None):
        from hopftrack.control.runtime import ControllerError
        from hopftrack.robot_io.supervisor import Command

        sup, ctl, row = self.sup, self.ctl, {"new": st is not None}
        why = sup.check(st)
        if st is not None:
            self.last_s = self.adapt(st)
            row.update(tick=st["tick"], sensors=self.last_s)
            if st.get("extra") is not None and np.any(st["extra"]):
                row["truth_vx"] = float(st["extra"][0])
        s = self.last_s  # a period without a new LowState: the controller sees the last one
        if why is not None:
            sup.stop(why)
        cmd, before = None, sup.phase
        if sup.phase != "damping":
            cmd = sup.advance(st, walk_ended=self.source.at(self.t_walk) is None)
            if sup.phase == "walk":
                if before != "walk":
                    self.t_walk = 0.0
                    ctl.reset(s)
                v = self.source.at(self.t_walk)
                v = float(ctl.speed_range[0]) if v is None else v  # ended: the next period lies down
                try:
                    obs = ctl.observation(s, v)
                    action = ctl.policy(obs)
                    q = ctl.apply(action)
                except ControllerError as exc:
                    sup.stop(f"controller: {exc}")
                else:
                    z = np.zeros(12)
                    cmd = Command(q, z, sup.kp, sup.kd, z)
                    row.update(v=v, action=action, estimate=obs[self.est] if self.est else None)
                self.t_walk += self.dt
        if sup.phase == "damping":
            cmd = sup.damping()
        row["phase"] = sup.phase
        if cmd is not None:
            row.update(q=None if sup.phase in ("damping", "done", "connect") else cmd.q, kp=float(cmd.kp[0]),
                       kd=float(cmd.kd[0]))
        return cmd, row

    def ended(self) -> tuple[str, int] | None:
        """(reason, exit code) once the sequence ended or stopped."""
        sup = self.sup
        if sup.phase == "done":
            return "done: lying down", 0
        if sup.phase == "damping":
            return sup.reason, 130 if sup.reason.startswith("interrupt") else 1
        return None


def run(o: RunOptions, prepared=None, out=sys.stderr) -> tuple[int, dict]:
    """Runs the sequence in real time; returns (exit code, summary)."""
    from hopftrack.robot_io import link as _link
    from hopftrack.robot_io.steplog import StepLog

    ctl, adapt, source, host, port = prepared or prepare(o)
    session = Session(ctl, adapt, source, o)
    sup, dt = session.sup, session.dt
    if o.rt_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(o.rt_priority))
        except (OSError, AttributeError) as exc:
            print(f"run: --rt-priority {o.rt_priority}: not granted ({exc}); normal scheduler", file=out)
    lk = _link.open_link(host, port, o.transport)
    log = StepLog(o.log, {"controller": os.path.basename(os.path.abspath(o.controller)), "robot": o.robot,
                          "transport": lk.name, "dt": dt, "sensors": list(_sensor_names(adapt)),
                          "joint_order": list(ctl.params.robot.joint_order)})
    old = {s: signal.signal(s, lambda *_: sup.interrupt()) for s in (signal.SIGINT, signal.SIGTERM)}
    n = {"steps": 0, "late": 0, "misses": 0, "stale_periods": 0, "new_states": 0}
    periods, computes = [], []
    code, last_sent, reason, damp_until = 0, None, None, 0
    t0 = time.perf_counter()
    print(f"run: {o.controller} -> {o.robot} ({lk.name}), {1 / dt:g} Hz; connecting", file=out, flush=True)
    try:
        k = 0
        while True:
            sched = t0 + k * dt
            _sleep_until(sched)
            wake = time.perf_counter()
            st = lk.poll()
            if st is None and sup.phase != "connect":
                n["stale_periods"] += 1
            n["new_states"] += st is not None
            if sup.phase == "connect" and st is None and wake - t0 > o.connect_timeout:
                reason, code = f"no LowState from {o.robot} within {o.connect_timeout:g} s", 1
                break
            cmd, row = session.period(st)
            if cmd is not None:
                lk.send(cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau)
            sent = time.perf_counter()
            late = wake - sched
            row.update(k=k, t=round(wake - t0, 5), lateness_ms=1000 * late, compute_ms=1000 * (sent - wake))
            if cmd is not None:
                if last_sent is not None:
                    row["period_ms"] = 1000 * (sent - last_sent)
                    periods.append(sent - last_sent)
                last_sent = sent
            computes.append(sent - wake)
            n["late"] += late > 0.2 * dt
            n["misses"] += sent > sched + dt
            n["steps"] += 1
            log.write(row)
            if reason is None and session.ended():
                reason, code = session.ended()
                # keep the damping command going for 0.5 s (a real motor board times out without commands)
                damp_until = k + int(round(0.5 / dt))
            if reason is not None and k >= damp_until:
                break
            k += 1
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        summary = dict(n, received=lk.received, rejected=lk.rejected, **_stats(periods, computes, dt))
        log.close({"end": reason, "exit": code, "summary": summary})
        lk.close()
    return code, {"reason": reason, **summary}


def run_offline(o: RunOptions, sim, prepared=None, max_seconds: float = 600.0) -> tuple[int, list[dict]]:
    """The same sequence in process: ``sim`` (a :class:`~hopftrack.robot_io.sim_robot.SimRobot`)
    stepped synchronously, a LowState read every control period; no UDP, no clock. The reference
    the real-time run is compared with. Returns (exit code, rows)."""
    from hopftrack.robot_io import wire

    ctl, adapt, source, _, _ = prepared or prepare(o)
    session = Session(ctl, adapt, source, o)
    sub = int(round(session.dt / sim.dt))
    rows, k = [], 0
    while k * session.dt < max_seconds:
        st = wire.state_arrays(np.frombuffer(wire.seal(sim.low_state()), dtype=wire.LOW_STATE)[0])
        cmd, row = session.period(st)
        row.update(k=k, t=round(k * session.dt, 5))
        rows.append(row)
        if session.ended():
            return session.ended()[1], rows
        if cmd is not None:
            sim.command({"mode": np.full(12, wire.SERVO_MODE), **wire.motor_commands(
                wire.parse(wire.low_cmd(cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau), wire.LOW_CMD))})
        for _ in range(sub):
            sim.step()
        k += 1
    return 1, rows


def _sensor_names(adapt):
    from hopftrack.robot_io import sensors

    return (sensors.ROBOT_SENSORS if adapt is sensors.from_state else sensors.TRUTH_SENSORS).keys()


def _stats(periods, computes, dt) -> dict:
    if not periods:
        return {}
    p = np.array(periods) * 1000
    c = np.array(computes) * 1000
    return {"period_ms_median": round(float(np.median(p)), 3), "period_ms_p99": round(float(np.percentile(p, 99)), 3),
            "period_ms_p1": round(float(np.percentile(p, 1)), 3), "period_ms_max": round(float(p.max()), 3),
            "period_abs_dev_ms_p99": round(float(np.percentile(np.abs(p - 1000 * dt), 99)), 3),
            "compute_ms_median": round(float(np.median(c)), 3), "compute_ms_p99": round(float(np.percentile(c, 99)), 3)}
