"""The four-method ablation (original, shaping, symmetry, full) x seeds, run as Ray tasks.

Each trial trains one (method, seed) into ``<out>/<method>-<seed>/`` (resumable: a trial
interrupted mid-training continues from its checkpoint) and then evaluates it with the paper's
protocol into ``eval.json``. A trial is finished when its ``eval.json`` exists *and* was made
with the configuration asked for (:func:`config_hash` of the tree, without the thread and
bookkeeping fields that do not change results); a trial stored with another configuration is
refused (or, with ``rerun_changed``, retrained from scratch). ``ray.init(address=None)`` starts a
local cluster, which is shut down however the driver exits (also on SIGTERM / SIGINT);
``address="auto"`` or ``"ray://host:port"`` joins an existing one, so the same command scales
past one machine.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
import signal
import time

import numpy as np

from hopftrack.errors import UsageError
from hopftrack.evaluate.protocol import evaluate
from hopftrack.experiments.raycluster import join
from hopftrack.files import atomic_write_json, writable_dir
from hopftrack.learn.config import METHODS, TrainConfig, from_saved
from hopftrack.learn.policy import load_policy
from hopftrack.learn.trainer import CHECKPOINT, Trainer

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


def trial_config(base: TrainConfig, trial: Trial) -> TrainConfig:
    """``base`` with the trial's method (which sets env.reward.shaping) and seed."""
    tree = base.to_dict()
    tree["env"]["reward"].pop("shaping", None)
    return TrainConfig.build(tree | {"method": trial.method, "seed": trial.seed})


def config_hash(cfg: TrainConfig) -> str:
    """Hash of what determines a trial's result: the tree without runner.* and physics threads."""
    tree = cfg.to_dict()
    tree.pop("runner", None)
    tree["env"]["physics"].pop("nthread", None)
    return hashlib.sha256(json.dumps(tree, sort_keys=True).encode()).hexdigest()[:16]


def stored_hash(out: str, t: Trial) -> str | None:
    """The config hash a trial folder was made with (None: an empty or absent folder)."""
    d = trial_dir(out, t)
    for name, key in (("eval.json", "config_hash"), ("config.json", None)):
        path = os.path.join(d, name)
        if os.path.isfile(path):
            try:
                with open(path) as f:
                    data = json.load(f)
                if key:
                    return data.get(key, "unknown")

                return config_hash(from_saved(data, path))
            except (OSError, ValueError, UsageError):
                return "unreadable"
    return None


def is_finished(out: str, t: Trial, cfg: TrainConfig | None = None) -> bool:
    done = os.path.isfile(os.path.join(trial_dir(out, t), "eval.json"))
    return done and (cfg is None or stored_hash(out, t) == config_hash(cfg))


def train_and_evaluate(cfg: TrainConfig, run_dir: str, eval_seconds: float,
                       resume: bool = False) -> tuple[dict, float, list[dict]]:
    """Trains ``cfg`` into ``run_dir`` (or resumes it) and runs the paper's protocol on the
    result: (protocol result, training wall time in s, the training history). The unit of work
    of ablations and sweeps."""
    t0 = time.time()
    trainer = Trainer(cfg, run_dir, resume=resume, quiet=True, evaluate=evaluate)
    try:
        trainer.train()
    finally:
        trainer.close()
    train_s = time.time() - t0
    return evaluate(load_policy(run_dir), seconds=eval_seconds), train_s, trainer.history


def run_trial(out: str, trial: Trial, cfg: TrainConfig, eval_seconds: float) -> dict:
    """Trains (or resumes) one trial and evaluates it; returns its eval result."""
    d = trial_dir(out, trial)
    result, train_s, _ = train_and_evaluate(cfg, d, eval_seconds, resume=os.path.isfile(os.path.join(d, CHECKPOINT)))
    result |= {"trial": trial.name, "train_wall_s": train_s, "env_steps": cfg.iterations * cfg.samples_per_iteration,
               "config_hash": config_hash(cfg)}
    atomic_write_json(os.path.join(d, "eval.json"), result)
    return result


