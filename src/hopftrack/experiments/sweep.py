"""``hopftrack sweep``: a hyperparameter search over the choices the paper leaves open, on Ray
Tune with Optuna's TPE sampler (``ray.tune.search.optuna.OptunaSearch``).

One Tune trial = one point of :data:`SPACE` trained with ``--seeds`` seeds (0, 1, ...; the same
seeds for every trial, so trials differ by their settings, not their luck) in turn, each for
exactly ``--steps`` env steps, then evaluated with the paper's protocol
(:func:`hopftrack.evaluate.protocol.evaluate`). The objective is the protocol's tracking error
averaged over the seeds (minimised); the yaw deviation, the worst target, falls, per-seed values
and the fraction of iterations the adaptive learning rate spent at its floor are reported beside
it. The trial reports through ``tune.report``: results come back to the driver through Ray, and
the training folders are temporary folders on the worker (no shared filesystem). The code goes
to the workers as a ``runtime_env`` (``py_modules``: this ``hopftrack`` package), so
``--address auto`` (a running cluster) works with nodes that have the dependencies but not
this checkout. Tune's experiment state lives in ``<out>/tune`` on the driver: rerunning the
same command resumes it (``Tuner.restore``): finished trials are kept, unfinished ones rerun.

The search space (``name``: how it enters the configuration tree). A flag or ``--config`` value
for a path a parameter writes fixes that parameter: it is not searched. Trial 1 is always the
base configuration (the defaults with the fixed values), its rollout rounded to a choice.

| name | type | range | log | writes |
|---|---|---|---|---|
| ppo.desired_kl | float | 0.003 - 0.1 | yes | ppo.desired_kl |
| ppo.learning_rate | float | 0.0001 - 0.002 | yes | ppo.learning_rate (initial rate) |
| ppo.learning_rate_min | float | 1e-06 - 0.0001 | yes | ppo.learning_rate_min (adaptive schedule's floor) |
| ppo.learning_rate_max | float | 0.003 - 0.03 | yes | ppo.learning_rate_max (adaptive schedule's ceiling) |
| rollout | categorical | 32x50, 64x25, 64x50, 100x20, 128x25 |  | env.num_envs, ppo.num_steps_per_env (envs x steps per env) |
| ppo.num_learning_epochs | int | 2 - 8 | no | ppo.num_learning_epochs |
| ppo.num_mini_batches | categorical | 2, 4, 8 |  | ppo.num_mini_batches |
| policy.width | categorical | 64, 128, 256 |  | policy.hidden_dims (every layer's width) |
| policy.depth | int | 1 - 3 | no | policy.hidden_dims (number of layers) |
| policy.init_std | float | 0.2 - 1 | yes | policy.init_std |
| ppo.entropy_coef | float | 0 - 0.01 | no | ppo.entropy_coef |
| env.reward.c_gain | float | 1 - 8 | yes | env.reward.c_gain |
| env.reward.heading_gain | float | 0 - 3 | no | env.reward.heading_gain |
| env.action.residual_scale | float | 0.03 - 0.3 | yes | env.action.residual_scale |
| tg.amplitude_max | float | 0.3 - 0.45 | no | env.tg.amplitude_range ([box's low A_h', value] (rad)) |
| tg.period_min | float | 0.18 - 0.3 | no | env.tg.period_range ([value, box's high T'] (s)) |

Every rollout choice has 1600-3200 samples per iteration dividing 800,000, so each trial trains
exactly ``--steps`` env steps; choices that do not divide ``--steps`` are dropped (a line says
so), and a fixed rollout that does not divide it is refused. Mini-batch choices that do not
divide every rollout are dropped too. (Our default 64 x 32 = 2048 does not divide 800,000: a
training run rounds up to 391 iterations = 800,768 steps.)
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time

from hopftrack.errors import UsageError

OBJECTIVE = "tracking_error"


@dataclasses.dataclass(frozen=True)
class Param:
    """One dimension of the search space: a float or int range (``log``: sampled in log space)
    or categorical ``choices``; ``writes``: the configuration paths its value sets."""

    name: str
    kind: str  # "float", "int", "categorical"
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple = ()
    writes: tuple[str, ...] = ()
    note: str = ""

    @property
    def paths(self) -> tuple[str, ...]:
        return self.writes or (self.name,)

    def distribution(self):
        from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

        if self.kind == "float":
            return FloatDistribution(self.low, self.high, log=self.log)
        if self.kind == "int":
            return IntDistribution(int(self.low), int(self.high), log=self.log)
        return CategoricalDistribution(list(self.choices))

    def clip(self, value):
        """``value`` moved into the parameter's range (the base configuration as a point)."""
        if self.kind == "categorical":
            return value if value in self.choices else self.choices[0]
        v = min(max(value, self.low), self.high)
        return int(round(v)) if self.kind == "int" else float(v)

    def describe(self) -> str:
        if self.kind == "categorical":
            return ", ".join(str(c) for c in self.choices)
        return f"{self.low:g} - {self.high:g}"


