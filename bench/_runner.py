"""What every bench script shares: its arguments, the policies, the error contract and the results.

    from _runner import Bench            # bench/ is on sys.path when a bench script runs

    BENCH = Bench(__file__, __doc__)

    def main(argv=None) -> int:
        ap = BENCH.parser(policies="positional")    # or "option" (--policy), or None
        ap.add_argument(...)                         # the bench's own arguments
        args = BENCH.parse(ap, argv)                 # --out and --name checked before any work
        for name, policy in BENCH.policies(args.policies):
            ...
        BENCH.save(args, result)                     # prints "wrote ..."
        return 0

    if __name__ == "__main__":
        BENCH.run(main)                              # bad input: one line, exit 2

Results. Every bench writes one record, ``{"bench": ..., "name": ..., "data": ...}``, into
``bench/results/results.jsonl`` (``--out``'s default): a record with the same bench and name is
replaced, any other is kept. ``--name`` names the record (default: the bench's own name, or what
the bench derives from its arguments, e.g. ``unseen_<label>``); ``--out FILE.json`` writes the
result to a file of its own instead. ``read(bench, name)`` reads a record back;
``read_doc_record(study, name)`` reads one of the docs' data files (``docs/data/<study>.jsonl``).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import subprocess
import sys

import numpy as np
from pydantic import ValidationError

from hopftrack.config import format_error
from hopftrack.errors import UsageError
from hopftrack.files import atomic_write_json, atomic_write_text, writable_file

BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(BENCH_DIR)
RESULTS = os.path.join(BENCH_DIR, "results", "results.jsonl")
DOCS_DATA = os.path.join(ROOT, "docs", "data")


def exit_code_of(main, prog: str, argv=None) -> int:
    """Runs ``main(argv)``: bad input (a UsageError, or a config value pydantic refuses) is one
    line on stderr and exit code 2, as in the ``hopftrack`` CLI."""
    try:
        return main(argv)
    except UsageError as exc:
        sys.stderr.write(f"{prog}: error: {exc}\n")
    except ValidationError as exc:
        sys.stderr.write(f"{prog}: error: {format_error(exc)}\n")
    return 2


class Bench:
    """One bench script: ``Bench(__file__, __doc__)``."""

    def __init__(self, path: str, doc: str | None):
        self.name = os.path.splitext(os.path.basename(path))[0]
        self.doc = (doc or "").strip()

    # -- arguments ------------------------------------------------------------------------------
    def parser(self, policies: str | None = None, default_policy: str | None = None,
               name: str | None = "") -> argparse.ArgumentParser:
        """The bench's parser with the shared arguments. ``policies``: ``"positional"`` (one or
        more policy folders or shipped names), ``"option"`` (``--policy``, default
        ``default_policy``: None is the shipped default) or None. ``name``: the record's default
        name ("" = the bench's name; None = the bench derives it after parsing)."""
        ap = argparse.ArgumentParser(prog=f"{self.name}.py", description=self.doc.split("\n\n")[0],
                                     epilog="\n\n".join(self.doc.split("\n\n")[1:]) or None,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
        if policies == "positional":
            ap.add_argument("policies", nargs="+", help="policies (folders or shipped names)")
        elif policies == "option":
            ap.add_argument("--policy", default=default_policy,
                            help=f"policy folder or shipped name (default: {default_policy or 'the shipped default'})")
        ap.add_argument("--out", default=RESULTS,
                        help="FILE.jsonl: the record --name in it, replaced if there (default: "
                             "bench/results/results.jsonl); FILE.json: a file of its own")
        ap.add_argument("--name", default=self.name if name == "" else name,
                        help="the record's name in --out" + (f" (default: {self.name})" if name == "" else ""))
        return ap

    def parse(self, ap: argparse.ArgumentParser, argv=None) -> argparse.Namespace:
        """Parses ``argv`` and checks, before any work, that ``--out`` can be written."""
        args = ap.parse_args(argv)
        if not args.out.lower().endswith((".json", ".jsonl")):
            raise UsageError(f"--out {args.out!r}: give a .jsonl data file or a .json file")
        writable_file(args.out, "--out")
        if args.name is not None and not str(args.name).strip():
            raise UsageError("--name: give a non-empty record name")
        return args

    # -- policies -------------------------------------------------------------------------------
    @staticmethod
    def policy(name: str | None):
        """A policy folder or shipped name (None: the shipped default); a bad one is a UsageError."""
        from hopftrack.learn.policy import load_policy

        return load_policy(name)

    def policies(self, names):
        """``(name, policy)`` for each name, loaded one at a time."""
        for name in names:
            yield name, self.policy(name)

    # -- results --------------------------------------------------------------------------------
    def save(self, args: argparse.Namespace, result, name: str | None = None, quiet: bool = False) -> str:
        """Writes ``result``: the record ``name`` (default ``args.name``) in a .jsonl ``--out``,
        or the whole file for a .json one; atomic either way."""
        path = args.out
        if path.lower().endswith(".json"):
            atomic_write_json(path, result)
        else:
            upsert(path, {"bench": self.name, "name": name or args.name, "data": result})
        if not quiet:
            print(f"wrote {shown(path)}" + ("" if path.lower().endswith(".json") else f" (record {name or args.name})"))
        return path

    def run(self, main) -> None:
        """``sys.exit`` with ``main(argv)``'s code; bad input is one line on stderr and exit 2."""
        sys.exit(exit_code_of(main, f"{self.name}.py"))


@contextlib.contextmanager
def competing(load: int):
    """``load`` competing CPU-bound processes (``python -c "while True: pass"``) while the block
    runs: the loaded half of a quiet-vs-loaded comparison. Ended (killed and reaped) on the way out."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(load)]
    try:
        yield hogs
    finally:
        for h in hogs:
            h.kill()
            h.wait()


def check_loads(text: str) -> list[int]:
    """``--load`` (comma-separated numbers of competing processes, each 0..8) as a list."""
    try:
        loads = [int(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(f"--load {text!r}: give comma-separated counts, e.g. 0,1") from None
    if any(n < 0 or n > 8 for n in loads):
        raise UsageError(f"--load {text!r}: each count must be in 0..8")
    return loads


def upsert(path: str, record: dict) -> None:
    """Replaces (or appends) the record with ``record``'s bench and name in the JSONL ``path``,
    holding a lock on its folder so two benches do not lose each other's record."""
    folder = os.path.dirname(os.path.abspath(path))
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        lines = []
        if os.path.exists(path):
            with open(path) as f:
                lines = [line for line in f.read().splitlines() if line.strip()]
        key = (record["bench"], record["name"])
        new = json.dumps(record)
        for i, line in enumerate(lines):
            r = json.loads(line)
            if (r.get("bench"), r.get("name")) == key:
                lines[i] = new
                break
        else:
            lines.append(new)
        atomic_write_text(path, "\n".join(lines) + "\n")
    finally:
        os.close(fd)


def records(path: str):
    """The records of a JSONL data file."""
    try:
        with open(path) as f:
            return [json.loads(line) for line in f if line.strip()]
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot read {shown(path)!r} ({exc})") from None


def read(bench: str, name: str, path: str = RESULTS):
    """The data of the record ``name`` of ``bench`` in a results file."""
    for r in records(path):
        if r["bench"] == bench and r["name"] == name:
            return r["data"]
    raise UsageError(f"{shown(path)} has no record {name!r} of bench {bench!r}")


def read_doc_record(study: str, name: str):
    """The data of the record ``name`` (the former file's path in docs/<study>/ without .json)
    of ``docs/data/<study>.jsonl``."""
    path = os.path.join(DOCS_DATA, f"{study}.jsonl")
    for r in records(path):
        if r["name"] == name:
            return r["data"]
    raise UsageError(f"{shown(path)} has no record {name!r}")


def shown(path: str) -> str:
    """A path inside this repository relative to it (results are committed)."""
    path = os.path.abspath(path)
    return os.path.relpath(path, ROOT) if path.startswith(ROOT + os.sep) else path


def terrain_cells(config: str, levels: str, speeds: str):
    """A preset's (or file's) terrain and the ``--levels`` / ``--speeds`` of a probe on its ground:
    (TerrainConfig, levels, speeds), or a UsageError naming the flag."""
    from hopftrack.config import load_config_text
    from hopftrack.learn.config import TrainConfig

    terrain = TrainConfig.build(load_config_text(config)).env.terrain
    try:
        lv = [int(v) for v in levels.split(",")]
        vs = [float(v) for v in speeds.split(",")]
    except ValueError:
        raise UsageError("--levels and --speeds: comma-separated numbers, e.g. --levels 4,6 --speeds 0.2,0.4") from None
    if not lv or not all(0 <= x < terrain.levels for x in lv):
        raise UsageError(f"--levels: each in 0..{terrain.levels - 1}")
    if not vs or not all(0.05 <= v <= 1.5 for v in vs):
        raise UsageError("--speeds: each in 0.05..1.5 m/s")
    return terrain, lv, vs


def episode_ends(alive, x) -> list[tuple[int, int, bool]]:
    """Per env of a run on a lane (``alive`` (steps, n) from ``run_policy``, ``x`` (steps + 1, n)
    the trunk's x per step): the last step alive, the step its walk ends (before a time-out at
    the lane's end starts it on a new lane) and whether it fell."""
    out = []
    for i in range(alive.shape[1]):
        last = max(int(alive[:, i].sum()) - 1, 0)
        back = np.flatnonzero(np.diff(x[: last + 1, i]) < -1.0)
        out.append((last, int(back[0]) if back.size else last, bool(not alive[-1, i]) and not back.size))
    return out


def check_positive(value: float, flag: str, what: str) -> float:
    """A finite number > 0, or a UsageError naming the flag."""
    import math

    if not math.isfinite(value) or value <= 0:
        raise UsageError(f"{flag} {value}: give a positive {what}")
    return value


def median_policy(scores: dict[str, dict]) -> str:
    """The policy of median validation ``score`` (of an odd count; of an even one, the better of
    the two middle ones): the seed a recipe ships, chosen by a score no suite reports."""
    ranked = sorted(scores, key=lambda n: scores[n]["score"])
    name = ranked[(len(ranked) - 1) // 2]
    print(f"median: {name}")
    return name
