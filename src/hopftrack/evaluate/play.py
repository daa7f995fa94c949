"""``hopftrack play``: the policy walking in MuJoCo's interactive viewer, speed set from the keyboard.

Keys (in the viewer window): up / down arrow: target speed +- 0.1 m/s (clipped to the policy's
speed range: the default policy 0-1.5, go1_full 0.2-1.2); with a steering policy
(``observation.steer``) left / right arrow: yaw rate +- 0.25 rad/s (left turns left), A / D:
lateral speed +- 0.1 m/s (A: to the left), space: steering back to 0; R: reset the robot. The simulation runs
in real time (100 Hz control), one env; a fall resets it. The top-left overlay shows the target
speed, the measured forward speed (mean over the last second) and the TG's reference speed; both
side panels start closed (the viewer's own keys open them again). Closing the window ends it (exit
0), so does Ctrl-C (one line, exit 130). Needs a display: it opens it first
(``hopftrack.render.display_problem``), and where none opens (DISPLAY unset, or ``DISPLAY=:99``
with no X server) it says so in one line (exit 2). ``--terrain TYPE[:LEVEL]`` walks on the terrain
suite's ground (``hopftrack.evaluate.terrain``). """

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections import deque

from hopftrack.errors import UsageError
from hopftrack.render import display_problem

KEY_UP, KEY_DOWN, KEY_R = 265, 264, 82  # GLFW key codes
KEY_LEFT, KEY_RIGHT, KEY_A, KEY_D, KEY_SPACE = 263, 262, 65, 68, 32
SPEED_STEP = 0.1
YAW_RATE_STEP = 0.25
LATERAL_STEP = 0.1
MEAN_SECONDS = 1.0  # the measured speed on screen is the mean over this window


def check_display() -> None:
    """UsageError (one line) unless a display opens here."""
    problem = display_problem()
    if problem:
        raise UsageError(f"{problem}: the viewer needs one; "
                         "use `hopftrack demo --video out.mp4` for an offscreen video instead")


def _speed(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.2f} m/s"


def overlay_text(target: float, measured: float | None, v_ref: float | None = None,
                 steer: tuple[float, float] | None = None) -> tuple[str, str]:
    """The viewer's overlay: (left column: labels, right column: values), lines matched;
    ``steer`` (lateral m/s, yaw rate rad/s) for a steering policy."""
    labels = ["target speed", f"measured ({MEAN_SECONDS:g} s mean)", "TG v_ref"]
    values = [_speed(target), _speed(measured), _speed(v_ref)]
    if steer is not None:
        labels += ["lateral speed", "yaw rate"]
        values += [_speed(steer[0]), f"{steer[1]:.2f} rad/s"]
    keys = "up/down: speed, left/right: turn, A/D: side, space: straight, R: reset" if steer is not None \
        else "up/down: speed, R: reset"
    return "\n".join(labels + ["", keys]), "\n".join(values + ["", ""])


def steer_key(key: int, lateral: float, yaw_rate: float, limits: tuple[float, float]) -> tuple[float, float]:
    """The steering command after ``key`` (left/right: yaw rate, A/D: lateral, space: 0), clipped to ``limits``."""
    lat_max, yaw_max = limits
    if key in (KEY_LEFT, KEY_RIGHT):
        yaw_rate = yaw_rate + (YAW_RATE_STEP if key == KEY_LEFT else -YAW_RATE_STEP)
    elif key in (KEY_A, KEY_D):
        lateral = lateral + (LATERAL_STEP if key == KEY_A else -LATERAL_STEP)
    elif key == KEY_SPACE:
        lateral, yaw_rate = 0.0, 0.0
    return round(min(max(lateral, -lat_max), lat_max), 6), round(min(max(yaw_rate, -yaw_max), yaw_max), 6)


class SpeedMeter:
    """Mean of the last ``window`` samples (None before the first)."""

    def __init__(self, window: int):
        self._values: deque[float] = deque(maxlen=max(1, int(window)))

    def add(self, v: float) -> None:
        self._values.append(float(v))

    def clear(self) -> None:
        self._values.clear()

    @property
    def mean(self) -> float | None:
        return sum(self._values) / len(self._values) if self._values else None