ROLLOUTS = ("32x50", "64x25", "64x50", "100x20", "128x25")

SPACE: tuple[Param, ...] = (
    Param("ppo.desired_kl", "float", 0.003, 0.1, log=True),
    Param("ppo.learning_rate", "float", 1e-4, 2e-3, log=True, note="initial rate"),
    Param("ppo.learning_rate_min", "float", 1e-6, 1e-4, log=True, note="adaptive schedule's floor"),
    Param("ppo.learning_rate_max", "float", 3e-3, 3e-2, log=True, note="adaptive schedule's ceiling"),
    Param("rollout", "categorical", choices=ROLLOUTS, writes=("env.num_envs", "ppo.num_steps_per_env"),
          note="envs x steps per env"),
    Param("ppo.num_learning_epochs", "int", 2, 8),
    Param("ppo.num_mini_batches", "categorical", choices=(2, 4, 8)),
    Param("policy.width", "categorical", choices=(64, 128, 256), writes=("policy.hidden_dims",),
          note="every layer's width"),
    Param("policy.depth", "int", 1, 3, writes=("policy.hidden_dims",), note="number of layers"),
    Param("policy.init_std", "float", 0.2, 1.0, log=True),
    Param("ppo.entropy_coef", "float", 0.0, 0.01),
    Param("env.reward.c_gain", "float", 1.0, 8.0, log=True),
    Param("env.reward.heading_gain", "float", 0.0, 3.0),
    Param("env.action.residual_scale", "float", 0.03, 0.3, log=True),
    Param("tg.amplitude_max", "float", 0.30, 0.45, writes=("env.tg.amplitude_range",),
          note="[box's low A_h', value] (rad)"),
    Param("tg.period_min", "float", 0.18, 0.30, writes=("env.tg.period_range",),
          note="[value, box's high T'] (s)"),
)
BY_NAME = {p.name: p for p in SPACE}


def space_table() -> str:
    """The search space as a Markdown table (docs/sweep.md)."""
    rows = ["| name | type | range | log | writes |", "|---|---|---|---|---|"]
    for p in SPACE:
        log = "" if p.kind == "categorical" else ("yes" if p.log else "no")
        note = f" ({p.note})" if p.note else ""
        rows.append(f"| {p.name} | {p.kind} | {p.describe()} | {log} | {', '.join(p.paths)}{note} |")
    return "\n".join(rows) + "\n"


# ------------------------------------------------------------------------------ the points
def rollout_of(text: str) -> tuple[int, int]:
    envs, steps = text.split("x")
    return int(envs), int(steps)


