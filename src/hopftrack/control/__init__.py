"""The controller core: TG, state estimator, observation assembly, the outer-loop terms, action -> joint targets
(:mod:`.core`), for N simulated robots or one real one; NumPy only (the ONNX runtime of an
export, :mod:`.runtime`, adds ONNX Runtime). Every module imports only its siblings, so
``hopftrack export --out`` ships this package as it is (``hopftrack_runtime/``)."""

from .core import ControllerCore, ControlParams, RobotParams, joint_targets, wrap_angle
from .estimator import EstimatorParams, StateEstimator
from .layout import ACTION, ACTION_DIM, ACTION_LAYOUT, OBS_DIM, OBS_LAYOUT, ROBOT_SENSORS, SENSORS
from .params import TGParams, TGScaling, reference_speed
from .runtime import FORMAT, Controller, ControllerError, load_spec
from .terms import TERMS

__all__ = ["ACTION", "ACTION_DIM", "ACTION_LAYOUT", "FORMAT", "OBS_DIM", "OBS_LAYOUT", "ROBOT_SENSORS", "SENSORS", "TERMS",
           "ControlParams", "EstimatorParams", "StateEstimator",
           "Controller", "ControllerCore", "ControllerError", "RobotParams", "TGParams", "TGScaling", "joint_targets",
           "load_spec", "reference_speed", "wrap_angle"]