def parse_methods(text: str) -> list[str]:
    methods = [m.strip() for m in str(text).split(",")]
    if not methods or any(not m for m in methods):
        raise UsageError(f"--methods {text!r}: give comma-separated methods from {', '.join(METHODS)}")
    return methods


def plan(methods, seeds: int, first_seed: int = 0) -> list[Trial]:
    """Each method x the seeds ``first_seed .. first_seed + seeds - 1``."""
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise UsageError(f"unknown method {unknown[0]!r}; choose from {', '.join(METHODS)}")
    if not methods:
        raise UsageError(f"no methods given; choose from {', '.join(METHODS)}")
    if not 1 <= seeds <= 1000:
        raise UsageError(f"--seeds {seeds}: need 1..1000 seeds")
    if not 0 <= first_seed <= 2 ** 31 - 1 - seeds:
        raise UsageError(f"--first-seed {first_seed}: need 0..{2 ** 31 - 1 - seeds} (seeds are 0..2^31-1)")
    return [Trial(m, s) for m in dict.fromkeys(methods) for s in range(first_seed, first_seed + seeds)]


@contextlib.contextmanager
def interrupts_raise():
    """SIGTERM (and SIGINT) raise KeyboardInterrupt, so ``finally`` blocks shut Ray down."""
    def handler(signum, frame):
        raise KeyboardInterrupt

    old = {}
    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            old[sig] = signal.signal(sig, handler)
        except ValueError:  # not the main thread: leave the handlers alone
            pass
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def run_ablation(out: str, trials: list[Trial], base: TrainConfig, eval_seconds: float = 50.0,
                 address: str | None = None, cpus_per_trial: int = 2, progress: bool = True,
                 rerun_changed: bool = False) -> dict:
    configs = {t: trial_config(base, t) for t in trials}
    changed = [t for t in trials if stored_hash(out, t) not in (None, config_hash(configs[t]))]
    if changed and not rerun_changed:
        raise UsageError(f"trial {changed[0].name} in {out!r} was run with another configuration "
                         f"(config hash {stored_hash(out, changed[0])}, asked {config_hash(configs[changed[0]])}); "
                         "pass --rerun-changed to retrain such trials or choose another --out")
    writable_dir(out, "--out")
    for t in changed:
        shutil.rmtree(trial_dir(out, t))
    todo = [t for t in trials if not is_finished(out, t, configs[t])]
    skipped = [t.name for t in trials if t not in todo]
    if todo:
        import ray
        from tqdm import tqdm

        ncpu = os.cpu_count() or 1
        cpus = max(1, min(cpus_per_trial, ncpu))
        # a trial's CPU share: its physics threads; torch: 1, or the trainer's auto rule (1 thread
        # collecting, `cpus` in the update: bench/train_throughput.py)
        threads = {"env.physics.nthread": cpus, "runner.torch_threads": 1 if cpus == 1 else None}
        with interrupts_raise():
            join(address, num_cpus=None if address else ncpu, include_dashboard=False,
                 log_to_driver=False, ignore_reinit_error=True, logging_level="ERROR",
                 runtime_env={"env_vars": {"PYTHONWARNINGS": "ignore"}})
            try:
                task = ray.remote(num_cpus=cpus, max_retries=1)(run_trial)
                refs = {task.remote(os.path.abspath(out), t, configs[t].replace(**threads), eval_seconds): t
                        for t in todo}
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


