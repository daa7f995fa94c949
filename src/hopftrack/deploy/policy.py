"""An export folder (``hopftrack export --out``) as a hopftrack policy: ``eval``, ``demo`` and
``play`` run its ``actor.onnx`` with ONNX Runtime in the env rebuilt from the config tree that
its ``controller.json`` carries."""

from __future__ import annotations

import os

import numpy as np

from hopftrack.errors import UsageError
from hopftrack.learn.policy import Policy


class ExportedPolicy(Policy):
    """``policy(obs (N, 58)) -> actions (N, 14)`` through ONNX Runtime; same interface as Policy
    (``config``, ``source``, ``env_config``, ``make_env``), no torch module (``actor`` is None)."""

    def __init__(self, session, config, source: str, spec: dict):
        self.actor = None
        self.session = session
        self.config = config
        self.source = source
        self.spec = spec
        self._input, self._output = spec["onnx"]["input"], spec["onnx"]["output"]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        return self.session.run([self._output], {self._input: x.reshape(-1, x.shape[-1])})[0].astype(np.float64)


def load_exported(folder: str) -> ExportedPolicy:
    """The export folder as a policy, or one UsageError line saying what is wrong with it."""
    from hopftrack.control.runtime import ControllerError, load_spec
    from hopftrack.env.observation import ACTION_DIM, obs_dim
    from hopftrack.learn.config import from_saved

    try:
        spec = load_spec(folder)
    except ControllerError as exc:
        raise UsageError(str(exc)) from None
    where = os.path.join(folder, "controller.json")
    try:
        sizes = (spec["observation"]["size"], spec["action"]["size"])
        onnx = spec["onnx"]
        model = os.path.join(folder, onnx["file"])
        tree = spec["config"]
    except (KeyError, TypeError) as exc:
        raise UsageError(f"{where!r} lacks {exc}; export the policy again") from None
    cfg = from_saved(tree, where)
    want = (obs_dim(cfg.env.observation), ACTION_DIM)
    if sizes != want:
        raise UsageError(f"{where!r}: observation/action sizes {sizes} do not match its config {want}")
    if not os.path.isfile(model):
        raise UsageError(f"export {folder!r} has no {onnx['file']}; export the policy again")
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1  # small batches: one thread (see evaluate.demo.torch_threads)
    opts.inter_op_num_threads = 1
    try:
        session = ort.InferenceSession(model, sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # ONNX Runtime's own exception types
        line = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
        raise UsageError(f"{model!r} is not a loadable ONNX model ({line}); export the policy again") from None
    return ExportedPolicy(session, cfg, folder, spec)
