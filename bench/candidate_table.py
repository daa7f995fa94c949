"""The fine-tune candidates of docs/speed_range.md side by side, from their evaluation results.

Each candidate has three results, written by `hopftrack eval` on its configured copy: `--suite
range`, the protocol and `--suite robust`. A candidate is named as

- `NAME`: the records `level/NAME.range`, `level/NAME.eval`, `level/NAME.suite` of
  docs/data/speed_range.jsonl (the candidates of docs/speed_range.md);
- `STUDY:PATH`: the records `PATH.range`, `PATH.eval`, `PATH.suite` of docs/data/STUDY.jsonl,
  e.g. `robustness:track/recipe/track-s0-ft6-g` or `speed_range:turn/go1_track-t0.5`;
- `DIR/NAME`: the files DIR/NAME.range.json, DIR/NAME.eval.json, DIR/NAME.suite.json (a new
  candidate, evaluated with `hopftrack eval --json`).

Prints the Markdown table of docs/speed_range.md and writes its rows to the record
``candidate_table`` (``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/candidate_table.py robustness:track/recipe/track-s0-ft6-g robustness:track/recipe/track-s1-ft7-g ang1-s0-ft6 ...
"""

from __future__ import annotations

import json
import os

from _runner import Bench, read_doc_record
from hopftrack.errors import UsageError

BENCH = Bench(__file__, __doc__)
COLUMNS = ("fine-tune", "range mean", "targets <= 0.030", "yaw <= 0.007", "max roll, pitch (whole run)",
           "after 2 s", "slowest step (s)", "protocol", "suite mean / max", "suite falls", "longest recovery (s)")


def _load(name: str, kind: str) -> dict:
    if ":" in name:  # STUDY:PATH, a record of docs/data/STUDY.jsonl
        study, path = name.split(":", 1)
        return read_doc_record(study, f"{path}.{kind}")
    if os.sep not in name:
        return read_doc_record("speed_range", f"level/{name}.{kind}")
    path = f"{name}.{kind}.json"
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot read {path!r} ({exc}); evaluate the candidate first (docs/speed_range.md)") from None


def candidate_row(name: str) -> dict:
    r, e, s = (_load(name, k) for k in ("range", "eval", "suite"))
    sp = r["protocol"]["speeds"]
    return {"name": os.path.basename(name.split(":", 1)[-1]), "range": r["protocol"]["tracking_error"],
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
    ap = BENCH.parser()
    ap.add_argument("candidates", nargs="+", help="NAME (level/NAME of docs/data/speed_range.jsonl), STUDY:PATH "
                                                  "or DIR/NAME (files)")
    args = BENCH.parse(ap, argv)
    rows = [candidate_row(n) for n in args.candidates]
    print(markdown(rows), end="")
    BENCH.save(args, {"rows": rows})
    return 0


if __name__ == "__main__":
    BENCH.run(main)
