"""``eval --suite terrain``: the policy on uneven ground, blind (what it reads is what it read on
flat ground).

Every policy is scored on the same ground, :data:`SUITE_TERRAIN` (``hopftrack.env.terrain``'s
defaults: slopes to 15 degrees, rough ground to 4 cm, steps to 8 cm, stairs with 5-10 cm
risers), whatever it was trained on:

1. **grid**: each type of :data:`SUITE_TYPES` at the levels :data:`SUITE_LEVELS` x the protocol's
   speeds (and flat ground at the same speeds, for reference), one env each, ``seconds`` long,
   all in one batch. Each run is scored as the protocol scores a flat run
   (:func:`hopftrack.env.metrics.run_metrics`), on the speed along the heading on the ground
   (``Terrain.speed_along_ground``: the world velocity on the unit vector of the heading tangent to
   the ground's mean plane), over the steps before any fall. A level **passes** when no run of
   it falls and each run's mean speed is within :data:`PASS_SPEED_ERROR` of its target; the
   type's **highest level passed** is the highest such level.
2. **steps**: :data:`CROSSING_RUNS` runs on the top level of steps (8 cm, up and down) at
   0.5 m/s: the step edges the trunk crossed, and the falls.
3. **stairs**: :data:`STAIR_RUNS` runs on the top level of stairs (10 cm risers) at 0.4 m/s: a run
   succeeds when the trunk passes the end of its first staircase (up and down, or down and up)
   without a fall.

A fall is the trunk or a hip touching anything, the trunk below 0.15 m over the ground under it,
or roll or pitch beyond 0.8 rad (:data:`SUITE_FALL`); a thigh on a step edge is a collision,
reported per run as ``thigh_contact_share`` (the share of its steps with a thigh touching).
The issue's goals are checked in ``result["goals"]``.
"""

from __future__ import annotations

import numpy as np

from hopftrack.env.config import CONTROL_HZ
from hopftrack.env.metrics import run_metrics
from hopftrack.env.terrain import TERRAIN_TYPES, TerrainConfig, difficulty
from hopftrack.evaluate.protocol import PAPER_SPEEDS, evaluation_env, run_policy
from hopftrack.files import atomic_savefig

#: The suite's ground (the same for every policy) and what it tests.
SUITE_TERRAIN = {"types": {t: 1.0 for t in TERRAIN_TYPES}, "levels": TerrainConfig().levels, "curriculum": False,
                 "length": 40.0,
                 "width": 6.0}
#: The fall on uneven ground: trunk or hip contact, the trunk too low or tilted; a thigh on a step
#: edge is a collision (counted as ``thigh_contact_share``), not a fall (``FallCriteria.thigh_contact``).
SUITE_FALL = {"episode.fall.thigh_contact": False}
SUITE_TYPES = ("slope", "rough", "steps", "stairs")
SUITE_LEVELS = (1, 3, 5, 7, 9)
#: A level passes when no run falls and each run's mean speed is within this of its target (m/s).
PASS_SPEED_ERROR = 0.1
CROSSING_RUNS, CROSSING_SPEED = 8, 0.5
STAIR_RUNS, STAIR_SPEED = 10, 0.4
SPECIAL_SECONDS = 30.0
#: The issue's goals: (type, top speed, error bound) and the special tests' bounds.
GOALS = {"slope_error": 0.06, "rough_error": 0.06, "goal_top_speed": 1.0, "step_crossings": 20, "stair_success": 0.9}


def suite_terrain() -> TerrainConfig:
    return TerrainConfig.model_validate(SUITE_TERRAIN)


def suite_ground(fall: dict = SUITE_FALL) -> dict:
    """The env changes (for ``evaluation_env``) that put a policy on the suite's ground, its falls
    judged by ``fall`` (dotted ``episode.fall`` settings): the suite's, ``demo --terrain``'s and
    ``play --terrain``'s."""
    return {"terrain": SUITE_TERRAIN} | fall


def value_at(cfg: TerrainConfig, kind: str, level: int) -> tuple[float, str]:
    """The size of a type's feature at a level: (value, unit) (slope in degrees, heights in cm)."""
    d = float(difficulty(level, cfg.levels))
    lo, hi = cfg.stair_riser
    return {"flat": (0.0, ""), "slope": (d * cfg.slope_max, "deg"), "rough": (100 * d * cfg.roughness_max, "cm"),
            "steps": (100 * d * cfg.step_max, "cm"), "stairs": (100 * (lo + d * (hi - lo)), "cm")}[kind]