class StopOnSigint:
    """While active (``with``), SIGINT sets ``requested`` instead of raising KeyboardInterrupt,
    so the loop can close the viewer and the env; a second SIGINT interrupts as usual. Only in
    the main thread (elsewhere Python cannot install signal handlers; it does nothing)."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def _handler(self, signum, frame):
        self.requested = True
        signal.signal(signal.SIGINT, signal.default_int_handler)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def play(policy_path: str | None, speed: float = 0.6, seconds: float | None = None,
         terrain: tuple[str, int] | None = None) -> int:
    """Runs the viewer until the window closes (0), Ctrl-C (130) or ``seconds`` pass (0); with
    ``terrain`` ((type, level)) on the terrain suite's ground of that type and level, the same
    ground after every reset (the lane is 40 m long: walking off it starts the robot again)."""
    check_display()
    import numpy as np
    import torch

    from hopftrack.evaluate.protocol import check_speeds
    from hopftrack.learn.policy import load_policy
    from hopftrack.render import Viewer

    torch.set_num_threads(1)  # batch-1 inference (see demo.torch_threads)
    policy = load_policy(policy_path)
    lo, hi = policy.config.env.command.speed_range
    state = {"speed": float(check_speeds([speed])[0]), "reset": False, "steer": (0.0, 0.0)}
    steers = policy.config.env.observation.steer
    c = policy.config.env.command
    limits = (max(abs(v) for v in c.lateral_range), max(abs(v) for v in c.yaw_rate_range))
    from hopftrack.env.locomotion import make_env
    from hopftrack.evaluate.protocol import evaluation_env

    ground = {}
    if terrain is not None:
        from hopftrack.evaluate.terrain import suite_ground

        ground = suite_ground()
    env = make_env(evaluation_env(policy, **{"num_envs": 1, "episode.length": 10 ** 9,
                                             "episode.init_joint_noise": 0.0, "physics.nthread": 1} | ground))
    if terrain is not None:
        env.terrain.hold([terrain[0]], [terrain[1]], seed=0)
    env.set_target_speed([state["speed"]])
    obs = env.reset_all()
    model = env.physics.models[0]  # the env's own (with terrain: its ground)

    def key_callback(key: int) -> None:
        if key in (KEY_UP, KEY_DOWN):
            state["speed"] = float(np.clip(state["speed"] + (SPEED_STEP if key == KEY_UP else -SPEED_STEP), lo, hi))
        elif key == KEY_R:
            state["reset"] = True
        elif steers:
            state["steer"] = steer_key(key, *state["steer"], limits)

    meter = SpeedMeter(round(MEAN_SECONDS / env.dt))
    t_end = None if seconds is None else time.monotonic() + seconds
    viewer = None
    stop = StopOnSigint()
    try:
        with stop:
            viewer = Viewer(model, key_callback=key_callback)
            print(f"policy {policy.source}: up/down arrows change the target speed (now {state['speed']:.1f} m/s), "
                  + ("left/right the yaw rate, A/D the lateral speed, space straightens, " if steers else "")
                  + "R resets; close the window or press Ctrl-C to quit", flush=True)
            while viewer.is_running() and not stop.requested and (t_end is None or time.monotonic() < t_end):
                if state["reset"]:
                    state["reset"] = False
                    obs = env.reset_all()
                    meter.clear()
                env.set_target_speed([state["speed"]])
                if steers:
                    env.set_steer(*state["steer"])
                obs, _, terminated, _, info = env.step(policy(obs))
                if terminated[0] or info["time_outs"][0]:  # a fall (or off the lane): the env has reset the robot
                    meter.clear()
                else:
                    meter.add(info["v_robot"][0])
                viewer.show(env.physics.qpos[0], overlay_text(state["speed"], meter.mean, float(info["v_ref"][0]),
                                                              state["steer"] if steers else None))
                viewer.pace(env.dt)
    finally:
        if viewer is not None:
            viewer.close()
        env.close()
    if stop.requested:
        sys.stderr.write("hopftrack play: interrupted: viewer closed\n")
        return 130
    return 0
