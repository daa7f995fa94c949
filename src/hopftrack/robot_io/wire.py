"""The Go1's low-level UDP messages, byte for byte as ``unitree_legged_sdk`` 3.8 puts them on the wire.

The SDK's C++ structs (``LowCmd``, ``LowState``) hold floats; on the wire several fields are
packed into fixed-point ``int16`` (scale below: wire value = int(value * scale), truncated toward
zero as a C cast does). Every multi-byte field is little-endian, no padding. Found by experiment
against the SDK wheel on loopback (docs/deploy.md, "How the wire format was verified").

LowCmd, 614 bytes (the controller -> the robot)

| offset | field | wire type | scale |
|---|---|---|---|
| 0 | head | u8[2] = FE EF | |
| 2 | levelFlag | u8 = FF (low level) | |
| 3 | frameReserve | u8 | |
| 4 | SN | u32[2] | |
| 12 | version | u32[2] | |
| 20 | bandWidth | u16 | |
| 22 | motorCmd[20] | 27 bytes each (below) | |
| 562 | bms | u8 off, u8[3] reserve | |
| 566 | wirelessRemote | u8[40] | |
| 606 | reserve | u32 | |
| 610 | crc | u32 | |

MotorCmd, 27 bytes: ``mode`` u8 (+0; 0x0A servo), ``q`` f32 (+1), ``dq`` f32 (+5), ``tau`` i16
(+9, x256), ``Kp`` i16 (+11, x32), ``Kd`` i16 (+13, x16), ``reserve`` u32[3] (+15).

LowState, 807 bytes (the robot -> the controller)

| offset | field | wire type | scale |
|---|---|---|---|
| 0 | head, levelFlag, frameReserve, SN, version, bandWidth | as LowCmd | |
| 22 | imu.quaternion | f32[4] (w, x, y, z) | |
| 38 | imu.gyroscope | f32[3] rad/s | |
| 50 | imu.accelerometer | f32[3] m/s^2 | |
| 62 | imu.rpy | f32[3] rad | |
| 74 | imu.temperature | i8 | |
| 75 | motorState[20] | 32 bytes each (below) | |
| 715 | bms | u8 version_h, version_l, bms_status, SOC; i32 current; u16 cycle; i8[2] BQ_NTC, MCU_NTC; u8[10] cell_vol | |
| 739 | footForce | i16[4] | 1 |
| 747 | footForceEst | i16[4] | 1 |
| 755 | tick | u32 (ms) | |
| 759 | wirelessRemote | u8[40] | |
| 799 | reserve | u32 | |
| 803 | crc | u32 | |

MotorState, 32 bytes: ``mode`` u8 (+0), ``q`` f32 (+1), ``dq`` f32 (+5), ``ddq`` i16 (+9, x1),
``tauEst`` i16 (+11, x256), ``q_raw`` f32 (+13), ``dq_raw`` f32 (+17), ``ddq_raw`` i16 (+21),
``temperature`` i8 (+23), ``reserve`` u32[2] (+24).

CRC: Unitree's ``crc32_core`` over the first ``size // 4 - 1`` little-endian 32-bit words (LowCmd
152 words = bytes 0-607, LowState 200 words = bytes 0-799; the last bytes of ``reserve`` before
``crc`` are not covered): polynomial 0x04C11DB7, initial value 0xFFFFFFFF, each word's bits from
the most significant, no reflection, no final xor. It equals CRC-32/MPEG-2 over the words written
big-endian (:func:`crc32_core`). The SDK refuses a LowState of the wrong size, head, levelFlag or CRC.
"""

from __future__ import annotations

import struct

import numpy as np

HEAD = (0xFE, 0xEF)
LOW_LEVEL = 0xFF
SERVO_MODE = 0x0A
#: The SDK's "no position / velocity loop" markers (``PosStopF``, ``VelStopF``).
POS_STOP = 2.146e9
VEL_STOP = 16000.0

_HEADER = [("head", "u1", (2,)), ("levelFlag", "u1"), ("frameReserve", "u1"), ("SN", "<u4", (2,)),
           ("version", "<u4", (2,)), ("bandWidth", "<u2")]

MOTOR_CMD = np.dtype([("mode", "u1"), ("q", "<f4"), ("dq", "<f4"), ("tau", "<i2"), ("Kp", "<i2"),
                      ("Kd", "<i2"), ("reserve", "<u4", (3,))])
