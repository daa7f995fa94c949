"""``hopftrack eval --suite steer``: yaw-rate and lateral tracking, step changes, turning on the
spot and following a path.

1. **Grid**: ``seconds`` (20 s) per command, the first ``START_SECONDS`` left out: yaw rates
   ``YAW_RATES`` at forward speeds ``TURN_SPEEDS``, lateral speeds ``LATERAL_SPEEDS`` at
   ``SIDE_SPEEDS``, and ``COMBINED`` commands. Per command: the yaw-rate error
   ``|mean omega - omega_c|`` (``mean omega``: the heading change over the window / its length;
   the trot's in-stride yaw swing averages out) and the per-step ``mean |omega_z - omega_c|``;
   the lateral error ``|mean v_y - v_y,c|`` and per step; the forward error ``|mean v_x - v_x,c|``;
   falls.
2. **Step changes**: one run through ``STEP_SEQUENCE`` (4 s each): the errors of each phase
   after its first second.
3. **Turning on the spot** at +-1 rad/s for 20 s: the drift of the trunk from where it started
   (max over the run, m).
4. **Paths**: the pure-pursuit follower (:mod:`hopftrack.evaluate.path`) on each course of
   ``COURSES`` at ``PATH_SPEEDS``, reading the robot's odometry (the controller's trunk
   velocity, the estimator's where the policy has one, integrated along the IMU's yaw); scored on
   the true pose: cross-track RMS and max (m), time to finish (s), falls. The same on the
   robustness suite's conditions (``--suite steer`` runs them all; falls and cross-track).

The goals of the steering work are beside the numbers (``GOALS``).
"""

from __future__ import annotations

import numpy as np

from hopftrack.control import wrap_angle
from hopftrack.env.config import CONTROL_HZ
from hopftrack.errors import UsageError
from hopftrack.evaluate.path import COURSES, PurePursuit, build_path, cross_track, path_length
from hopftrack.evaluate.protocol import START_SECONDS, check_seconds, evaluation_env, evaluation_run_env, torch_threads
from hopftrack.evaluate.workers import in_order, run_tasks
from hopftrack.files import atomic_savefig
from hopftrack.learn.policy import non_finite_rows

