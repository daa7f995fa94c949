"""``hopftrack eval --suite robust``: the protocol under changed dynamics, latency, noise and pushes.

Each condition is a set of ``env.randomization`` overrides with degenerate ranges (a fixed
value), applied to the env the policy was trained in; every condition runs the protocol's six
target speeds for ``seconds`` (20 s by default) from standing, deterministic policy. Per
condition: the tracking error (mean over speeds; the metrics stop at a fall), falls, and for the
push conditions the recovery time after each push (``hopftrack.env.metrics.recovery_time``:
until the 0.3 s running mean of v_x is back within 0.05 m/s of the target). Pushes come every
5 s (at 5, 10, 15 s), each in a random sign along the named axis (seeded).
"""

from __future__ import annotations

import json

import numpy as np

from hopftrack.env.config import CONTROL_HZ
from hopftrack.env.metrics import recovery_time, run_metrics
from hopftrack.evaluate.protocol import PAPER_SPEEDS, check_seconds, evaluation_env, run_policy
from hopftrack.evaluate.workers import run_tasks
from hopftrack.files import atomic_savefig


def fixed_condition(name, value):
    """``env.randomization.<name>`` set to ``value`` (a degenerate range holds one value)."""
    return {f"randomization.{name}": value}


def push_condition(speed, direction, interval: float = 5.0):
    """Pushes of ``speed`` m/s along ``direction`` every ``interval`` s (the first at ``interval``)."""
    return {"randomization.push_velocity": [speed, speed], "randomization.push_interval": [interval, interval],
            "randomization.push_direction": direction}


#: (name, env overrides). Nominal friction is the MJCF's 0.8.
CONDITIONS: tuple[tuple[str, dict], ...] = (
    ("nominal", {}),
    ("friction 0.4", fixed_condition("friction", [0.4, 0.4])),
    ("friction 1.2", fixed_condition("friction", [1.2, 1.2])),
    ("payload +3 kg", fixed_condition("payload", [3.0, 3.0])),
    ("kp, kd x 0.85", fixed_condition("kp_scale", [0.85, 0.85]) | fixed_condition("kd_scale", [0.85, 0.85])),
    ("kp, kd x 1.15", fixed_condition("kp_scale", [1.15, 1.15]) | fixed_condition("kd_scale", [1.15, 1.15])),
    ("latency 10 ms", fixed_condition("latency_steps", [1, 1])),
    ("latency 20 ms", fixed_condition("latency_steps", [2, 2])),
    ("observation noise x 1", fixed_condition("obs_noise", 1.0)),
    ("push 0.5 m/s sideways", push_condition(0.5, "lateral")),
    ("push 1.0 m/s sideways", push_condition(1.0, "lateral")),
    ("push 0.5 m/s fore-aft", push_condition(0.5, "longitudinal")),
    ("push 1.0 m/s fore-aft", push_condition(1.0, "longitudinal")),
)


#: The randomisation fields a shared batch holds per env (``Randomizer.hold``): a condition that
#: fixes them to one value (a degenerate range) needs no draw from the env's generator.
HELD = {"friction": "friction", "payload": "payload", "kp_scale": "kp", "kd_scale": "kd",
        "motor_strength": "strength", "latency_steps": "latency"}
#: Fewest envs per condition for a shared batch: torch's kernels for 1-3 rows round differently
#: from those for 4 or more (measured: a row's actions agree across every batch of 4-80 rows, not
#: between 3 rows and 4), so a condition of fewer speeds runs alone.
MIN_SHARED_SPEEDS = 4
_NOMINAL = {"payload": 0.0, "kp": 1.0, "kd": 1.0, "strength": 1.0, "latency": 0}


def _held_values(cfg) -> dict | None:
    """A condition's fixed values of the HELD fields ({field: value}, None for the file's), or
    None where its run draws from the env's generator (a range, noise, pushes, a centre-of-mass
    shift, a sensor model): such a condition runs in a batch of its own, so that its stream of
    draws, and its numbers, are those of a run alone."""
    r = cfg.randomization
    if cfg.sensors.estimator or r.com_offset > 0 or r.obs_noise > 0 or r.push_velocity[1] > 0:
        return None
    out = {}
    for name in HELD:
        v = getattr(r, name)
        if v is not None and v[0] != v[1]:
            return None
        out[name] = None if v is None else v[0]
    return out


