"""What the randomisation (``--config robust``) costs in env steps/s and in training samples/s.

Interleaved in one process (the machine is shared and noisy: compare the ratio, not the
absolute numbers): rounds of (a) 300 env steps of 64 envs with uniform random actions, 2 physics
threads, and (b) a few PPO iterations of ``full`` (64 envs x 32 steps), each with the nominal env
and with the robust preset's randomisation (one MjModel per env, latency, noise, pushes,
mid-episode commands). Best of the rounds. Writes the record ``randomization_cost`` (``--name``)
of bench/results/results.jsonl.

    .venv/bin/python bench/randomization_cost.py
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from _runner import Bench
from hopftrack.config import load_config_text
from hopftrack.env.locomotion import make_env
from hopftrack.learn.config import TrainConfig
from hopftrack.learn.trainer import Trainer

BENCH = Bench(__file__, __doc__)


def configs() -> dict[str, TrainConfig]:
    robust = TrainConfig.build(load_config_text("robust"))
    return {"nominal": robust.replace(**{"env.randomization": {}, "env.command.resample_steps": 0,
                                         "env.command.zero_probability": 0.0}),
            "robust": robust}


def env_steps_per_s(cfg: TrainConfig, steps: int = 300) -> float:
    env = make_env(cfg.env.replace(num_envs=64), seed=0)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, 64, 14))
    for a in acts[:30]:
        env.step(a)
    t = time.perf_counter()
    for a in acts:
        env.step(a)
    dt = time.perf_counter() - t
    env.close()
    return 64 * steps / dt


def train_samples_per_s(cfg: TrainConfig, iterations: int = 6) -> float:
    cfg = cfg.replace(steps=(iterations + 2) * cfg.samples_per_iteration, **{"runner.save_every": 10 ** 6})
    with tempfile.TemporaryDirectory() as d:
        t = Trainer(cfg, d, quiet=True)
        try:
            t.train()
        finally:
            t.close()
    h = t.history[2:]
    return float(sum(r["samples_per_s"] * 0 + cfg.samples_per_iteration for r in h)
                 / sum(r["collect_s"] + r["update_s"] for r in h))


def main(argv=None) -> int:
    args = BENCH.parse(BENCH.parser(), argv)
    cfgs = configs()
    rows = {name: {"env_steps_per_s": [], "train_samples_per_s": []} for name in cfgs}
    for _ in range(3):
        for name, cfg in cfgs.items():
            rows[name]["env_steps_per_s"].append(env_steps_per_s(cfg))
            rows[name]["train_samples_per_s"].append(train_samples_per_s(cfg))
    best = {n: {k: max(v) for k, v in r.items()} for n, r in rows.items()}
    result = {
        "rounds": rows, "best": best,
        "env_cost_fraction": 1 - best["robust"]["env_steps_per_s"] / best["nominal"]["env_steps_per_s"],
        "train_cost_fraction": 1 - best["robust"]["train_samples_per_s"] / best["nominal"]["train_samples_per_s"],
        "load_average": os.getloadavg(),
    }
    for n, b in best.items():
        print(f"{n:8s}: env {b['env_steps_per_s']:8.0f} steps/s, training {b['train_samples_per_s']:7.0f} samples/s")
    print(f"cost of the randomisation: env {100 * result['env_cost_fraction']:.1f} %, "
          f"training {100 * result['train_cost_fraction']:.1f} % (goal < 15 %)")
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
