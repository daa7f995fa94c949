"""Writing files safely: atomic writes, and output locations checked before any work is done.

Every file hopftrack writes goes to ``<path>.tmp...`` first and is moved into place with
``os.replace``: a crash never leaves a half-written file. Output folders are created and probed
up front, so a bad ``--out`` is one line (UsageError, exit 2) before anything is computed.
"""

from __future__ import annotations

import json
import os

from hopftrack.errors import UsageError


def writable_dir(folder: str, what: str = "output folder") -> str:
    """Creates ``folder`` if needed and checks that a file can be written in it."""
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{what} {folder!r}: cannot create the folder ({exc.strerror or exc})") from None
    probe = os.path.join(folder, ".hopftrack-write-test")
    try:
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError as exc:
        raise UsageError(f"{what} {folder!r}: the folder is not writable ({exc.strerror or exc})") from None
    return folder


def writable_file(path: str, what: str, suffix: str | None = None) -> str:
    """Checks a file name (optional suffix) and that its folder can be written."""
    if suffix and not path.lower().endswith(suffix):
        raise UsageError(f"{what} {path!r}: give a file name ending in {suffix}")
    writable_dir(os.path.dirname(os.path.abspath(path)), f"{what} {path!r}: folder")
    return path


def atomic_write_bytes(path: str, data: bytes) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def atomic_write_text(path: str, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str, obj, indent: int = 1) -> None:
    atomic_write_text(path, json.dumps(obj, indent=indent))


def atomic_savefig(fig, path: str, dpi: int = 110) -> None:
    """Saves a matplotlib figure as PNG atomically."""
    tmp = f"{path}.tmp.png"
    fig.savefig(tmp, dpi=dpi)
    os.replace(tmp, path)
