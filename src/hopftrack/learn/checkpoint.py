"""Checkpoints and policy folders: written atomically, read without executing pickled code,
validated as a whole.

A checkpoint is a ``torch.save`` of plain containers of tensors, numbers and strings, read back
with ``torch.load(weights_only=True)`` (PyTorch's restricted unpickler: no arbitrary code).
It is written to a temporary file and moved into place with ``os.replace``; the generation it
replaces is kept as ``checkpoint.prev.pt``, so a truncated newest checkpoint falls back to the
previous one (:func:`load_run_checkpoint`). A policy folder is a safetensors file of the actor's
weights plus ``config.json`` (format, the whole config tree, dimensions, training progress).
"""

from __future__ import annotations

import json
import math
import os

import torch

from hopftrack.env.observation import action_dim, obs_dim
from hopftrack.errors import UsageError
from hopftrack.files import atomic_write_text, atomic_writer
from hopftrack.learn.integrity import bytes_digest, check_finite, tree_digest

FORMAT = "hopftrack-checkpoint-v2"
#: Checkpoint formats read: v2 carries a digest; v1 (before it) is checked by value only.
FORMATS = ("hopftrack-checkpoint-v1", FORMAT)
POLICY_FORMAT = "hopftrack-policy-v3"
#: Policy formats read: v3 carries digests (integrity), v2 (the shipped policies) is checked by
#: value only; a config.json with any other ``format`` is refused.
POLICY_FORMATS = ("hopftrack-policy-v2", POLICY_FORMAT)
#: Every part a checkpoint must hold, and its type.
CHECKPOINT_PARTS = {"config": (dict, str), "iteration": (int,), "actor": (dict,), "critic": (dict,),
                    "optimizer": (dict,), "learning_rate": (float, int), "torch_rng": (torch.Tensor,),
                    "env": (dict,), "history": (str,)}


def previous_generation(path: str) -> str:
    root, ext = os.path.splitext(path)
    return f"{root}.prev{ext}"


def save_checkpoint(path: str, payload: dict) -> None:
    """Writes ``payload`` atomically; the checkpoint it replaces becomes the previous generation."""
    payload = {"format": FORMAT, **payload}
    payload["digest"] = tree_digest(payload)
    with atomic_writer(path, "wb") as f:
        torch.save(payload, f)
        f.flush()
        os.fsync(f.fileno())
        if os.path.exists(path):
            os.replace(path, previous_generation(path))


def load_checkpoint(path: str) -> dict:
    """Loads and validates a checkpoint or raises UsageError with one line saying what is wrong."""
    if not os.path.isfile(path):
        raise UsageError(f"checkpoint {path!r} does not exist; pass the path of a checkpoint.pt")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # the restricted unpickler fails on foreign bytes in many ways (KeyError, ...)
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"checkpoint {path!r} is corrupt, truncated or not a hopftrack checkpoint ({msg[:120]})") from None
    if not isinstance(data, dict) or data.get("format") not in FORMATS:
        raise UsageError(f"{path!r} is not a hopftrack checkpoint (format {FORMAT} expected)")
    digest = data.pop("digest", None)
    if (digest is not None or data["format"] != FORMATS[0]) and digest != tree_digest(data):
        raise UsageError(f"checkpoint {path!r} is corrupt: its content does not match its digest")
    for part, types in CHECKPOINT_PARTS.items():
        if part not in data:
            raise UsageError(f"checkpoint {path!r} lacks its {part!r} part; it is not a complete hopftrack checkpoint")
        if not isinstance(data[part], types) or isinstance(data[part], bool):
            raise UsageError(f"checkpoint {path!r}: part {part!r} is a {type(data[part]).__name__}, "
                             f"not a {' or '.join(t.__name__ for t in types)}")
    if isinstance(data["config"], str):  # v1 checkpoints stored the config as JSON text
        try:
            data["config"] = json.loads(data["config"])
        except ValueError as exc:  # also a number of > 4300 digits
            raise UsageError(f"checkpoint {path!r}: part 'config' is not valid JSON ({getattr(exc, 'msg', exc)})") from None
    try:
        history = json.loads(data["history"])
    except ValueError as exc:
        raise UsageError(f"checkpoint {path!r}: part 'history' is not valid JSON ({getattr(exc, 'msg', exc)})") from None
    lr, it = data["learning_rate"], data["iteration"]
    if not (math.isfinite(lr) and 0 < lr < 1e3):
        raise UsageError(f"checkpoint {path!r}: learning_rate {lr!r} must be a finite number > 0")
    if not isinstance(history, list) or not 0 <= it <= 10 ** 9 or len(history) != it:
        raise UsageError(f"checkpoint {path!r}: iteration {it} does not match its history "
                         f"({len(history) if isinstance(history, list) else '?'} iterations)")
    for part in ("actor", "critic", "optimizer"):
        check_finite(data[part], f"checkpoint {path!r}", part)
    return data


