"""Training throughput: samples/s of PPO training, split into collection and update,
with the mirror-symmetry loss on (method full) and off (method shaping).

    .venv/bin/python bench/train_throughput.py [--iterations 30]

Writes bench/results/train_throughput.json (key ``samples_per_second``: the full method).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

from hopftrack.learn.config import TrainConfig
from hopftrack.learn.trainer import Trainer

OUT = os.path.join(os.path.dirname(__file__), "results")


def measure(method: str, iterations: int) -> dict:
    cfg = TrainConfig(method=method, steps=(iterations + 3) * 64 * 32, save_every=10**6)
    with tempfile.TemporaryDirectory() as d:
        t = Trainer(cfg, d, quiet=True)
        t0 = time.perf_counter()
        t.train()
        wall = time.perf_counter() - t0
        t.close()
    h = t.history[3:]  # skip warm-up iterations
    collect = float(np.sum([r["collect_s"] for r in h]))
    update = float(np.sum([r["update_s"] for r in h]))
    n = len(h) * cfg.samples_per_iteration
    return {
        "method": method, "symmetry_loss": cfg.symmetry, "iterations": len(h),
        "samples": n, "num_envs": cfg.num_envs, "num_steps_per_env": cfg.num_steps_per_env,
        "samples_per_second": n / (collect + update),
        "collection_samples_per_second": n / collect,
        "update_samples_per_second": n / update,
        "collection_fraction": collect / (collect + update),
        "wall_s_including_checkpoint": wall,
    }


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--iterations", type=int, default=30)
    args = p.parse_args()
    rows = [measure("full", args.iterations), measure("shaping", args.iterations)]
    for r in rows:
        print(f"{r['method']:8s} symmetry={str(r['symmetry_loss']):5s} {r['samples_per_second']:8.0f} samples/s "
              f"(collection {r['collection_samples_per_second']:.0f}/s, update {r['update_samples_per_second']:.0f}/s, "
              f"{100 * r['collection_fraction']:.0f} % collecting)")
    res = {"samples_per_second": rows[0]["samples_per_second"], "runs": rows, "cpu_count": os.cpu_count(),
           "load_average_at_end": os.getloadavg()}
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "train_throughput.json")
    with open(path + ".tmp", "w") as f:
        json.dump(res, f, indent=1)
    os.replace(path + ".tmp", path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
