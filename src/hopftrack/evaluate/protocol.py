"""The paper's evaluation protocol.

For each target speed: start standing (no joint noise), run ``seconds`` x 100 control steps with
the deterministic policy in the env it was trained in (rebuilt from the policy's config), all
targets in one batch. Per target, the metrics of ``hopftrack.env.metrics`` (tracking error, mean
speed error, yaw deviation, max roll / pitch / yaw deviation, and max roll / pitch after the
first ``START_SECONDS`` (2 s: the start from rest left out); they stop at a fall), ``fell``,
and the TG parameters the policy chose: ``amplitude`` (A_h', rad), ``period`` (T', s),
``v_ref`` (m/s), averaged over the run. Top level: the averages of ``tracking_error`` and
``yaw_deviation`` over the targets.
"""

from __future__ import annotations

import contextlib
import sys

import numpy as np

from hopftrack.env.config import CONTROL_HZ, SPEED_RANGE, EnvConfig
from hopftrack.env.locomotion import make_env
from hopftrack.env.metrics import run_metrics
from hopftrack.errors import UsageError
from hopftrack.learn.policy import non_finite_rows

PAPER_SPEEDS = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
#: Longest run the protocol accepts per target (s): 1 hour of simulated time.
MAX_SECONDS = 3600.0
#: Shortest (s): one control step.
MIN_SECONDS = 1.0 / CONTROL_HZ
#: Most targets in one evaluation batch, and most simulated target-seconds (memory bound).
MAX_TARGETS = 64
MAX_TARGET_SECONDS = 6 * MAX_SECONDS
#: Envs per MuJoCo thread of an evaluation, at least (physics_threads).
ENVS_PER_THREAD = 16
#: The start from rest that the "after the start" maxima of roll and pitch leave out (s).
START_SECONDS = 2.0


def check_seconds(seconds, flag: str = "--seconds") -> float:
    """A run duration (s): finite, at least one control step, at most MAX_SECONDS."""
    try:
        seconds = float(seconds)
    except (TypeError, ValueError):
        raise UsageError(f"{flag} {seconds!r}: give a number of seconds") from None
    if not (np.isfinite(seconds) and MIN_SECONDS <= seconds <= MAX_SECONDS):
        raise UsageError(f"{flag} {seconds:g}: must be between {MIN_SECONDS:g} and {MAX_SECONDS:g} s")
    return seconds


def check_speeds(speeds, speed_range=SPEED_RANGE) -> np.ndarray:
    speeds = np.asarray(speeds, dtype=float).ravel()
    lo, hi = speed_range
    if speeds.size == 0:
        raise UsageError("no target speeds given")
    if speeds.size > MAX_TARGETS:
        raise UsageError(f"{speeds.size} target speeds given; at most {MAX_TARGETS} per evaluation")
    bad = speeds[~np.isfinite(speeds) | (speeds < lo - 1e-9) | (speeds > hi + 1e-9)]
    if bad.size:
        raise UsageError(f"target speed {bad[0]:g} m/s is outside the supported range {lo:g}-{hi:g} m/s")
    return speeds


def parse_speeds(text, flag: str = "--speeds") -> np.ndarray:
    """Comma-separated target speeds (or a sequence) -> checked array; UsageError naming ``flag``."""
    if isinstance(text, str):
        try:
            text = [float(v) for v in text.split(",")]
        except ValueError:
            raise UsageError(f"{flag} {text!r}: give comma-separated speeds in m/s, e.g. 0.2,0.6,1.2") from None
    try:
        return check_speeds(text)
    except UsageError as exc:
        raise UsageError(f"{flag}: {exc}") from None


