"""``hopftrack export``: the actor as ONNX, checked against PyTorch with ONNX Runtime.

The exported graph is rsl_rl's own ONNX view of the actor (``MLPModel.as_onnx``, the module that
``OnPolicyRunner.export_policy_to_onnx`` exports): observation normaliser (the running mean / std
learnt in training) -> MLP -> deterministic output (the Gaussian's mean). Input ``obs``
(N, 58) float32, output ``actions`` (N, 14) float32, N dynamic. Actions are *not* clipped: the
environment clips them to [-1, 1], as it does for the PyTorch policy.

The file is exported to ``<name>.tmp.onnx``, checked with ``onnx.checker`` and moved into place
with ``os.replace``. ``verify`` runs the policy in ``LocomotionEnv`` (4 envs x 50 steps = 200
recorded observations) and compares ONNX Runtime's actions with PyTorch's.
"""

from __future__ import annotations

import contextlib
import io
import os
import warnings

import numpy as np

from hopftrack.evaluate.demo import torch_threads
from hopftrack.evaluate.protocol import run_policy
from hopftrack.files import WriteError, writable_file

TOLERANCE = 1e-5
OPSET = 18


def check_onnx_path(path: str) -> str:
    return writable_file(path, "--onnx", ".onnx")


def onnx_module(policy):
    """rsl_rl's export view of the actor: normaliser + MLP + deterministic output, (N, 58) -> (N, 14)."""
    m = policy.actor.as_onnx(verbose=False)
    m.to("cpu")
    return m.eval()


def export_onnx(policy, path: str) -> str:
    import onnx
    import torch

    check_onnx_path(path)
    module = onnx_module(policy)
    root, ext = os.path.splitext(path)
    tmp = f"{root}.tmp{ext}"
    dummy = (torch.zeros(2, module.input_size),)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            torch.onnx.export(
                module, dummy, tmp, export_params=True, opset_version=OPSET, dynamo=False,
                input_names=module.input_names, output_names=module.output_names,
                dynamic_axes={"obs": {0: "batch"}, "actions": {0: "batch"}},
            )
        onnx.checker.check_model(onnx.load(tmp))
        os.replace(tmp, path)
    except OSError as exc:  # no space left, ...: one line (exit 2), the temporary file removed below

        raise WriteError(f"cannot write {path!r}: {exc.strerror or exc}") from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def record_observations(policy, targets=(0.2, 0.6, 1.0, 1.2), seconds: float = 0.5) -> np.ndarray:
    """Observations the policy sees while it runs in LocomotionEnv (len(targets) envs, 100 Hz)."""
    obs = []
    with torch_threads(1):
        run_policy(policy, np.asarray(targets, dtype=float), seconds,
                   on_step=lambda k, env: obs.append(env.obs.copy()))
    return np.concatenate(obs).astype(np.float32)


def torch_actions(policy, obs: np.ndarray) -> np.ndarray:
    import torch
    from tensordict import TensorDict

    with torch.inference_mode():
        t = torch.as_tensor(obs, dtype=torch.float32)
        return policy.actor(TensorDict({"policy": t, "critic": t}, batch_size=[t.shape[0]])).numpy()


def onnx_actions(path: str, obs: np.ndarray) -> np.ndarray:
    import onnxruntime as ort

    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    return sess.run(["actions"], {"obs": obs.astype(np.float32)})[0]


def verify(policy, path: str, obs: np.ndarray | None = None) -> float:
    """Max |ONNX Runtime - PyTorch| over recorded observations."""
    obs = record_observations(policy) if obs is None else obs
    return float(np.max(np.abs(onnx_actions(path, obs) - torch_actions(policy, obs))))
