"""``hopftrack export --out DIR``: a deployable controller folder.

``DIR`` holds

* ``actor.onnx``: the actor (``hopftrack.evaluate.onnx_export``: normaliser + MLP + mean), with
  every part of ``controller.json`` but ``verification`` as ONNX ``metadata_props`` (JSON text
  per key), so the file alone still says what it expects;
* ``controller.json``: everything a robot-side runtime needs (:func:`controller_spec`): the
  observation and action layouts, the TG constants and box, control rate, joint order, nominal
  pose, gains, joint and torque limits, link length, theta0, joint signs, residual scale,
  supported speeds, fall thresholds, the sensors, the checks run at export, and the policy's
  whole config tree;
* ``hopftrack_runtime/``: the runtime (``hopftrack/deploy/runtime.py``) with the TG modules it
  imports (``hopftrack/tg/hopf.py``, ``gaits.py``, ``params.py``), copied as they are: NumPy and
  ONNX Runtime only.

The folder is built in ``DIR.tmp-<pid>`` and renamed into place; an existing non-empty ``DIR``
is refused unless it is a previous export (then it is replaced). Two checks run before the
rename: ONNX Runtime vs PyTorch on 200 recorded observations (``onnx_export.verify``), and the
runtime replaying the PyTorch policy's own simulated run (its sensors, step by step): the joint
targets it computes against the env's.
"""

from __future__ import annotations

import json
import os
import shutil

import numpy as np

from hopftrack.errors import UsageError
from hopftrack.files import move_folder_into_place

RUNTIME_PACKAGE = "hopftrack_runtime"
ACTOR_FILE = "actor.onnx"
#: Largest |runtime - env| joint target (rad) on the replayed run that the export accepts.
REPLAY_TOLERANCE = 1e-4
REPLAY_SECONDS = 2.0
REPLAY_TARGET = 0.6

_INIT = '''"""hopftrack's exported controller runtime (NumPy + ONNX Runtime); see runtime.py."""

from .runtime import FORMAT, SENSORS, Controller, ControllerError, load_spec

__all__ = ["FORMAT", "SENSORS", "Controller", "ControllerError", "load_spec"]
'''

#: The sensors the runtime reads: name -> (size, unit, frame and meaning).
SENSOR_DOC = {
    "base_linvel": (3, "m/s", "trunk linear velocity (vx forward, vy left, vz up) in the trunk frame"),
    "base_height": (1, "m", "height of the trunk origin above the ground"),
    "rpy": (3, "rad", "trunk roll, pitch, yaw: ZYX Euler angles of the trunk in the world frame "
                      "(R = Rz(yaw) Ry(pitch) Rx(roll)); yaw relative to the yaw at reset()"),
    "base_angvel": (3, "rad/s", "trunk angular velocity in the trunk frame (gyroscope)"),
    "joint_pos": (12, "rad", "joint angles, robot.joint_order (nominal pose = robot.nominal_pose)"),
    "joint_vel": (12, "rad/s", "joint velocities, robot.joint_order"),
}


def runtime_sources() -> dict[str, str]:
    """File name in ``hopftrack_runtime/`` -> the source file in this package it is a copy of."""
    from hopftrack.deploy import runtime
    from hopftrack.env import features
    from hopftrack.tg import gaits, hopf, params

    return {f"{m.__name__.rsplit('.', 1)[1]}.py": m.__file__ for m in (runtime, hopf, gaits, params, features)}


def _layout(layout) -> list[dict]:
    rows, start = [], 0
    for name, size, meaning, mirror in layout:
        rows.append({"name": name, "start": start, "size": size, "meaning": meaning, "mirror": mirror})
        start += size
    return rows


