"""Which torch build scripts/setup.sh installs: the CPU build, from wherever pip finds one.

``python scripts/torch_build.py VERSION`` asks pip which wheel ``pip install torch==VERSION``
would take here (``pip install --dry-run --report``: metadata only, no wheel downloaded) and
prints the pip arguments that install the CPU build, one a line:

- ``torch==VERSION`` when that wheel is a CPU build already: a ``+cpu`` wheel (a local one, a
  configured index's), or one without CUDA dependencies (macOS's, for one);
- else (PyPI's Linux wheels are CUDA builds: ``nvidia-*`` and ``triton`` dependencies, ~3 GB more)
  ``torch==VERSION+cpu`` and ``--extra-index-url`` the PyTorch CPU index: only the ``+cpu``
  build matches that pin, and its dependencies still come from PyPI at the lockfile's versions.

The reason goes to stderr. ``--report FILE`` decides from a saved report instead of asking pip
(the tests); ``--dry-run`` prints the whole ``pip install`` command line instead of the arguments.
Standard library only (and pip's vendored ``packaging`` for the dependencies' markers).
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import tempfile

CPU_INDEX = "https://download.pytorch.org/whl/cpu"
GPU_DEPENDENCIES = ("nvidia-", "triton")


def _name(requirement: str) -> str:
    for i, ch in enumerate(requirement):
        if not (ch.isalnum() or ch in "-_."):
            return requirement[:i].lower().replace("_", "-")
    return requirement.lower().replace("_", "-")


def _applies(requirement: str, environment: dict | None) -> bool:
    """Whether a Requires-Dist entry applies in pip's marker ``environment`` (an extra's never);
    when the markers cannot be evaluated, it counts (the cautious side: the CPU index)."""
    if ";" not in requirement:
        return True
    marker = requirement.split(";", 1)[1].strip()
    if "extra" in marker:
        return False
    try:
        try:
            from pip._vendor.packaging.markers import Marker
        except ImportError:  # pragma: no cover - a pip without it
            from packaging.markers import Marker
        return Marker(marker).evaluate(dict(environment or {}))
    except Exception:  # noqa: BLE001 - an unreadable marker: count it
        return True


def decide(report: dict, version: str) -> tuple[list[str], str]:
    """(pip arguments, reason) from pip's installation report for ``torch==version``."""
    items = [i for i in report.get("install", []) if _name(i.get("metadata", {}).get("name", "")) == "torch"]
    if not items:
        raise ValueError(f"pip's report installs no torch (asked for torch=={version})")
    meta = items[0]["metadata"]
    got = meta.get("version", "")
    url = items[0].get("download_info", {}).get("url", "")
    wheel = os.path.basename(url).replace("%2B", "+")
    local = got.partition("+")[2].lower()
    cpu = [f"torch=={version}+cpu", "--extra-index-url", CPU_INDEX]
    if local.startswith(("cu", "rocm", "xpu")):
        return cpu, f"pip would install torch {got} ({wheel}), a GPU build; the CPU build comes from {CPU_INDEX}"
    if local == "cpu":
        return [f"torch=={version}"], f"pip installs torch {got} ({wheel}), the CPU build"
    gpu = [d for d in meta.get("requires_dist", []) or []
           if _name(d).startswith(GPU_DEPENDENCIES) and _applies(d, report.get("environment"))]
    if gpu:
        return cpu, (f"pip would install torch {got} ({wheel}), a CUDA build ({len(gpu)} dependencies such as "
                        f"{_name(gpu[0])}); the CPU build comes from {CPU_INDEX}")
    return [f"torch=={version}"], f"pip installs torch {got} ({wheel}), which has no CUDA dependencies here"


def pip_report(version: str, python: str = sys.executable) -> dict:
    """pip's installation report for ``torch==version`` in ``python``'s environment (its pip
    configuration included), metadata only."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "report.json")
        r = subprocess.run([python, "-m", "pip", "install", "--dry-run", "--ignore-installed", "--no-deps", "--quiet",
                            "--report", path, f"torch=={version}"], capture_output=True, text=True, timeout=600)
        if r.returncode != 0 or not os.path.exists(path):
            last = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("WARNING: Location")]
            raise RuntimeError(f"pip could not resolve torch=={version}: {(last or ['no output'])[-1][:200]}")
        with open(path) as f:
            return json.load(f)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    dry = "--dry-run" in argv
    argv = [a for a in argv if a != "--dry-run"]
    report_file = None
    if "--report" in argv:
        i = argv.index("--report")
        if i + 1 >= len(argv):
            print("torch_build: --report needs a FILE", file=sys.stderr)
            return 2
        report_file = argv[i + 1]
        del argv[i:i + 2]
    if len(argv) != 1 or not argv[0] or argv[0].startswith("-") or "+" in argv[0]:
        print("usage: python scripts/torch_build.py [--dry-run] [--report FILE] VERSION (e.g. 2.13.0)", file=sys.stderr)
        return 2
    version = argv[0]
    try:
        if report_file:
            with open(report_file) as f:
                report = json.load(f)
        else:
            report = pip_report(version)
        args, reason = decide(report, version)
    except (OSError, ValueError, RuntimeError, subprocess.SubprocessError) as exc:
        print(f"torch_build: {exc}", file=sys.stderr)
        return 1
    print(f"torch_build: {reason}", file=sys.stderr)
    if dry:
        print(shlex.join(["pip", "install", *args]))
    else:
        print("\n".join(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