@contextlib.contextmanager
def torch_threads(n: int = 1):
    """Inference on a handful of envs: one torch thread. With torch's default (one per core) a
    small forward pass spins against the physics threads and any other job on the machine
    (measured here: 8 s of profile 6.4 s with 2 threads vs 0.55 s with 1; the robustness suite
    84.6 s vs 41.0 s beside a training, bench/suite_speed.py).
    One thread also gives a row the same actions whatever the batch size (two do not at 6 rows),
    so batching conditions keeps their numbers."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def physics_threads(num_envs: int) -> int:
    """MuJoCo threads for an evaluation batch of ``num_envs``: one per core that other processes
    leave free (:func:`hopftrack.cores.free_cores`, measured at the start), and at least
    ENVS_PER_THREAD envs a thread; below 2 x ENVS_PER_THREAD envs, one (nothing measured). The
    numbers do not depend on it (each env is stepped alone, on whichever thread)."""
    if num_envs < 2 * ENVS_PER_THREAD:
        return 1
    from hopftrack.cores import free_cores

    return max(1, min(free_cores(), num_envs // ENVS_PER_THREAD))


#: What an evaluation leaves out of the training env: the randomisation, the terrain (the flat
#: plane: evaluations set their own conditions, e.g. the terrain suite its ground), and the
#: training's random steering draws (a steering policy walks with v_y,c = omega_c = 0 unless the
#: evaluation commands otherwise, ``LocomotionEnv.set_steer``: the paper's task).
EVALUATION_OFF = {"randomization": {}, "terrain": {}, "command.lateral_probability": 0.0,
                  "command.yaw_rate_probability": 0.0}


def evaluation_env(policy, **changes) -> EnvConfig:
    """The env the policy was trained in, without what :data:`EVALUATION_OFF` names, with
    ``changes`` (dotted paths) applied."""
    return policy.config.env.replace(**(EVALUATION_OFF | changes))


def run_policy(policy, targets: np.ndarray, seconds: float, env_cfg: EnvConfig | None = None,
               schedule=None, seed: int = 0, on_step=None, robot=None, reward_terms: tuple[str, ...] = (),
               setup=None):
    """Runs the policy on one env per row of ``targets``; ``schedule(t_seconds) -> speeds`` (optional)
    changes the command during the run; ``on_step(k, env)`` (optional) is called after each step
    (e.g. to record ``env.physics.qpos`` for a video); each name in ``reward_terms`` also records
    that unweighted reward term as ``"reward_NAME"``; ``setup(env)`` (optional) is called on the
    new env before its reset (e.g. to hold per-env randomisation values). The policy runs on one
    torch thread (:func:`torch_threads`), the physics on :func:`physics_threads`. Returns the time series (dict of (steps, N) arrays)."""
    with torch_threads(1):
        return _run_policy(policy, targets, seconds, env_cfg, schedule, seed, on_step, robot, reward_terms, setup)


def evaluation_run_env(policy, n: int, steps: int, env_cfg: EnvConfig | None = None, seed: int = 0, robot=None,
                       setup=None):
    """The env of an evaluation run: ``n`` envs of ``env_cfg`` (default: the policy's evaluation
    env) whose episodes outlast ``steps``, no initial joint noise, :func:`physics_threads`;
    ``setup(env)`` (optional) called on it before its reset."""
    base = env_cfg or evaluation_env(policy)
    cfg = base.replace(**{"num_envs": n, "episode.length": steps + 1, "episode.init_joint_noise": 0.0,
                          "physics.nthread": physics_threads(n)})
    env = make_env(cfg, seed=seed, robot=robot)
    if setup is not None:
        setup(env)
    return env


def _run_policy(policy, targets, seconds, env_cfg, schedule, seed, on_step, robot, reward_terms, setup):
    n = len(targets)
    steps = int(round(seconds * CONTROL_HZ))
    env = evaluation_run_env(policy, n, steps, env_cfg, seed, robot, setup)
    env.set_target_speed(targets)
    obs = env.reset_all()
    keys = ("v_robot", "v_target", "v_ref", "amplitude", "period", "yaw", "roll", "pitch", "tracking_error")
    series = {k: np.zeros((steps, n)) for k in keys}
    series["foot_contact"] = np.zeros((steps, n, 4))
    series["alive"] = np.zeros((steps, n), bool)
    for name in reward_terms:
        series[f"reward_{name}"] = np.zeros((steps, n))
    if env.randomizer is not None:
        series["pushes"] = np.zeros((steps, n), np.int64)
    alive = np.ones(n, bool)
    failed = np.zeros(n, bool)  # a non-finite action: the episode stops, a failure (non_finite_rows)
    for k in range(steps):
        if schedule is not None:
            env.set_target_speed(schedule(k * env.dt))
        actions = np.array(policy(obs), dtype=np.float64)
        bad = non_finite_rows(actions) & ~failed
        for i in np.flatnonzero(bad):
            sys.stderr.write(f"hopftrack: warning: policy {getattr(policy, 'source', '?')} gave a NaN or inf action "
                             f"at {k * env.dt:.2f} s (env {i}, target {float(np.ravel(targets)[i]):g} m/s); that "
                             "episode is stopped and counts as a failure\n")
        failed |= bad
        actions[failed] = 0.0
        obs, _, terminated, _, info = env.step(actions)
        alive &= ~terminated & ~failed
        for key in keys:
            series[key][k] = info[key]
        series["foot_contact"][k] = info["foot_contact"]
        series["alive"][k] = alive
        for name in reward_terms:
            series[f"reward_{name}"][k] = info["reward_terms"][name]
        if "pushes" in series:
            series["pushes"][k] = info["pushes"]
        if on_step is not None:
            on_step(k, env)
    env.close()
    series["policy_failed"] = failed
    return series


def evaluate(policy, speeds=PAPER_SPEEDS, seconds: float = 50.0, robot=None) -> dict:
    speeds = check_speeds(speeds, policy.config.env.command.speed_range)
    seconds = check_seconds(seconds)
    if seconds * speeds.size > MAX_TARGET_SECONDS:
        raise UsageError(f"{speeds.size} targets x {seconds:g} s is more than {MAX_TARGET_SECONDS:g} simulated "
                         "seconds in one evaluation; use fewer targets or shorter runs")
    s = run_policy(policy, speeds, seconds, robot=robot)
    rows = []
    for i, v in enumerate(speeds):
        a = s["alive"][:, i]
        a = a if a.any() else np.ones_like(a)
        rows.append({
            "target": float(v),
            **run_metrics(s["v_robot"][a, i], v, s["yaw"][a, i], s["roll"][a, i], s["pitch"][a, i],
                          start_steps=int(round(START_SECONDS * CONTROL_HZ))),
            "fell": bool(not s["alive"][-1, i]),
            "amplitude": float(np.mean(s["amplitude"][a, i])),
            "period": float(np.mean(s["period"][a, i])),
            "v_ref": float(np.mean(s["v_ref"][a, i])),
        })
        if s["policy_failed"][i]:  # a failure in every metric, never a number that looks like a result
            rows[-1] = {k: (float("nan") if isinstance(x, float) else x) for k, x in rows[-1].items()}
            rows[-1] |= {"target": float(v), "fell": True, "policy_failed": True}
    return {
        "policy": policy.source,
        "method": policy.config.method,
        "seconds": seconds,
        "steps": int(round(seconds * CONTROL_HZ)),
        "speeds": rows,
        "tracking_error": float(np.mean([r["tracking_error"] for r in rows])),
        "yaw_deviation": float(np.mean([r["yaw_deviation"] for r in rows])),
        "falls": int(sum(r["fell"] for r in rows)),
        "policy_failures": int(sum(r.get("policy_failed", False) for r in rows)),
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
