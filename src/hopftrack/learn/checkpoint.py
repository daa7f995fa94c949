"""Checkpoints: written atomically, read without executing pickled code.

A checkpoint is a ``torch.save`` of plain containers of tensors, numbers and strings, read back
with ``torch.load(weights_only=True)`` (PyTorch's restricted unpickler: no arbitrary code).
It is written to ``<path>.tmp`` and moved into place with ``os.replace``, so a crash never leaves a
half-written file. A shipped policy is a safetensors file of the actor's weights plus a JSON config.
"""

from __future__ import annotations

import json
import os
import pickle
import zipfile

import torch

from hopftrack.errors import UsageError
from hopftrack.files import atomic_write_text

FORMAT = "hopftrack-checkpoint-v1"


def save_checkpoint(path: str, payload: dict) -> None:
    tmp = f"{path}.tmp"
    torch.save({"format": FORMAT, **payload}, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_checkpoint(path: str) -> dict:
    """Loads a checkpoint or raises UsageError with one line saying what is wrong."""
    if not os.path.isfile(path):
        raise UsageError(f"checkpoint {path!r} does not exist; pass the path of a checkpoint.pt")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, zipfile.BadZipFile, RuntimeError, EOFError, ValueError, OSError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"checkpoint {path!r} is corrupt, truncated or not a hopftrack checkpoint ({msg[:120]})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UsageError(f"{path!r} is not a hopftrack checkpoint (format {FORMAT} expected)")
    return data


def save_policy(directory: str, actor_state: dict, config: dict) -> None:
    """Writes ``policy.safetensors`` (actor weights) and ``config.json`` into ``directory``."""
    from safetensors.torch import save_file

    os.makedirs(directory, exist_ok=True)
    tmp = os.path.join(directory, "policy.safetensors.tmp")
    save_file({k: v.contiguous() for k, v in actor_state.items()}, tmp)
    os.replace(tmp, os.path.join(directory, "policy.safetensors"))
    atomic_write_text(os.path.join(directory, "config.json"), json.dumps(config, indent=1))


def load_policy_files(directory: str) -> tuple[dict, dict]:
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    w = os.path.join(directory, "policy.safetensors")
    c = os.path.join(directory, "config.json")
    if not (os.path.isfile(w) and os.path.isfile(c)):
        raise UsageError(f"{directory!r} holds no policy (policy.safetensors and config.json expected)")
    try:
        state = load_file(w)
        with open(c) as f:
            config = json.load(f)
    except (SafetensorError, json.JSONDecodeError, OSError, ValueError) as exc:
        raise UsageError(f"policy in {directory!r} is corrupt ({str(exc).splitlines()[0][:120]})") from None
    return state, config
