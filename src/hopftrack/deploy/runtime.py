"""The robot-side controller of a hopftrack export: NumPy and ONNX Runtime, nothing else.

``hopftrack export --policy P --out DIR`` copies this file, with the TG modules it uses
(``hopf.py``, ``gaits.py``, ``params.py``: the same files hopftrack itself runs, so every
equation stays written once), into ``DIR/hopftrack_runtime/``. Use it from the robot's computer:

    import sys; sys.path.insert(0, "DIR")
    from hopftrack_runtime import Controller

    ctl = Controller("DIR")                  # reads DIR/controller.json and DIR/actor.onnx
    ctl.reset(sensors)                       # standing, right before the first step
    while running:                           # every 10 ms (controller.json: control.rate_hz)
        q_target = ctl.step(sensors, 0.6)    # (12,) joint position targets [rad] for the servos

``sensors`` is a mapping with the trunk and joint state at the time of the step (docs/deploy.md
gives the units and frames): ``base_linvel`` (3,) trunk-frame linear velocity [m/s],
``base_height`` trunk height above the ground [m], ``rpy`` (3,) roll, pitch, yaw (ZYX Euler) [rad],
``base_angvel`` (3,) trunk-frame angular velocity [rad/s], ``joint_pos`` (12,) [rad] and
``joint_vel`` (12,) [rad/s] in the joint order of ``controller.json`` (FR, FL, RR, RL x
ab/ad, thigh, knee). Targets go to position servos with the ``robot.kp`` / ``robot.kd`` of the
export. A step is: observation (the layout in ``controller.json``), the ONNX actor, the action
clipped to [-1, 1], the TG parameters ``A_h' = a0 + a1 |a|``, ``T' = t0 + t1 |a|``, one TG step,
``q* = clip(nominal + TG offsets + residual_scale * residual, joint limits)``: what
``hopftrack.env.LocomotionEnv`` does in simulation.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

if __name__ == "hopftrack.deploy.runtime":  # the source, inside the hopftrack package
    from hopftrack.env import features
    from hopftrack.tg import gaits, hopf, params
else:  # an export folder: the copies beside this file
    from . import features, gaits, hopf, params

FORMAT = "hopftrack-controller-v1"
SPEC_FILE = "controller.json"
#: The sensor values a step needs: name -> size (docs/deploy.md: units and frames).
SENSORS = {"base_linvel": 3, "base_height": 1, "rpy": 3, "base_angvel": 3, "joint_pos": 12, "joint_vel": 12}
#: The observation parts this runtime builds (the sensors, the command, the TG, the last action).
OBS_PARTS = (*SENSORS, "target_speed", "reference_speed", "phase_cos", "phase_sin", "prev_action")
#: Optional parts (``env.observation``): the moving averages of the speed error.
OPTIONAL_PARTS = ("speed_error_ema",)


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


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class Controller:
    """One robot: TG state, previous action and heading reference, and the ONNX actor."""

    def __init__(self, folder: str, threads: int = 1, providers=None):
        import onnxruntime as ort

        self.folder = folder
        self.spec = spec = load_spec(folder)
        try:
            tg, robot = spec["tg"], spec["robot"]
            self.dt = 1.0 / float(spec["control"]["rate_hz"])
            self.obs_layout = [(row["name"], int(row["size"])) for row in spec["observation"]["layout"]]
            self.obs_dim = int(spec["observation"]["size"])
            act = {row["name"]: (int(row["start"]), int(row["size"])) for row in spec["action"]["layout"]}
            self.action_dim = int(spec["action"]["size"])
            self.box = params.TGScaling(**{k: float(tg["box"][k]) for k in ("a0", "a1", "t0", "t1")})
            self.beta, self.alpha, self.sharpness = float(tg["beta"]), float(tg["alpha"]), float(tg["sharpness"])
            self.substeps, self.knee_amplitude = int(tg["rk4_substeps"]), float(tg["knee_amplitude"])
            # limit-cycle radius: "amplitude" (the paper's, mu = A_h'^2) or "unit" (signals scaled by A_h')
            self.unit = tg.get("oscillator", "amplitude") == "unit"
            self.lift_ramp = float(tg.get("knee_lift_ramp", 0.0)) if self.unit else 0.0
            self.amplitude_rate = float(tg.get("amplitude_rate", 0.0))  # absent in older exports: none
            self.start_phase = float(tg.get("start_phase", 0.0))  # absent in older exports: touch-down
            self.phase_offsets = np.asarray(tg["phase_offsets"], dtype=np.float64)
            self.nominal = np.asarray(robot["nominal_pose"], dtype=np.float64)
            self.lower = np.asarray(robot["joint_limits"]["lower"], dtype=np.float64)
            self.upper = np.asarray(robot["joint_limits"]["upper"], dtype=np.float64)
            self.link_length, self.theta0 = float(robot["link_length"]), float(robot["theta0"])
            self.thigh_sign, self.knee_sign = float(robot["thigh_sign"]), float(robot["knee_sign"])
            # one per joint (a single number in exports made before per-joint scales)
            self.residual_scale = np.broadcast_to(np.asarray(spec["action_to_targets"]["residual_scale"],
                                                             dtype=np.float64), (12,)).copy()
            self.foot_placement_gain = float(spec["action_to_targets"].get("foot_placement_gain", 0.0))
            self.foot_placement_tau = float(spec["action_to_targets"].get("foot_placement_tau", 0.0))
            self.foot_placement_deadband = float(spec["action_to_targets"].get("foot_placement_deadband", 0.0))
            self.foot_placement_legs = str(spec["action_to_targets"].get("foot_placement_legs", "all"))
            self._abad = [i for i, name in enumerate(robot["joint_order"]) if name.endswith("_hip")]
            self._thigh = [i for i, name in enumerate(robot["joint_order"]) if name.endswith("_thigh")]
            self._left = [name.split("_")[0][1] == "L" for name in robot["joint_order"][::3]]
            # the heading correction (absent in exports made before it: off)
            self.heading_tau = float(spec["action_to_targets"].get("heading_correction_tau", 0.0))
            self.track_width = float(robot.get("track_width", 0.0))
            self.heading_turn_gain = float(spec["action_to_targets"].get("heading_turn_gain", 0.0))
            self._front = [name.split("_")[0][0] == "F" for name in robot["joint_order"][::3]]
            self.speed_range = tuple(float(v) for v in spec["command"]["speed_range"])
            # the integral speed correction (absent in exports made before it: off)
            self.speed_integral = tuple(float(spec["command"].get(k, d)) for k, d in
                                        (("speed_integral_gain", 0.0), ("speed_integral_limit", 0.3),
                                         ("speed_integral_band", 0.25)))
            self.fall = {k: float(v) for k, v in spec["safety"]["fall"].items()}
            self.ema_taus = tuple(float(t) for t in spec["observation"].get("speed_error_ema_taus", ()))
            onnx = spec["onnx"]
        except (KeyError, TypeError, ValueError) as exc:
            raise ControllerError(f"{os.path.join(folder, SPEC_FILE)!r} is incomplete or malformed "
                                  f"({type(exc).__name__}: {exc}); export the policy again") from None
        self._res = slice(act["residual"][0], act["residual"][0] + act["residual"][1])
        self._amp, self._per = act["tg_amplitude"][0], act["tg_period"][0]
        if sum(n for _, n in self.obs_layout) != self.obs_dim or self.nominal.shape != (12,):
            raise ControllerError(f"{os.path.join(folder, SPEC_FILE)!r}: layout sizes do not add up; "
                                  "export the policy again")
        model = os.path.join(folder, onnx["file"])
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
        self._input, self._output = onnx["input"], onnx["output"]
        self._slices, start = {}, 0
        for name, n in self.obs_layout:
            self._slices[name] = slice(start, start + n)
            start += n
        unknown = [name for name in self._slices if name not in OBS_PARTS + OPTIONAL_PARTS]
        if unknown or set(OBS_PARTS) - set(self._slices):
            raise ControllerError(f"the export's observation parts {[n for n, _ in self.obs_layout]} are not "
                                  "the ones this runtime builds; use the runtime of the same export")
        self._obs = np.zeros(self.obs_dim)
        self._x32 = np.zeros((1, self.obs_dim), dtype=np.float32)
        self._y32 = np.zeros((1, self.action_dim), dtype=np.float32)
        self._binding = self._bind()
        self.reset()

    # ---------------------------------------------------------------------------- state
    def reset(self, sensors=None) -> None:
        """Back to the start of an episode: TG on its limit cycle at the gait's phase offsets,
        previous action 0, TG parameters of the zero action; the yaw of ``sensors`` (if given)
        becomes the heading reference (observation ``rpy[2]`` is yaw minus it)."""
        self.action = np.zeros(self.action_dim)
        self.amplitude = float(self.box.amplitude(0.0))
        self.period = float(self.box.period(0.0))
        self.x, self.z = gaits.initial_state(self.phase_offsets, self._radius(), self.beta, self.start_phase)
        self.yaw0 = 0.0 if sensors is None else float(np.asarray(sensors["rpy"], dtype=np.float64)[2])
        self.speed_error_ema = np.zeros(len(self.ema_taus))
        self.lateral_speed = 0.0  # v_y of the last observation (the foot placement's input)
        self.foot_placement_held = np.zeros(4)  # swing_hold: each leg's ab/ad offset at touchdown
        self.yaw_error, self.heading_speed = 0.0, 0.0  # the heading correction's inputs (last observation)
        self.speed_correction = 0.0  # u of the integral speed correction
        self.speed_correction_target = None  # the v_T u was found at (None: set at the first step)
        self.steps = 0

    def _radius(self) -> float:
        """Radius of the oscillators' limit cycle (``HopfTG``): 1 or A_h'."""
        return 1.0 if self.unit else self.amplitude

    def reference_speed(self) -> float:
        """v_ref (m/s) of the TG parameters in use (those of the last action)."""
        return float(params.reference_speed(self.amplitude, self.period, self.beta, self.link_length, self.theta0))

    # ---------------------------------------------------------------------------- one step
    def observation(self, sensors, target_speed: float) -> np.ndarray:
        """The actor's input (obs_dim,) float64, assembled in the order of the export's layout."""
        obs, sl = self._obs, self._slices
        for name, n in SENSORS.items():
            v = sensors[name]
            if np.size(v) != n:
                raise ControllerError(f"sensor {name!r} has {np.size(v)} values, expected {n}")
            try:
                obs[sl[name]] = v
            except (TypeError, ValueError):
                raise ControllerError(f"sensor {name!r}: {n} numbers expected, got {v!r:.80}") from None
        i = sl["rpy"].start + 2
        obs[i] = _wrap(obs[i] - self.yaw0)
        obs[sl["joint_pos"]] -= self.nominal
        self.yaw_error, self.heading_speed = float(obs[i]), target_speed
        target_speed = self.commanded_speed(target_speed, float(obs[sl["base_linvel"].start]))
        obs[sl["target_speed"]] = target_speed
        obs[sl["reference_speed"]] = self.reference_speed()
        r = np.maximum(np.hypot(self.x, self.z), 1e-9)
        obs[sl["phase_cos"]] = self.x / r
        obs[sl["phase_sin"]] = self.z / r
        obs[sl["prev_action"]] = self.action
        v_y = float(obs[sl["base_linvel"].start + 1])  # the foot placement's input (as the env)
        if self.foot_placement_tau > 0.0 and self.steps > 0:
            v_y = float(features.ema_step(np.array([self.lateral_speed]), v_y, self.dt, (self.foot_placement_tau,))[0])
        self.lateral_speed = v_y
        if "speed_error_ema" in sl:  # as the env: updated from every measurement after the first
            if self.steps > 0:
                err = target_speed - float(obs[sl["base_linvel"].start])
                self.speed_error_ema = features.ema_step(self.speed_error_ema, err, self.dt, self.ema_taus)
            obs[sl["speed_error_ema"]] = self.speed_error_ema
        if not np.isfinite(obs).all():
            raise ControllerError("a sensor value is NaN or infinite")
        return obs.copy()

    def commanded_speed(self, target_speed: float, v_x: float) -> float:
        """The speed the actor is commanded: v_T, or with the integral speed correction
        (``command.speed_integral_gain`` > 0) v_T + u, u updated from the measured v_x (as the env)."""
        gain, limit, band = self.speed_integral
        if not gain:
            return target_speed
        if self.steps > 0:
            self.speed_correction = float(features.speed_integral_step(
                self.speed_correction, target_speed, v_x, self.speed_correction_target, self.dt, gain, limit, band))
        self.speed_correction_target = target_speed
        return float(features.commanded_speed(target_speed, self.speed_correction))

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
        """Action -> joint targets (12,): clip, TG parameters, one TG step, offsets + residuals."""
        a = np.asarray(action, dtype=np.float64)
        a = np.minimum(np.maximum(np.where(a == a, a, 0.0), -1.0), 1.0)  # NaN -> 0, clip (the env's rule)
        self.action = a
        amplitude = float(self.box.amplitude(a[self._amp]))
        if self.amplitude_rate:
            amplitude = features.amplitude_rate_limit(amplitude, self.amplitude, self.amplitude_rate, self.dt)
        self.amplitude = amplitude
        self.period = float(self.box.period(a[self._per]))
        # One leg at a time on floats: on 4-element arrays NumPy's per-call overhead is twice the
        # arithmetic; the values are bitwise those of the array form the env runs (tested).
        legs = [hopf.hopf_step(x, z, self._radius(), self.period, self.beta, self.dt, self.substeps,
                               self.alpha, self.sharpness) for x, z in zip(self.x.tolist(), self.z.tolist())]
        self.x = np.array([leg[0] for leg in legs], dtype=np.float64)
        self.z = np.array([leg[1] for leg in legs], dtype=np.float64)
        if self.unit:
            offsets = hopf.joint_offsets(self.x, self.z, self.amplitude, self.knee_amplitude,
                                         self.thigh_sign, self.knee_sign, True, self.lift_ramp)
        else:
            offsets = hopf.joint_offsets(self.x, self.z, self.amplitude, self.knee_amplitude,
                                         self.thigh_sign, self.knee_sign)
        if self.heading_tau:
            offsets[self._thigh] *= features.heading_stride_scale(self.yaw_error, self.heading_speed, self.heading_tau,
                                                                  self.track_width, self._left)
        if self.heading_turn_gain:
            offsets[self._abad] += features.heading_turn_offsets(self.yaw_error, self.heading_turn_gain, self._front,
                                                                 self.z)
        if self.foot_placement_gain:
            abad = features.lateral_foot_placement(self.lateral_speed, self.foot_placement_gain,
                                                   self.foot_placement_deadband)
            abad, self.foot_placement_held = features.foot_placement_offsets(
                np.array([abad]), self.z, self.foot_placement_legs, self.foot_placement_held)
            offsets[self._abad] += abad
        self.steps += 1
        return np.minimum(np.maximum(self.nominal + offsets + self.residual_scale * a[self._res], self.lower),
                          self.upper)

    def step(self, sensors, target_speed: float) -> np.ndarray:
        """One control step: sensors now + target speed (m/s, clipped to the supported range)
        -> the 12 joint position targets (rad) to hold until the next step."""
        v = float(target_speed)
        if not math.isfinite(v):
            raise ControllerError(f"target speed {target_speed!r} is not a finite number")
        v = min(max(v, self.speed_range[0]), self.speed_range[1])
        return self.apply(self.policy(self.observation(sensors, v)))

    # ---------------------------------------------------------------------------- safety
    def fallen(self, sensors) -> str | None:
        """Why the robot counts as fallen (the training env's thresholds), or None."""
        h = float(np.asarray(sensors["base_height"], dtype=np.float64).reshape(-1)[0])
        roll, pitch = (float(v) for v in np.asarray(sensors["rpy"], dtype=np.float64)[:2])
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
        return self.nominal.copy()