def overrides(params: dict, base) -> dict:
    """{config path: value} that the sampled ``params`` set on top of ``base`` (a TrainConfig)."""
    out: dict = {}
    width = params.get("policy.width")
    depth = params.get("policy.depth")
    if width is not None or depth is not None:
        dims = base.policy.hidden_dims
        width = width if width is not None else dims[0]
        depth = depth if depth is not None else len(dims)
        out["policy.hidden_dims"] = [int(width)] * int(depth)
    for name, value in params.items():
        if name in ("policy.width", "policy.depth"):
            continue
        if name == "rollout":
            out["env.num_envs"], out["ppo.num_steps_per_env"] = rollout_of(value)
        elif name == "tg.amplitude_max":
            out["env.tg.amplitude_range"] = [base.env.tg.box.amplitude_range[0], float(value)]
        elif name == "tg.period_min":
            out["env.tg.period_range"] = [float(value), base.env.tg.box.period_range[1]]
        else:
            out[name] = value
    return out


def base_point(space: list[Param], base) -> dict:
    """The base configuration as a point of ``space`` (clipped into the ranges)."""
    values = {"rollout": f"{base.env.num_envs}x{base.ppo.num_steps_per_env}",
              "policy.width": base.policy.hidden_dims[0], "policy.depth": len(base.policy.hidden_dims),
              "tg.amplitude_max": base.env.tg.box.amplitude_range[1],
              "tg.period_min": base.env.tg.box.period_range[0]}
    point = {}
    for p in space:
        if p.name in values:
            v = values[p.name]
        else:
            v = base
            for k in p.name.split("."):
                v = getattr(v, k)
        if p.name == "rollout" and v not in p.choices:  # nearest choice with the same envs, else the first
            same = [c for c in p.choices if rollout_of(c)[0] == base.env.num_envs]
            v = same[0] if same else p.choices[0]
        point[p.name] = p.clip(v)
    return point


def trial_config(base, params: dict, seed: int):
    """The TrainConfig of one seed of a trial."""
    return base.replace(**overrides(params, base), seed=seed)


def nested(flat: dict) -> dict:
    """{dotted path: value} -> the nested JSON object ``--config`` takes."""
    from hopftrack.config import set_path

    tree: dict = {}
    for k, v in flat.items():
        set_path(tree, k, v)
    return tree


