"""LowState -> the controller's ``sensors`` mapping, and which exports the robot's sensors can run.

The robot's sensors (the keys an export with an estimator takes in ``step`` / ``reset``):

| key | size | from the LowState |
|---|---|---|
| `imu_quaternion` | 4 | `imu.quaternion` (w, x, y, z) |
| `imu_gyroscope` | 3 | `imu.gyroscope` (rad/s, trunk frame) |
| `imu_accelerometer` | 3 | `imu.accelerometer` (m/s^2, trunk frame) |
| `joint_pos` | 12 | `motorState[0..11].q` (rad) |
| `joint_vel` | 12 | `motorState[0..11].dq` (rad/s) |
| `foot_force` | 4 | `footForce` (legs FR, FL, RR, RL) |

An export that needs anything else (the true-state exports: `base_linvel`, `base_height`, `rpy`,
`base_angvel`) needs simulator-only inputs; ``run`` refuses it unless ``--sim-truth`` is given,
which feeds them from the sim-robot's extra slots (:func:`truth_sensors`, TEMPORARY: until every
export carries the estimator).
"""

from __future__ import annotations

import numpy as np

from hopftrack.control.layout import ROBOT_SENSORS
from hopftrack.control.layout import SENSORS as TRUTH_SENSORS
from hopftrack.errors import UsageError


def from_state(st: dict) -> dict[str, np.ndarray]:
    """The robot's sensors of a LowState (``wire.state_arrays`` / ``link`` form)."""
    return {"imu_quaternion": st["quaternion"], "imu_gyroscope": st["gyroscope"],
            "imu_accelerometer": st["accelerometer"], "joint_pos": st["q"], "joint_vel": st["dq"],
            "foot_force": st["foot_force"]}


def truth_sensors(st: dict) -> dict[str, np.ndarray]:
    """TEMPORARY adapter: the true-state sensors of the old exports, from the sim-robot's extra
    slots (``motorState[12..15].q``: trunk velocity in the trunk frame, trunk height). A real
    Go1 sends zeros there: never use it on a robot."""
    from hopftrack.env.state import quat_to_rpy

    e = st["extra"]
    return {"base_linvel": e[0:3], "base_height": e[3:4], "rpy": quat_to_rpy(st["quaternion"]),
            "base_angvel": st["gyroscope"], "joint_pos": st["q"], "joint_vel": st["dq"]}


def needed(ctl) -> dict[str, int]:
    """name -> size of what the controller's step needs (``ctl.sensor_sizes``, or the old runtime's SENSORS)."""
    sizes = getattr(ctl, "sensor_sizes", None)
    if sizes is None:
        from hopftrack.control.layout import SENSORS

        sizes = SENSORS
    return {str(k): int(v) for k, v in dict(sizes).items()}


def adapter(ctl, sim_truth: bool):
    """The function LowState -> sensors for this controller; UsageError if the robot cannot feed it."""
    need = needed(ctl)
    if all(ROBOT_SENSORS.get(k) == n for k, n in need.items()):
        return from_state
    if sim_truth and all(TRUTH_SENSORS.get(k) == n for k, n in need.items()):
        return truth_sensors
    extra = sorted(k for k in need if k not in ROBOT_SENSORS)
    raise UsageError(f"this export needs simulator-only inputs ({', '.join(extra)}); a robot has only "
                     f"{', '.join(ROBOT_SENSORS)} (against the sim-robot, --sim-truth feeds its true state)")


_FROM = {"imu_quaternion": "`imu.quaternion` (w, x, y, z)", "imu_gyroscope": "`imu.gyroscope` (rad/s, trunk frame)",
         "imu_accelerometer": "`imu.accelerometer` (m/s^2 specific force, trunk frame)",
         "joint_pos": "`motorState[0..11].q` (rad)", "joint_vel": "`motorState[0..11].dq` (rad/s)",
         "foot_force": "`footForce` (N in the sim-robot; legs FR, FL, RR, RL)"}


def sensors_table() -> str:
    """The robot's sensors and where each comes from in a LowState (docs/deploy.md is generated from it)."""
    rows = ["| key | size | from the LowState |", "|---|---|---|"]
    rows += [f"| `{k}` | {n} | {_FROM[k]} |" for k, n in ROBOT_SENSORS.items()]
    return "\n".join(rows) + "\n"
