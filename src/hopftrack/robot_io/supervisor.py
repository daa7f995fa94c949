"""The safety supervisor: a state machine over the control periods, no I/O and no clock of its own.

    connect --first LowState--> stand_up --ramp done + hold--> walk --profile ended--> lie_down --> done
        any phase --stop condition--> damping (terminal)

| phase | joint targets sent (kp, kd: the export's servo gains) | leaves when |
|---|---|---|
| `connect` | zero gains (q* PosStopF, dq* VelStopF, Kp = Kd = 0: what the SDK's ``InitCmdData`` holds), which asks the robot for LowStates | the first LowState arrives (``run`` gives up after ``--connect-timeout``) |
| `stand_up` | measured pose at entry -> nominal pose, smoothstep over ``stand_seconds``, then the nominal pose for ``hold_seconds`` | the hold is over: the controller is ``reset`` and the walk starts |
| `walk` | the controller's ``step(sensors, v)`` | the speed source ends |
| `lie_down` | the nominal pose for ``hold_seconds``, then smoothstep to the lying pose over ``lie_seconds``, held ``hold_seconds`` | done (then one damping command, exit 0) |
| `damping` | Kp 0, Kd ``damping_kd``, dq* 0 on every motor (the robot sits down slowly) | terminal |

Stop conditions, checked on every period before the phase acts (the damping command goes out in
the same period the condition is seen):

| reason | condition |
|---|---|
| `stale` | no new LowState (a new ``tick``) for ``stale_periods`` (3) control periods in a row |
| `nan` | a NaN or infinite IMU or joint value |
| `joint_limit` | a joint angle beyond its limit by more than ``joint_margin`` (0.05 rad) |
| `torque` | a ``tauEst`` beyond 1.05 x the motor's torque limit |
| `tilt` | \\|roll\\| or \\|pitch\\| of the IMU quaternion over the fall threshold (0.8 rad) |
| `interrupt` | Ctrl-C / SIGTERM (``interrupt()``) |
| `controller` | the controller raised ``ControllerError`` (a sensor it cannot use) |
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

PHASES = ("connect", "stand_up", "walk", "lie_down", "done", "damping")


@dataclasses.dataclass
class Limits:
    lower: np.ndarray
    upper: np.ndarray
    torque: np.ndarray
    max_tilt: float = 0.8
    joint_margin: float = 0.05
    torque_factor: float = 1.05
    stale_periods: int = 3


@dataclasses.dataclass
class Command:
    """What to send this period: per-motor q*, dq*, Kp, Kd, tau (12 each); ``walk`` asks the controller."""

    q: np.ndarray
    dq: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau: np.ndarray


def smoothstep(a: float) -> float:
    a = min(max(a, 0.0), 1.0)
    return a * a * (3.0 - 2.0 * a)


def tilt(quat: np.ndarray) -> tuple[float, float]:
    w, x, y, z = (float(v) for v in quat)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(min(1.0, max(-1.0, 2 * (w * y - z * x))))
    return roll, pitch


class Supervisor:
    def __init__(self, limits: Limits, nominal, lying, kp: float, kd: float, dt: float,
                 stand_seconds: float = 2.0, lie_seconds: float = 2.0, hold_seconds: float = 1.0,
                 damping_kd: float = 3.0):
        self.lim, self.dt = limits, dt
        self.nominal, self.lying = np.asarray(nominal, float), np.asarray(lying, float)
        self.kp, self.kd = np.full(12, float(kp)), np.full(12, float(kd))
        self.stand_s, self.lie_s, self.hold_s, self.damping_kd = stand_seconds, lie_seconds, hold_seconds, damping_kd
        self.phase, self.reason, self.t_phase = "connect", None, 0.0
        self.last_tick, self.no_new, self.interrupted = None, 0, False
        self.start_pose = None

    # ---------------------------------------------------------------------------- checks
    def interrupt(self) -> None:
        self.interrupted = True

    def check(self, st: dict | None) -> str | None:
        """The stop reason for this period's LowState (None: the period had no new one), or None."""
        if self.interrupted:
            return "interrupt: Ctrl-C"
        new = st is not None and st["tick"] != self.last_tick
        if new:
            self.last_tick, self.no_new = st["tick"], 0
        elif self.phase != "connect":
            self.no_new += 1
            if self.no_new >= self.lim.stale_periods:
                return f"stale: no new LowState for {self.no_new} control periods ({1000 * self.no_new * self.dt:.0f} ms)"
        if st is None:
            return None
        vals = (st["quaternion"], st["gyroscope"], st["accelerometer"], st["q"], st["dq"], st["tau_est"])
        if not all(np.isfinite(v).all() for v in vals):
            return "nan: a NaN or infinite value in the LowState"
        q, lim = st["q"], self.lim
        over = np.flatnonzero((q < lim.lower - lim.joint_margin) | (q > lim.upper + lim.joint_margin))
        if over.size:
            i = int(over[0])
            return f"joint_limit: motor {i} at {q[i]:.3f} rad, range {lim.lower[i]:.3f}..{lim.upper[i]:.3f}"
        hot = np.flatnonzero(np.abs(st["tau_est"]) > lim.torque_factor * lim.torque)
        if hot.size:
            i = int(hot[0])
            return f"torque: motor {i} at {st['tau_est'][i]:.1f} N m, limit {lim.torque[i]:.2f}"
        roll, pitch = tilt(st["quaternion"])
        if max(abs(roll), abs(pitch)) > lim.max_tilt:
            return f"tilt: roll {roll:.2f}, pitch {pitch:.2f} rad (limit {lim.max_tilt:g})"
        return None

    # ---------------------------------------------------------------------------- the phases
    def stop(self, reason: str) -> None:
        if self.phase != "damping":
            self.phase, self.reason, self.t_phase = "damping", reason, 0.0

    def damping(self) -> Command:
        z = np.zeros(12)
        from hopftrack.robot_io.wire import POS_STOP

        return Command(np.full(12, POS_STOP), z, z.copy(), np.full(12, self.damping_kd), z.copy())

    def passive(self) -> Command:
        from hopftrack.robot_io.wire import POS_STOP, VEL_STOP

        z = np.zeros(12)
        return Command(np.full(12, POS_STOP), np.full(12, VEL_STOP), z, z.copy(), z.copy())

    def _pd(self, q) -> Command:
        return Command(np.asarray(q, float), np.zeros(12), self.kp, self.kd, np.zeros(12))

    def _enter(self, phase: str) -> None:
        self.phase, self.t_phase = phase, 0.0

    def advance(self, st: dict | None, walk_ended: bool) -> Command | None:
        """This period's command for the phase (None in ``walk``: the controller's targets). Call
        after :meth:`check` found nothing."""
        t = self.t_phase
        self.t_phase += self.dt
        if self.phase == "connect":
            if st is None:
                return self.passive()
            self.start_pose = np.asarray(st["q"], float).copy()
            self._enter("stand_up")
            t = 0.0
            self.t_phase = self.dt
        if self.phase == "stand_up":
            if t >= self.stand_s + self.hold_s:
                self._enter("walk")
                return None
            a = smoothstep(t / self.stand_s)
            return self._pd(self.start_pose + a * (self.nominal - self.start_pose))
        if self.phase == "walk":
            if not walk_ended:
                return None
            self._enter("lie_down")
            t = 0.0
            self.t_phase = self.dt
        if self.phase == "lie_down":
            if t >= self.hold_s + self.lie_s + self.hold_s:
                self.phase = "done"
                return self.damping()
            a = smoothstep((t - self.hold_s) / self.lie_s)
            return self._pd(self.nominal + a * (self.lying - self.nominal))
        return self.damping()