def controller_spec(policy, robot=None) -> dict:
    """controller.json (without ``verification``) for a policy and the robot of its env."""
    import hopftrack
    from hopftrack.deploy.runtime import FORMAT
    from hopftrack.env.config import CONTROL_HZ
    from hopftrack.env.locomotion import robot_for
    from hopftrack.env.observation import ACTION_DIM, ACTION_LAYOUT, obs_dim, obs_layout
    from hopftrack.evaluate.onnx_export import OPSET
    from hopftrack.robot import JOINT_NAMES, LEGS
    from hopftrack.tg import gait_offsets

    env = policy.config.env
    robot = robot or robot_for(env)
    tg, box = env.tg, env.tg.box
    lo, hi = robot.nominal_joint_range()
    fl = lambda a: [float(v) for v in np.asarray(a).ravel()]  # noqa: E731
    return {
        "format": FORMAT,
        "hopftrack_version": hopftrack.__version__,
        "source": policy.source,
        "method": policy.config.method,
        "control": {"rate_hz": CONTROL_HZ, "dt": 1.0 / CONTROL_HZ,
                    "note": "call step() once per control period; hold its targets until the next call"},
        "onnx": {"file": ACTOR_FILE, "input": "obs", "output": "actions", "dtype": "float32",
                 "input_shape": ["batch", obs_dim(env.observation)], "output_shape": ["batch", ACTION_DIM],
                 "opset": OPSET,
                 "contains": "observation normaliser (training statistics) -> MLP -> action mean; not clipped"},
        "observation": {"size": obs_dim(env.observation), "layout": _layout(obs_layout(env.observation)),
                        "speed_error_ema_taus": [float(t) for t in env.observation.speed_error_ema]},
        "action": {"size": ACTION_DIM, "layout": _layout(ACTION_LAYOUT), "clip": [-1.0, 1.0],
                   "nan": "becomes 0 before clipping"},
        "sensors": {k: {"size": n, "unit": u, "meaning": m} for k, (n, u, m) in SENSOR_DOC.items()},
        "tg": {
            "alpha": tg.alpha, "sharpness": tg.sharpness, "beta": tg.beta, "rk4_substeps": tg.rk4_substeps,
            "knee_amplitude": tg.knee_amplitude, "gait": tg.gait, "phase_offsets": fl(gait_offsets(tg.gait)),
            "oscillator": getattr(tg, "oscillator", "amplitude"),
            "knee_lift_ramp": float(getattr(tg, "knee_lift_ramp", 0.0)),
            "amplitude_rate": float(getattr(tg, "amplitude_rate", 0.0)),
            "amplitude_rate_equation": "amplitude_rate r > 0: A_h' = clip(a0 + a1 |a_amp|, A_prev - r dt, "
                                       "A_prev + r dt), A_prev the last step's A_h' (a0 after a reset)",
            "start_phase": float(getattr(tg, "start_phase", 0.0)),
            "legs": list(LEGS),
            "box": {"name": tg.scaling, "a0": box.a0, "a1": box.a1, "t0": box.t0, "t1": box.t1,
                    "amplitude": "A_h' = a0 + a1 |a_amp| (rad)", "period": "T' = t0 + t1 |a_per| (s)"},
            "reference_speed": "v_ref = 4 link_length cos(theta0) sin(A_h') / (beta T')",
            "limit_cycle": "radius A_h' (oscillator 'amplitude', the paper's mu = A_h'^2) or 1 (oscillator 'unit': "
                           "thigh signal A_h' x, knee lift scaled by clip(A_h' / knee_lift_ramp, 0, 1))",
            "reset": "oscillators on the limit cycle at cycle fractions start_phase + the gait's phase offsets, "
                     "A_h' = a0, T' = t0",
        },
        "robot": {
            "joint_order": list(JOINT_NAMES),
            "nominal_pose": fl(robot.nominal),
            "kp": robot.kp, "kd": robot.kd,
            "servo": "position servo: tau = clip(kp (q* - q) - kd qdot, -torque_limit, torque_limit)",
            "joint_limits": {"lower": fl(lo), "upper": fl(hi)},
            "torque_limits": fl(robot.torque_limit()),
            "link_length": robot.link_length, "theta0": robot.theta0,
            "thigh_sign": robot.thigh_sign, "knee_sign": robot.knee_sign,
            "standing_height": robot.standing_height,
            "track_width": robot.track_width,
        },
        "action_to_targets": {
            "residual_scale": fl(env.action.joint_residual_scales()),
            "foot_placement_gain": env.action.foot_placement_gain,
            "foot_placement_tau": env.action.foot_placement_tau,
            "foot_placement_deadband": env.action.foot_placement_deadband,
            "foot_placement_legs": env.action.foot_placement_legs,
            "heading_correction_tau": env.action.heading_correction_tau,
            "heading_equation": "tau > 0: each leg's TG thigh offset x (1 + side k e), side +1 on the left legs "
                                "(FL, RL) and -1 on the right, k e clipped to +-0.5, k = track_width / "
                                "(2 tau max(|v_T|, 0.1)), e = the observation's rpy[2] (yaw - yaw0) and v_T the "
                                "target speed of the step's observation",
            "heading_turn_gain": env.action.heading_turn_gain,
            "heading_turn_equation": "g > 0: each leg whose TG state has z < 0 after this step gets a hip ab/ad "
                                     "offset -clip(g e, -0.15, 0.15) on the front legs (FR, FL) and "
                                     "+clip(g e, -0.15, 0.15) on the rear legs (RR, RL), the stance legs 0, "
                                     "e = the observation's rpy[2] (yaw - yaw0); added before the foot placement",
            "equation": "q* = clip(nominal_pose + TG offsets + residual_scale * residual, joint_limits) "
                        "(residual_scale per joint, joint_order); every hip ab/ad target also gets "
                        "foot_placement_gain * sign(v_y) max(|v_y| - foot_placement_deadband, 0), v_y the "
                        "base_linvel[1] of the observations averaged "
                        "(v_y += (dt / foot_placement_tau) (measured - v_y) after an episode's first; "
                        "tau 0: the last measurement), on every leg or (foot_placement_legs swing) on "
                        "the legs whose TG state has z < 0 after this step (swing_hold: and in stance "
                        "the value of the leg's last swing step); "
                        "TG offsets per leg: ab/ad 0, thigh thigh_sign * x, "
                        "knee knee_sign * (knee_amplitude / A_h') max(-z, 0)",
        },
        "command": {"speed_range": list(env.command.speed_range),
                    "speed_integral_gain": env.command.speed_integral_gain,
                    "speed_integral_limit": env.command.speed_integral_limit,
                    "speed_integral_band": env.command.speed_integral_band,
                    "note": "target speeds outside the range are clipped to it (0: stand still)",
                    "equation": "the observation's target_speed is v_c = max(v_T + u, 0); gain 0: u = 0; else, "
                                "from the second step on, u = 0 if |v_T - last step's v_T| > band, then "
                                "u = clip(u + gain dt (v_T - base_linvel[0]), -limit, limit) if "
                                "|v_T - base_linvel[0]| <= band, and u = 0 if v_T = 0; the speed_error_ema "
                                "channels average v_c - base_linvel[0]"},
        "safety": {
            "fall": {"min_height": env.episode.fall.min_height, "max_roll": env.episode.fall.max_roll,
                     "max_pitch": env.episode.fall.max_pitch},
            "stop": "stop calling step() and send robot.nominal_pose (stand) or put the servos in damping "
                    "(kp 0, kd > 0); see docs/deploy.md",
        },
        "config": policy.config.to_dict(),
    }


