"""``hopftrack play``: the policy walking in MuJoCo's interactive viewer, speed set from the keyboard.

Keys (in the viewer window): up / down arrow: target speed +- 0.1 m/s (clipped to 0.2-1.2);
R: reset the robot. The simulation runs in real time (100 Hz control), one env; a fall resets it.
Needs a display: on Linux without DISPLAY or WAYLAND_DISPLAY it says so in one line (exit 2).
"""

from __future__ import annotations

import os
import sys
import time

from hopftrack.errors import UsageError

KEY_UP, KEY_DOWN, KEY_R = 265, 264, 82  # GLFW key codes
SPEED_STEP = 0.1


def check_display() -> None:
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError("no display (DISPLAY / WAYLAND_DISPLAY unset): the viewer needs one; "
                         "use `hopftrack demo --video out.mp4` for an offscreen video instead")


def play(policy_path: str | None, speed: float = 0.6, seconds: float | None = None) -> int:
    check_display()
    import dataclasses

    import mujoco
    import mujoco.viewer
    import numpy as np
    import torch

    from hopftrack.env.config import EnvConfig
    from hopftrack.env.locomotion import LocomotionEnv
    from hopftrack.evaluate.protocol import check_speeds
    from hopftrack.learn.policy import load_policy

    torch.set_num_threads(1)  # batch-1 inference (see demo.torch_threads)
    policy = load_policy(policy_path)
    lo, hi = 0.2, 1.2
    state = {"speed": float(check_speeds([speed])[0]), "reset": False}
    tc = policy.config
    cfg = dataclasses.replace(
        EnvConfig(reward_mode="shaping" if tc.shaping else "original", scaling=tc.scaling,
                  residual_scale=tc.residual_scale, c_from=tc.c_from),
        num_envs=1, episode_length=10 ** 9, init_joint_noise=0.0, nthread=1)
    env = LocomotionEnv(cfg)
    env.set_target_speed([state["speed"]])
    obs = env.reset_all()
    model = env.robot.model
    data = mujoco.MjData(model)

    def key_callback(key: int) -> None:
        if key in (KEY_UP, KEY_DOWN):
            state["speed"] = float(np.clip(state["speed"] + (SPEED_STEP if key == KEY_UP else -SPEED_STEP), lo, hi))
            print(f"target speed {state['speed']:.1f} m/s", flush=True)
        elif key == KEY_R:
            state["reset"] = True

    print(f"policy {policy.source}: up/down arrows change the target speed (now {state['speed']:.1f} m/s), "
          "R resets, close the window to quit", flush=True)
    t_end = None if seconds is None else time.monotonic() + seconds
    try:
        with mujoco.viewer.launch_passive(model, data, key_callback=key_callback) as viewer:
            with viewer.lock():
                viewer.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
                viewer.cam.fixedcamid = model.camera("track").id
            next_t = time.monotonic()
            while viewer.is_running() and (t_end is None or time.monotonic() < t_end):
                if state["reset"]:
                    state["reset"] = False
                    obs = env.reset_all()
                env.set_target_speed([state["speed"]])
                obs, _, _, _, _ = env.step(policy(obs))
                with viewer.lock():
                    data.qpos[:] = env.physics.qpos[0]
                    mujoco.mj_forward(model, data)
                viewer.sync()
                next_t += env.dt
                delay = next_t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                else:
                    next_t = time.monotonic()
    finally:
        env.close()
    return 0
