"""The controller's end of the UDP link: the Go1 SDK's ``robot_interface.UDP``, or the same wire
format written with ``struct`` (``wire``) where the SDK is not installed.

Both have ``send(q, dq, kp, kd, tau)`` (arrays of 12 motors, SI units), ``poll()`` (the newest
LowState that arrived since the last call, as ``wire.state_arrays`` gives it, or None; the number
of valid datagrams drained is added to ``received``, invalid ones to ``rejected``) and ``close()``.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import urllib.parse

import numpy as np

from hopftrack.errors import UsageError
from hopftrack.robot_io import wire


def parse_robot(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` (HOST an IPv4 address) -> (HOST, PORT); UsageError otherwise."""
    u = urllib.parse.urlsplit(url) if isinstance(url, str) else None
    try:
        port = u.port if u is not None else None
    except ValueError:
        port = None
    if u is None or u.scheme != "udp" or not u.hostname or port is None or u.path not in ("", "/"):
        raise UsageError(f"--robot {url!r}: expected udp://HOST:PORT, e.g. udp://127.0.0.1:8007")
    try:
        ipaddress.IPv4Address(u.hostname)
    except ValueError:
        raise UsageError(f"--robot {url!r}: HOST must be an IPv4 address (the sim-robot: 127.0.0.1)") from None
    if not 1 <= port <= 65535:
        raise UsageError(f"--robot {url!r}: port must be in 1..65535")
    return u.hostname, port


def sdk_module():
    """``unitree_legged_sdk.robot_interface``, or None where the wheel is not installed."""
    try:
        from unitree_legged_sdk import robot_interface
    except ImportError:
        return None
    return robot_interface


class WireLink:
    name = "wire"

    def __init__(self, host: str, port: int):
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1" if ipaddress.IPv4Address(host).is_loopback else "0.0.0.0", 0))
        self.sock.setblocking(False)
        self.received = self.rejected = 0

    def send(self, q, dq, kp, kd, tau) -> None:
        try:
            self.sock.sendto(wire.low_cmd(q, dq, kp, kd, tau), self.addr)
        except OSError:  # nobody listening (ECONNREFUSED on loopback): the state goes stale
            pass

    def poll(self):
        newest = None
        while True:
            try:
                data = self.sock.recv(2048)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                break
            try:
                newest = wire.parse(data, wire.LOW_STATE)
                self.received += 1
            except wire.WireError:
                self.rejected += 1
        return None if newest is None else wire.state_arrays(newest)

    def close(self) -> None:
        self.sock.close()


class SdkLink:
    """Through the Go1's SDK (``UDP(LOWLEVEL, local port, robot IP, robot port)``)."""

    name = "sdk"

    def __init__(self, host: str, port: int, ri=None):
        ri = ri or sdk_module()
        self.ri = ri
        with _quiet_stdout():  # the SDK prints "UDP Initialized ..." on stdout
            self.udp = ri.UDP(0xFF, 0, host, port)
        self.cmd, self.state = ri.LowCmd(), ri.LowState()
        self.udp.InitCmdData(self.cmd)
        self.received = self.rejected = 0

    def send(self, q, dq, kp, kd, tau) -> None:
        mc = self.cmd.motorCmd
        for i in range(wire.N_MOTORS):
            m = mc[i]
            m.mode, m.q, m.dq, m.Kp, m.Kd, m.tau = wire.SERVO_MODE, float(q[i]), float(dq[i]), float(kp[i]), float(kd[i]), float(tau[i])
        self.udp.SetSend(self.cmd)
        self.udp.Send()

    def poll(self):
        got = False
        while True:
            r = self.udp.Recv()
            if r == -1:
                break
            if r == 0:
                got = True
                self.received += 1
            else:
                self.rejected += 1
        if not got:
            return None
        st = self.state
        self.udp.GetRecv(st)
        ms = st.motorState
        motors = [ms[i] for i in range(16)]
        imu = st.imu
        return {"tick": int(st.tick), "quaternion": np.array(imu.quaternion, dtype=np.float64),
                "gyroscope": np.array(imu.gyroscope, dtype=np.float64),
                "accelerometer": np.array(imu.accelerometer, dtype=np.float64),
                "q": np.array([m.q for m in motors[:12]]), "dq": np.array([m.dq for m in motors[:12]]),
                "tau_est": np.array([m.tauEst for m in motors[:12]]),
                "foot_force": np.array(st.footForce, dtype=np.float64),
                "extra": np.array([m.q for m in motors[12:16]])}

    def close(self) -> None:
        with _quiet_stdout():
            del self.udp


class _quiet_stdout:
    def __enter__(self):
        import sys

        sys.stdout.flush()
        self.saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)

    def __exit__(self, *exc):
        os.dup2(self.saved, 1)
        os.close(self.saved)


def open_link(host: str, port: int, transport: str = "auto"):
    """``transport``: ``sdk`` (the Go1 SDK; UsageError if missing), ``wire`` or ``auto`` (the SDK if installed)."""
    ri = sdk_module() if transport in ("auto", "sdk") else None
    if transport == "sdk" and ri is None:
        raise UsageError("--transport sdk: the Go1 SDK (unitree-legged-sdk 3.8, module robot_interface) is not "
                         "installed; `pip install hopftrack[robot]` or use --transport wire")
    return SdkLink(host, port, ri) if ri is not None else WireLink(host, port)