def is_export(folder: str) -> bool:
    return os.path.isfile(os.path.join(folder, "controller.json"))


def check_export_dir(out: str) -> str:
    """Refuses (creating nothing) an --out that is a file or a non-empty folder that is not an export."""
    from hopftrack.files import check_out_dir

    if not isinstance(out, str) or not out.strip():
        raise UsageError("--out: give a folder name")
    check_out_dir(out)
    if os.path.isdir(out) and os.listdir(out) and not is_export(out):
        raise UsageError(f"--out {out!r} exists and is not empty (and is not a previous export); "
                         "give a new or empty folder")
    return out


def add_metadata(path: str, spec: dict) -> None:
    """Writes every part of ``spec`` as JSON text into the ONNX model's metadata_props."""
    import onnx

    model = onnx.load(path)
    del model.metadata_props[:]
    onnx.helper.set_model_props(model, {k: json.dumps(v) for k, v in spec.items() if k != "verification"})
    onnx.checker.check_model(model)
    onnx.save(model, path)


def write_runtime(folder: str) -> str:
    pkg = os.path.join(folder, RUNTIME_PACKAGE)
    os.makedirs(pkg)
    for name, src in runtime_sources().items():
        shutil.copyfile(src, os.path.join(pkg, name))
    with open(os.path.join(pkg, "__init__.py"), "w", encoding="utf-8") as f:
        f.write(_INIT)
    return pkg


