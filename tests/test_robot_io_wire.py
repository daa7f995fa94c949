"""The Go1 wire format (hopftrack.robot_io.wire) against the SDK's own encoder and decoder."""

import random
import socket
import struct
import time

import numpy as np
import pytest

from hopftrack.robot_io import wire


def test_sizes_and_crc_reference():
    assert (wire.LOW_CMD.itemsize, wire.LOW_STATE.itemsize) == (614, 807)
    rng = random.Random(0)
    data = bytes(rng.randrange(256) for _ in range(807))
    words = struct.unpack_from("<200I", data)
    assert wire.crc32_core(data, 200) == wire.crc32_core_bitwise(words)


def test_roundtrip_and_refusals():
    q = np.linspace(-1, 1, 12)
    data = wire.low_cmd(q, np.zeros(12), np.full(12, 100.0), np.full(12, 2.5), np.full(12, -1.5))
    cmd = wire.motor_commands(wire.parse(data, wire.LOW_CMD))
    assert np.allclose(cmd["q"], q, atol=1e-6) and np.all(cmd["kp"] == 100.0) and np.all(cmd["kd"] == 2.5)
    assert np.all(cmd["tau"] == -1.5)
    bad = bytearray(data)
    bad[30] ^= 1
    for d in (bytes(bad), data[:-1], b"\x00" + data[1:]):
        with pytest.raises(wire.WireError):
            wire.parse(d, wire.LOW_CMD)


def test_layout_table_names_every_field():
    t = wire.layout_table(wire.LOW_STATE)
    assert "| 755 | `tick` |" in t and "| 807 | (size) |" in t


# ---------------------------------------------------------------------------- against the SDK
@pytest.fixture
def sdk_pair():
    ri = pytest.importorskip("unitree_legged_sdk.robot_interface",
                             reason="unitree-legged-sdk 3.8 (cp311, x86_64 wheel) is not installed")
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    robot.settimeout(2.0)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    local = probe.getsockname()[1]
    probe.close()
    udp = ri.UDP(0xFF, local, "127.0.0.1", robot.getsockname()[1])
    yield ri, udp, robot, local
    robot.close()


def test_sdk_lowcmd_decodes(sdk_pair):
    ri, udp, robot, _ = sdk_pair
    cmd = ri.LowCmd()
    udp.InitCmdData(cmd)
    for i in range(12):
        m = cmd.motorCmd[i]
        m.q, m.dq, m.Kp, m.Kd, m.tau = 0.1 * i - 0.5, 0.25 * i, 20.0 + i, 0.5 + 0.0625 * i, -3.0 + 0.5 * i
    udp.SetSend(cmd)
    udp.Send()
    data, _ = robot.recvfrom(2048)
    assert len(data) == 614
    got = wire.motor_commands(wire.parse(data, wire.LOW_CMD))
    i = np.arange(12)
    assert np.allclose(got["q"], 0.1 * i - 0.5, atol=1e-6)
    assert np.allclose(got["dq"], 0.25 * i) and np.allclose(got["kp"], 20.0 + i)
    assert np.allclose(got["kd"], 0.5 + 0.0625 * i) and np.allclose(got["tau"], -3.0 + 0.5 * i)
    ours = wire.low_cmd(got["q"], got["dq"], got["kp"], got["kd"], got["tau"])
    assert ours == data  # byte for byte, the 8 unused slots included


def test_sdk_accepts_our_lowstate(sdk_pair):
    ri, udp, robot, local = sdk_pair
    msg = np.zeros((), dtype=wire.LOW_STATE)
    msg["imu"]["quaternion"] = (0.9, 0.1, -0.2, 0.3)
    msg["imu"]["accelerometer"] = (0.1, 0.2, 9.81)
    msg["motorState"]["q"][:12] = np.linspace(-2, 2, 12)
    msg["motorState"]["tauEst"][:12] = wire.fixed(np.linspace(-30, 30, 12), wire.TAU_EST_SCALE)
    msg["footForce"] = (10, 20, 30, 40)
    msg["tick"] = 123456
    data = wire.seal(msg)
    for payload, accepted in ((data[:-1] + bytes([data[-1] ^ 1]), False), (data + b"\0", False), (data, True)):
        robot.sendto(payload, ("127.0.0.1", local))
        for _ in range(500):
            r = udp.Recv()
            if r != -1 or not accepted:
                break
            time.sleep(0.001)
        time.sleep(0.01)
        if not accepted:
            while udp.Recv() != -1:
                pass
            continue
        assert r == 0
    st = ri.LowState()
    udp.GetRecv(st)
    assert st.tick == 123456 and list(st.footForce) == [10, 20, 30, 40]
    assert np.allclose(st.imu.quaternion, (0.9, 0.1, -0.2, 0.3), atol=1e-6)
    assert np.allclose([st.motorState[i].q for i in range(12)], np.linspace(-2, 2, 12), atol=1e-6)
    assert np.allclose([st.motorState[i].tauEst for i in range(12)], np.linspace(-30, 30, 12), atol=1 / 256)
