"""The search space and the objective of ``hopftrack sweep`` (no Ray here; Optuna only inside
the functions that need it): :data:`SPACE`, ``--params`` planning and validation
(:func:`plan_space`), a trial's parameters applied to a configuration (:func:`trial_config`),
:func:`space_table` (docs/sweep.md embeds it), the objective from a trial's seeds
(:func:`summarise`), and the report: parameter importances and ``sweep.md``. The Ray Tune
driver is :mod:`hopftrack.experiments.sweep`.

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
import warnings

import numpy as np

from hopftrack.config import set_path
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

    def contains(self, value) -> bool:
        """Whether ``value`` (read back from JSON) is a point of this dimension."""
        import math

        if self.kind == "categorical":
            return json.dumps(value) in {json.dumps(c) for c in self.choices}
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return False
        if self.kind == "int" and value != int(value):
            return False
        return self.low <= value <= self.high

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



# ------------------------------------------------------------------------------ the objective
def summarise(seeds: list[dict]) -> dict:
    """A trial's result from its seeds' results (:func:`hopftrack.experiments.sweep.run_seed`): the
    objective (:data:`OBJECTIVE`, the mean tracking error) and the numbers reported beside it."""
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


# ------------------------------------------------------------------------------ the report
def short_value(v) -> str:
    """A parameter value in a table or a progress line."""
    return f"{v:.3g}" if isinstance(v, float) else str(v)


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
    try:
        with warnings.catch_warnings():  # PED-ANOVA warns when few trials make its quantiles coincide
            warnings.simplefilter("ignore")
            imp = optuna.importance.get_param_importances(study, evaluator=evaluator, params=[p.name for p in varied])
    except (ValueError, RuntimeError, ZeroDivisionError) as exc:
        return {}, f"{name} failed: {exc}"
    return {k: float(v) for k, v in imp.items()}, name


def report(rows: list[dict], space: list[Param], base, spec: dict, imp: dict, evaluator: str) -> str:
    """``sweep.md``: the best settings against the base, the importances, every finished trial."""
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
        lines += [f"| {n} | {short_value(best['params'][n])} | {short_value(base_pt[n])} |" for n in names]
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
                     + " | ".join(short_value(r["params"][n]) for n in names) + " |")
    return "\n".join(lines) + "\n"