def sensors(env, i: int = 0) -> dict:
    """The runtime's sensor values for env ``i`` of a LocomotionEnv (what a robot would measure)."""
    st = env.state
    return {"base_linvel": st.base_linvel[i], "base_height": st.base_pos[i, 2], "rpy": st.rpy[i],
            "base_angvel": st.base_angvel[i], "joint_pos": st.joint_pos[i], "joint_vel": st.joint_vel[i]}


def replay_difference(policy, controller, seconds: float = REPLAY_SECONDS, target: float = REPLAY_TARGET) -> float:
    """Max |runtime - env| joint target (rad) while the PyTorch policy runs in LocomotionEnv
    (one env, standing start) and the runtime is fed that run's sensors step by step."""
    from hopftrack.env.config import CONTROL_HZ

    from hopftrack.env.locomotion import make_env
    from hopftrack.evaluate.protocol import evaluation_env

    # the nominal env (no training randomisation: the runtime is fed the true sensor values)
    env = make_env(evaluation_env(policy, **{"num_envs": 1, "episode.length": 10 ** 6,
                                             "episode.init_joint_noise": 0.0, "physics.nthread": 1}))
    try:
        env.set_target_speed([target])
        obs = env.reset_all()
        controller.reset(sensors(env))
        worst = 0.0
        for _ in range(int(round(seconds * CONTROL_HZ))):
            mine = controller.step(sensors(env), target)
            theirs = env._apply_action(policy(obs))  # the env's step stages, without rewards and resets
            worst = max(worst, float(np.max(np.abs(mine - theirs[0]))))
            env._simulate(theirs)
            obs = env.observe(np.zeros(1, bool))[1]  # what the actor sees, its features moved
    finally:
        env.close()
    return worst


def export_controller(policy, out: str) -> dict:
    """Writes the export folder ``out`` (see the module docstring); returns controller.json."""
    from hopftrack.deploy.runtime import Controller
    from hopftrack.evaluate.demo import torch_threads
    from hopftrack.evaluate.onnx_export import TOLERANCE, export_onnx, verify

    if getattr(policy, "actor", None) is None:
        raise UsageError(f"policy {policy.source!r} is already an export; export needs a policy folder, "
                         "a run folder or a checkpoint.pt")
    check_export_dir(out)
    out = os.path.normpath(out)
    tmp = f"{out}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        os.makedirs(tmp)
        spec = controller_spec(policy)
        actor = os.path.join(tmp, ACTOR_FILE)
        export_onnx(policy, actor)
        add_metadata(actor, spec)
        onnx_diff = verify(policy, actor)
        if not onnx_diff <= TOLERANCE:
            raise UsageError(f"ONNX Runtime's actions differ from PyTorch's by {onnx_diff:.3g} (> {TOLERANCE:g}) "
                             "on recorded observations; nothing written")
        write_runtime(tmp)
        _write_json(os.path.join(tmp, "controller.json"), spec)  # the runtime reads it for the replay
        with torch_threads(1):
            replay = replay_difference(policy, Controller(tmp))
        if not replay <= REPLAY_TOLERANCE:
            raise UsageError(f"the runtime's joint targets differ from the env's by {replay:.3g} rad "
                             f"(> {REPLAY_TOLERANCE:g}) on a replayed run; nothing written")
        spec["verification"] = {
            "onnx_vs_pytorch_max_abs_action": onnx_diff, "onnx_observations": 200, "onnx_tolerance": TOLERANCE,
            "replay_max_abs_joint_target_rad": replay, "replay_seconds": REPLAY_SECONDS,
            "replay_target_speed": REPLAY_TARGET, "replay_tolerance_rad": REPLAY_TOLERANCE,
        }
        _write_json(os.path.join(tmp, "controller.json"), spec)
        move_folder_into_place(tmp, out)
    except OSError as exc:
        raise UsageError(f"cannot write the export {out!r}: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return spec


def _write_json(path: str, obj) -> None:
    with open(path, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=1)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())

