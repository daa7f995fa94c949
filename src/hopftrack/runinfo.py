"""What a run was made with: library versions, the git commit, the command line, the host.

A run folder's ``run_info.json`` holds one entry per start of ``train`` (the first, then each
``--resume``), written atomically; a policy's ``config.json`` records the versions under
``versions``, and ``eval`` notes in one line when the installed MuJoCo differs from them.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import subprocess
import sys
import time
from importlib.metadata import PackageNotFoundError, version

from hopftrack.files import atomic_write_json

RUN_INFO = "run_info.json"
#: what the shipped policies were trained with (their config.json predates ``versions``); pyproject pins these
TRAINED_WITH = {"mujoco": "4.0.1", "torch": "2.13.0"}
#: the distributions whose versions decide a run's numbers (import name aside: rsl-rl-lib is rsl_rl)
PACKAGES = ("hopftrack", "mujoco", "torch", "rsl-rl-lib", "numpy", "gymnasium")


def versions() -> dict[str, str | None]:
    """{distribution: installed version (None: not installed)}, and the Python version."""
    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    out["python"] = platform.python_version()
    return out


def git_commit() -> dict | None:
    """{"commit", "dirty"} of the git checkout hopftrack runs from; None outside one (an
    installed wheel, no git)."""
    src = os.path.dirname(os.path.abspath(__file__))
    try:
        top = _git(src, "rev-parse", "--show-toplevel")
        if os.path.realpath(os.path.join(top, "src", "hopftrack")) != os.path.realpath(src):
            return None  # hopftrack installed inside some other repository
        return {"commit": _git(src, "rev-parse", "HEAD"),
                "dirty": bool(_git(src, "status", "--porcelain", "--untracked-files=no"))}
    except (OSError, subprocess.SubprocessError):
        return None


def _git(cwd: str, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=5,
                          check=True).stdout.strip()


def command_line() -> str:
    from hopftrack import outdir

    return outdir.COMMAND or shlex.join([os.path.basename(sys.argv[0]), *sys.argv[1:]])


def entry(iteration: int) -> dict:
    """One start of a run: when, from which iteration, the command, the code, the host."""
    return {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "iteration": iteration, "command": command_line(),
            "versions": versions(), "git": git_commit(), "host": {"cpu_count": os.cpu_count(),
                                                                  "platform": platform.platform()}}


def record_start(out_dir: str, iteration: int) -> dict:
    """Appends this start to ``out_dir/run_info.json`` (a file that cannot be read starts anew)."""
    path = os.path.join(out_dir, RUN_INFO)
    starts: list = []
    try:
        with open(path) as f:
            starts = list(json.load(f)["starts"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    e = entry(iteration)
    atomic_write_json(path, {"starts": starts + [e]})
    return e


def mujoco_mismatch(policy_dir: str) -> str | None:
    """A one-line note when the installed MuJoCo is not the one the policy in ``policy_dir`` was
    trained with; None when they agree or the policy does not record it."""
    try:
        with open(os.path.join(policy_dir, "config.json")) as f:
            trained = (json.load(f).get("versions") or {}).get("mujoco")
    except (OSError, ValueError, AttributeError):
        return None
    installed = versions()["mujoco"]
    if not trained or trained == installed:
        return None
    return (f"note: {policy_dir} was trained with MuJoCo {trained}, this is MuJoCo {installed}; "
            "its numbers may differ slightly")
