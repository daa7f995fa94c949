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
import os

import torch

from hopftrack.env.observation import ACTION_DIM, obs_dim
from hopftrack.errors import UsageError
from hopftrack.files import atomic_write_text, atomic_writer

FORMAT = "hopftrack-checkpoint-v1"
POLICY_FORMAT = "hopftrack-policy-v2"
#: Every part a checkpoint must hold, and its type.
CHECKPOINT_PARTS = {"config": (dict, str), "iteration": (int,), "actor": (dict,), "critic": (dict,),
                    "optimizer": (dict,), "learning_rate": (float, int), "torch_rng": (torch.Tensor,),
                    "env": (dict,), "history": (str,)}


def previous_generation(path: str) -> str:
    root, ext = os.path.splitext(path)
    return f"{root}.prev{ext}"


def save_checkpoint(path: str, payload: dict) -> None:
    """Writes ``payload`` atomically; the checkpoint it replaces becomes the previous generation."""
    with atomic_writer(path, "wb") as f:
        torch.save({"format": FORMAT, **payload}, f)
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
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UsageError(f"{path!r} is not a hopftrack checkpoint (format {FORMAT} expected)")
    for part, types in CHECKPOINT_PARTS.items():
        if part not in data:
            raise UsageError(f"checkpoint {path!r} lacks its {part!r} part; it is not a complete hopftrack checkpoint")
        if not isinstance(data[part], types) or isinstance(data[part], bool):
            raise UsageError(f"checkpoint {path!r}: part {part!r} is a {type(data[part]).__name__}, "
                             f"not a {' or '.join(t.__name__ for t in types)}")
    if isinstance(data["config"], str):  # v1 checkpoints stored the config as JSON text
        try:
            data["config"] = json.loads(data["config"])
        except json.JSONDecodeError as exc:
            raise UsageError(f"checkpoint {path!r}: part 'config' is not valid JSON ({exc.msg})") from None
    try:
        json.loads(data["history"])
    except json.JSONDecodeError as exc:
        raise UsageError(f"checkpoint {path!r}: part 'history' is not valid JSON ({exc.msg})") from None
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
    """The ``config.json`` of a policy folder: the whole config tree and what the weights fit."""
    return {"format": POLICY_FORMAT, "config": cfg.to_dict(), "obs_dim": obs_dim(cfg.env.observation),
            "action_dim": ACTION_DIM,
            "iteration": iteration, "env_steps": iteration * cfg.samples_per_iteration}


def save_policy(directory: str, actor_state: dict, config: dict) -> None:
    """Writes ``policy.safetensors`` (actor weights) and ``config.json`` into ``directory``."""
    from safetensors.torch import save

    os.makedirs(directory, exist_ok=True)
    data = save({k: v.contiguous() for k, v in actor_state.items()})
    with atomic_writer(os.path.join(directory, "policy.safetensors"), "wb") as f:
        f.write(data)
    atomic_write_text(os.path.join(directory, "config.json"), json.dumps(config, indent=1))


def load_policy_files(directory: str) -> tuple[dict, dict]:
    """(actor weights, config.json) of a policy folder, each checked, or one clear line."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    w = os.path.join(directory, "policy.safetensors")
    c = os.path.join(directory, "config.json")
    if not (os.path.isfile(w) and os.path.isfile(c)):
        raise UsageError(f"{directory!r} holds no policy (policy.safetensors and config.json expected)")
    try:
        state = load_file(w)
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise UsageError(f"{w!r} is corrupt ({str(exc).splitlines()[0][:120]})") from None
    try:
        with open(c) as f:
            config = json.load(f)
    except (json.JSONDecodeError, OSError, ValueError) as exc:
        raise UsageError(f"{c!r} is not valid JSON ({str(exc).splitlines()[0][:120]})") from None
    if not isinstance(config, dict):
        raise UsageError(f"{c!r} must be a JSON object")
    return state, config
