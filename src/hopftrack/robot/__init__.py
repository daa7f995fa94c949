"""The robot: our Go1-class MJCF and the one module that knows its joints, pose and mirror maps."""

from hopftrack.robot.model import (
    CONTROL_DT,
    JOINT_NAMES,
    LEGS,
    Robot,
    RobotError,
    default_xml,
    load_robot,
)

__all__ = ["CONTROL_DT", "JOINT_NAMES", "LEGS", "Robot", "RobotError", "default_xml", "load_robot"]