LOW_CMD = np.dtype(_HEADER + [("motorCmd", MOTOR_CMD, (20,)), ("bms", [("off", "u1"), ("reserve", "u1", (3,))]),
                              ("wirelessRemote", "u1", (40,)), ("reserve", "<u4"), ("crc", "<u4")])

IMU = np.dtype([("quaternion", "<f4", (4,)), ("gyroscope", "<f4", (3,)), ("accelerometer", "<f4", (3,)),
                ("rpy", "<f4", (3,)), ("temperature", "i1")])
MOTOR_STATE = np.dtype([("mode", "u1"), ("q", "<f4"), ("dq", "<f4"), ("ddq", "<i2"), ("tauEst", "<i2"),
                        ("q_raw", "<f4"), ("dq_raw", "<f4"), ("ddq_raw", "<i2"), ("temperature", "i1"),
                        ("reserve", "<u4", (2,))])
BMS_STATE = np.dtype([("version_h", "u1"), ("version_l", "u1"), ("bms_status", "u1"), ("SOC", "u1"),
                      ("current", "<i4"), ("cycle", "<u2"), ("BQ_NTC", "i1", (2,)), ("MCU_NTC", "i1", (2,)),
                      ("cell_vol", "u1", (10,))])
LOW_STATE = np.dtype(_HEADER + [("imu", IMU), ("motorState", MOTOR_STATE, (20,)), ("bms", BMS_STATE),
                                ("footForce", "<i2", (4,)), ("footForceEst", "<i2", (4,)), ("tick", "<u4"),
                                ("wirelessRemote", "u1", (40,)), ("reserve", "<u4"), ("crc", "<u4")])

#: Fixed-point scales (wire int16 = value * scale).
TAU_SCALE, KP_SCALE, KD_SCALE, TAU_EST_SCALE = 256.0, 32.0, 16.0, 256.0
LOW_CMD_SIZE, LOW_STATE_SIZE = LOW_CMD.itemsize, LOW_STATE.itemsize
assert (LOW_CMD_SIZE, LOW_STATE_SIZE) == (614, 807)
N_MOTORS = 12  # the Go1 uses motors 0..11 of the 20 slots: FR, FL, RR, RL x (hip, thigh, calf)


class WireError(ValueError):
    """A datagram that is not a valid message (size, head, level or CRC)."""


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i << 24
        for _ in range(8):
            c = ((c << 1) ^ 0x04C11DB7) if c & 0x80000000 else (c << 1)
        table.append(c & 0xFFFFFFFF)
    return table


_TABLE = _crc_table()


def crc32_core(data: bytes | bytearray | memoryview, words: int) -> int:
    """Unitree's ``crc32_core`` over the first ``words`` little-endian 32-bit words of ``data``."""
    be = struct.pack(f">{words}I", *struct.unpack_from(f"<{words}I", data))
    crc, table = 0xFFFFFFFF, _TABLE
    for b in be:
        crc = ((crc << 8) & 0xFFFFFFFF) ^ table[(crc >> 24) ^ b]
    return crc


def crc32_core_bitwise(words) -> int:
    """The SDK's algorithm literally, bit by bit (a reference for the tests)."""
    crc = 0xFFFFFFFF
    for data in words:
        xbit = 1 << 31
        for _ in range(32):
            crc = (((crc << 1) & 0xFFFFFFFF) ^ 0x04C11DB7) if crc & 0x80000000 else ((crc << 1) & 0xFFFFFFFF)
            if data & xbit:
                crc ^= 0x04C11DB7
            xbit >>= 1
    return crc


