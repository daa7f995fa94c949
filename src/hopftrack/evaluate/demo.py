"""``hopftrack demo``: a trained policy following a speed profile, then the evaluation protocol.

1. Profile run: one env, starting standing; the target speed steps through ``profile`` (m/s),
   each value held ``seconds_per_step`` s (``protocol.run_policy``'s schedule). Per segment the
   mean |v_x - v_T| is reported, skipping the first ``transient`` s of each segment (1 s, or half
   the segment when segments are shorter than 2 s).
2. Evaluation protocol (``protocol.evaluate``): the paper's six targets, ``eval_seconds`` each,
   in one batch of six envs.
3. Into ``out``: speed.png, attitude.png, gait.png (profile run), tg_params.png (evaluation),
   eval.json, eval.md, profile.json; optionally an MP4 of the profile run (``video``).
4. With ``terrain`` ((type, level) of the terrain suite's ground): the profile run walks there
   (scored on the speed along the heading on the ground; the protocol stays on flat ground), and
   terrain.png shows the lane's ground and the trunk's track over it.
5. With ``path`` (a course of :data:`hopftrack.evaluate.path.COURSES`, a steering policy): the
   pure-pursuit follower on it at 0.5 and 1.0 m/s, path.png (the path and the tracks) and
   path.json.

Imports of mujoco / torch happen inside the functions, so the CLI can choose the OpenGL backend
(``video.select_gl_backend``) before mujoco is loaded.
"""

from __future__ import annotations

import json
import os

import numpy as np

from hopftrack.errors import UsageError
from hopftrack.files import check_out_dir
from hopftrack.outdir import check_owned, take

#: Start from standing, walk, run, stop, start again: the targets outside the policy's range are
#: left out (a policy trained on the paper's 0.2-1.2 m/s gets 0.6, 1.2, 0.3, 1.0).
DEFAULT_PROFILE = (0.0, 0.6, 1.5, 0.0, 0.3, 1.0)
DEFAULT_SECONDS_PER_STEP = 5.0
DEFAULT_EVAL_SECONDS = 50.0
VIDEO_FPS = 30
VIDEO_SIZE = (640, 360)


def parse_profile(text) -> np.ndarray:
    from hopftrack.evaluate.protocol import parse_speeds

    return parse_speeds(text, "--profile")


def check_out(out: str, force: bool = False) -> str:
    """Checks, creating nothing, that the output folder can be created and written, and is new,
    empty or an earlier demo's (``force``: any folder) (UsageError)."""
    check_out_dir(out, "--out")
    check_owned(out, "demo", force)
    return out


def check_seconds(seconds_per_step: float, eval_seconds: float) -> None:
    from hopftrack.evaluate.protocol import check_seconds as check

    check(seconds_per_step, "--seconds-per-step")
    check(eval_seconds, "--eval-seconds")


def profile_schedule(profile, seconds_per_step: float):
    profile = np.asarray(profile, dtype=float)

    def schedule(t: float) -> np.ndarray:
        i = min(int(t / seconds_per_step + 1e-9), len(profile) - 1)
        return np.array([profile[i]])

    return schedule


