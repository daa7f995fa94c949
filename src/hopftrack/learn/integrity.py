"""Loaded weights checked as a whole: digests written with them, and their values.

A checkpoint carries ``digest``: sha256 over every part (tensors by name, dtype, shape and bytes;
the rest as sorted JSON), computed when it is saved and checked when it is loaded, so a flipped
byte anywhere is a refusal, not a run that resumes from garbage. A policy folder's
``config.json`` carries ``weights_sha256`` (of ``policy.safetensors``) and ``digest`` (of the
rest of ``config.json``): change a policy's settings with ``hopftrack configure``, not by hand.
Values: the loaded tensors must have the names, dtypes and shapes of the network they fill, and
be finite (a NaN weight makes a robot that stands still and an evaluation that looks like one).
"""

from __future__ import annotations

import hashlib
import json

import torch

from hopftrack.errors import UsageError


def _feed(h, obj) -> None:
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous().reshape(-1)
        h.update(f"T{obj.dtype}{tuple(obj.shape)}".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    elif isinstance(obj, dict):
        h.update(b"{")
        for k in sorted(obj, key=str):
            h.update(json.dumps(str(k)).encode())
            _feed(h, obj[k])
        h.update(b"}")
    elif isinstance(obj, (list, tuple)):
        h.update(b"[")
        for v in obj:
            _feed(h, v)
        h.update(b"]")
    else:
        h.update(json.dumps(obj, sort_keys=True, default=repr).encode())


def tree_digest(obj) -> str:
    """sha256 hex of a tree of dicts, lists, tensors and JSON scalars."""
    h = hashlib.sha256()
    _feed(h, obj)
    return h.hexdigest()


def bytes_digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def check_state(state: dict, reference: dict, where: str) -> None:
    """``state`` (loaded) has exactly ``reference``'s tensors (names, dtypes, shapes), all finite."""
    if not isinstance(state, dict):
        raise UsageError(f"{where}: the weights are not a table of tensors")
    missing = [k for k in reference if k not in state]
    extra = [k for k in state if k not in reference]
    if missing or extra:
        name = (missing or extra)[0]
        raise UsageError(f"{where}: the weights do not fit the network ({'missing' if missing else 'unexpected'} "
                         f"tensor {name!r})")
    for k, ref in reference.items():
        t = state[k]
        if not isinstance(t, torch.Tensor):
            raise UsageError(f"{where}: weight {k!r} is not a tensor")
        if t.dtype != ref.dtype or tuple(t.shape) != tuple(ref.shape):
            raise UsageError(f"{where}: weight {k!r} is {str(t.dtype).removeprefix('torch.')} "
                             f"{tuple(t.shape)}, the network needs {str(ref.dtype).removeprefix('torch.')} "
                             f"{tuple(ref.shape)}")
    check_finite(state, where)


def check_finite(tree, where: str, path: str = "") -> None:
    """Every floating tensor (and float) in a tree of dicts / lists is finite."""
    if isinstance(tree, torch.Tensor):
        if tree.is_floating_point() and not bool(torch.isfinite(tree).all()):
            raise UsageError(f"{where}: {path or 'a tensor'} holds NaN or inf values; the file is corrupt or "
                             "the training diverged")
    elif isinstance(tree, float):
        if tree != tree or tree in (float("inf"), float("-inf")):
            raise UsageError(f"{where}: {path or 'a value'} is {tree!r}")
    elif isinstance(tree, dict):
        for k, v in tree.items():
            check_finite(v, where, f"{path}.{k}" if path else str(k))
    elif isinstance(tree, (list, tuple)):
        for i, v in enumerate(tree):
            check_finite(v, where, f"{path}[{i}]")