def collect(out: str, methods, seeds: int, first_seed: int = 0) -> dict:
    """Aggregates eval.json and history.json of every trial (seeds ``first_seed ..``): mean +- std over seeds."""
    agg = {}
    for m in methods:
        evals, hists, floors = [], [], []
        for s in range(first_seed, first_seed + seeds):
            d = trial_dir(out, Trial(m, s))
            with open(os.path.join(d, "eval.json")) as f:
                evals.append(json.load(f))
            hp = os.path.join(d, "history.json")
            if os.path.isfile(hp):
                with open(hp) as f:
                    hists.append(json.load(f))
                floors.append(_lr_floor_of(d))
        eval_curves = [eval_curve(h) for h in hists]
        te = np.array([e["tracking_error"] for e in evals])
        yd = np.array([e["yaw_deviation"] for e in evals])
        per_speed = np.array([[r["tracking_error"] for r in e["speeds"]] for e in evals])
        agg[m] = {
            "tracking_error_mean": float(te.mean()), "tracking_error_std": float(te.std()),
            "yaw_deviation_mean": float(yd.mean()), "yaw_deviation_std": float(yd.std()),
            "falls": int(sum(e["falls"] for e in evals)),
            "speeds": [r["target"] for r in evals[0]["speeds"]],
            "per_speed_mean": per_speed.mean(0).tolist(), "per_speed_std": per_speed.std(0).tolist(),
            # the TG box the policies use: A_h' (rad) and T' (s) per target, mean over seeds
            "amplitude_per_speed": np.mean([[r["amplitude"] for r in e["speeds"]] for e in evals], 0).tolist(),
            "period_per_speed": np.mean([[r["period"] for r in e["speeds"]] for e in evals], 0).tolist(),
            "box": _tg_box_of(trial_dir(out, Trial(m, first_seed))),
            "seeds": list(range(first_seed, first_seed + seeds)),
            "tracking_error_per_seed": te.tolist(), "yaw_deviation_per_seed": yd.tolist(),
            "train_wall_s": [e.get("train_wall_s") for e in evals],
            "curves": [[(h["env_steps"], h["tracking_error"], h["reward"]) for h in hist] for hist in hists],
            "lr_floor_fraction_per_seed": [lr_floor_fraction(h, f) for h, f in zip(hists, floors)],
            "eval_curves": eval_curves,
            "steps_to_paper_error_per_seed": [steps_to(c, PAPER["full"][0]) for c in eval_curves],
        }
    return agg


def _run_config(run_dir: str) -> TrainConfig | None:
    """The configuration a trial folder was trained with (None: missing or unreadable)."""
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            return from_saved(json.load(f), run_dir)
    except (OSError, ValueError, UsageError):
        return None


def _lr_floor_of(run_dir: str) -> float:
    """The adaptive schedule's floor a run trained with (its ppo.learning_rate_min)."""
    cfg = _run_config(run_dir)
    return 1e-5 if cfg is None else cfg.ppo.learning_rate_min


def _tg_box_of(run_dir: str) -> dict | None:
    """The TG box (A_h' and T' ranges) a run's policy maps its actions into."""
    cfg = _run_config(run_dir)
    if cfg is None:
        return None
    box = cfg.env.tg.box
    return {"amplitude": list(box.amplitude_range), "period": list(box.period_range)}


def eval_curve(history: list[dict]) -> list[tuple[int, float, float]]:
    """(env steps, protocol tracking error, yaw deviation) of the periodic evaluations in a
    training history (``runner.eval_every``); empty when the run had none."""
    return [(h["env_steps"], h["eval_tracking_error"], h["eval_yaw_deviation"])
            for h in history if "eval_tracking_error" in h]


def steps_to(curve: list[tuple[int, float, float]], error: float) -> int | None:
    """The first evaluated env step at which the tracking error was <= ``error`` (None: never)."""
    return next((s for s, e, _ in curve if e <= error), None)


def lr_floor_fraction(history: list[dict], floor: float = 1e-5) -> float | None:
    """Share of the iterations whose adaptive learning rate sat at the floor (``floor``, within
    rounding); None for histories that did not record the learning rate."""
    lrs = [h["learning_rate"] for h in history if "learning_rate" in h]
    return None if not lrs else float(np.mean([lr <= floor * (1 + 1e-9) for lr in lrs]))
