"""``hopftrack eval --suite range``: the whole speed range, standing included, and step responses.

1. The protocol (``seconds`` per target, 50 s by default) on every target of ``RANGE_SPEEDS``
   (0.0, 0.1, ..., 1.5 m/s, clipped to the policy's range), with the goals of the speed-range
   work beside each row: tracking error <= 0.030 m/s, yaw deviation <= 0.007 rad, max |roll|
   and |pitch| <= 0.05 rad, no fall.
2. Step responses: one env per ordered pair of ``STEP_SPEEDS`` (0, 0.3, 0.6, 1.0, 1.5 m/s),
   holding the first target for ``hold`` s (5 s) and the second for ``hold`` s; the settling
   time is :func:`hopftrack.env.metrics.recovery_time` after the switch (0.3 s running mean
   within 0.05 m/s of the new target); goal <= 0.5 s.
"""

from __future__ import annotations

import itertools

import numpy as np

from hopftrack.env.config import CONTROL_HZ
from hopftrack.env.metrics import recovery_time
from hopftrack.evaluate.protocol import START_SECONDS, check_seconds, evaluate, run_policy
from hopftrack.files import atomic_savefig

RANGE_SPEEDS = tuple(round(0.1 * k, 1) for k in range(16))
STEP_SPEEDS = (0.0, 0.3, 0.6, 1.0, 1.5)
GOALS = {"tracking_error": 0.030, "yaw_deviation": 0.007, "max_roll": 0.05, "max_pitch": 0.05, "settle_s": 0.5}


def _in_range(speeds, policy) -> list[float]:
    lo, hi = policy.config.env.command.speed_range
    return [v for v in speeds if lo - 1e-9 <= v <= hi + 1e-9]


def step_runs(policy, speeds=STEP_SPEEDS, hold: float = 5.0, seed: int = 0, robot=None):
    """One env per ordered pair (a, b) of ``speeds`` in the policy's range: ``hold`` s at a, then
    ``hold`` s at b. Returns (pairs, the time series of ``run_policy``, the step index of the
    change); no pairs: ([], None, 0)."""
    pairs = [(a, b) for a, b in itertools.permutations(_in_range(speeds, policy), 2)]
    if not pairs:
        return [], None, 0
    first = np.array([a for a, _ in pairs])
    second = np.array([b for _, b in pairs])

    def schedule(t):
        return first if t < hold - 1e-9 else second

    s = run_policy(policy, first, 2 * hold, schedule=schedule, seed=seed, robot=robot)
    return pairs, s, int(round(hold * CONTROL_HZ))


def step_responses(policy, speeds=STEP_SPEEDS, hold: float = 5.0, seed: int = 0, robot=None) -> list[dict]:
    pairs, s, steps = step_runs(policy, speeds, hold, seed, robot)
    dt = 1.0 / CONTROL_HZ
    rows = []
    for i, (a, b) in enumerate(pairs):
        alive = s["alive"][:, i]
        t = recovery_time(s["v_robot"][:, i], b, steps, dt, alive=alive)
        rows.append({"from": a, "to": b, "settle_s": t, "fell": bool(not alive[-1])})
    return rows


def range_suite(policy, seconds: float = 50.0, seed: int = 0, robot=None, hold: float = 5.0) -> dict:
    seconds = check_seconds(seconds)
    protocol = evaluate(policy, _in_range(RANGE_SPEEDS, policy), seconds, robot=robot)
    for r in protocol["speeds"]:
        r["meets"] = {k: bool(r[k] <= g) for k, g in GOALS.items() if k in r} | {"no_fall": not r["fell"]}
    steps = step_responses(policy, hold=hold, seed=seed, robot=robot)
    settle = [r["settle_s"] for r in steps]
    return {"policy": policy.source, "seconds": seconds, "goals": GOALS, "protocol": protocol, "steps": steps,
            "settle_max_s": None if any(t is None for t in settle) or not settle else float(max(settle)),
            "unsettled": sum(t is None for t in settle)}


def range_table(result: dict) -> str:
    lines = ["| target (m/s) | tracking error | mean speed | yaw dev. (rad) | max roll | max pitch "
             f"| roll, pitch after {START_SECONDS:g} s | fell | A_h' (rad) | T' (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    g = result["goals"]

    def mark(v, goal):
        return f"{v:.3f}" + ("" if v <= goal else " x")

    for r in result["protocol"]["speeds"]:
        lines.append(f"| {r['target']:.1f} | {mark(r['tracking_error'], g['tracking_error'])} | {r['mean_speed']:.3f} | "
                     f"{mark(r['yaw_deviation'], g['yaw_deviation'])} | {mark(r['max_roll'], g['max_roll'])} | "
                     f"{mark(r['max_pitch'], g['max_pitch'])} | "
                     f"{r['max_roll_after_start']:.3f}, {r['max_pitch_after_start']:.3f} | {'yes' if r['fell'] else 'no'} | "
                     f"{r['amplitude']:.3f} | {r['period']:.3f} |")
    p = result["protocol"]
    lines.append(f"| **mean** | **{p['tracking_error']:.3f}** | | **{p['yaw_deviation']:.3f}** | | | | {p['falls']} falls | | |")
    lines.append("")
    lines.append("x: misses the goal (tracking error <= 0.030 m/s, yaw <= 0.007 rad, |roll|, |pitch| <= 0.05 rad, "
                 f"over the whole run). After {START_SECONDS:g} s: the maxima without the start from rest.")
    if result["steps"]:
        speeds = sorted({r["from"] for r in result["steps"]})
        lines += ["", "Settling time (s) after a step from the row's target to the column's (goal <= 0.5 s; - never):", "",
                  "| from \\ to | " + " | ".join(f"{v:g}" for v in speeds) + " |",
                  "|---|" + "---|" * len(speeds)]
        by = {(r["from"], r["to"]): r for r in result["steps"]}
        for a in speeds:
            cells = []
            for b in speeds:
                r = by.get((a, b))
                cells.append("" if r is None else ("-" if r["settle_s"] is None else f"{r['settle_s']:.2f}")
                             + (" F" if r and r["fell"] else ""))
            lines.append(f"| {a:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_range(result: dict, path: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    rows = result["protocol"]["speeds"]
    v = np.array([r["target"] for r in rows])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    ax1.plot(v, [r["mean_speed"] for r in rows], "o-", label="mean speed")
    ax1.plot(v, v, "k--", lw=1, label="target")
    ax1.set_xlabel("target speed (m/s)")
    ax1.set_ylabel("speed (m/s)")
    ax1.legend()
    ax1.set_title("Mean speed over the whole range")
    ax2.bar(v, [r["tracking_error"] for r in rows], width=0.07, label="tracking error")
    ax2.axhline(GOALS["tracking_error"], color="k", ls=":", lw=1, label="goal 0.030")
    ax2.set_xlabel("target speed (m/s)")
    ax2.set_ylabel("tracking error (m/s)")
    ax2.legend()
    ax2.set_title(f"Tracking error (mean {result['protocol']['tracking_error']:.3f} m/s)")
    fig.tight_layout()
    atomic_savefig(fig, path)
    plt.close(fig)
    return path