def run_on_terrain(policy, kinds, levels, speeds, seconds: float, seed: int = 0, robot=None,
                   fall: dict = SUITE_FALL) -> dict:
    """One batch: env i walks at ``speeds[i]`` on ground of type ``kinds[i]`` at ``levels[i]``,
    falls judged by ``fall`` (dotted ``episode.fall`` settings; the suite's by default).
    Returns the protocol's series plus ``v_ground`` (steps, N), ``x`` (steps, N) the trunk's
    position along the lane, and ``heights`` (N, ncol) each lane's centre line."""
    cfg = evaluation_env(policy, **suite_ground(fall))
    steps = int(round(seconds * CONTROL_HZ))
    n = len(speeds)
    extra = {"v_ground": np.zeros((steps, n)), "x": np.zeros((steps, n)), "thigh": np.zeros((steps, n), bool)}
    lanes = {}

    def setup(env):
        env.terrain.hold(list(kinds), list(levels))

    def on_step(k, env):
        st, t = env.state, env.terrain
        if k == 0:
            lanes["heights"] = t.heights[:, t.grid.nrow // 2].copy()
            lanes["x"] = t.grid.x.copy()
        qvel = env.physics.qvel[:, st.free_v:st.free_v + 3]
        extra["v_ground"][k] = t.speed_along_ground(st.base_pos[:, :2], st.rpy[:, 2], qvel)
        extra["x"][k] = st.base_pos[:, 0]
        extra["thigh"][k] = st.thigh_contact.any(axis=1)

    s = run_policy(policy, np.asarray(speeds, float), seconds, env_cfg=cfg, seed=seed, on_step=on_step,
                   robot=robot, setup=setup)
    return s | extra | {"heights": lanes["heights"], "lane_x": lanes["x"]}


def _alive_slice(alive):
    return alive if alive.any() else np.ones_like(alive)


def grid(policy, seconds: float, speeds=PAPER_SPEEDS, seed: int = 0, robot=None) -> list[dict]:
    """Part 1: every type x level x speed (and flat x speed) in one batch."""
    cfg = suite_terrain()
    cells = [("flat", 0, v) for v in speeds] + [(t, lv, v) for t in SUITE_TYPES for lv in SUITE_LEVELS for v in speeds]
    kinds, levels, targets = zip(*cells)
    s = run_on_terrain(policy, kinds, levels, targets, seconds, seed, robot)
    rows = []
    for i, (kind, level, v) in enumerate(cells):
        a = _alive_slice(s["alive"][:, i])
        m = run_metrics(s["v_ground"][a, i], v, s["yaw"][a, i], s["roll"][a, i], s["pitch"][a, i])
        value, unit = value_at(cfg, kind, level)
        rows.append({"type": kind, "level": int(level), "value": round(value, 2), "unit": unit, "target": float(v),
                     "tracking_error": m["tracking_error"], "mean_speed_error": m["mean_speed_error"],
                     "mean_speed": m["mean_speed"], "max_pitch": m["max_pitch"], "max_roll": m["max_roll"],
                     "fell": bool(not s["alive"][-1, i]) or bool(s["policy_failed"][i]),
                     "walked": float(s["x"][a, i][-1] - s["x"][0, i]),
                     "thigh_contact_share": float(s["thigh"][a, i].mean())})
    return rows


def _summaries(rows: list[dict]) -> dict:
    """Per type and level: mean tracking error over the speeds, falls, passed; per type: the
    highest level passed."""
    out = {}
    for kind in ("flat",) + SUITE_TYPES:
        levels = {}
        for level in sorted({r["level"] for r in rows if r["type"] == kind}):
            rs = [r for r in rows if r["type"] == kind and r["level"] == level]
            levels[level] = {"value": rs[0]["value"], "unit": rs[0]["unit"],
                             "tracking_error": float(np.mean([r["tracking_error"] for r in rs])),
                             "falls": int(sum(r["fell"] for r in rs)),
                             "passed": all(not r["fell"] and r["mean_speed_error"] <= PASS_SPEED_ERROR for r in rs)}
        passed = [lv for lv, x in levels.items() if x["passed"]]
        out[kind] = {"levels": levels, "highest_passed": max(passed) if passed else None}
    return out


def _edges(heights, lane_x, min_step: float):
    """x of the lane's step edges (height changes of at least ``min_step`` between neighbours)."""
    jump = np.abs(np.diff(heights)) >= min_step
    return lane_x[1:][jump]


def _first_staircase_end(heights, lane_x) -> float:
    """x where the lane first comes back to height 0 after leaving it (the end of its first
    staircase up and down)."""
    off = np.flatnonzero(np.abs(heights) > 1e-6)
    if off.size == 0:
        return float(lane_x[0])
    back = np.flatnonzero((np.abs(heights) <= 1e-6) & (np.arange(heights.size) > off[0]))
    return float(lane_x[back[0]]) if back.size else float("inf")


def special(policy, seed: int = 0, robot=None, fall: dict = SUITE_FALL) -> dict:
    """Parts 2 and 3 in one batch: steps crossings at CROSSING_SPEED, stairs at STAIR_SPEED
    (falls judged by ``fall``, as :func:`run_on_terrain`)."""
    cfg = suite_terrain()
    top = cfg.levels - 1
    kinds = ["steps"] * CROSSING_RUNS + ["stairs"] * STAIR_RUNS
    speeds = [CROSSING_SPEED] * CROSSING_RUNS + [STAIR_SPEED] * STAIR_RUNS
    s = run_on_terrain(policy, kinds, [top] * len(kinds), speeds, SPECIAL_SECONDS, seed + 1, robot, fall)
    step_h = value_at(cfg, "steps", top)[0] / 100
    crossings, step_falls, success = 0, 0, []
    thigh = np.array([s["thigh"][_alive_slice(s["alive"][:, i]), i].mean() for i in range(len(kinds))])
    for i, kind in enumerate(kinds):
        alive = s["alive"][:, i]
        a = _alive_slice(alive)
        x0, x1 = s["x"][0, i], s["x"][a, i][-1]
        fell = bool(not alive[-1]) or bool(s["policy_failed"][i])
        if kind == "steps":
            edges = _edges(s["heights"][i], s["lane_x"], 0.5 * step_h)
            crossings += int(np.sum((edges > x0) & (edges < x1)))
            step_falls += int(fell)
        else:
            success.append(bool(not fell and x1 >= _first_staircase_end(s["heights"][i], s["lane_x"])))
    return {"steps": {"height_cm": round(100 * step_h, 2), "speed": CROSSING_SPEED, "runs": CROSSING_RUNS,
                      "seconds": SPECIAL_SECONDS, "crossings": crossings, "falls": step_falls,
                      "thigh_contact_share": float(thigh[:CROSSING_RUNS].mean())},
            "stairs": {"riser_cm": round(value_at(cfg, "stairs", top)[0], 2), "speed": STAIR_SPEED, "runs": STAIR_RUNS,
                       "seconds": SPECIAL_SECONDS, "success": float(np.mean(success)),
                       "successes": int(sum(success)), "thigh_contact_share": float(thigh[CROSSING_RUNS:].mean())}}


def terrain_suite(policy, seconds: float = 20.0, seed: int = 0, robot=None, progress=None) -> dict:
    """The whole suite (module docstring); ``progress(part, text)`` after each part."""
    rows = grid(policy, seconds, seed=seed, robot=robot)
    summary = _summaries(rows)
    if progress:
        progress("grid", ", ".join(f"{k} {v['highest_passed']}" for k, v in summary.items()))
    sp = special(policy, seed, robot)
    if progress:
        progress("steps", f"{sp['steps']['crossings']} crossings, {sp['steps']['falls']} falls; stairs success "
                          f"{sp['stairs']['success']:.0%}")
    top = suite_terrain().levels - 1

    def at_top(kind):
        return [r for r in rows if r["type"] == kind and r["level"] == top and r["target"] <= GOALS["goal_top_speed"]]

    goals = {}
    for kind in ("slope", "rough"):
        rs = at_top(kind)
        err = float(np.mean([r["tracking_error"] for r in rs]))
        falls = int(sum(r["fell"] for r in rs))
        goals[kind] = {"tracking_error": err, "falls": falls,
                       "met": bool(err <= GOALS[f"{kind}_error"] and falls == 0)}
    goals["steps"] = {"crossings": sp["steps"]["crossings"], "falls": sp["steps"]["falls"],
                      "met": bool(sp["steps"]["crossings"] >= GOALS["step_crossings"] and sp["steps"]["falls"] == 0)}
    goals["stairs"] = {"success": sp["stairs"]["success"], "met": bool(sp["stairs"]["success"] >= GOALS["stair_success"])}
    return {"policy": policy.source, "method": policy.config.method, "seconds": seconds, "seed": seed,
            "terrain": SUITE_TERRAIN, "rows": rows, "summary": summary, **sp, "goals": goals,
            "tracking_error": float(np.mean([r["tracking_error"] for r in rows if r["type"] != "flat"])),
            "falls": int(sum(r["fell"] for r in rows))}


def terrain_table(result: dict) -> str:
    """Markdown: per type and level the value, mean tracking error over the speeds, falls; then
    the special tests and the goals."""
    lines = ["| terrain | level | size | tracking error (m/s) | falls | passed |", "|---|---|---|---|---|---|"]
    for kind, x in result["summary"].items():
        for level, v in x["levels"].items():
            size = f"{v['value']:g} {v['unit']}".strip() if kind != "flat" else "-"
            lines.append(f"| {kind} | {level} | {size} | {v['tracking_error']:.3f} | {v['falls']} | "
                         f"{'yes' if v['passed'] else 'no'} |")
    lines.append("")
    lines.append("highest level passed: " + ", ".join(f"{k} {v['highest_passed']}" for k, v in result["summary"].items()))
    st, sr = result["steps"], result["stairs"]
    lines.append(f"steps {st['height_cm']:g} cm at {st['speed']:g} m/s: {st['crossings']} crossings in {st['runs']} "
                 f"runs of {st['seconds']:g} s, {st['falls']} falls")
    lines.append(f"stairs {sr['riser_cm']:g} cm risers at {sr['speed']:g} m/s: {sr['successes']}/{sr['runs']} "
                 f"crossed up and down ({sr['success']:.0%})")
    g = result["goals"]
    lines.append("goals: " + "; ".join(
        f"{k} {'met' if v['met'] else 'missed'}" + (f" ({v['tracking_error']:.3f} m/s, {v['falls']} falls)"
                                                    if "tracking_error" in v else "") for k, v in g.items()))
    return "\n".join(lines) + "\n"


def plot_terrain(results, path: str) -> str:
    """Tracking error vs level per type (a cross marks a level with a fall); ``results`` is one
    suite result or a dict label -> result (drawn solid, dashed, dotted, ...)."""
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if "summary" in results:
        results = {os.path.basename(str(results["policy"]).rstrip("/")): results}
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    colors = dict(zip(SUITE_TYPES, ("tab:blue", "tab:orange", "tab:green", "tab:red")))
    for (label, result), style in zip(results.items(), ("-", "--", ":", "-.")):
        for kind in SUITE_TYPES:
            lv = result["summary"][kind]["levels"]
            xs = sorted(lv, key=int)
            ys = [lv[x]["tracking_error"] for x in xs]
            ax.plot([int(x) for x in xs], ys, "o" + style, color=colors[kind], ms=4,
                    label=f"{kind} ({label})" if len(results) > 1 else kind)
            fell = [i for i, x in enumerate(xs) if lv[x]["falls"]]
            ax.plot([int(xs[i]) for i in fell], [ys[i] for i in fell], "x", ms=10, mew=2, color=colors[kind])
        flat = next(iter(result["summary"]["flat"]["levels"].values()))["tracking_error"]
        ax.axhline(flat, color="k", ls=style, lw=0.8, label=f"flat ({label})" if len(results) > 1 else "flat")
    ax.set_xlabel("terrain level (difficulty (level + 1) / 10)")
    ax.set_ylabel("tracking error (m/s)")
    ax.set_title("terrain suite: " + ", ".join(results) + " (x: a fall)", fontsize=9)
    ax.legend(fontsize=7, ncol=2 if len(results) > 1 else 1)
    ax.grid(alpha=0.3)
    try:
        atomic_savefig(fig, path)
    finally:
        plt.close(fig)
    return path
