"""Tracking error against training steps: evaluates every policy snapshot of a run.

    .venv/bin/python bench/eval_curve.py --run runs/go1-full [--seconds 50]

A run keeps snapshots when trained with ``snapshot_every`` > 0. Each snapshot gets the paper's
protocol (6 targets x ``--seconds``). Writes bench/results/eval_curve.json and eval_curve.png,
with the training curve (history.json, noisy policy, random targets) drawn beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from hopftrack.evaluate.protocol import evaluate
from hopftrack.learn.policy import load_policy

OUT = os.path.join(os.path.dirname(__file__), "results")


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--run", required=True)
    p.add_argument("--seconds", type=float, default=50.0)
    args = p.parse_args()
    snap_dir = os.path.join(args.run, "snapshots")
    snaps = sorted(os.listdir(snap_dir)) if os.path.isdir(snap_dir) else []
    if not snaps:
        print(f"no snapshots in {snap_dir}: train with snapshot_every > 0", file=sys.stderr)
        return 2
    rows = []
    for s in snaps:
        r = evaluate(load_policy(os.path.join(snap_dir, s)), seconds=args.seconds)
        rows.append({"env_steps": int(s), "tracking_error": r["tracking_error"], "yaw_deviation": r["yaw_deviation"],
                     "falls": r["falls"], "per_speed": [x["tracking_error"] for x in r["speeds"]]})
        print(f"{int(s):>9d} steps: tracking error {r['tracking_error']:.3f} m/s, yaw deviation "
              f"{r['yaw_deviation']:.3f} rad, falls {r['falls']}, worst bucket {max(rows[-1]['per_speed']):.3f}")
    hist_path = os.path.join(args.run, "history.json")
    hist = json.load(open(hist_path)) if os.path.isfile(hist_path) else []
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "eval_curve.json")
    with open(path + ".tmp", "w") as f:
        json.dump({"run": args.run, "seconds": args.seconds, "evaluations": rows}, f, indent=1)
    os.replace(path + ".tmp", path)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    if hist:
        steps = np.array([h["env_steps"] for h in hist])
        err = np.array([h["tracking_error"] for h in hist])
        k = max(1, len(err) // 50)
        ax.plot(steps[k - 1:], np.convolve(err, np.ones(k) / k, "valid"), color="0.6",
                label="training (stochastic policy, random targets)")
    ax.plot([r["env_steps"] for r in rows], [r["tracking_error"] for r in rows], "o-",
            label=f"eval protocol (deterministic, 6 targets x {args.seconds:g} s)")
    ax.plot([r["env_steps"] for r in rows], [max(r["per_speed"]) for r in rows], "s--", ms=3,
            label="eval: worst target")
    ax.axhline(0.041, color="red", ls=":", label="paper: 0.041 m/s")
    ax.axvline(800_000, color="k", ls=":", lw=0.8, label="paper's budget")
    ax.set_ylim(0, max(0.3, 1.1 * max(r["tracking_error"] for r in rows[1:] or rows)))
    ax.set_xlabel("environment steps")
    ax.set_ylabel("tracking error [m/s]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    png = os.path.join(OUT, "eval_curve.png")
    fig.savefig(png + ".tmp.png", dpi=110)
    os.replace(png + ".tmp.png", png)
    print(f"wrote {path} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
