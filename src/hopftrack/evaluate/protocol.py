"""The evaluation protocol (SPEC section 7).

For each target speed: start standing (no joint noise), run ``seconds`` x 100 control steps with
the deterministic policy, all targets in one batch. Per target:

* ``tracking_error``: mean over the steps of |v_x - v_T| (v_x: trunk-frame forward speed);
* ``mean_speed_error``: |mean v_x - v_T|;
* ``yaw_deviation``: mean |yaw(t) - yaw(0)| (rad); ``max_roll``, ``max_pitch``, ``max_yaw_deviation``;
* ``fell`` (metrics stop at a fall), and the TG parameters the policy chose: ``amplitude``
  (A_h', rad), ``period`` (T', s), ``v_ref`` (m/s), averaged over the run.
Top level: the averages of ``tracking_error`` and ``yaw_deviation`` over the targets.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hopftrack.env.config import EnvConfig
from hopftrack.env.locomotion import LocomotionEnv
from hopftrack.errors import UsageError

PAPER_SPEEDS = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)


def check_speeds(speeds, speed_range=(0.2, 1.2)) -> np.ndarray:
    speeds = np.asarray(speeds, dtype=float).ravel()
    lo, hi = speed_range
    if speeds.size == 0:
        raise UsageError("no target speeds given")
    bad = speeds[~np.isfinite(speeds) | (speeds < lo - 1e-9) | (speeds > hi + 1e-9)]
    if bad.size:
        raise UsageError(f"target speed {bad[0]:g} m/s is outside the supported range {lo:g}-{hi:g} m/s")
    return speeds


def parse_speeds(text, flag: str = "--speeds") -> np.ndarray:
    """Comma-separated target speeds (or a sequence) -> checked array; UsageError naming ``flag``."""
    if isinstance(text, str):
        try:
            text = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise UsageError(f"{flag} {text!r}: give comma-separated speeds in m/s, e.g. 0.2,0.6,1.2") from None
    try:
        return check_speeds(text)
    except UsageError as exc:
        raise UsageError(f"{flag}: {exc}") from None


def run_policy(policy, targets: np.ndarray, seconds: float, env_cfg: EnvConfig | None = None,
               schedule=None, seed: int = 0, on_step=None):
    """Runs the policy on one env per row of ``targets``; ``schedule(t_seconds) -> speeds`` (optional)
    changes the command during the run; ``on_step(k, env)`` (optional) is called after each step
    (e.g. to record ``env.physics.qpos`` for a video). Returns the time series (dict of (steps, N) arrays)."""
    n = len(targets)
    steps = int(round(seconds * 100))
    tc = policy.config
    base = env_cfg or EnvConfig(
        reward_mode="shaping" if tc.shaping else "original", scaling=tc.scaling,
        residual_scale=tc.residual_scale, c_from=tc.c_from, c_gain=tc.c_gain,
        heading_gain=tc.heading_gain)
    cfg = dataclasses.replace(base, num_envs=n, episode_length=steps + 1, init_joint_noise=0.0)
    env = LocomotionEnv(cfg, seed=seed)
    env.set_target_speed(targets)
    obs = env.reset_all()
    keys = ("v_robot", "v_target", "v_ref", "amplitude", "period", "yaw", "roll", "pitch", "tracking_error")
    series = {k: np.zeros((steps, n)) for k in keys}
    series["foot_contact"] = np.zeros((steps, n, 4))
    series["alive"] = np.zeros((steps, n), bool)
    alive = np.ones(n, bool)
    for k in range(steps):
        if schedule is not None:
            env.set_target_speed(schedule(k * env.dt))
        obs, _, terminated, _, info = env.step(policy(obs))
        alive &= ~terminated
        for key in keys:
            series[key][k] = info[key]
        series["foot_contact"][k] = info["foot_contact"]
        series["alive"][k] = alive
        if on_step is not None:
            on_step(k, env)
    env.close()
    return series


def evaluate(policy, speeds=PAPER_SPEEDS, seconds: float = 50.0) -> dict:
    speeds = check_speeds(speeds)
    if not seconds > 0:
        raise UsageError(f"--seconds {seconds}: must be > 0")
    s = run_policy(policy, speeds, seconds)
    rows = []
    for i, v in enumerate(speeds):
        a = s["alive"][:, i]
        a = a if a.any() else np.ones_like(a)
        vx = s["v_robot"][a, i]
        yaw = s["yaw"][a, i]
        rows.append({
            "target": float(v),
            "tracking_error": float(np.mean(np.abs(vx - v))),
            "mean_speed_error": float(abs(np.mean(vx) - v)),
            "mean_speed": float(np.mean(vx)),
            "yaw_deviation": float(np.mean(np.abs(yaw))),
            "max_roll": float(np.max(np.abs(s["roll"][a, i]))),
            "max_pitch": float(np.max(np.abs(s["pitch"][a, i]))),
            "max_yaw_deviation": float(np.max(np.abs(yaw))),
            "fell": bool(not s["alive"][-1, i]),
            "amplitude": float(np.mean(s["amplitude"][a, i])),
            "period": float(np.mean(s["period"][a, i])),
            "v_ref": float(np.mean(s["v_ref"][a, i])),
        })
    return {
        "policy": policy.source,
        "method": policy.config.method,
        "seconds": seconds,
        "steps": int(round(seconds * 100)),
        "speeds": rows,
        "tracking_error": float(np.mean([r["tracking_error"] for r in rows])),
        "yaw_deviation": float(np.mean([r["yaw_deviation"] for r in rows])),
        "falls": int(sum(r["fell"] for r in rows)),
    }


def markdown_table(result: dict) -> str:
    lines = [
        "| target (m/s) | tracking error | mean speed error | mean speed | yaw dev. (rad) | max roll | max pitch | max yaw dev. | fell | A_h' (rad) | T' (s) | v_ref (m/s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["speeds"]:
        lines.append(
            f"| {r['target']:.2f} | {r['tracking_error']:.3f} | {r['mean_speed_error']:.3f} | {r['mean_speed']:.3f} | "
            f"{r['yaw_deviation']:.3f} | {r['max_roll']:.3f} | {r['max_pitch']:.3f} | {r['max_yaw_deviation']:.3f} | "
            f"{'yes' if r['fell'] else 'no'} | {r['amplitude']:.3f} | {r['period']:.3f} | {r['v_ref']:.3f} |")
    lines.append(f"| **mean** | **{result['tracking_error']:.3f}** | | | **{result['yaw_deviation']:.3f}** | | | | "
                 f"{result['falls']} falls | | | |")
    return "\n".join(lines) + "\n"
