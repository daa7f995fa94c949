"""The four-method ablation (original, shaping, symmetry, full) x seeds, run as Ray tasks.

Each trial trains one (method, seed) into ``<out>/<method>-<seed>/`` (resumable: a trial
interrupted mid-training continues from its checkpoint) and then evaluates it with the paper's
protocol into ``eval.json``. A trial whose ``eval.json`` exists is finished and not run again.
``ray.init(address=None)`` starts a local cluster; ``address="auto"`` or ``"ray://host:port"``
joins an existing one, so the same command scales past one machine.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

import numpy as np

from hopftrack.errors import UsageError
from hopftrack.files import writable_dir
from hopftrack.learn.config import METHODS, TrainConfig

#: The paper's table (RaiSim, its robot): method -> (tracking error m/s, yaw deviation rad).
PAPER = {
    "full": (0.041, 0.007),
    "shaping": (0.091, 0.015),
    "symmetry": (0.052, 0.008),
    "original": (0.068, 0.010),
}
LABELS = {
    "full": "PMTG + shaping reward + symmetry loss",
    "shaping": "PMTG + shaping reward",
    "symmetry": "PMTG + symmetry loss",
    "original": "original PMTG",
}


@dataclasses.dataclass(frozen=True)
class Trial:
    method: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.method}-{self.seed}"


def trial_dir(out: str, t: Trial) -> str:
    return os.path.join(out, t.name)


def is_finished(out: str, t: Trial) -> bool:
    return os.path.isfile(os.path.join(trial_dir(out, t), "eval.json"))


def run_trial(out: str, trial: Trial, base: dict, eval_seconds: float) -> dict:
    """Trains (or resumes) one trial and evaluates it; returns its eval result."""
    from hopftrack.evaluate.protocol import evaluate
    from hopftrack.files import atomic_write_text
    from hopftrack.learn.policy import load_policy
    from hopftrack.learn.trainer import CHECKPOINT, Trainer

    d = trial_dir(out, trial)
    cfg = TrainConfig.from_dict(base | {"method": trial.method, "seed": trial.seed})
    t0 = time.time()
    trainer = Trainer(cfg, d, resume=os.path.isfile(os.path.join(d, CHECKPOINT)), quiet=True)
    try:
        trainer.train()
    finally:
        trainer.close()
    train_s = time.time() - t0
    result = evaluate(load_policy(d), seconds=eval_seconds)
    result |= {"trial": trial.name, "train_wall_s": train_s, "env_steps": cfg.iterations * cfg.samples_per_iteration}
    atomic_write_text(os.path.join(d, "eval.json"), json.dumps(result, indent=1))
    return result


def plan(methods, seeds: int) -> list[Trial]:
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise UsageError(f"unknown method {unknown[0]!r}; choose from {', '.join(METHODS)}")
    if seeds < 1:
        raise UsageError(f"--seeds {seeds}: need at least one seed")
    return [Trial(m, s) for m in methods for s in range(seeds)]


def run_ablation(out: str, methods, seeds: int, base: dict, eval_seconds: float = 50.0,
                 address: str | None = None, cpus_per_trial: int = 2, progress: bool = True) -> dict:
    trials = plan(methods, seeds)
    writable_dir(out, "--out")
    todo = [t for t in trials if not is_finished(out, t)]
    skipped = [t.name for t in trials if t not in todo]
    if todo:
        import ray
        from tqdm import tqdm

        ncpu = os.cpu_count() or 1
        cpus = max(1, min(cpus_per_trial, ncpu))
        base = base | {"nthread": cpus}
        ray.init(address=address, num_cpus=None if address else ncpu, include_dashboard=False,
                 log_to_driver=False, ignore_reinit_error=True,
                 runtime_env={"env_vars": {"PYTHONWARNINGS": "ignore"}})
        try:
            task = ray.remote(num_cpus=cpus, max_retries=1)(run_trial)
            refs = {task.remote(os.path.abspath(out), t, base, eval_seconds): t for t in todo}
            bar = tqdm(total=len(trials), initial=len(skipped), unit="trial", disable=not progress,
                       desc="ablation")
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                r = ray.get(done[0])
                bar.update(1)
                bar.set_postfix(last=r["trial"], err=f"{r['tracking_error']:.3f}")
            bar.close()
        finally:
            ray.shutdown()
    return {"trials": [t.name for t in trials], "ran": [t.name for t in todo], "skipped": skipped}


def collect(out: str, methods, seeds: int) -> dict:
    """Aggregates eval.json and history.json of every trial: mean +- std over seeds."""
    agg = {}
    for m in methods:
        evals, hists = [], []
        for s in range(seeds):
            d = trial_dir(out, Trial(m, s))
            with open(os.path.join(d, "eval.json")) as f:
                evals.append(json.load(f))
            hp = os.path.join(d, "history.json")
            if os.path.isfile(hp):
                with open(hp) as f:
                    hists.append(json.load(f))
        te = np.array([e["tracking_error"] for e in evals])
        yd = np.array([e["yaw_deviation"] for e in evals])
        per_speed = np.array([[r["tracking_error"] for r in e["speeds"]] for e in evals])
        agg[m] = {
            "tracking_error_mean": float(te.mean()), "tracking_error_std": float(te.std()),
            "yaw_deviation_mean": float(yd.mean()), "yaw_deviation_std": float(yd.std()),
            "falls": int(sum(e["falls"] for e in evals)),
            "speeds": [r["target"] for r in evals[0]["speeds"]],
            "per_speed_mean": per_speed.mean(0).tolist(), "per_speed_std": per_speed.std(0).tolist(),
            "tracking_error_per_seed": te.tolist(), "yaw_deviation_per_seed": yd.tolist(),
            "train_wall_s": [e.get("train_wall_s") for e in evals],
            "curves": [[(h["env_steps"], h["tracking_error"], h["reward"]) for h in hist] for hist in hists],
        }
    return agg
