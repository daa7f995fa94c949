"""A trained actor, loaded for inference from a policy folder, a training checkpoint or an export
folder (``hopftrack export --out``: its ``actor.onnx`` run with ONNX Runtime), with the
environment it was trained in (the policy's config carries the whole tree)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile

import numpy as np
import torch

from hopftrack.env.locomotion import make_env
from hopftrack.env.observation import action_dim, obs_dim
from hopftrack.errors import UsageError
from hopftrack.files import check_out_dir, move_folder_into_place
from hopftrack.learn.checkpoint import load_checkpoint, load_policy_files, seal
from hopftrack.learn.config import TrainConfig, changed_fields, from_saved
from hopftrack.learn.integrity import check_state
from hopftrack.learn.network import build_actor, observation_td

POLICIES_DIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "policies")
DEFAULT_POLICY = os.path.join(POLICIES_DIR, "go1_steer")


class Policy:
    """Deterministic actor: ``policy(obs (N, 58)) -> actions (N, 14)`` (NumPy in, NumPy out)."""

    def __init__(self, actor: torch.nn.Module, config: TrainConfig, source: str):
        self.actor = actor.eval()
        self.config = config
        self.source = source

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return self.actor(observation_td(torch.as_tensor(obs, dtype=torch.float32))).numpy().astype(np.float64)

    def env_config(self, **changes):
        """The env this policy was trained in, with ``changes`` (dotted paths allowed) applied."""
        return self.config.env.replace(**changes)

    def make_env(self, seed: int = 0, **changes):
        return make_env(self.env_config(**changes), seed=seed)

    def with_changes(self, **changes) -> "Policy":
        """The same weights under a config with ``changes`` (dotted paths from the config's root,
        e.g. ``env.tg.knee_amplitude``) applied: a probe, not a policy folder (``configure`` writes one)."""
        return Policy(self.actor, self.config.replace(**changes), self.source)


def non_finite_rows(actions: np.ndarray) -> np.ndarray:
    """(N,) bool: the rows of a batch of actions holding a NaN or inf. The env would turn them into
    0 (the runtime's rule, docs/deploy.md), so an evaluation checks them first: such an episode
    is stopped and counted as a failure, never scored as a robot standing still."""
    return ~np.isfinite(np.asarray(actions, dtype=np.float64)).all(axis=-1)


def shipped_policies() -> list[str]:
    """Names of the policies shipped in the package (``--policy NAME``)."""
    return sorted(d for d in os.listdir(POLICIES_DIR) if os.path.isdir(os.path.join(POLICIES_DIR, d)))


def _resolve(path: str) -> str:
    if not os.path.exists(path) and os.sep not in path and path in shipped_policies():
        path = os.path.join(POLICIES_DIR, path)  # a shipped policy by name
    if os.path.isdir(path) and not os.path.isfile(os.path.join(path, "policy.safetensors")) \
            and os.path.isdir(os.path.join(path, "policy")):
        return os.path.join(path, "policy")
    return path


def load_policy(path: str | None = None) -> Policy:
    """``path``: a policy folder (policy.safetensors + config.json), a run folder (its
    ``policy/``), a ``checkpoint.pt``, or an export folder (``hopftrack export --out``: run with
    ONNX Runtime, :class:`ExportedPolicy`). None: the shipped default policy."""

    path = _resolve(DEFAULT_POLICY if path is None else path)
    if os.path.isdir(path) and any(os.path.exists(os.path.join(path, f))
                                   for f in ("controller.json", "actor.onnx", "hopftrack_runtime")):
        return load_exported(path)
    if os.path.isfile(path) and path.lower().endswith(".onnx"):
        raise UsageError(f"{path!r} is a bare ONNX actor: it lacks the TG and observation settings a policy "
                         "needs; pass the folder of `hopftrack export --out DIR` (or the policy itself)")
    if os.path.isdir(path):
        state, meta = load_policy_files(path)
        where = os.path.join(path, "config.json")
        tree = meta.get("config", meta.get("train"))  # v2: "config"; v1: "train" (flat)
        if tree is None:
            raise UsageError(f"{where!r} lacks its 'config' part; it is not a hopftrack policy config")
        cfg = from_saved(tree, where)
        for key, want in (("obs_dim", obs_dim(cfg.env)), ("action_dim", action_dim(cfg.env))):
            if key in meta and meta[key] != want:
                raise UsageError(f"{where!r}: {key} {meta[key]!r} does not match this hopftrack ({want})")
    elif os.path.isfile(path):
        ck = load_checkpoint(path)
        cfg = from_saved(ck["config"], f"checkpoint {path!r}")
        state = ck["actor"]
    else:
        raise UsageError(f"policy {path!r} does not exist; pass a policy folder, a run folder or a checkpoint.pt")
    actor = build_actor(cfg.policy, obs_dim(cfg.env), action_dim(cfg.env))
    check_state(state, actor.state_dict(), f"policy {path!r}")  # names, dtypes, shapes, finite
    try:
        actor.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError) as exc:
        raise UsageError(f"policy {path!r} does not fit the actor network ({str(exc).splitlines()[0][:120]})") from None
    return Policy(actor, cfg, path)


def configure_policy(source: str | None, out: str, changes: dict) -> dict:
    """``hopftrack configure``: a copy of a policy with the same weights and changed ``env``
    settings (dotted paths below ``env.``) that keep its observation and action layout: the
    outer loops around the policy (``command.speed_integral_*``, ``action.heading_correction_tau``,
    the foot placement), the command range, the fall limits. ``out`` must be new or empty; it is
    written whole or not at all. The new ``config.json`` records the source and the changes under
    ``configured`` (the tree itself says how the policy now runs, not how it was trained).
    Returns the changes {path: [old, new]}."""
    if not changes:
        raise UsageError("no setting to change given; e.g. --env.command.speed_integral_gain 2")
    bad = [p for p in changes if not p.startswith("env.")]
    if bad:
        raise UsageError(f"{bad[0]}: configure changes env settings only (the training's are history)")
    check_out_dir(out)
    if os.path.isdir(out) and os.listdir(out):
        raise UsageError(f"--out {out!r} exists and is not empty; give a new or empty folder")
    path = _resolve(DEFAULT_POLICY if source is None else source)
    if not (os.path.isdir(path) and os.path.isfile(os.path.join(path, "policy.safetensors"))):
        raise UsageError(f"--policy {source!r}: configure needs a policy folder (or a run folder, or a shipped "
                         "policy's name)")
    policy = load_policy(path)
    new = policy.config.replace(**changes)
    if (obs_dim(new.env), action_dim(new.env)) != (obs_dim(policy.config.env), action_dim(policy.config.env)):
        raise UsageError("the changes alter the observation or action layout the actor was trained on; retrain instead")

    diff = {p: [a, b] for p, a, b in changed_fields(policy.config, new)}
    with open(os.path.join(path, "config.json")) as f:
        meta = json.load(f)
    earlier = meta.get("configured", {}).get("changes", {})
    meta["config"] = new.to_dict()
    meta["configured"] = {"from": source or os.path.basename(DEFAULT_POLICY), "changes": {**earlier, **diff}}
    parent = os.path.dirname(os.path.abspath(out))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".configure-", dir=parent)
    try:
        shutil.copy2(os.path.join(path, "policy.safetensors"), tmp)
        with open(os.path.join(tmp, "policy.safetensors"), "rb") as f:
            meta = seal(meta, f.read())
        with open(os.path.join(tmp, "config.json"), "w") as f:
            json.dump(meta, f, indent=1)
        move_folder_into_place(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return diff


class ExportedPolicy(Policy):
    """``policy(obs (N, obs_dim)) -> actions (N, action_dim)`` through ONNX Runtime; same interface as Policy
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
    from hopftrack.deploy.check import check_export_folder

    spec, model = check_export_folder(folder)  # self-contained, its ONNX graph = controller.json
    where = os.path.join(folder, "controller.json")
    sizes = (spec["observation"]["size"], spec["action"]["size"])
    cfg = from_saved(spec["config"], where)
    want = (obs_dim(cfg.env), action_dim(cfg.env))
    if sizes != want:
        raise UsageError(f"{where!r}: observation/action sizes {sizes} do not match its config {want}")
    import onnxruntime as ort  # only for export folders

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1  # small batches: one thread (see evaluate.demo.torch_threads)
    opts.inter_op_num_threads = 1
    try:
        session = ort.InferenceSession(model, sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # ONNX Runtime's own exception types
        line = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
        raise UsageError(f"{model!r} is not a loadable ONNX model ({line}); export the policy again") from None
    return ExportedPolicy(session, cfg, folder, spec)