YAW_RATES = (-1.5, -1.0, -0.5, 0.5, 1.0, 1.5)
TURN_SPEEDS = (0.0, 0.5, 1.0)
LATERAL_SPEEDS = (-0.4, -0.2, 0.2, 0.4)
SIDE_SPEEDS = (0.0, 0.5)
COMBINED = ((0.3, 0.2, 0.5), (0.7, -0.2, -0.8), (0.8, 0.1, 1.2))
STEP_SEQUENCE = ((0.5, 0.0, 0.0), (0.5, 0.0, 1.0), (0.0, 0.0, -1.0), (0.0, 0.3, 0.0), (0.8, -0.2, 0.5),
                 (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
STEP_SECONDS = 4.0
SPOT_SECONDS = 20.0
PATH_SPEEDS = (0.5, 1.0)
LOOKAHEAD = 0.5
GOALS = {"yaw_rate_error": 0.08, "lateral_error": 0.04, "cross_track_rms": 0.10, "cross_track_max": 0.30,
         "spot_drift": 0.3}


def check_steering(policy) -> None:
    if not policy.config.env.observation.steer:
        raise UsageError(f"policy {policy.source!r} takes forward-speed commands only (observation.steer is off); "
                         "the steer suite needs a steering policy (go1_steer, the default)")


ODOMETRY = ("robot", "true")


def run_commands(policy, n: int, seconds: float, command, env_cfg=None, seed: int = 0, robot=None, setup=None,
                 until=None, odometry: str = "robot"):
    """Runs the policy on ``n`` envs for ``seconds`` (or until ``until(alive)`` says so after a
    step: the series end there); before each step ``command(k, odometry)``
    gives (v_x (n,), v_y (n,), yaw rate (n,)), ``odometry`` (xy (n, 2), yaw (n,)) the pose the
    robots would estimate (see the module docstring). Returns the time series: the true
    ``xy``, ``yaw`` (unwrapped, from the start), ``v_robot``, ``v_lateral``, ``yaw_rate``, the
    commands ``cmd`` (steps, n, 3), ``alive``, and the odometry ``odom_xy``. ``odometry="true"``
    integrates the simulator's true trunk velocity and yaw instead (an external localisation, as a
    motion-capture system would give: what the follower does without the odometry's drift)."""
    if odometry not in ODOMETRY:
        raise UsageError(f"odometry {odometry!r}: choose {' or '.join(ODOMETRY)}")
    with torch_threads(1):
        return _run(policy, n, seconds, command, env_cfg, seed, robot, setup, until, odometry)


def _run(policy, n, seconds, command, env_cfg, seed, robot, setup, until, odometry="robot"):
    steps = int(round(seconds * CONTROL_HZ))
    env = evaluation_run_env(policy, n, steps, env_cfg, seed, robot, setup)
    cfg = env.cfg
    obs = env.reset_all()
    st, dt = env.state, env.dt
    start_xy, start_yaw = st.base_pos[:, :2].copy(), st.rpy[:, 2].copy()
    trunk = (lambda: env.control.trunk) if odometry == "robot" else env.true_state
    odom_xy, odom_yaw0 = np.zeros((n, 2)), trunk()["rpy"][:, 2].copy()
    out = {k: np.zeros((steps, n)) for k in ("yaw", "v_robot", "v_lateral", "yaw_rate")}
    out |= {"xy": np.zeros((steps, n, 2)), "odom_xy": np.zeros((steps, n, 2)), "cmd": np.zeros((steps, n, 3)),
            "alive": np.zeros((steps, n), bool)}
    alive, yaw_prev, yaw_acc = np.ones(n, bool), start_yaw.copy(), np.zeros(n)
    for k in range(steps):
        odom_yaw = trunk()["rpy"][:, 2] - odom_yaw0
        vx, vy, w = (np.broadcast_to(np.asarray(c, float), (n,)) for c in command(k, (odom_xy, odom_yaw)))
        env.set_target_speed(np.clip(vx, *cfg.command.speed_range))
        env.set_steer(vy, w)
        actions = np.array(policy(obs), dtype=np.float64)
        bad = non_finite_rows(actions)
        actions[bad] = 0.0
        obs, _, terminated, _, info = env.step(actions)
        alive &= ~terminated & ~bad
        yaw = st.rpy[:, 2]
        yaw_acc += wrap_angle(yaw - yaw_prev)
        yaw_prev = yaw.copy()
        # odometry: the controller's trunk velocity (the estimate, or the sensors') along its yaw
        v = trunk()["base_linvel"]
        c, s = np.cos(odom_yaw), np.sin(odom_yaw)
        odom_xy += dt * np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1)
        rel = st.base_pos[:, :2] - start_xy
        c0, s0 = np.cos(start_yaw), np.sin(start_yaw)  # the true pose in the start frame
        out["xy"][k] = np.stack([c0 * rel[:, 0] + s0 * rel[:, 1], -s0 * rel[:, 0] + c0 * rel[:, 1]], axis=1)
        out["yaw"][k] = yaw_acc
        out["odom_xy"][k] = odom_xy
        out["v_robot"][k], out["v_lateral"][k], out["yaw_rate"][k] = info["v_robot"], info["v_lateral"], info["yaw_rate"]
        out["cmd"][k] = np.stack([vx, vy, w], axis=1)
        out["alive"][k] = alive
        if until is not None and until(alive):
            out = {key: v[:k + 1] for key, v in out.items()}
            break
    env.close()
    return out


def window_metrics(s: dict, i: int, lo: int, hi: int, cmd) -> dict:
    """Env ``i``'s means over the steps ``lo:hi`` of :func:`run_commands`' series (the yaw rate as the
    heading change over the window / its length) and their errors against ``cmd`` (v_x, v_y, yaw rate)."""
    vx, vy, w = cmd
    t = (hi - lo) / CONTROL_HZ
    mean_w = (s["yaw"][hi - 1, i] - s["yaw"][lo, i]) / max(t - 1.0 / CONTROL_HZ, 1e-9)
    mean_vy, mean_vx = float(np.mean(s["v_lateral"][lo:hi, i])), float(np.mean(s["v_robot"][lo:hi, i]))
    return {"command": [float(vx), float(vy), float(w)],
            "mean_yaw_rate": float(mean_w), "mean_lateral": mean_vy, "mean_forward": mean_vx,
            "yaw_rate_error": float(abs(mean_w - w)),
            "yaw_rate_error_per_step": float(np.mean(np.abs(s["yaw_rate"][lo:hi, i] - w))),
            "lateral_error": float(abs(mean_vy - vy)),
            "lateral_error_per_step": float(np.mean(np.abs(s["v_lateral"][lo:hi, i] - vy))),
            "forward_error": float(abs(mean_vx - vx)),
            "fell": bool(not s["alive"][hi - 1, i])}


def grid_commands() -> list[tuple[float, float, float]]:
    turn = [(v, 0.0, w) for v in TURN_SPEEDS for w in YAW_RATES]
    side = [(v, vy, 0.0) for v in SIDE_SPEEDS for vy in LATERAL_SPEEDS]
    return turn + side + list(COMBINED)


def grid(policy, seconds: float = 20.0, seed: int = 0, robot=None) -> list[dict]:
    cmds = np.array(grid_commands())
    s = run_commands(policy, len(cmds), seconds, lambda k, odo: cmds.T, seed=seed, robot=robot)
    lo, hi = int(round(START_SECONDS * CONTROL_HZ)), int(round(seconds * CONTROL_HZ))
    return [window_metrics(s, i, lo, hi, c) for i, c in enumerate(cmds)]


def step_changes(policy, seed: int = 0, robot=None) -> list[dict]:
    per = int(round(STEP_SECONDS * CONTROL_HZ))
    seq = np.array(STEP_SEQUENCE)
    s = run_commands(policy, 1, STEP_SECONDS * len(seq), lambda k, odo: seq[min(k // per, len(seq) - 1)][:, None],
                     seed=seed, robot=robot)
    return [window_metrics(s, 0, j * per + CONTROL_HZ, (j + 1) * per, c) for j, c in enumerate(seq)]


def spot_turn(policy, seed: int = 0, robot=None) -> list[dict]:
    rates = np.array([1.0, -1.0])
    s = run_commands(policy, 2, SPOT_SECONDS, lambda k, odo: (0.0, 0.0, rates), seed=seed, robot=robot)
    lo, hi = int(round(START_SECONDS * CONTROL_HZ)), int(round(SPOT_SECONDS * CONTROL_HZ))
    return [window_metrics(s, i, lo, hi, (0.0, 0.0, w))
            | {"drift": float(np.max(np.linalg.norm(s["xy"][:, i], axis=1)))} for i, w in enumerate(rates)]


def follow(policy, course: str, speeds=PATH_SPEEDS, env_cfg=None, seed: int = 0, robot=None, setup=None,
           lookahead: float = LOOKAHEAD, odometry: str = "robot") -> tuple[list[dict], dict]:
    """The follower on ``course`` at ``speeds`` (one env each), reading ``odometry``
    (:func:`run_commands`); returns the rows and the series."""
    path = build_path(COURSES[course])
    speeds = np.asarray(speeds, float)
    seconds = path_length(path) / speeds.min() * 1.6 + 4.0
    follower = PurePursuit(path, len(speeds), speeds, lookahead)
    finish = np.full(len(speeds), np.nan)

    def command(k, odo):
        xy, yaw = odo
        v, w = follower.command(xy, yaw)
        newly = follower.finished & np.isnan(finish)
        finish[newly] = k / CONTROL_HZ
        return v, 0.0, w

    s = run_commands(policy, len(speeds), seconds, command, env_cfg=env_cfg, seed=seed, robot=robot, setup=setup,
                     until=lambda alive: bool(np.all(follower.finished | ~alive)), odometry=odometry)
    rows = []
    for i, v in enumerate(speeds):
        end = int(finish[i] * CONTROL_HZ) if np.isfinite(finish[i]) else len(s["xy"])
        end = max(min(end, int(np.sum(s["alive"][:, i]))), 1)  # a fall ends the score (the env resets the robot)
        e = cross_track(path, s["xy"][:end, i])
        eo = cross_track(path, s["odom_xy"][:end, i])  # the follower's own error: the path vs where it thinks it is
        rows.append({"course": course, "speed": float(v), "cross_track_rms": float(np.sqrt(np.mean(e * e))),
                     "cross_track_max": float(e.max()), "finish_s": None if np.isnan(finish[i]) else float(finish[i]),
                     "odometry_cross_track_rms": float(np.sqrt(np.mean(eo * eo))),
                     "odometry_cross_track_max": float(eo.max()),
                     "odometry_error_end": float(np.linalg.norm(s["odom_xy"][end - 1, i] - s["xy"][end - 1, i])),
                     "fell": bool(not s["alive"][-1, i])})
    return rows, {"path": path, "xy": s["xy"], "odom_xy": s["odom_xy"], "alive": s["alive"], "speeds": speeds}


def steer_suite(policy, seconds: float = 20.0, seed: int = 0, robot=None, conditions=None, progress=None,
                workers: int | None = None) -> dict:
    """Every part of the suite (module docstring); ``conditions`` (name, env overrides) for the
    paths (default: the robustness suite's). The parts are independent runs, on ``workers``
    processes (:func:`hopftrack.evaluate.workers.run_tasks`; None: one per CPU, 1: this
    process); the numbers do not depend on it. ``progress(part, rows)`` in the parts' order."""
    from hopftrack.evaluate.robustness import CONDITIONS

    check_steering(policy)
    seconds = check_seconds(seconds)
    if seconds <= START_SECONDS + 1.0:
        raise UsageError(f"--seconds {seconds:g}: the steer suite needs more than {START_SECONDS + 1:g} s per command")
    say = progress or (lambda *a: None)
    conds = [(name, evaluation_env(policy, **o)) for name, o in (CONDITIONS if conditions is None else conditions) if o]
    courses = list(COURSES)
    tasks = [(grid, (policy, seconds, seed, robot), {}), (step_changes, (policy, seed, robot), {}),
             (spot_turn, (policy, seed, robot), {})]
    tasks += [(follow, (policy, c), {"seed": seed, "robot": robot}) for c in courses]
    tasks += [(follow, (policy, c), {"env_cfg": cfg, "seed": seed, "robot": robot}) for _, cfg in conds for c in courses]
    first_cond = 3 + len(courses)

    def report(k, done):
        if k < 3:
            say(("grid", "steps", "spot")[k], done[k])
        elif k == first_cond - 1:
            say("paths", [row for j in range(3, first_cond) for row in done[j][0]])
        elif k >= first_cond and (k - first_cond) % len(courses) == len(courses) - 1:
            c = (k - first_cond) // len(courses)
            say("condition", [row | {"condition": conds[c][0]}
                              for j in range(first_cond + c * len(courses), k + 1) for row in done[j][0]])

    done = in_order(run_tasks(tasks, workers), report)
    out = {"policy": policy.source, "seconds": seconds, "goals": GOALS,
           "grid": done[0], "steps": done[1], "spot": done[2], "paths": [], "tracks": {}, "conditions": []}
    for j, c in enumerate(courses, start=3):
        out["paths"] += done[j][0]
        out["tracks"][c] = done[j][1]
    for j in range(first_cond, len(tasks)):
        name = conds[(j - first_cond) // len(courses)][0]
        out["conditions"] += [r | {"condition": name} for r in done[j][0]]
    out["summary"] = summary(out)
    return out


def summary(r: dict) -> dict:
    g = r["grid"]
    turn = [x for x in g if x["command"][2] != 0 and x["command"][1] == 0 and x["command"][0] <= 1.0]
    side = [x for x in g if x["command"][1] != 0 and x["command"][2] == 0]
    out = {"yaw_rate_error": float(np.mean([x["yaw_rate_error"] for x in turn])),
           "yaw_rate_error_max": float(np.max([x["yaw_rate_error"] for x in turn])),
           "yaw_rate_error_per_step": float(np.mean([x["yaw_rate_error_per_step"] for x in turn])),
           "lateral_error": float(np.mean([x["lateral_error"] for x in side])),
           "lateral_error_max": float(np.max([x["lateral_error"] for x in side])),
           "grid_falls": int(sum(x["fell"] for x in g)),
           "spot_drift": float(max(x["drift"] for x in r["spot"])),
           "cross_track_rms": float(max(x["cross_track_rms"] for x in r["paths"])),
           "cross_track_max": float(max(x["cross_track_max"] for x in r["paths"])),
           "odometry_cross_track_rms": float(max(x["odometry_cross_track_rms"] for x in r["paths"])),
           "odometry_cross_track_max": float(max(x["odometry_cross_track_max"] for x in r["paths"])),
           "path_falls": int(sum(x["fell"] for x in r["paths"])),
           "unfinished": int(sum(x["finish_s"] is None for x in r["paths"]))}
    if r.get("conditions"):
        c = r["conditions"]
        out |= {"conditions_cross_track_rms": float(max(x["cross_track_rms"] for x in c)),
                "conditions_odometry_cross_track_max": float(max(x["odometry_cross_track_max"] for x in c)),
                "conditions_cross_track_max": float(max(x["cross_track_max"] for x in c)),
                "conditions_falls": int(sum(x["fell"] for x in c)),
                "conditions_unfinished": int(sum(x["finish_s"] is None for x in c))}
    return out


def _f(v, fmt="{:.3f}"):
    return "-" if v is None else fmt.format(v)


def steer_table(r: dict) -> str:
    g = r["goals"]
    lines = ["| command (v_x, v_y, yaw rate) | yaw-rate error (rad/s) | per step | lateral error (m/s) | per step "
             "| forward error (m/s) | fell |", "|---|---|---|---|---|---|---|"]
    for x in r["grid"] + [dict(s, command=s["command"]) for s in r["steps"]]:
        vx, vy, w = x["command"]
        lines.append(f"| {vx:g}, {vy:g}, {w:g} | {x['yaw_rate_error']:.3f} | {x['yaw_rate_error_per_step']:.3f} "
                     f"| {x['lateral_error']:.3f} | {x['lateral_error_per_step']:.3f} | {x['forward_error']:.3f} "
                     f"| {'yes' if x['fell'] else 'no'} |")
    lines += ["", "| path | speed (m/s) | condition | cross-track RMS (m) | max (m) | on its odometry: RMS | max "
              "| finish (s) | odometry error at the end (m) | fell |", "|---|---|---|---|---|---|---|---|---|---|"]
    for x in r["paths"] + r.get("conditions", []):
        lines.append(f"| {x['course']} | {x['speed']:g} | {x.get('condition', 'nominal')} | {x['cross_track_rms']:.3f} "
                     f"| {x['cross_track_max']:.3f} | {x['odometry_cross_track_rms']:.3f} | {x['odometry_cross_track_max']:.3f} "
                     f"| {_f(x['finish_s'], '{:.1f}')} | {x['odometry_error_end']:.2f} | {'yes' if x['fell'] else 'no'} |")
    s = r["summary"]
    lines += ["", f"spot turn at +-1 rad/s for {SPOT_SECONDS:g} s: drift {s['spot_drift']:.2f} m (goal <= {g['spot_drift']:g})",
              f"yaw-rate error at v_x <= 1.0 m/s: mean {s['yaw_rate_error']:.3f}, max {s['yaw_rate_error_max']:.3f} rad/s "
              f"(goal mean <= {g['yaw_rate_error']:g}); lateral error: mean {s['lateral_error']:.3f}, max "
              f"{s['lateral_error_max']:.3f} m/s (goal <= {g['lateral_error']:g})",
              f"paths: cross-track RMS <= {s['cross_track_rms']:.3f} m, max {s['cross_track_max']:.3f} m (goals "
              f"{g['cross_track_rms']:g}, {g['cross_track_max']:g}), falls {s['path_falls']}, unfinished {s['unfinished']}; "
              f"from its own odometry RMS <= {s['odometry_cross_track_rms']:.3f}, max {s['odometry_cross_track_max']:.3f} m"]
    if "conditions_falls" in s:
        lines.append(f"paths under the robustness conditions: cross-track RMS <= {s['conditions_cross_track_rms']:.3f} m, "
                     f"max {s['conditions_cross_track_max']:.3f} m, falls {s['conditions_falls']}, unfinished "
                     f"{s['conditions_unfinished']}")
    return "\n".join(lines) + "\n"


def plot_tracks(tracks: dict, path_png: str, title: str = "") -> str:
    """The courses and the robots' tracks (true, and as the odometry saw them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(tracks), figsize=(6 * len(tracks), 5))
    axes = np.atleast_1d(axes)
    for ax, (name, t) in zip(axes, tracks.items()):
        ax.plot(t["path"][:, 0], t["path"][:, 1], "k--", lw=1, label="path")
        for i, v in enumerate(t["speeds"]):
            line, = ax.plot(t["xy"][:, i, 0], t["xy"][:, i, 1], lw=1.5, label=f"{v:g} m/s (true)")
            ax.plot(t["odom_xy"][:, i, 0], t["odom_xy"][:, i, 1], ":", color=line.get_color(), lw=1,
                    label=f"{v:g} m/s (odometry)")
        ax.set_aspect("equal")
        ax.set_title(f"{name}{' - ' + title if title else ''}")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    atomic_savefig(fig, path_png)
    plt.close(fig)
    return path_png
