"""``hopftrack export --out DIR``: a deployable controller folder.

``DIR`` holds

* ``actor.onnx``: the actor (``hopftrack.evaluate.onnx_export``: normaliser + MLP + mean), with
  every part of ``controller.json`` but ``verification`` as ONNX ``metadata_props`` (JSON text
  per key), so the file alone still says what it expects;
* ``controller.json``: everything a robot-side runtime needs (:func:`controller_spec`): the
  controller's parameters (``control``: ``hopftrack.control.ControlParams``, the TG, the robot's
  geometry, the residual scale, the speeds and the outer-loop terms with their parameters; the
  equations are the package's code), the observation and action layouts, the sensors, the
  servo gains and torque limits, the fall thresholds, the checks run at export, and the
  policy's whole config tree;
* ``hopftrack_runtime/``: the controller core, the package ``hopftrack.control`` copied as it is
  (its runtime ``Controller``: NumPy and ONNX Runtime only), with a ``pyproject.toml`` beside it
  so that ``pip install DIR`` installs it.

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

import hopftrack.control
from hopftrack.control.layout import ROBOT_SENSOR_DOC, SENSOR_DOC
from hopftrack.control.runtime import FORMAT, Controller
from hopftrack.env.config import CONTROL_HZ
from hopftrack.env.control import control_params
from hopftrack.env.locomotion import make_env, robot_for
from hopftrack.errors import UsageError
from hopftrack.evaluate.demo import torch_threads
from hopftrack.evaluate.onnx_export import OPSET, TOLERANCE, export_onnx, verify
from hopftrack.evaluate.protocol import evaluation_env
from hopftrack.files import check_out_dir, move_folder_into_place
from hopftrack.outdir import LOCK, MARKER, check_owned, claim, owned_by_us
from hopftrack.version import __version__

RUNTIME_PACKAGE = "hopftrack_runtime"
ACTOR_FILE = "actor.onnx"
#: Largest |runtime - env| joint target (rad) on the replayed run that the export accepts.
REPLAY_TOLERANCE = 1e-4
REPLAY_SECONDS = 2.0
REPLAY_TARGET = 0.6
#: the lateral speed (m/s) and yaw rate (rad/s) of the replay of a steering policy
REPLAY_STEER = (0.1, 0.5)

_PYPROJECT = """[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"

[project]
name = "hopftrack-runtime"
version = "{version}"
description = "hopftrack's exported controller runtime (controller core + ONNX actor)"
requires-python = ">=3.9"
dependencies = ["numpy", "onnxruntime"]

[tool.setuptools]
packages = ["hopftrack_runtime"]
"""

def runtime_sources() -> dict[str, str]:
    """File name in ``hopftrack_runtime/`` -> the source file of ``hopftrack.control`` it is a copy
    of: every module of the package."""
    folder = os.path.dirname(hopftrack.control.__file__)
    return {name: os.path.join(folder, name) for name in sorted(os.listdir(folder)) if name.endswith(".py")}


def _layout(layout) -> list[dict]:
    rows, start = [], 0
    for name, size, meaning, mirror in layout:
        rows.append({"name": name, "start": start, "size": size, "meaning": meaning, "mirror": mirror})
        start += size
    return rows


def controller_spec(policy, robot=None) -> dict:
    """controller.json (without ``verification``) for a policy and the robot of its env."""
    env = policy.config.env
    robot = robot or robot_for(env)
    params = control_params(env, robot)
    doc = ROBOT_SENSOR_DOC if params.estimator is not None else SENSOR_DOC
    obs_dim = sum(row[1] for row in params.obs_layout)
    action_dim = sum(row[1] for row in params.action_layout)
    return {
        "format": FORMAT,
        "hopftrack_version": __version__,
        "source": os.path.basename(os.path.normpath(policy.source)),
        "method": policy.config.method,
        "control": params.to_dict(),
        "onnx": {"file": ACTOR_FILE, "input": "obs", "output": "actions", "dtype": "float32",
                 "input_shape": ["batch", obs_dim], "output_shape": ["batch", action_dim], "opset": OPSET,
                 "contains": "observation normaliser (training statistics) -> MLP -> action mean; not clipped"},
        "observation": {"size": obs_dim, "layout": _layout(params.obs_layout)},
        "action": {"size": action_dim, "layout": _layout(params.action_layout), "clip": [-1.0, 1.0],
                   "nan": "becomes 0 before clipping"},
        "sensors": {k: {"size": n, "unit": doc[k][0], "meaning": doc[k][1]} for k, n in params.sensors.items()},
        "servo": {"kp": robot.kp, "kd": robot.kd, "torque_limits": [float(v) for v in robot.torque_limit()],
                  "standing_height": robot.standing_height},
        "safety": {
            "fall": {"min_height": env.episode.fall.min_height, "max_roll": env.episode.fall.max_roll,
                     "max_pitch": env.episode.fall.max_pitch},
        },
        "config": policy.config.to_dict(),
    }


def is_export(folder: str) -> bool:
    """A folder hopftrack wrote as an export (its marker says so): the one kind replaced whole."""
    return owned_by_us(folder, "export")


def check_export_dir(out: str, force: bool = False) -> str:
    """Refuses (creating nothing) an --out that is a file, or a non-empty folder that is not a
    previous export (``force``: any folder; its files are then written into it, nothing deleted)."""
    if not isinstance(out, str) or not out.strip():
        raise UsageError("--out: give a folder name")
    check_out_dir(out)
    check_owned(out, "export", force)
    if force and os.path.isdir(out) and not is_export(out):
        clash = [e for e in (ACTOR_FILE, "controller.json", "pyproject.toml", RUNTIME_PACKAGE, MARKER)
                 if os.path.lexists(os.path.join(out, e)) and not os.path.isfile(os.path.join(out, e))]
        if clash:
            raise UsageError(f"--out {out!r}: {clash[0]!r} there is not a regular file; hopftrack deletes no "
                             "folder it did not create, remove it yourself or choose another --out")
    return out


def _place(tmp: str, out: str) -> None:
    """The built export ``tmp`` into ``out``: a previous export (or an empty or absent folder) is
    replaced whole; another folder (``--force``) gets the export's entries, nothing else touched."""
    if not os.path.isdir(out) or is_export(out) or not [e for e in os.listdir(out) if e != LOCK]:
        move_folder_into_place(tmp, out)
        return
    for entry in os.listdir(tmp):
        if entry == MARKER:
            continue  # someone else's folder stays unmarked: never replaced whole later
        target = os.path.join(out, entry)
        if entry == RUNTIME_PACKAGE and os.path.isdir(target) and not os.path.islink(target):
            raise UsageError(f"--out {out!r}: {RUNTIME_PACKAGE}/ exists there; hopftrack deletes no folder it "
                             "did not create")
        os.replace(os.path.join(tmp, entry), target)


def add_metadata(path: str, spec: dict) -> None:
    """Writes every part of ``spec`` as JSON text into the ONNX model's metadata_props."""
    import onnx

    model = onnx.load(path)
    del model.metadata_props[:]
    onnx.helper.set_model_props(model, {k: json.dumps(v) for k, v in spec.items() if k != "verification"})
    onnx.checker.check_model(model)
    onnx.save(model, path)


def write_runtime(folder: str) -> str:
    """Copies the controller package into ``folder/hopftrack_runtime`` (and its pyproject.toml)."""
    pkg = os.path.join(folder, RUNTIME_PACKAGE)
    os.makedirs(pkg)
    for name, src in runtime_sources().items():
        shutil.copyfile(src, os.path.join(pkg, name))
    with open(os.path.join(folder, "pyproject.toml"), "w", encoding="utf-8") as f:
        f.write(_PYPROJECT.format(version=__version__))
    return pkg


def sensors(env, i: int = 0) -> dict:
    """The runtime's sensor values for env ``i`` of a LocomotionEnv (what a robot would measure)."""
    return {k: v[i] for k, v in env.sensors().items()}


def replay_difference(policy, controller, seconds: float = REPLAY_SECONDS, target: float = REPLAY_TARGET) -> float:
    """Max |runtime - env| joint target (rad) while the PyTorch policy runs in LocomotionEnv
    (one env, standing start) and the runtime is fed that run's sensors step by step (a steering
    policy also turns and side-steps: :data:`REPLAY_STEER`)."""
    # the nominal env (no training randomisation: the runtime is fed the true sensor values)
    env = make_env(evaluation_env(policy, **{"num_envs": 1, "episode.length": 10 ** 6,
                                             "episode.init_joint_noise": 0.0, "physics.nthread": 1}))
    try:
        env.set_target_speed([target])
        command = target
        if env.cfg.observation.steer:
            env.set_steer(*REPLAY_STEER)
            command = (target, *REPLAY_STEER)
        obs = env.reset_all()
        controller.reset(sensors(env))
        worst = 0.0
        for _ in range(int(round(seconds * CONTROL_HZ))):
            mine = controller.step(sensors(env), command)
            theirs = env.apply_action(policy(obs))  # the env's step stages, without rewards and resets
            worst = max(worst, float(np.max(np.abs(mine - theirs[0]))))
            env.simulate(theirs)
            obs = env.observe(np.zeros(1, bool))[1]  # what the actor sees, its features moved
    finally:
        env.close()
    return worst


def export_controller(policy, out: str, force: bool = False) -> dict:
    """Writes the export folder ``out`` (see the module docstring); returns controller.json."""
    if getattr(policy, "actor", None) is None:
        raise UsageError(f"policy {policy.source!r} is already an export; export needs a policy folder, "
                         "a run folder or a checkpoint.pt")
    check_export_dir(out, force)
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
            "actor_sha256": file_sha256(actor),
        }
        _write_json(os.path.join(tmp, "controller.json"), spec)
        claim(tmp, "export", spec["config"])
        _place(tmp, out)
    except OSError as exc:
        raise UsageError(f"cannot write the export {out!r}: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return spec


def file_sha256(path: str) -> str:
    import hashlib

    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _write_json(path: str, obj) -> None:
    with open(path, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=1)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())

