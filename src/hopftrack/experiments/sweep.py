"""``hopftrack sweep``'s Ray Tune driver: a hyperparameter search over the choices the paper
leaves open, on Ray Tune with Optuna's TPE sampler (``ray.tune.search.optuna.OptunaSearch``).
This module holds the Tune / Optuna setup, the trial function the workers run, resuming, the
local cluster and the CLI; the search space, the objective and the report are
:mod:`hopftrack.experiments.sweep_space` (Ray and Optuna are imported inside the functions that
use them, so neither module needs them to be imported).

One Tune trial = one point of :data:`~hopftrack.experiments.sweep_space.SPACE` trained with
``--seeds`` seeds (0, 1, ...; the same seeds for every trial, so trials differ by their
settings, not their luck) in turn, each for exactly ``--steps`` env steps, then evaluated with
the paper's protocol (:func:`hopftrack.evaluate.protocol.evaluate`). The objective is the
protocol's tracking error averaged over the seeds (minimised); the yaw deviation, the worst
target, falls, per-seed values and the fraction of iterations the adaptive learning rate spent
at its floor are reported beside it. The trial reports through ``tune.report``: results come
back to the driver through Ray, and the training folders are temporary folders on the worker
(no shared filesystem). The code goes to the workers as a ``runtime_env`` (``py_modules``: this
``hopftrack`` package), so ``--address auto`` (a running cluster) works with nodes that have the
dependencies but not this checkout. Tune's files live in ``<out>/tune`` on the driver, but a
rerun of the same command resumes from hopftrack's own JSON record of the finished trials,
``<out>/trials.json`` (written by the driver as each trial finishes, checked when read), never
from Tune's pickles (``Tuner.restore`` unpickles ``tune/tuner.pkl``: a sweep folder someone hands
you would run their code). The finished trials are kept and given to Optuna as evaluated points
(``evaluated_rewards``), the remaining ones run in a fresh Tuner; unfinished ones rerun.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import tempfile
import time

from hopftrack.config import deep_merge, load_config_text
from hopftrack.errors import UsageError
from hopftrack.evaluate.protocol import check_seconds
from hopftrack.experiments.ablation import interrupts_raise, config_hash, lr_floor_fraction, train_and_evaluate
from hopftrack.experiments.raycluster import check_address, join
from hopftrack.experiments.sweep_args import add_arguments  # noqa: F401  (the CLI imports it from sweep_args)
from hopftrack.experiments.sweep_space import (
    OBJECTIVE,
    Param,
    base_point,
    check_space_configs,
    importance,
    leaf_paths,
    nested,
    overrides,
    plan_space,
    report,
    short_value,
    summarise,
    trial_config,
)
from hopftrack.files import atomic_write_json, atomic_write_text, check_out_dir
from hopftrack.learn.config import TrainConfig
from hopftrack.outdir import check_owned, take


def _package_dir() -> str:
    """The ``hopftrack`` package folder this module was imported from (on a worker: the
    runtime_env's copy, not a checkout)."""
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# ------------------------------------------------------------------------------ a trial (on a worker)
def run_seed(cfg, eval_seconds: float) -> dict:
    """Trains one seed in a temporary folder and evaluates it; the numbers only."""
    with tempfile.TemporaryDirectory(prefix="hopftrack-sweep-") as d:
        ev, train_s, history = train_and_evaluate(cfg, d, eval_seconds)
    return {"seed": cfg.seed, "tracking_error": ev["tracking_error"], "yaw_deviation": ev["yaw_deviation"],
            "falls": ev["falls"], "per_speed": [r["tracking_error"] for r in ev["speeds"]],
            "speeds": [r["target"] for r in ev["speeds"]],
            "env_steps": cfg.iterations * cfg.samples_per_iteration, "train_wall_s": train_s,
            "lr_at_floor": lr_floor_fraction(history, cfg.ppo.learning_rate_min) or 0.0,
            "final_learning_rate": history[-1]["learning_rate"] if history else None}


def sweep_trial(params: dict, base: dict, seeds: list[int], eval_seconds: float) -> None:
    """The Tune function trainable: every seed in turn, a ``tune.report`` after each (the
    summary of the seeds so far; the last one is the trial's result)."""
    from ray import tune

    cfg = TrainConfig.build(base)
    rows = []
    for s in seeds:
        rows.append(run_seed(trial_config(cfg, params, s), eval_seconds))
        tune.report(summarise(rows) | {"seeds_done": len(rows), "seeds_total": len(seeds), "code": _package_dir()})


# ------------------------------------------------------------------------------ progress on the driver
def progress_line(n_done: int, total: int, trial_id: str, params: dict, m: dict) -> str:
    seeds = " ".join(f"{s['tracking_error']:.3f}" for s in m.get("seeds", []))
    ps = " ".join(f"{k}={short_value(v)}" for k, v in params.items())
    return (f"trial {n_done}/{total} {trial_id}: tracking error {m[OBJECTIVE]:.3f} m/s (seeds {seeds}), "
            f"yaw {m['yaw_deviation']:.3f} rad, falls {m['falls']}, lr at floor {100 * m['lr_at_floor']:.0f} %, "
            f"{m['train_wall_s']:.0f} s | {ps}")


def _finished(trial) -> bool:
    return trial.status == "TERMINATED" and OBJECTIVE in (trial.last_result or {})


def _callback(total: int, records_path: str, done_before: int):
    """Tune callback (on the driver): a progress line per finished trial, to sys.stdout as it is
    then (no stream is kept), and each finished trial appended to ``trials.json`` (the record a
    rerun resumes from: :func:`load_records`). ``done_before``: trials finished by earlier runs."""
    from ray.tune import Callback

    class Progress(Callback):
        def on_trial_result(self, iteration, trials, trial, result, **info):
            done, total_seeds = result.get("seeds_done"), result.get("seeds_total")
            if done and total_seeds and done < total_seeds and result.get("seeds"):
                s = result["seeds"][-1]
                print(f"  trial {trial.trial_id}: seed {s['seed']} ({done}/{total_seeds}): tracking error "
                      f"{s['tracking_error']:.3f} m/s, yaw {s['yaw_deviation']:.3f} rad, {s['train_wall_s']:.0f} s",
                      file=sys.stdout, flush=True)

        def on_trial_complete(self, iteration, trials, trial, **info):
            m = trial.last_result or {}
            if OBJECTIVE not in m:
                return
            # Tune marks the trial TERMINATED after this hook: count it by its id
            done = {t.trial_id for t in trials if _finished(t)} | {trial.trial_id}
            append_record(records_path, trial.trial_id, trial.config, m)
            print(progress_line(done_before + len(done), total, trial.trial_id, trial.config, m), file=sys.stdout,
                  flush=True)

        def on_trial_error(self, iteration, trials, trial, **info):
            print(f"trial {trial.trial_id} failed: {trial.error_file or 'see the Ray logs'}", file=sys.stdout,
                  flush=True)

    return Progress()


# ------------------------------------------------------------------------------ the stored sweep
def _spec(base, space: list[Param], seeds, trials, eval_seconds, search_seed) -> dict:
    """What ``sweep_spec.json`` holds: the settings a rerun must repeat to resume the sweep."""
    return {"base": base.to_dict(), "seeds": list(seeds), "trials": trials, "eval_seconds": eval_seconds,
            "search_seed": search_seed,
            "space": [dataclasses.asdict(p) | {"choices": list(p.choices)} for p in space]}


def _same_spec(old: dict, new: dict) -> str | None:
    """The first setting in which a stored sweep differs from the one asked for (None: same)."""
    for key in ("seeds", "trials", "eval_seconds", "search_seed", "space"):
        if json.loads(json.dumps(old.get(key))) != json.loads(json.dumps(new[key])):
            return key
    try:
        if config_hash(TrainConfig.build(old["base"])) != config_hash(TrainConfig.build(new["base"])):
            return "the base configuration"
    except (UsageError, KeyError, TypeError):
        return "the base configuration"
    return None


def _check_stored(out: str, spec: dict, spec_path: str, tune_dir: str) -> None:
    """A stored sweep in ``out`` must be this one (then it is resumed); one line if not."""
    if os.path.isfile(spec_path):
        try:
            with open(spec_path) as f:
                old = json.load(f)
        except (OSError, ValueError):
            raise UsageError(f"{spec_path!r} is unreadable; remove it or choose another --out") from None
        diff = _same_spec(old, spec)
        if diff:
            raise UsageError(f"--out {out!r} holds a sweep with other settings ({diff} differ); rerun its own "
                             "command to resume it, or choose another --out")
    elif os.path.isdir(tune_dir):
        raise UsageError(f"--out {out!r} holds Tune results but no sweep_spec.json; choose another --out")


#: What a finished trial's record keeps of its last result.
RESULT_KEYS = ("tracking_error", "tracking_error_std", "tracking_error_worst_seed", "yaw_deviation",
               "worst_target_error", "per_speed", "speeds", "falls", "lr_at_floor", "env_steps",
               "train_wall_s", "seeds", "code")
RECORDS = "trials.json"


def append_record(path: str, trial_id: str, params: dict, metrics: dict) -> None:
    """Adds a finished trial {trial_id, params, metrics} to the records file (rewritten atomically)."""
    try:
        with open(path) as f:
            records = json.load(f)
    except (OSError, ValueError):
        records = []
    records.append({"trial_id": trial_id, "params": dict(params),
                    "metrics": {k: metrics[k] for k in (OBJECTIVE, *RESULT_KEYS) if k in metrics}})
    atomic_write_json(path, records)


def load_records(path: str, space: list[Param]) -> list[dict]:
    """The finished trials of earlier runs of this sweep, from hopftrack's own JSON record: the
    resume reads no pickle (Tune's ``tuner.pkl`` / experiment state in ``tune/`` are never
    restored: a sweep folder someone hands you stays data, not a program). Each record is
    checked: its parameters are the space's, within their ranges, and its objective a finite number."""
    import math

    if not os.path.exists(path):
        return []
    try:
        with open(path) as f:
            records = json.load(f)
    except (OSError, ValueError) as exc:
        raise UsageError(f"{path!r} is unreadable ({str(exc).splitlines()[0][:100]}); remove it to start the "
                         "sweep over, or choose another --out") from None
    names = {p.name: p for p in space}
    ok = isinstance(records, list)
    for r in records if ok else ():
        ok = (isinstance(r, dict) and isinstance(r.get("trial_id"), str) and isinstance(r.get("params"), dict)
              and set(r["params"]) == set(names) and all(names[k].contains(v) for k, v in r["params"].items())
              and isinstance(r.get("metrics"), dict)
              and isinstance(r["metrics"].get(OBJECTIVE), (int, float))
              and not isinstance(r["metrics"][OBJECTIVE], bool) and math.isfinite(r["metrics"][OBJECTIVE]))
        if not ok:
            break
    if not ok:
        raise UsageError(f"{path!r} is not a record of this sweep's trials (edited or corrupt); remove it to "
                         "start the sweep over, or choose another --out")
    return records


# ------------------------------------------------------------------------------ the driver
def run_sweep(base, out: str, *, trials: int = 8, seeds: int = 3, names: list[str] | None = None,
              fixed_paths=(), eval_seconds: float = 50.0, address: str | None = None, cpus_per_trial: int = 1,
              concurrency: int | None = None, search_seed: int = 0, command: str = "hopftrack sweep",
              force: bool = False) -> dict:
    """Validates everything, then runs (or resumes) the sweep; writes ``sweep.json``, ``sweep.md``
    and ``best_config.json`` to ``out``. Returns the sweep.json content."""
    if not 1 <= trials <= 100_000:
        raise UsageError(f"--trials {trials}: need 1..100000 trials")
    if not 1 <= seeds <= 1000:
        raise UsageError(f"--seeds {seeds}: need 1..1000 seeds")
    if not 1 <= cpus_per_trial <= 1024:
        raise UsageError(f"--cpus-per-trial {cpus_per_trial}: must be in 1..1024")
    if concurrency is not None and not 1 <= concurrency <= 10_000:
        raise UsageError(f"--concurrency {concurrency}: must be in 1..10000")
    if not 0 <= search_seed <= 2 ** 31 - 1:
        raise UsageError(f"--search-seed {search_seed}: must be in 0..2147483647")
    eval_seconds = check_seconds(eval_seconds, "--eval-seconds")
    check_address(address)
    check_out_dir(out)
    check_owned(out, "sweep", force)
    notes: list[str] = []
    space = plan_space(base, fixed_paths, names, notes)
    check_space_configs(base, space)
    seed_list = list(range(seeds))
    spec = _spec(base, space, seed_list, trials, eval_seconds, search_seed)
    spec_path = os.path.join(out, "sweep_spec.json")
    tune_dir = os.path.join(os.path.abspath(out), "tune")
    _check_stored(out, spec, spec_path, tune_dir)
    records_path = os.path.join(out, RECORDS)
    records = load_records(records_path, space)[:trials]

    # ---- validated: from here on things are created
    import ray
    from ray import tune

    for n in notes:
        print(f"sweep: {n}", file=sys.stdout)
    cpus = max(1, cpus_per_trial)
    # one trial's share of the machine: its physics threads; torch auto (1 collecting, cpus updating)
    threads = {"env.physics.nthread": cpus, "runner.torch_threads": 1 if cpus == 1 else None}
    worker_base = base.replace(**{k: v for k, v in threads.items() if k not in fixed_paths},
                               **{"runner.save_every": 10 ** 9})
    runtime_env = {"py_modules": [_package_dir()], "excludes": ["__pycache__", "*.pyc"],
                   "env_vars": {"PYTHONWARNINGS": "ignore", "TUNE_DISABLE_AUTO_CALLBACK_LOGGERS": "1"}}
    # Tune's own files stay quiet and small; its experiment state is saved every 2 s (a killed
    # driver loses at most that); SIGINT / SIGTERM end the run the way Tune's SIGUSR1 does:
    # running trials stop, the state is saved, a rerun resumes
    os.environ.update({"TUNE_DISABLE_AUTO_CALLBACK_LOGGERS": "1", "RAY_AIR_NEW_OUTPUT": "0",
                       "TUNE_GLOBAL_CHECKPOINT_S": "2", "TUNE_DISABLE_SIGINT_HANDLER": "1"})
    t_start = time.time()
    interrupted: list[int] = []
    with interrupts_raise():
        join(address, num_cpus=None if address else (os.cpu_count() or 1), include_dashboard=False,
             log_to_driver=False, ignore_reinit_error=True, logging_level="ERROR", runtime_env=runtime_env)
        lock = None
        try:
            lock = take(out, "sweep", spec)  # the first thing created, once Ray is there
            atomic_write_json(spec_path, spec | {"command": command})
            _stop_gracefully_on(interrupted)
            trainable = tune.with_resources(
                tune.with_parameters(sweep_trial, base=worker_base.to_dict(), seeds=seed_list,
                                     eval_seconds=eval_seconds),
                {"cpu": cpus})
            grid = []
            if records:
                print(f"sweep: resuming from {records_path}: {len(records)} of {trials} trials already finished",
                      file=sys.stdout)
            if len(records) < trials:
                # a fresh Tuner (never Tuner.restore: it unpickles tune/); Optuna is told the finished trials
                tuner, limit = _new_tuner(trainable, tune_dir, base, space, trials, cpus, concurrency, search_seed,
                                          records, records_path)
                print(f"sweep: {trials - len(records)} trials x {seeds} seeds x {base.steps:,} steps of "
                      f"{base.method}, {len(space)} parameters ({', '.join(p.name for p in space)}), {cpus} CPU(s) "
                      f"per trial, up to {limit} at once; Tune state in {tune_dir}", file=sys.stdout, flush=True)
                grid = tuner.fit()
        finally:
            ray.shutdown()
            if lock is not None:
                lock.release()
    rows, failed = _collect(grid, space, base, records)
    imp, evaluator = importance(space, rows)
    result = {"command": command, "method": base.method, "steps": base.steps, "seeds": seed_list,
              "eval_seconds": eval_seconds, "trials_asked": trials, "trials_finished": len(rows),
              "search": "Ray Tune + OptunaSearch (TPE, seed %d), trial 1 = the base configuration" % search_seed,
              "space": [{"name": p.name, "kind": p.kind, "range": p.describe(), "log": p.log} for p in space],
              "base_point": base_point(space, base), "best": rows[0] if rows else None,
              "importance": imp, "importance_evaluator": evaluator, "trials": rows, "failed": failed,
              "wall_s_this_run": time.time() - t_start}
    result["interrupted"] = bool(interrupted)
    atomic_write_json(os.path.join(out, "sweep.json"), result)
    atomic_write_text(os.path.join(out, "sweep.md"), report(rows, space, base, spec | {"command": command},
                                                           imp, evaluator))
    if rows:
        atomic_write_json(os.path.join(out, "best_config.json"), nested(rows[0]["overrides"]))
    if interrupted:
        print(f"sweep: interrupted; {len(rows)} trials finished so far (in {out}/sweep.json); rerun the same "
              "command to resume", file=sys.stdout)
        raise KeyboardInterrupt
    return result


def _new_tuner(trainable, tune_dir: str, base, space: list[Param], trials: int, cpus: int,
               concurrency: int | None, search_seed: int, records: list[dict], records_path: str):
    """A fresh Tuner (Optuna's TPE through ``OptunaSearch``, trial 1 = the base point) for the
    trials not yet in ``records``, and the most trials it runs at once. Resuming, Optuna's study
    starts with the recorded trials (``points_to_evaluate`` with their ``evaluated_rewards``:
    added to the study, not rerun), so TPE samples from what was already learnt."""
    import optuna
    import ray
    from ray import tune
    from ray.tune.search import ConcurrencyLimiter
    from ray.tune.search.optuna import OptunaSearch

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=search_seed, n_startup_trials=max(2, min(10, trials // 2)))
    if records:
        seeded = {"points_to_evaluate": [r["params"] for r in records],
                  "evaluated_rewards": [r["metrics"][OBJECTIVE] for r in records]}
    else:
        seeded = {"points_to_evaluate": [base_point(space, base)]}
    searcher = OptunaSearch(space={p.name: p.distribution() for p in space}, metric=OBJECTIVE,
                            mode="min", sampler=sampler, **seeded)
    todo = trials - len(records)
    fit = int(ray.cluster_resources().get("CPU", os.cpu_count() or 1) // cpus) or 1
    limit = concurrency or max(1, min(todo, fit))
    tuner = tune.Tuner(
        trainable,
        tune_config=tune.TuneConfig(search_alg=ConcurrencyLimiter(searcher, max_concurrent=limit),
                                    num_samples=todo, metric=OBJECTIVE, mode="min"),
        run_config=tune.RunConfig(name="tune", storage_path=os.path.dirname(tune_dir), verbose=0,
                                  failure_config=tune.FailureConfig(max_failures=2),
                                  callbacks=[_callback(trials, records_path, len(records))]),
    )
    return tuner, limit


def _row(trial_id, params: dict, m: dict, base) -> dict:
    return {"trial_id": trial_id, "params": params, "overrides": overrides(params, base),
            **{k: m[k] for k in RESULT_KEYS if k in m}}


def _collect(grid, space: list[Param], base, records: list[dict] = ()) -> tuple[list[dict], list[dict]]:
    """The finished trials (the records of earlier runs, then this run's ``ResultGrid``; best
    first) and the failed ones."""
    rows = [_row(r["trial_id"], {p.name: r["params"].get(p.name) for p in space}, r["metrics"], base)
            for r in records]
    seen = {r["trial_id"] for r in rows}
    failed = []
    for res in grid:
        m = res.metrics or {}
        params = {p.name: (res.config or {}).get(p.name) for p in space}
        if res.error is not None or OBJECTIVE not in m:
            failed.append({"trial_id": m.get("trial_id") or os.path.basename(res.path or ""),
                           "params": params, "error": str(res.error).splitlines()[0][:300] if res.error else "no result"})
            continue
        if m.get("trial_id") not in seen:
            rows.append(_row(m.get("trial_id"), params, m, base))
    rows.sort(key=lambda r: r[OBJECTIVE])
    return rows, failed


def _stop_gracefully_on(flag: list) -> None:
    """SIGINT / SIGTERM -> Tune's SIGUSR1 (stop the trials, save the state, return from fit)."""
    def handler(signum, frame):
        flag.append(signum)
        if hasattr(signal, "SIGUSR1"):
            os.kill(os.getpid(), signal.SIGUSR1)

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, handler)
        except ValueError:  # not the main thread
            pass


# ------------------------------------------------------------------------------ CLI
def run_from_args(args, flags: dict) -> int:
    """``hopftrack sweep``: the flags to :func:`run_sweep`, its outcome in a few lines; 0 when a
    trial finished, else 1."""
    extra = load_config_text(args.config)
    if "seed" in extra:
        raise UsageError("--config: seed is set by the sweep (--seeds); drop it")
    base = TrainConfig.build(deep_merge({"method": "full"}, extra), flags)
    names = None
    if args.params is not None:
        names = [n.strip() for n in str(args.params).split(",")]
        if not names or any(not n for n in names):
            raise UsageError(f"--params {args.params!r}: give comma-separated names, e.g. ppo.desired_kl,rollout")
    fixed = leaf_paths(extra) + list(flags)
    fixed = [p for p in fixed if p not in ("method", "steps")]
    command = " ".join(["hopftrack", *sys.argv[1:]]) if sys.argv[1:2] == ["sweep"] else "hopftrack sweep"
    res = run_sweep(base, args.out, trials=args.trials, seeds=args.seeds, names=names, fixed_paths=fixed,
                    eval_seconds=args.eval_seconds, address=args.address, cpus_per_trial=args.cpus_per_trial,
                    concurrency=args.concurrency, search_seed=args.search_seed, command=command,
                    force=args.force)
    best = res["best"]
    if best:
        print(f"best: trial {best['trial_id']}, tracking error {best[OBJECTIVE]:.3f} m/s, yaw {best['yaw_deviation']:.3f} "
              f"rad ({res['trials_finished']} of {res['trials_asked']} trials finished)")
        if res["importance"]:
            print("importance (" + res["importance_evaluator"] + "): "
                  + ", ".join(f"{k} {v:.2f}" for k, v in res["importance"].items()))
    for f in res["failed"]:
        print(f"failed: trial {f['trial_id']}: {f['error']}")
    print(f"wrote {args.out}/sweep.json, sweep.md" + (", best_config.json" if best else ""))
    return 0 if best else 1
