"""The robot-side controller of a hopftrack export: the controller core for one robot and the
ONNX actor; NumPy and ONNX Runtime, nothing else.

``hopftrack export --policy P --out DIR`` copies this package (``hopftrack.control``, the same
files hopftrack itself runs, so every equation stays written once) into ``DIR/hopftrack_runtime/``
(installable: ``pip install DIR``). Use it from the robot's computer:

    import sys; sys.path.insert(0, "DIR")
    from hopftrack_runtime import Controller

    ctl = Controller("DIR")                  # reads DIR/controller.json and DIR/actor.onnx
    ctl.reset(sensors)                       # standing, right before the first step
    while running:                           # every 10 ms (controller.json: control.dt)
        q_target = ctl.step(sensors, 0.6)    # (12,) joint position targets [rad] for the servos
        # a steering export (controller.json control.terms.steer) also takes (v_x, v_y, yaw rate):
        q_target = ctl.step(sensors, (0.5, 0.0, 0.8))

``sensors`` is a mapping with the robot's measurements at the time of the step:
:attr:`Controller.sensor_sizes` names them. A controller with the state estimator (controller.json
``control.estimator``) reads what a Go1 measures (``layout.ROBOT_SENSORS``: IMU, joint encoders,
foot forces); one without it, the trunk state (``layout.SENSORS``: velocity, height, ...).
docs/deploy.md gives the units and frames. Targets go to position servos with
the ``robot.kp`` / ``robot.kd`` of the export. A step is :meth:`ControllerCore.observe`, the ONNX
actor, :meth:`ControllerCore.act`: what ``hopftrack.env.LocomotionEnv`` runs in simulation.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from .core import ControllerCore, ControlParams
from .rotations import quat_to_rpy

FORMAT = "hopftrack-controller-v2"
SPEC_FILE = "controller.json"


class ControllerError(ValueError):
    """An export folder or a sensor value the controller cannot use (the message is one line)."""


def load_spec(folder: str) -> dict:
    """``controller.json`` of an export folder, checked for its format; ControllerError otherwise."""
    path = os.path.join(folder, SPEC_FILE)
    if not os.path.isfile(path):
        raise ControllerError(f"{folder!r} has no {SPEC_FILE}; it is not a hopftrack export "
                              f"(write one with `hopftrack export --out`)")
    try:
        with open(path, encoding="utf-8") as f:
            spec = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        msg = getattr(exc, "msg", None) or getattr(exc, "strerror", None) or type(exc).__name__
        raise ControllerError(f"{path!r} is unreadable or not valid JSON ({msg}); export the policy again") from None
    if not isinstance(spec, dict) or spec.get("format") != FORMAT:
        got = spec.get("format") if isinstance(spec, dict) else type(spec).__name__
        raise ControllerError(f"{path!r}: format {got!r}, expected {FORMAT!r}; export the policy again")
    return spec


class Controller:
    """One robot: the controller core (N = 1) and the ONNX actor."""

    def __init__(self, folder: str, threads: int = 1, providers=None):
        import onnxruntime as ort

        self.folder = folder
        self.spec = spec = load_spec(folder)
        where = os.path.join(folder, SPEC_FILE)
        try:
            self.params = ControlParams.from_dict(spec["control"])
            self.fall = {k: float(v) for k, v in spec["safety"]["fall"].items()}
            onnx = spec["onnx"]
            self.obs_dim, self.action_dim = int(spec["observation"]["size"]), int(spec["action"]["size"])
            model = os.path.join(folder, onnx["file"])
            self._input, self._output = onnx["input"], onnx["output"]
        except (KeyError, TypeError, ValueError) as exc:
            raise ControllerError(f"{where!r} is incomplete or malformed "
                                  f"({type(exc).__name__}: {exc}); export the policy again") from None
        self.core = ControllerCore(self.params, 1)
        self.sensor_sizes = self.params.sensors
        self.dt = self.params.dt
        self.speed_range = self.params.speed_range
        steer = self.params.terms.get("steer")
        #: the largest |lateral speed| (m/s) and |yaw rate| (rad/s) a command may have (0, 0: forward only)
        self.steer_limits = (0.0, 0.0) if steer is None else (steer.lateral_limit, steer.yaw_rate_limit)
        if self.core.obs_dim != self.obs_dim or len(self.params.robot.nominal) != 12:
            raise ControllerError(f"{where!r}: layout sizes do not add up; export the policy again")
        if not os.path.isfile(model):
            raise ControllerError(f"{folder!r} has no {onnx['file']}; export the policy again")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        try:
            self.session = ort.InferenceSession(model, sess_options=opts,
                                                providers=providers or ["CPUExecutionProvider"])
        except Exception as exc:  # ONNX Runtime raises its own exception types
            line = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
            raise ControllerError(f"{model!r} is not a loadable ONNX model ({line}); export the policy again") from None
        self._x32 = np.zeros((1, self.obs_dim), dtype=np.float32)
        self._y32 = np.zeros((1, self.action_dim), dtype=np.float32)
        self._binding = self._bind()
        self.reset()

    # ---------------------------------------------------------------------------- state
    def reset(self, sensors=None) -> None:
        """Back to the start of an episode: TG on its limit cycle at the gait's phase offsets,
        previous action 0, TG parameters of the zero action; the yaw of ``sensors`` (if given)
        becomes the heading reference (observation ``rpy[2]`` is yaw minus it); the state
        estimator starts again at the next step."""
        yaw = 0.0 if sensors is None else float(self._rpy(sensors)[2])
        self.core.reset(np.array([0]), yaw)
        self.core.trunk = None
        self.steps = 0

    @property
    def x(self) -> np.ndarray:
        """(4,) the oscillators' x (legs FR, FL, RR, RL)."""
        return self.core.tg.x[0]

    @property
    def z(self) -> np.ndarray:
        return self.core.tg.z[0]

    @property
    def amplitude(self) -> float:
        return float(self.core.amplitude[0])

    @property
    def period(self) -> float:
        return float(self.core.period[0])

    def reference_speed(self) -> float:
        """v_ref (m/s) of the TG parameters in use (those of the last action)."""
        return float(self.core.reference_speed()[0])

    # ---------------------------------------------------------------------------- one step
    def _sensor(self, sensors, name: str) -> np.ndarray:
        n = self.sensor_sizes[name]
        try:
            v = sensors[name]
        except (KeyError, TypeError):
            raise ControllerError(f"sensor {name!r} is missing; a step needs {', '.join(self.sensor_sizes)}") from None
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise ControllerError(f"sensor {name!r}: {n} numbers expected, got {v!r:.80}") from None
        if a.size != n:
            raise ControllerError(f"sensor {name!r} has {a.size} values, expected {n}")
        return a.reshape(1, n)

    def observation(self, sensors, target_speed: float, steer=(0.0, 0.0)) -> np.ndarray:
        """The actor's input (obs_dim,) float64, assembled in the order of the export's layout
        (``steer``: lateral speed m/s and yaw rate rad/s, for a steering export)."""
        arrays = {name: self._sensor(sensors, name) for name in self.sensor_sizes}
        obs = self.core.observe(arrays, np.array([float(target_speed)]), np.array([self.steps == 0]),
                                steer=np.asarray(steer, dtype=np.float64).reshape(1, 2))[1][0]
        if not np.isfinite(obs).all():
            raise ControllerError("a sensor value is NaN or infinite")
        return obs

    def _bind(self):
        """ONNX Runtime's I/O binding of two fixed buffers (a few us less per call than ``run``),
        kept only if it gives ``run``'s answer on a test input."""
        b = None
        try:
            b = self.session.io_binding()
            b.bind_cpu_input(self._input, self._x32)
            b.bind_output(self._output, "cpu", 0, np.float32, list(self._y32.shape), self._y32.ctypes.data)
            self._x32[0] = np.linspace(-1.0, 1.0, self.obs_dim)
            self.session.run_with_iobinding(b)
            ok = np.array_equal(self._y32, self.session.run([self._output], {self._input: self._x32})[0])
        except Exception:  # an ONNX Runtime without it: plain run()
            ok = False
        self._x32[:] = 0.0
        return b if ok else None

    def policy(self, obs: np.ndarray) -> np.ndarray:
        """The raw actions (action_dim,) float64 of the ONNX actor for one observation."""
        self._x32[0] = obs
        if self._binding is not None:
            self.session.run_with_iobinding(self._binding)
            return self._y32[0].astype(np.float64)
        return self.session.run([self._output], {self._input: self._x32})[0][0].astype(np.float64)

    def apply(self, action: np.ndarray) -> np.ndarray:
        """Action -> joint targets (12,): the core's act stage."""
        q = self.core.act(np.asarray(action, dtype=np.float64).reshape(1, -1))[0]
        self.steps += 1
        return q

    def command(self, command) -> tuple[float, tuple[float, float]]:
        """A command as the controller takes it: a forward speed (m/s), or (v_x m/s, v_y m/s, yaw
        rate rad/s) (v_y + = left, yaw rate + = turning left), each clipped to the supported range;
        ControllerError if it is not finite, not 1 or 3 numbers, or steers a forward-only export."""
        try:
            c = [float(v) for v in (command if isinstance(command, (tuple, list, np.ndarray)) else (command,))]
        except (TypeError, ValueError):
            raise ControllerError(f"command {command!r:.60}: a speed or (v_x, v_y, yaw rate) expected") from None
        if len(c) not in (1, 3) or not all(math.isfinite(v) for v in c):
            raise ControllerError(f"command {command!r:.60}: a finite speed or (v_x, v_y, yaw rate) expected")
        v = min(max(c[0], self.speed_range[0]), self.speed_range[1])
        steer = (0.0, 0.0) if len(c) == 1 else (c[1], c[2])
        if steer != (0.0, 0.0) and self.steer_limits == (0.0, 0.0):
            raise ControllerError("this export takes forward-speed commands only (no steer term); "
                                  "command (v_x, 0, 0) or export a steering policy")
        lat, yaw = self.steer_limits
        return v, (min(max(steer[0], -lat), lat), min(max(steer[1], -yaw), yaw))

    def step(self, sensors, command) -> np.ndarray:
        """One control step: sensors now + the command (a target speed m/s, or (v_x, v_y, yaw
        rate) for a steering export; clipped to the supported ranges, :meth:`command`) -> the 12
        joint position targets (rad) to hold until the next step."""
        v, steer = self.command(command)
        action = self.policy(self.observation(sensors, v, steer))
        if not np.isfinite(action).all():
            raise ControllerError("the policy's action is NaN or infinite (a broken actor.onnx?); stop the robot")
        return self.apply(action)

    # ---------------------------------------------------------------------------- safety
    def _rpy(self, sensors) -> np.ndarray:
        """(3,) roll, pitch, yaw of ``sensors`` (from the IMU's quaternion with the estimator)."""
        if self.core.estimator is None:
            return self._sensor(sensors, "rpy")[0]
        q = self._sensor(sensors, "imu_quaternion")[0]
        return quat_to_rpy(q / np.linalg.norm(q)) if np.linalg.norm(q) > 0 else np.full(3, np.nan)

    def fallen(self, sensors) -> str | None:
        """Why the robot counts as fallen (the training env's thresholds), or None. With the
        estimator the height is its estimate at the last step (none before the first)."""
        if self.core.estimator is None:
            h = float(self._sensor(sensors, "base_height")[0, 0])
        else:
            h = float(self.core.trunk["base_height"][0]) if self.core.trunk is not None else math.inf
        roll, pitch = (float(v) for v in self._rpy(sensors)[:2])
        if not (math.isfinite(h) and math.isfinite(roll) and math.isfinite(pitch)):
            return "a trunk sensor value is NaN or infinite"
        if h < self.fall["min_height"]:
            return f"trunk height {h:.3f} m < {self.fall['min_height']:g} m"
        if abs(roll) > self.fall["max_roll"]:
            return f"|roll| {abs(roll):.3f} rad > {self.fall['max_roll']:g} rad"
        if abs(pitch) > self.fall["max_pitch"]:
            return f"|pitch| {abs(pitch):.3f} rad > {self.fall['max_pitch']:g} rad"
        return None

    def stand_targets(self) -> np.ndarray:
        """The nominal pose (12,): the position targets to send to stop (stand)."""
        return np.array(self.params.robot.nominal)