def plan_batches(policy, conditions, n_speeds: int = len(PAPER_SPEEDS)) -> list[list[int]]:
    """The conditions (indices) that share an env batch: those that draw nothing (see
    :func:`_held_values`) and agree on everything but the HELD values, and on whether their env
    has per-env models (those also give the floor's friction priority in every contact); every
    other condition alone, and every condition alone below MIN_SHARED_SPEEDS speeds. Each
    condition's numbers are then those of its run alone."""
    groups: dict[str, list[int]] = {}
    batches: list[list[int]] = []
    for i, (_, overrides) in enumerate(conditions):
        cfg = evaluation_env(policy, **overrides)
        if n_speeds < MIN_SHARED_SPEEDS or _held_values(cfg) is None:
            batches.append([i])
            continue
        key = json.dumps([cfg.randomization.dynamics, cfg.replace(randomization={}).to_dict()],
                         sort_keys=True)
        if key not in groups:
            groups[key] = []
            batches.append(groups[key])
        groups[key].append(i)
    return batches


def run_batch(policy, conditions, speeds, seconds: float, seed: int = 0, robot=None) -> list[dict]:
    """Runs ``conditions`` ((name, overrides) that :func:`plan_batches` put together) in one env
    batch, ``len(speeds)`` envs each; returns each condition's result (:func:`run_condition`)."""
    speeds = list(speeds)
    cfgs = [evaluation_env(policy, **o) for _, o in conditions]
    if len(conditions) == 1:
        cfg, setup = cfgs[0], None
    else:
        held = [_held_values(c) for c in cfgs]
        used = [f for f in HELD if any(h[f] is not None and (f != "latency_steps" or h[f] > 0) for h in held)]
        cfg = cfgs[0].replace(randomization={f: [min(h[f] for h in held if h[f] is not None),
                                                 max(h[f] for h in held if h[f] is not None)] for f in used})

        def setup(env):
            nominal = _NOMINAL | {"friction": env.randomizer.nominal["friction"]}
            env.randomizer.hold(**{HELD[f]: np.repeat([nominal[HELD[f]] if h[f] is None else h[f] for h in held],
                                                      len(speeds)) for f in used})

        if not used:  # all nominal: nothing to hold
            setup = None
    s = run_policy(policy, np.tile(np.asarray(speeds, float), len(conditions)), seconds, env_cfg=cfg, seed=seed,
                   robot=robot, setup=setup)
    return [_condition_result(s, j * len(speeds), speeds, c.randomization.active) for j, c in enumerate(cfgs)]


def run_condition(policy, overrides: dict, speeds, seconds: float, seed: int = 0, robot=None) -> dict:
    """One condition alone: the protocol's ``speeds`` for ``seconds`` under ``overrides``."""
    return run_batch(policy, [("", overrides)], speeds, seconds, seed, robot)[0]


def _condition_result(s: dict, first: int, speeds, randomized: bool) -> dict:
    """One condition's result from the columns ``first`` .. ``first + len(speeds)`` of a batch's
    time series; ``randomized``: whether its env alone would have a randomiser (push rows)."""
    rows = []
    dt = 1.0 / CONTROL_HZ
    for i, v in enumerate(speeds, start=first):
        alive = s["alive"][:, i]
        a = alive if alive.any() else np.ones_like(alive)
        row = {"target": float(v),
               **run_metrics(s["v_robot"][a, i], v, s["yaw"][a, i], s["roll"][a, i], s["pitch"][a, i]),
               "fell": bool(not alive[-1])}
        if randomized:
            steps = np.flatnonzero(np.diff(s["pushes"][:, i], prepend=0) > 0)
            rec = [recovery_time(s["v_robot"][:, i], v, k, dt, alive=alive) for k in steps]
            row["push_steps"] = steps.tolist()
            row["recovery_s"] = [None if r is None else float(r) for r in rec]
        rows.append(row)
    out = {"tracking_error": float(np.mean([r["tracking_error"] for r in rows])),
           "falls": int(sum(r["fell"] for r in rows)), "speeds": rows}
    rec = [x for r in rows for x in r.get("recovery_s", [])]
    if rec:
        ok = [x for x in rec if x is not None]
        out["recovery_max_s"] = None if len(ok) < len(rec) else float(max(ok))
        out["recovery_mean_s"] = float(np.mean(ok)) if ok else None
        out["unrecovered"] = len(rec) - len(ok)
    return out


