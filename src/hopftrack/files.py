"""Writing files safely: atomic writes, and output locations checked before any work is done.

Every file hopftrack writes goes to ``<path>.tmp...`` first and is moved into place with
``os.replace``: a crash never leaves a half-written file. Output folders are created and probed
up front, so a bad ``--out`` is one line (UsageError, exit 2) before anything is computed.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import stat

from hopftrack.errors import EnvironmentFailure, UsageError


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


def check_out_dir(folder: str, what: str = "--out") -> str:
    """Checks, creating nothing, that ``folder`` is (or can be created as) a writable folder."""
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise UsageError(f"{what} {folder!r} is a file, not a folder")
    probe = os.path.abspath(folder)
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise UsageError(f"{what} {folder!r}: {probe!r} is a file, so the folder cannot be created")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"{what} {folder!r}: {probe!r} is not writable")
    return folder


def writable_file(path: str, what: str, suffix: str | None = None) -> str:
    """Checks, creating nothing, that ``path`` can be written: a file name (with ``suffix`` if
    given) in an existing, writable folder, and not an existing folder."""
    if not isinstance(path, str) or not path or path.endswith(("/", os.sep)):
        raise UsageError(f"{what} {path!r}: give a file name")
    if suffix and not path.lower().endswith(suffix):
        raise UsageError(f"{what} {path!r}: give a file name ending in {suffix}")
    if os.path.isdir(path):
        raise UsageError(f"{what} {path!r} is a folder; give a file name")
    check_regular(path, what)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"{what} {path!r}: the folder {os.path.dirname(path) or '.'!r} does not exist "
                         f"(or is a file); create it first")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{what} {path!r}: the folder is not writable")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise UsageError(f"{what} {path!r} exists and is not writable")
    return path


def check_regular(path: str, what: str = "output") -> None:
    """An output file replaces only a regular file: never a symlink (nor its target), a device,
    a pipe or a folder."""
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return  # absent: written new
    if not stat.S_ISREG(mode):
        kind = "a symlink" if stat.S_ISLNK(mode) else "a folder" if stat.S_ISDIR(mode) else "not a regular file"
        raise UsageError(f"{what} {path!r} is {kind}; hopftrack replaces only regular files, give another name")


class WriteError(EnvironmentFailure):
    """An OS error while writing (disk full, permissions): one line naming the path, exit 1."""


@contextlib.contextmanager
def atomic_writer(path: str, mode: str = "w"):
    """Yields a file object for ``<path>.tmp-<pid>``; on success it replaces ``path``.

    The temporary file gets the usual permissions (0666 minus the umask, as ``open`` would);
    on any error it is removed, and an ``OSError`` (e.g. no space left) becomes a
    :class:`WriteError` naming ``path``. An existing ``path`` is never touched until the
    new content is complete."""
    check_regular(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        _remove_quietly(tmp)
        raise WriteError(f"cannot write {path!r}: {exc.strerror or exc}") from None
    except BaseException:
        _remove_quietly(tmp)
        raise


def _remove_quietly(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass


def atomic_write_bytes(path: str, data: bytes) -> None:
    with atomic_writer(path, "wb") as f:
        f.write(data)


def atomic_write_text(path: str, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str, obj, indent: int = 1) -> None:
    atomic_write_text(path, json.dumps(obj, indent=indent))


def atomic_savefig(fig, path: str, dpi: int = 110) -> None:
    """Saves a matplotlib figure as PNG atomically."""
    with atomic_writer(path, "wb") as f:
        fig.savefig(f, dpi=dpi, format="png")


def move_folder_into_place(tmp: str, out: str) -> None:
    """The folder ``tmp`` becomes ``out`` (written whole or not at all); a previous folder in
    ``out`` is moved aside first, then removed (and put back if the move fails). The folder gets
    the permissions of one made with ``os.mkdir`` (``tempfile.mkdtemp`` makes it private)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)
    old = None
    if os.path.isdir(out):
        if os.listdir(out):
            old = f"{out}.old-{os.getpid()}"
            shutil.rmtree(old, ignore_errors=True)
            os.rename(out, old)
        else:
            os.rmdir(out)
    try:
        os.rename(tmp, out)
    except OSError:
        if old is not None:
            os.rename(old, out)  # put the previous folder back
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
