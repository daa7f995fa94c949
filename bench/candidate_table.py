"""The fine-tune candidates of docs/speed_range.md side by side, from their evaluation files.

Each candidate NAME has three files, written by `hopftrack eval` on its configured copy:
NAME.range.json (`--suite range`), NAME.eval.json (the protocol) and NAME.suite.json
(`--suite robust`). The default folder is docs/speed_range/level/; a `DIR/NAME` argument reads
another folder. Prints the Markdown table of docs/speed_range.md and writes its rows to
bench/results/candidate_table.json.

    .venv/bin/python bench/candidate_table.py docs/robustness/track/recipe/track-s0-ft6-g docs/robustness/track/recipe/track-s1-ft7-g ang1-s0-ft6 ...
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from hopftrack.errors import UsageError, exit_code_of
from hopftrack.files import atomic_write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LEVEL = os.path.join(ROOT, "docs", "speed_range", "level")
OUT = os.path.join(os.path.dirname(__file__), "results", "candidate_table.json")
COLUMNS = ("fine-tune", "range mean", "targets <= 0.030", "yaw <= 0.007", "max roll, pitch (whole run)",
           "after 2 s", "slowest step (s)", "protocol", "suite mean / max", "suite falls", "longest recovery (s)")


def _load(base: str, kind: str) -> dict:
    path = f"{base}.{kind}.json"
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot read {path!r} ({exc}); evaluate the candidate first (docs/speed_range.md)") from None


def candidate_row(name: str) -> dict:
    base = name if os.sep in name else os.path.join(LEVEL, name)
    r, e, s = (_load(base, k) for k in ("range", "eval", "suite"))
    sp = r["protocol"]["speeds"]
    return {"name": os.path.basename(name), "range": r["protocol"]["tracking_error"],
            "targets_met": sum(x["tracking_error"] <= 0.030 for x in sp),
            "yaw_met": sum(x["yaw_deviation"] <= 0.007 for x in sp),
            "max_roll": max(x["max_roll"] for x in sp), "max_pitch": max(x["max_pitch"] for x in sp),
            "max_roll_after_start": max(x["max_roll_after_start"] for x in sp),
            "max_pitch_after_start": max(x["max_pitch_after_start"] for x in sp),
            "slowest_step_s": r["settle_max_s"], "protocol": e["tracking_error"],
            "suite_mean": s["tracking_error_mean"], "suite_max": s["tracking_error_max"], "suite_falls": s["falls"],
            "recovery_max_s": s["recovery_max_s"]}


def markdown(rows: list[dict]) -> str:
    f = lambda v, fmt: "-" if v is None else format(v, fmt)  # noqa: E731
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in rows:
        lines.append(f"| {r['name']} | {r['range']:.3f} | {r['targets_met']} | {r['yaw_met']} | "
                     f"{r['max_roll']:.3f}, {r['max_pitch']:.3f} | {r['max_roll_after_start']:.3f}, "
                     f"{r['max_pitch_after_start']:.3f} | {f(r['slowest_step_s'], '.2f')} | {r['protocol']:.3f} | "
                     f"{r['suite_mean']:.3f} / {r['suite_max']:.3f} | {r['suite_falls']} | "
                     f"{f(r['recovery_max_s'], '.2f')} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("candidates", nargs="+", help="names in docs/speed_range/level/ or DIR/NAME")
    ap.add_argument("--out", default=OUT)
    args = ap.parse_args(argv)
    rows = [candidate_row(n) for n in args.candidates]
    print(markdown(rows), end="")
    atomic_write_json(args.out, {"rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(exit_code_of(main, os.path.basename(__file__)))