def load_run_checkpoint(path: str) -> tuple[dict, str | None]:
    """A run's newest readable checkpoint: ``path``, else its previous generation.

    Returns (checkpoint, note): the note says when the newest was unreadable and how many
    iterations the fallback loses."""
    prev = previous_generation(path)
    if not os.path.exists(path) and not os.path.exists(prev):
        raise UsageError(f"--resume: no checkpoint in {os.path.dirname(path) or '.'!r} "
                         f"(expected {os.path.basename(path)})")
    try:
        return load_checkpoint(path), None
    except UsageError as newest:
        if not os.path.exists(prev):
            raise
        try:
            ck = load_checkpoint(prev)
        except UsageError:
            raise newest from None
    lost = "?"
    history = os.path.join(os.path.dirname(path), "history.json")
    try:
        with open(history) as f:
            lost = str(max(0, len(json.load(f)) - int(ck["iteration"])))
    except (OSError, ValueError, TypeError):
        pass
    return ck, (f"the newest checkpoint {path!r} is unreadable; resumed from the previous generation at "
                f"iteration {ck['iteration']} ({lost} iteration(s) lost)")


def policy_metadata(cfg, iteration: int) -> dict:
    """The ``config.json`` of a policy folder: the whole config tree, what the weights fit, and
    the library versions it was trained with (``eval`` notes a different MuJoCo)."""
    from hopftrack.runinfo import versions

    return {"format": POLICY_FORMAT, "config": cfg.to_dict(), "obs_dim": obs_dim(cfg.env),
            "action_dim": action_dim(cfg.env),
            "iteration": iteration, "env_steps": iteration * cfg.samples_per_iteration, "versions": versions()}


def save_policy(directory: str, actor_state: dict, config: dict) -> None:
    """Writes ``policy.safetensors`` (actor weights) and ``config.json`` into ``directory``."""
    from safetensors.torch import save

    os.makedirs(directory, exist_ok=True)
    data = save({k: v.contiguous() for k, v in actor_state.items()})
    with atomic_writer(os.path.join(directory, "policy.safetensors"), "wb") as f:
        f.write(data)
    atomic_write_text(os.path.join(directory, "config.json"), json.dumps(seal(config, data), indent=1))


def seal(meta: dict, weights: bytes) -> dict:
    """``meta`` (a policy's config.json) with the digests of :mod:`hopftrack.learn.integrity`."""
    meta = {k: v for k, v in meta.items() if k != "digest"}
    meta["format"] = POLICY_FORMAT
    meta["weights_sha256"] = bytes_digest(weights)
    meta["digest"] = tree_digest(meta)
    return meta


def check_seal(meta: dict, weights: bytes, where: str) -> None:
    """A v3 config.json's digests match it and its weights; a v2 one has none to check."""
    fmt = meta.get("format", POLICY_FORMATS[0])
    if fmt not in POLICY_FORMATS:
        raise UsageError(f"{where!r}: format {fmt!r} is not one this hopftrack reads ({', '.join(POLICY_FORMATS)})")
    if fmt == POLICY_FORMATS[0]:
        return
    body = {k: v for k, v in meta.items() if k != "digest"}
    if meta.get("digest") != tree_digest(body):
        raise UsageError(f"{where!r} was edited or is corrupt (its digest does not match); change a policy's "
                         "settings with `hopftrack configure`")
    if meta.get("weights_sha256") != bytes_digest(weights):
        raise UsageError(f"{os.path.join(os.path.dirname(where), 'policy.safetensors')!r} is corrupt or not this "
                         "policy's (its sha256 differs from config.json's weights_sha256)")


def load_policy_files(directory: str) -> tuple[dict, dict]:
    """(actor weights, config.json) of a policy folder, each checked, or one clear line."""
    from safetensors import SafetensorError

    w = os.path.join(directory, "policy.safetensors")
    c = os.path.join(directory, "config.json")
    if not (os.path.isfile(w) and os.path.isfile(c)):
        raise UsageError(f"{directory!r} holds no policy (policy.safetensors and config.json expected)")
    from safetensors.torch import load

    try:
        with open(w, "rb") as f:
            weights = f.read()
        state = load(weights)
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise UsageError(f"{w!r} is corrupt ({(str(exc).splitlines() or [type(exc).__name__])[0][:120]})") from None
    try:
        with open(c) as f:
            config = json.load(f)
    except (OSError, ValueError, RecursionError) as exc:  # ValueError: also JSON numbers of > 4300 digits
        raise UsageError(f"{c!r} is not valid JSON ({(str(exc).splitlines() or [type(exc).__name__])[0][:120]})") from None
    if not isinstance(config, dict):
        raise UsageError(f"{c!r} must be a JSON object")
    check_seal(config, weights, c)
    return state, config