# ------------------------------------------------------------------------------ planning
def leaf_paths(tree: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in tree.items():
        if isinstance(v, dict):
            out += leaf_paths(v, f"{prefix}{k}.")
        else:
            out.append(prefix + k)
    return out


def plan_space(base, fixed_paths, names: list[str] | None, notes: list[str]) -> list[Param]:
    """The parameters to search: ``names`` (default all) less those whose paths are fixed;
    rollout and mini-batch choices that would not give exactly ``base.steps`` steps dropped."""
    if names is not None:
        unknown = [n for n in names if n not in BY_NAME]
        if unknown:
            raise UsageError(f"--params: unknown parameter {unknown[0]!r}; choose from {', '.join(BY_NAME)}")
    chosen = [p for p in SPACE if names is None or p.name in names]
    fixed = set(fixed_paths)
    space = []
    for p in chosen:
        hit = [q for q in p.paths if q in fixed or any(q.startswith(f + ".") for f in fixed)]
        if hit:
            if names is not None:
                raise UsageError(f"--params names {p.name}, but {hit[0]} is fixed by a flag or --config; "
                                 "drop one of them")
            notes.append(f"{p.name} not searched: {hit[0]} is fixed")
            continue
        space.append(p)
    steps = base.steps
    by = {p.name: p for p in space}
    if "rollout" in by:
        ok = tuple(c for c in ROLLOUTS if steps % (rollout_of(c)[0] * rollout_of(c)[1]) == 0)
        if not ok:
            raise UsageError(f"--steps {steps}: no rollout choice ({', '.join(ROLLOUTS)}) divides it; give a "
                             f"multiple of 16,000 or fix env.num_envs and ppo.num_steps_per_env")
        if ok != ROLLOUTS:
            notes.append(f"rollout choices {', '.join(c for c in ROLLOUTS if c not in ok)} dropped: "
                         f"they do not divide --steps {steps}")
        by["rollout"] = dataclasses.replace(by["rollout"], choices=ok)
        products = [rollout_of(c)[0] * rollout_of(c)[1] for c in ok]
    else:
        n = base.samples_per_iteration
        if steps % n:
            raise UsageError(f"--steps {steps} is not a multiple of env.num_envs x ppo.num_steps_per_env = {n}; "
                             "the sweep compares trials at exactly --steps env steps")
        products = [n]
    if "ppo.num_mini_batches" in by:
        p = by["ppo.num_mini_batches"]
        ok = tuple(c for c in p.choices if all(n % c == 0 for n in products))
        if not ok:
            raise UsageError(f"no ppo.num_mini_batches choice ({', '.join(map(str, p.choices))}) divides the "
                             f"rollout's {products[0]} samples; fix ppo.num_mini_batches")
        by["ppo.num_mini_batches"] = dataclasses.replace(p, choices=ok)
    elif any(n % base.ppo.num_mini_batches for n in products):
        raise UsageError(f"ppo.num_mini_batches={base.ppo.num_mini_batches} does not divide every rollout "
                         f"choice's samples ({', '.join(map(str, products))})")
    space = [by[p.name] for p in space]
    if not space:
        raise UsageError("nothing to search: every parameter is fixed; drop a flag or name --params")
    return space


def check_space_configs(base, space: list[Param]) -> None:
    """Every corner of the space must build a valid TrainConfig (one line if not)."""
    lo = {p.name: p.choices[0] if p.kind == "categorical" else p.clip(p.low) for p in space}
    hi = {p.name: p.choices[-1] if p.kind == "categorical" else p.clip(p.high) for p in space}
    for point in (base_point(space, base), lo, hi):
        trial_config(base, point, 0)


# ------------------------------------------------------------------------------ a trial (on a worker)

def run_seed(cfg, eval_seconds: float) -> dict:
    """Trains one seed in a temporary folder and evaluates it; the numbers only."""
    import tempfile

    from hopftrack.experiments.ablation import lr_floor_fraction, train_and_evaluate

    with tempfile.TemporaryDirectory(prefix="hopftrack-sweep-") as d:
        ev, train_s, history = train_and_evaluate(cfg, d, eval_seconds)
    return {"seed": cfg.seed, "tracking_error": ev["tracking_error"], "yaw_deviation": ev["yaw_deviation"],
            "falls": ev["falls"], "per_speed": [r["tracking_error"] for r in ev["speeds"]],
            "speeds": [r["target"] for r in ev["speeds"]],
            "env_steps": cfg.iterations * cfg.samples_per_iteration, "train_wall_s": train_s,
            "lr_at_floor": lr_floor_fraction(history, cfg.ppo.learning_rate_min) or 0.0,
            "final_learning_rate": history[-1]["learning_rate"] if history else None}


def summarise(seeds: list[dict]) -> dict:
    import numpy as np

    te = np.array([s["tracking_error"] for s in seeds])
    yd = np.array([s["yaw_deviation"] for s in seeds])
    per_speed = np.array([s["per_speed"] for s in seeds])
    return {OBJECTIVE: float(te.mean()), "tracking_error_std": float(te.std()),
            "tracking_error_worst_seed": float(te.max()), "yaw_deviation": float(yd.mean()),
            "worst_target_error": float(per_speed.mean(0).max()), "per_speed": per_speed.mean(0).tolist(),
            "speeds": seeds[0]["speeds"], "falls": int(sum(s["falls"] for s in seeds)),
            "lr_at_floor": float(np.mean([s["lr_at_floor"] for s in seeds])),
            "env_steps": seeds[0]["env_steps"], "train_wall_s": float(sum(s["train_wall_s"] for s in seeds)),
            "seeds": seeds}


def _code_path() -> str:
    """Where the worker imported hopftrack from (the runtime_env's copy, not a checkout)."""
    import hopftrack

    return os.path.dirname(os.path.abspath(hopftrack.__file__))


def sweep_trial(params: dict, base: dict, seeds: list[int], eval_seconds: float) -> None:
    """The Tune function trainable: every seed in turn, a ``tune.report`` after each (the
    summary of the seeds so far; the last one is the trial's result)."""
    from ray import tune

    from hopftrack.learn.config import TrainConfig

    cfg = TrainConfig.build(base)
    rows = []
    for s in seeds:
        rows.append(run_seed(trial_config(cfg, params, s), eval_seconds))
        tune.report(summarise(rows) | {"seeds_done": len(rows), "seeds_total": len(seeds), "code": _code_path()})


# ------------------------------------------------------------------------------ the driver
def _short(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def progress_line(n_done: int, total: int, trial_id: str, params: dict, m: dict) -> str:
    seeds = " ".join(f"{s['tracking_error']:.3f}" for s in m.get("seeds", []))
    ps = " ".join(f"{k}={_short(v)}" for k, v in params.items())
    return (f"trial {n_done}/{total} {trial_id}: tracking error {m[OBJECTIVE]:.3f} m/s (seeds {seeds}), "
            f"yaw {m['yaw_deviation']:.3f} rad, falls {m['falls']}, lr at floor {100 * m['lr_at_floor']:.0f} %, "
            f"{m['train_wall_s']:.0f} s | {ps}")


def _callback(total: int, already: int):
    """Tune callback (on the driver): a progress line per finished trial, to sys.stdout as it is
    then (Tune pickles its callbacks with the experiment: no stream is kept)."""
    from ray.tune import Callback

    class Progress(Callback):
        def __init__(self):
            self.done = already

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
            self.done += 1
            print(progress_line(self.done, total, trial.trial_id, trial.config, m), file=sys.stdout, flush=True)

        def on_trial_error(self, iteration, trials, trial, **info):
            print(f"trial {trial.trial_id} failed: {trial.error_file or 'see the Ray logs'}", file=sys.stdout,
                  flush=True)

    return Progress()


def importance(space: list[Param], rows: list[dict]) -> tuple[dict, str]:
    """Parameter importances from the finished trials (Optuna: fANOVA with scikit-learn, else
    PED-ANOVA), and the evaluator's name; {} with a reason when there are too few trials."""
    import optuna

    varied = [p for p in space if len({json.dumps(r["params"].get(p.name)) for r in rows}) > 1]
    if len(rows) < 2 or not varied:
        return {}, "too few finished trials (or no parameter varied)"
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize")
    dists = {p.name: p.distribution() for p in space}
    for r in rows:
        study.add_trial(optuna.trial.create_trial(params={k: r["params"][k] for k in dists},
                                                  distributions=dists, value=r[OBJECTIVE]))
    try:
        import sklearn  # noqa: F401

        evaluator, name = optuna.importance.FanovaImportanceEvaluator(seed=0), "fANOVA (optuna, seed 0)"
    except ImportError:
        evaluator, name = optuna.importance.PedAnovaImportanceEvaluator(), "PED-ANOVA (optuna)"
    import warnings

    try:
        with warnings.catch_warnings():  # PED-ANOVA warns when few trials make its quantiles coincide
            warnings.simplefilter("ignore")
            imp = optuna.importance.get_param_importances(study, evaluator=evaluator, params=[p.name for p in varied])
    except (ValueError, RuntimeError, ZeroDivisionError) as exc:
        return {}, f"{name} failed: {exc}"
    return {k: float(v) for k, v in imp.items()}, name


def report(rows: list[dict], space: list[Param], base, spec: dict, imp: dict, evaluator: str) -> str:
    rows = sorted(rows, key=lambda r: r[OBJECTIVE])
    names = [p.name for p in space]
    lines = [f"# Sweep: {len(rows)} finished trials x {len(spec['seeds'])} seeds x {base.steps:,} steps "
             f"(method {base.method})", "",
             f"Command: `{spec['command']}`", "",
             "Objective: the protocol's tracking error (m/s) averaged over the seeds "
             f"({spec['eval_seconds']:g} s per target); yaw deviation (rad) beside it.", ""]
    if rows:
        best = rows[0]
        lines += ["## Best settings", "",
                  f"Trial `{best['trial_id']}`: tracking error **{best[OBJECTIVE]:.3f}** m/s (seeds "
                  + ", ".join(f"{s['tracking_error']:.3f}" for s in best["seeds"])
                  + f"), worst target {best['worst_target_error']:.3f}, yaw deviation {best['yaw_deviation']:.3f} rad, "
                  f"falls {best['falls']}.", "",
                  "| parameter | best | base |", "|---|---|---|"]
        base_pt = base_point(space, base)
        lines += [f"| {n} | {_short(best['params'][n])} | {_short(base_pt[n])} |" for n in names]
        lines += ["", "As `hopftrack train --config` (`best_config.json`):", "",
                  "    " + json.dumps(nested(best["overrides"])), ""]
    lines += ["## Parameter importance", ""]
    if imp:
        lines += [f"{evaluator}, on the finished trials' objective:", "", "| parameter | importance |", "|---|---|"]
        lines += [f"| {k} | {v:.3f} |" for k, v in imp.items()]
    else:
        lines.append(f"Not estimated: {evaluator}.")
    lines += ["", "## Trials (best first)", "",
              "| trial | tracking error | std | worst seed | worst target | yaw dev. | falls | lr at floor | "
              + " | ".join(names) + " |",
              "|---" * (8 + len(names)) + "|"]
    for r in rows:
        lines.append(f"| {r['trial_id']} | {r[OBJECTIVE]:.3f} | {r['tracking_error_std']:.3f} | "
                     f"{r['tracking_error_worst_seed']:.3f} | {r['worst_target_error']:.3f} | {r['yaw_deviation']:.3f} | "
                     f"{r['falls']} | {100 * r['lr_at_floor']:.0f} % | "
                     + " | ".join(_short(r["params"][n]) for n in names) + " |")
    return "\n".join(lines) + "\n"


def _spec(base, space, seeds, trials, eval_seconds, search_seed) -> dict:
    return {"base": base.to_dict(), "seeds": list(seeds), "trials": trials, "eval_seconds": eval_seconds,
            "search_seed": search_seed,
            "space": [dataclasses.asdict(p) | {"choices": list(p.choices)} for p in space]}


def _same_spec(old: dict, new: dict) -> str | None:
    """The first setting in which a stored sweep differs from the one asked for (None: same)."""
    from hopftrack.experiments.ablation import config_hash
    from hopftrack.learn.config import TrainConfig

    for key in ("seeds", "trials", "eval_seconds", "search_seed", "space"):
        if json.loads(json.dumps(old.get(key))) != json.loads(json.dumps(new[key])):
            return key
    try:
        if config_hash(TrainConfig.build(old["base"])) != config_hash(TrainConfig.build(new["base"])):
            return "the base configuration"
    except (UsageError, KeyError, TypeError):
        return "the base configuration"
    return None


def run_sweep(base, out: str, *, trials: int = 8, seeds: int = 3, names: list[str] | None = None,
              fixed_paths=(), eval_seconds: float = 50.0, address: str | None = None, cpus_per_trial: int = 1,
              concurrency: int | None = None, search_seed: int = 0, command: str = "hopftrack sweep") -> dict:
    """Validates everything, then runs (or resumes) the sweep; writes ``sweep.json``, ``sweep.md``
    and ``best_config.json`` to ``out``. Returns the sweep.json content."""
    from hopftrack.evaluate.protocol import check_seconds
    from hopftrack.experiments.ablation import _interrupts_raise
    from hopftrack.files import atomic_write_json, atomic_write_text, check_out_dir, writable_dir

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
    notes: list[str] = []
    space = plan_space(base, fixed_paths, names, notes)
    check_space_configs(base, space)
    seed_list = list(range(seeds))
    spec = _spec(base, space, seed_list, trials, eval_seconds, search_seed)
    spec_path = os.path.join(out, "sweep_spec.json")
    tune_dir = os.path.join(os.path.abspath(out), "tune")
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

    # ---- validated: from here on things are created
    import ray
    from ray import tune
    from ray.tune.search import ConcurrencyLimiter
    from ray.tune.search.optuna import OptunaSearch

    import hopftrack
    from hopftrack.learn.config import TrainConfig

    for n in notes:
        print(f"sweep: {n}", file=sys.stdout)
    cpus = max(1, cpus_per_trial)
    # one trial's share of the machine: its physics threads; torch auto (1 collecting, cpus updating)
    threads = {"env.physics.nthread": cpus, "runner.torch_threads": 1 if cpus == 1 else None}
    worker_base = base.replace(**{k: v for k, v in threads.items() if k not in fixed_paths},
                               **{"runner.save_every": 10 ** 9})
    pkg = os.path.dirname(os.path.abspath(hopftrack.__file__))
    runtime_env = {"py_modules": [pkg], "excludes": ["__pycache__", "*.pyc"],
                   "env_vars": {"PYTHONWARNINGS": "ignore", "TUNE_DISABLE_AUTO_CALLBACK_LOGGERS": "1"}}
    # Tune's own files stay quiet and small; its experiment state is saved every 2 s (a killed
    # driver loses at most that); SIGINT / SIGTERM end the run the way Tune's SIGUSR1 does:
    # running trials stop, the state is saved, a rerun resumes
    os.environ.update({"TUNE_DISABLE_AUTO_CALLBACK_LOGGERS": "1", "RAY_AIR_NEW_OUTPUT": "0",
                       "TUNE_GLOBAL_CHECKPOINT_S": "2", "TUNE_DISABLE_SIGINT_HANDLER": "1"})
    ncpu = os.cpu_count() or 1
    t_start = time.time()
    interrupted: list[int] = []
    with _interrupts_raise():
        try:
            ray.init(address=address, num_cpus=None if address else ncpu, include_dashboard=False,
                     log_to_driver=False, ignore_reinit_error=True, logging_level="ERROR",
                     runtime_env=runtime_env)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise UsageError(f"--address {address!r}: cannot join a Ray cluster there "
                             f"({str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__})") from None
        try:
            writable_dir(out, "--out")  # the first thing created, once Ray is there
            atomic_write_json(spec_path, spec | {"command": command})
            _stop_gracefully_on(interrupted)
            trainable = tune.with_resources(
                tune.with_parameters(sweep_trial, base=worker_base.to_dict(), seeds=seed_list,
                                     eval_seconds=eval_seconds),
                {"cpu": cpus})
            restoring = tune.Tuner.can_restore(tune_dir)
            if restoring:
                tuner = tune.Tuner.restore(tune_dir, trainable=trainable, resume_unfinished=True,
                                           resume_errored=False, restart_errored=True)
                already = _finished_count(tuner)
                print(f"sweep: resuming {tune_dir}: {already} of {trials} trials already finished", file=sys.stdout)
            else:
                already = 0
                import optuna

                optuna.logging.set_verbosity(optuna.logging.WARNING)
                sampler = optuna.samplers.TPESampler(seed=search_seed, n_startup_trials=max(2, min(10, trials // 2)))
                searcher = OptunaSearch(space={p.name: p.distribution() for p in space}, metric=OBJECTIVE,
                                        mode="min", points_to_evaluate=[base_point(space, base)], sampler=sampler)
                fit = int(ray.cluster_resources().get("CPU", ncpu) // cpus) or 1
                limit = concurrency or max(1, min(trials, fit))
                tuner = tune.Tuner(
                    trainable,
                    tune_config=tune.TuneConfig(search_alg=ConcurrencyLimiter(searcher, max_concurrent=limit),
                                                num_samples=trials, metric=OBJECTIVE, mode="min"),
                    run_config=tune.RunConfig(name="tune", storage_path=os.path.dirname(tune_dir), verbose=0,
                                              failure_config=tune.FailureConfig(max_failures=2),
                                              callbacks=[_callback(trials, 0)]),
                )
                print(f"sweep: {trials} trials x {seeds} seeds x {base.steps:,} steps of {base.method}, "
                      f"{len(space)} parameters ({', '.join(p.name for p in space)}), {cpus} CPU(s) per trial, "
                      f"up to {limit} at once; Tune state in {tune_dir}", file=sys.stdout, flush=True)
            if restoring:  # Tuner.restore takes no callbacks: give the restored run config our progress lines
                run_config = getattr(getattr(tuner, "_local_tuner", None), "_run_config", None)
                if run_config is not None:
                    run_config.callbacks = [_callback(trials, already)]
            grid = tuner.fit()
        finally:
            ray.shutdown()
    rows, failed = [], []
    for res in grid:
        m = res.metrics or {}
        params = {p.name: (res.config or {}).get(p.name) for p in space}
        if res.error is not None or OBJECTIVE not in m:
            failed.append({"trial_id": m.get("trial_id") or os.path.basename(res.path or ""),
                           "params": params, "error": str(res.error).splitlines()[0][:300] if res.error else "no result"})
            continue
        keep = {k: m[k] for k in ("tracking_error", "tracking_error_std", "tracking_error_worst_seed", "yaw_deviation",
                                  "worst_target_error", "per_speed", "speeds", "falls", "lr_at_floor", "env_steps",
                                  "train_wall_s", "seeds", "code") if k in m}
        rows.append({"trial_id": m.get("trial_id"), "params": params,
                     "overrides": overrides(params, base), **keep})
    rows.sort(key=lambda r: r[OBJECTIVE])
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


def check_address(address: str | None) -> None:
    """``--address``: None (a local cluster), ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``; an
    explicit address must accept a TCP connection within 5 s (Ray itself retries for minutes)."""
    import socket

    if address is None or address == "auto":
        return
    target = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--address {address!r}: give auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=5).close()
    except OSError as exc:
        raise UsageError(f"--address {address!r}: nothing answers there ({exc.strerror or exc})") from None


def _stop_gracefully_on(flag: list) -> None:
    """SIGINT / SIGTERM -> Tune's SIGUSR1 (stop the trials, save the state, return from fit)."""
    import signal

    def handler(signum, frame):
        flag.append(signum)
        if hasattr(signal, "SIGUSR1"):
            os.kill(os.getpid(), signal.SIGUSR1)

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, handler)
        except ValueError:  # not the main thread
            pass


def _finished_count(tuner) -> int:
    try:
        grid = tuner.get_results()
    except Exception:  # noqa: BLE001 - a fresh or unreadable experiment: nothing finished
        return 0
    return sum(1 for r in grid if r.error is None and OBJECTIVE in (r.metrics or {}))


# ------------------------------------------------------------------------------ CLI
def add_arguments(p) -> None:
    p.add_argument("--trials", type=int, default=8, help="number of Tune trials (points of the space)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per trial (0, 1, ...); the objective is their mean")
    p.add_argument("--params", default=None,
                   help="comma-separated names of the space to search (default: all; see docs/sweep.md)")
    p.add_argument("--out", default="runs/sweep", help="folder for sweep.json, sweep.md, best_config.json, tune/")
    p.add_argument("--eval-seconds", type=float, default=50.0, help="seconds per target of the protocol (paper: 50)")
    p.add_argument("--address", default=None, help="join an existing Ray cluster (e.g. auto); default: a local one")
    p.add_argument("--cpus-per-trial", type=int, default=1, help="CPUs (and physics threads) of one trial")
    p.add_argument("--concurrency", type=int, default=None, help="most trials at once (default: as many as fit)")
    p.add_argument("--search-seed", type=int, default=0, help="seed of Optuna's sampler")
    p.add_argument("--config", default=None,
                   help="JSON object (inline or a file) of fixed config fields for every trial (not searched)")


def run_from_args(args, flags: dict) -> int:
    from hopftrack.config import deep_merge, load_config_text
    from hopftrack.learn.config import TrainConfig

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
                    concurrency=args.concurrency, search_seed=args.search_seed, command=command)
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