def run_profile(policy, profile, seconds_per_step: float, record_qpos: bool = False, terrain=None):
    """Runs the profile on one env (on ``terrain`` = (type, level) of the terrain suite's ground,
    the same ground for every run: ``series["v_robot"]`` is then the speed along the heading on
    the ground, and ``series["ground"]`` holds the lane's centre line and the trunk's track).
    Returns (series, qpos (steps, nq) of env 0 or None, model)."""
    from hopftrack.evaluate.protocol import evaluation_env, run_policy

    profile = np.asarray(profile, dtype=float)
    qpos, holder, track = [], {}, []

    def on_step(k, env):
        if k == 0:
            holder["model"] = env.physics.models[0]  # with terrain: the env's own, with its ground
        if record_qpos:
            qpos.append(env.physics.qpos[0].copy())
        if terrain is not None:
            st, t = env.state, env.terrain
            v = t.speed_along_ground(st.base_pos[:1, :2], st.rpy[:1, 2], env.physics.qvel[:1, st.free_v:st.free_v + 3])
            track.append((st.base_pos[0, 0], st.base_pos[0, 2], v[0]))
            if k == 0:
                holder["lane"] = (t.grid.x.copy(), t.heights[0, t.grid.nrow // 2].copy())

    setup, env_cfg = None, None
    if terrain is not None:
        from hopftrack.evaluate.terrain import suite_ground

        env_cfg = evaluation_env(policy, **suite_ground())

        def setup(env):
            env.terrain.hold([terrain[0]], [terrain[1]], seed=0)

    series = run_policy(policy, profile[:1], seconds_per_step * len(profile),
                        schedule=profile_schedule(profile, seconds_per_step), env_cfg=env_cfg, setup=setup,
                        on_step=on_step if (record_qpos or terrain is not None) else None)
    if terrain is not None:
        track = np.array(track)
        series["v_robot"] = track[:, 2:3]
        series["ground"] = {"type": terrain[0], "level": terrain[1], "lane_x": holder["lane"][0],
                            "lane_h": holder["lane"][1], "x": track[:, 0], "z": track[:, 1]}
    return series, (np.array(qpos) if record_qpos else None), holder.get("model")


def transient_seconds(seconds_per_step: float, transient: float = 1.0) -> float:
    return min(transient, 0.5 * seconds_per_step)


def segment_errors(series: dict, profile, seconds_per_step: float, transient: float = 1.0,
                   dt: float = 0.01) -> list[dict]:
    """Mean |v_x - v_T| and mean v_x per profile segment, after the transient, while alive."""
    from hopftrack.env.metrics import tracking_error

    steps_per = int(round(seconds_per_step / dt))
    skip = int(round(transient_seconds(seconds_per_step, transient) / dt))
    rows = []
    for i, v in enumerate(profile):
        sl = slice(i * steps_per + skip, (i + 1) * steps_per)
        alive = series["alive"][sl, 0]
        vx = series["v_robot"][sl, 0][alive]
        rows.append({
            "segment": i, "target": float(v),
            "start_s": i * seconds_per_step, "scored_from_s": i * seconds_per_step + skip * dt,
            "end_s": (i + 1) * seconds_per_step,
            "tracking_error": float(np.mean(tracking_error(vx, v))) if vx.size else float("nan"),
            "mean_speed": float(np.mean(vx)) if vx.size else float("nan"),
            "fell": bool(not alive.all()) if alive.size else bool(not series["alive"][-1, 0]),
        })
    return rows


def segment_table(rows: list[dict]) -> str:
    lines = ["| segment | target (m/s) | scored (s) | tracking error (m/s) | mean speed (m/s) | fell |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['segment']} | {r['target']:.2f} | {r['scored_from_s']:.1f}-{r['end_s']:.1f} | "
                     f"{r['tracking_error']:.3f} | {r['mean_speed']:.3f} | {'yes' if r['fell'] else 'no'} |")
    errs = [r["tracking_error"] for r in rows if np.isfinite(r["tracking_error"])]
    lines.append(f"| **mean** | | | **{np.mean(errs) if errs else float('nan'):.3f}** | | |")
    return "\n".join(lines) + "\n"


def torch_threads(n: int = 1):
    """:func:`hopftrack.evaluate.protocol.torch_threads` (imported on first use: protocol loads the env)."""
    from hopftrack.evaluate.protocol import torch_threads as threads

    return threads(n)


def _gait_window(profile, seconds_per_step: float):
    """The last (up to) 2 s of the segment whose target is closest to 0.6 m/s (a mid-range trot)."""
    i = int(np.argmin(np.abs(np.asarray(profile) - 0.6)))
    window = min(2.0, seconds_per_step)
    return (i + 1) * seconds_per_step - window, window, float(profile[i])


def run_demo(policy_path: str | None, out: str, profile=None,
             seconds_per_step: float = DEFAULT_SECONDS_PER_STEP, eval_seconds: float = DEFAULT_EVAL_SECONDS,
             video: str | None = None, echo=print, force: bool = False, path: str | None = None,
             terrain: tuple[str, int] | None = None) -> dict:
    """The whole demo (inputs already validated by the caller or validated here)."""
    with torch_threads(1):
        return _run_demo(policy_path, out, profile, seconds_per_step, eval_seconds, video, echo, force, path, terrain)


def check_path(path: str | None) -> None:
    from hopftrack.evaluate.path import COURSES

    if path is not None and path not in COURSES:
        raise UsageError(f"--path {path!r}: unknown course; choose one of {', '.join(COURSES)}")


def _run_demo(policy_path, out, profile, seconds_per_step, eval_seconds, video, echo, force, path=None,
              terrain=None) -> dict:
    import time

    from hopftrack.learn.policy import load_policy

    if profile is not None:
        profile = parse_profile(profile)
    check_seconds(seconds_per_step, eval_seconds)
    check_path(path)
    check_out(out, force)
    t0 = time.perf_counter()
    policy = load_policy(policy_path)
    if path is not None:
        from hopftrack.evaluate.steer import check_steering

        check_steering(policy)
    lo, hi = policy.config.env.command.speed_range
    if profile is None:
        profile = [v for v in DEFAULT_PROFILE if lo - 1e-9 <= v <= hi + 1e-9]
    from hopftrack.evaluate.protocol import check_speeds

    try:
        profile = check_speeds(profile, (lo, hi))
    except UsageError as exc:
        raise UsageError(f"--profile: {exc} (this policy's range)") from None
    lock = take(out, "demo", policy.config.to_dict())  # created only once the inputs are known to be good
    try:
        return _demo(policy, out, profile, seconds_per_step, eval_seconds, video, echo, t0, path, terrain)
    finally:
        lock.release()


def _path_demo(policy, course: str, out: str, echo) -> tuple[list[dict], list[str]]:
    from hopftrack.evaluate.steer import follow, plot_tracks
    from hopftrack.files import atomic_write_text

    rows, series = follow(policy, course)
    echo(f"\npath {course!r}: pure pursuit on the robot's odometry, scored on the true pose:")
    lines = ["| speed (m/s) | cross-track RMS (m) | max (m) | finish (s) | fell |", "|---|---|---|---|---|"]
    lines += [f"| {r['speed']:g} | {r['cross_track_rms']:.3f} | {r['cross_track_max']:.3f} | "
              f"{'-' if r['finish_s'] is None else format(r['finish_s'], '.1f')} | {'yes' if r['fell'] else 'no'} |"
              for r in rows]
    echo("\n".join(lines))
    png = plot_tracks({course: series}, os.path.join(out, "path.png"), policy.source)
    js = os.path.join(out, "path.json")
    atomic_write_text(js, json.dumps({"course": course, "rows": rows, "path": series["path"][::5].tolist(),
                                      "xy": series["xy"][::10].tolist()}, indent=0))
    return rows, [png, js]


def _demo(policy, out, profile, seconds_per_step, eval_seconds, video, echo, t0, path=None, terrain=None) -> dict:
    import time

    from hopftrack.evaluate import plots
    from hopftrack.evaluate.protocol import PAPER_SPEEDS, evaluate, markdown_table
    from hopftrack.files import atomic_write_text

    echo(f"policy {policy.source} ({policy.config.method})")

    series, qpos, model = run_profile(policy, profile, seconds_per_step, record_qpos=video is not None,
                                      terrain=terrain)
    t_profile = time.perf_counter() - t0
    rows = segment_errors(series, profile, seconds_per_step)
    seg = segment_table(rows)
    where = "" if terrain is None else f" on {terrain[0]} ground, level {terrain[1]} (speed along the ground)"
    echo(f"\nspeed profile {', '.join(f'{v:g}' for v in profile)} m/s, {seconds_per_step:g} s each{where} "
         f"(first {transient_seconds(seconds_per_step):g} s of each segment skipped as transient):")
    echo(seg, end="")

    result = evaluate(policy, PAPER_SPEEDS, eval_seconds)
    t_eval = time.perf_counter() - t0 - t_profile
    table = markdown_table(result)
    echo(f"\nevaluation protocol: {len(PAPER_SPEEDS)} targets x {eval_seconds:g} s (paper: 50 s), one batch:")
    echo(table, end="")

    start, window, v_gait = _gait_window(profile, seconds_per_step)
    written = [
        plots.plot_speed(series, os.path.join(out, "speed.png"),
                         title=f"Speed profile, {seconds_per_step:g} s per step"),
        plots.plot_attitude(series, os.path.join(out, "attitude.png")),
        plots.plot_gait(series, os.path.join(out, "gait.png"), start=start, window=window,
                        title=f"Gait diagram at {v_gait:g} m/s (grey: foot in contact)"),
        plots.plot_tg_params(result, os.path.join(out, "tg_params.png")),
    ]
    if terrain is not None:
        written.append(plots.plot_ground(series, os.path.join(out, "terrain.png")))
    summary = {"policy": policy.source, "profile": [float(v) for v in profile],
               "seconds_per_step": seconds_per_step,
               "transient_s": transient_seconds(seconds_per_step), "segments": rows}
    for name, text in (("eval.json", json.dumps(result, indent=1)), ("eval.md", table),
                       ("profile.json", json.dumps(summary, indent=1)), ("profile.md", seg)):
        p = os.path.join(out, name)
        atomic_write_text(p, text)
        written.append(p)

    path_rows = None
    if path is not None:
        path_rows, files = _path_demo(policy, path, out, echo)
        written += files

    frames = None
    if video is not None:
        from hopftrack.evaluate.video import render_video

        frames = render_video(model, qpos, video, dt=0.01, fps=VIDEO_FPS,
                              width=VIDEO_SIZE[0], height=VIDEO_SIZE[1])
        written.append(video)
    elapsed = time.perf_counter() - t0
    echo(f"\nwrote {', '.join(written)}" + (f" ({frames} frames at {VIDEO_FPS} fps)" if frames else ""))
    echo(f"time: profile {t_profile:.1f} s, evaluation {t_eval:.1f} s, total {elapsed:.1f} s")
    return {"segments": rows, "eval": result, "files": written, "frames": frames, "seconds": elapsed,
            "path": path_rows}