def robustness_suite(policy, speeds=PAPER_SPEEDS, seconds: float = 20.0, seed: int = 0, robot=None,
                     conditions=CONDITIONS, progress=None, workers: int | None = None) -> dict:
    """Every condition's protocol (see the module). The conditions that draw nothing share env
    batches (:func:`plan_batches`); the batches run on ``workers`` processes
    (:func:`hopftrack.evaluate.workers.run_tasks`; None: one per CPU, 1: this process). The
    numbers depend on neither."""
    seconds = check_seconds(seconds)
    speeds = [float(v) for v in speeds]
    batches = plan_batches(policy, conditions, len(speeds))
    tasks = [(run_batch, (policy, [conditions[i] for i in b], speeds, seconds, seed, robot), {}) for b in batches]
    done: dict[int, dict] = {}
    results = []
    for k, batch_results in run_tasks(tasks, workers):
        for i, r in zip(batches[k], batch_results):
            name, overrides = conditions[i]
            done[i] = {"condition": name, "overrides": overrides, **r}
        while len(results) in done:  # in the conditions' order, each as soon as those before it are done
            results.append(done[len(results)])
            if progress:
                progress(results[-1])
    errs = [r["tracking_error"] for r in results]
    return {"policy": policy.source, "method": policy.config.method, "seconds": seconds,
            "speeds": [float(v) for v in speeds], "conditions": results,
            "tracking_error_mean": float(np.mean(errs)), "tracking_error_max": float(np.max(errs)),
            "falls": int(sum(r["falls"] for r in results)),
            "recovery_max_s": max((r.get("recovery_max_s") or 0.0 for r in results), default=0.0)
            if all(r.get("unrecovered", 0) == 0 for r in results) else None}


def _fmt(x, f="{:.3f}"):
    return "-" if x is None else f.format(x)


def suite_table(result: dict) -> str:
    head = " | ".join(f"{v:g}" for v in result["speeds"])
    lines = [f"| condition | tracking error (m/s) | {head} | falls | recovery max (s) |",
             "|---|---|" + "---|" * len(result["speeds"]) + "---|---|"]
    for c in result["conditions"]:
        per = " | ".join(f"{r['tracking_error']:.3f}{' F' if r['fell'] else ''}" for r in c["speeds"])
        rec = "" if "recovery_mean_s" not in c else (_fmt(c.get("recovery_max_s"), "{:.2f}")
                                                       + (f" ({c['unrecovered']} not)" if c["unrecovered"] else ""))
        lines.append(f"| {c['condition']} | {c['tracking_error']:.3f} | {per} | {c['falls']} | {rec} |")
    lines.append(f"| **mean** | **{result['tracking_error_mean']:.3f}** (max {result['tracking_error_max']:.3f}) | "
                 + " | " * (len(result["speeds"]) - 1) + f" | {result['falls']} | |")
    return "\n".join(lines) + "\n"


def plot_suite(results: dict[str, dict], path: str) -> str:
    """Bars of the tracking error per condition, one colour per policy (``results``: label -> suite)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    names = [c["condition"] for c in next(iter(results.values()))["conditions"]]
    fig, ax = plt.subplots(figsize=(11, 4.2))
    w = 0.8 / len(results)
    for j, (label, res) in enumerate(results.items()):
        errs = [c["tracking_error"] for c in res["conditions"]]
        x = np.arange(len(names)) + (j - (len(results) - 1) / 2) * w
        ax.bar(x, errs, w, label=f"{label} (mean {res['tracking_error_mean']:.3f})")
        for xi, c in zip(x, res["conditions"]):
            if c["falls"]:
                ax.text(xi, c["tracking_error"], f"{c['falls']}F", ha="center", va="bottom", fontsize=7, color="red")
    ax.axhline(0.05, color="k", ls=":", lw=1, label="0.05 m/s")
    ax.set_xticks(np.arange(len(names)), names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("tracking error (m/s)")
    ax.set_title(f"Robustness suite: {len(names)} conditions x 6 speeds (F: falls)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_savefig(fig, path)
    plt.close(fig)
    return path