def seal(msg: np.ndarray) -> bytes:
    """The message's bytes with head, level and CRC filled in."""
    msg["head"] = HEAD
    msg["levelFlag"] = LOW_LEVEL
    buf = bytearray(msg.tobytes())
    struct.pack_into("<I", buf, len(buf) - 4, crc32_core(buf, len(buf) // 4 - 1))
    return bytes(buf)


def parse(data: bytes, dtype: np.dtype) -> np.ndarray:
    """A received datagram as a record of ``dtype`` (LOW_CMD or LOW_STATE); WireError if the SDK would refuse it."""
    if len(data) != dtype.itemsize:
        raise WireError(f"{len(data)} bytes, expected {dtype.itemsize}")
    if data[0] != HEAD[0] or data[1] != HEAD[1] or data[2] != LOW_LEVEL:
        raise WireError("wrong head or level flag")
    crc = struct.unpack_from("<I", data, len(data) - 4)[0]
    if crc != crc32_core(data, len(data) // 4 - 1):
        raise WireError("CRC mismatch")
    return np.frombuffer(data, dtype=dtype)[0].copy()


def fixed(value, scale: float) -> np.ndarray:
    """Float(s) -> the wire's int16 fixed point, truncated toward zero and saturated like int16."""
    return np.clip(np.trunc(np.asarray(value, dtype=np.float64) * scale), -32768, 32767).astype(np.int16)


def low_cmd(q, dq, kp, kd, tau, mode: int = SERVO_MODE) -> bytes:
    """A sealed LowCmd for motors 0..11 (arrays of 12; the other 8 slots as the SDK's InitCmdData leaves them)."""
    msg = np.zeros((), dtype=LOW_CMD)
    m = msg["motorCmd"]
    m["mode"] = SERVO_MODE
    m["q"], m["dq"] = POS_STOP, VEL_STOP
    m["mode"][:N_MOTORS] = mode
    m["q"][:N_MOTORS] = q
    m["dq"][:N_MOTORS] = dq
    m["tau"][:N_MOTORS] = fixed(tau, TAU_SCALE)
    m["Kp"][:N_MOTORS] = fixed(kp, KP_SCALE)
    m["Kd"][:N_MOTORS] = fixed(kd, KD_SCALE)
    return seal(msg)


def motor_commands(msg: np.ndarray) -> dict[str, np.ndarray]:
    """A parsed LowCmd's motors 0..11 in SI units: q, dq (rad, rad/s), kp, kd, tau (N m)."""
    m = msg["motorCmd"][:N_MOTORS]
    return {"mode": m["mode"].astype(np.int64), "q": m["q"].astype(np.float64), "dq": m["dq"].astype(np.float64),
            "kp": m["Kp"] / KP_SCALE, "kd": m["Kd"] / KD_SCALE, "tau": m["tau"] / TAU_SCALE}


def state_arrays(msg: np.ndarray) -> dict[str, np.ndarray]:
    """A parsed LowState as float64 arrays (the keys of :func:`hopftrack.robot_io.sensors.from_state`)."""
    m = msg["motorState"]
    return {"tick": int(msg["tick"]), "quaternion": msg["imu"]["quaternion"].astype(np.float64),
            "gyroscope": msg["imu"]["gyroscope"].astype(np.float64),
            "accelerometer": msg["imu"]["accelerometer"].astype(np.float64),
            "q": m["q"][:N_MOTORS].astype(np.float64), "dq": m["dq"][:N_MOTORS].astype(np.float64),
            "tau_est": m["tauEst"][:N_MOTORS] / TAU_EST_SCALE, "foot_force": msg["footForce"].astype(np.float64),
            "extra": m["q"][N_MOTORS:].astype(np.float64)}


def layout_table(dtype: np.dtype) -> str:
    """A Markdown table of a message's fields, offsets and wire types (docs/deploy.md is generated from it)."""
    rows = ["| offset | field | wire type |", "|---|---|---|"]
    for name in dtype.names:
        base, off = dtype.fields[name][:2]
        if base.subdtype is not None:
            inner, shape = base.subdtype
            kind = f"{_type_name(inner)}[{'x'.join(map(str, shape))}]"
        else:
            kind = _type_name(base)
        rows.append(f"| {off} | `{name}` | {kind} ({base.itemsize} bytes) |")
    rows.append(f"| {dtype.itemsize} | (size) | |")
    return "\n".join(rows) + "\n"


def _type_name(dt: np.dtype) -> str:
    if dt.names:
        return "{" + ", ".join(f"{n} {_type_name(dt.fields[n][0])}" for n in dt.names) + "}"
    if dt.subdtype is not None:
        inner, shape = dt.subdtype
        return f"{_type_name(inner)}[{'x'.join(map(str, shape))}]"
    return {"u": "u", "i": "i", "f": "f"}[dt.kind] + str(8 * dt.itemsize)
