"""Output folders hopftrack owns: a marker file says who wrote a folder, a lock says who writes it now.

An output folder (``train --out``, ``demo --out``, ``export --out``, ``sweep --out``, ``ablate
--out`` / ``--report-dir``, ``recipe --out``) is used only when it is new, empty, or carries
hopftrack's marker ``.hopftrack`` (JSON: the kind of folder, the command that made it, the
hash of its configuration, the version); anything else is one line, exit 2, nothing touched,
unless ``--force``. A folder made before the marker existed needs ``--force`` once (the marker
is written then). While a process writes a folder it holds an exclusive ``flock`` on
``.hopftrack.lock`` inside it: a second writer gets one line, exit 2 (the lock goes with the
process, so a killed run leaves no stale lock).
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shlex
import sys

from hopftrack.errors import UsageError
from hopftrack.files import atomic_write_json

MARKER = ".hopftrack"
LOCK = ".hopftrack.lock"
#: The command line written into new markers (the CLI sets it; else the process's argv).
COMMAND: str | None = None


def config_digest(tree) -> str:
    """sha256 (16 hex digits) of a JSON tree, keys sorted."""
    return hashlib.sha256(json.dumps(tree, sort_keys=True).encode()).hexdigest()[:16]


def read_marker(folder: str) -> dict | None:
    """The marker of ``folder`` (None: none, or not one of ours)."""
    path = os.path.join(folder, MARKER)
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("kind"), str) else None


def _entries(folder: str) -> list[str]:
    return [e for e in os.listdir(folder) if e != LOCK]


def check_owned(folder: str, kind: str, force: bool = False, what: str = "--out") -> None:
    """Creating nothing: ``folder`` is absent, empty or a ``kind`` folder hopftrack wrote; else
    one line (UsageError) unless ``force``."""
    if force or not os.path.isdir(folder) or not _entries(folder):
        return
    mark = read_marker(folder)
    if mark is None:
        raise UsageError(f"{what} {folder!r} exists, is not empty and was not written by hopftrack (no {MARKER} "
                         "marker); give a new or empty folder, or pass --force to write into it anyway")
    if mark["kind"] != kind:
        raise UsageError(f"{what} {folder!r} holds a hopftrack {mark['kind']} folder, not a {kind} one; "
                         "give another folder (or --force)")


def claim(folder: str, kind: str, config=None) -> None:
    """Writes the marker into the (existing) ``folder`` unless it has one already."""
    if read_marker(folder) is not None:
        return
    from hopftrack.version import __version__

    atomic_write_json(os.path.join(folder, MARKER), {
        "kind": kind, "command": COMMAND or shlex.join(sys.argv),
        "config_hash": None if config is None else config_digest(config), "hopftrack_version": __version__})


def owned_by_us(folder: str, kind: str) -> bool:
    mark = read_marker(folder)
    return mark is not None and mark["kind"] == kind


class FolderLock:
    """An exclusive, non-blocking ``flock`` on ``folder/.hopftrack.lock`` (``release()`` or the
    process's end frees it)."""

    def __init__(self, folder: str, what: str = "--out"):
        path = os.path.join(folder, LOCK)
        self._f = open(path, "a+")
        try:
            fcntl.flock(self._f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._f.seek(0)
            pid = self._f.read().strip() or "?"
            self._f.close()
            raise UsageError(f"{what} {folder!r} is being written by another hopftrack process (pid {pid}); "
                             "wait for it or choose another folder") from None
        self._f.seek(0)
        self._f.truncate()
        self._f.write(str(os.getpid()))
        self._f.flush()

    def release(self) -> None:
        if not self._f.closed:
            fcntl.flock(self._f, fcntl.LOCK_UN)
            self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def take(folder: str, kind: str, config=None, what: str = "--out") -> FolderLock:
    """Creates ``folder`` (if needed), locks it and marks it as a ``kind`` folder; returns the
    lock (hold it while writing). Call :func:`check_owned` first, before any work."""
    from hopftrack.files import writable_dir

    created = not os.path.exists(folder)
    writable_dir(folder, what)
    lock = FolderLock(folder, what)
    try:
        lock.marked = read_marker(folder) is None
        claim(folder, kind, config)
    except BaseException:
        lock.release()
        raise
    lock.created = created
    return lock


def abandon(lock: FolderLock, folder: str) -> None:
    """Undoes :func:`take` when the work failed before writing anything: the marker (if this
    process wrote it), the lock file, and the folder itself if this process created it (and it is
    empty then); releases the lock."""
    if getattr(lock, "marked", False):
        _remove(os.path.join(folder, MARKER))
    _remove(os.path.join(folder, LOCK))
    lock.release()
    if getattr(lock, "created", False):
        try:
            os.rmdir(folder)
        except OSError:
            pass


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass
