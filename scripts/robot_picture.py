"""The README's picture: the default policy at 1.0 m/s, a frame 2.6 s after the start, from the
demo's `track` camera (EGL or OSMesa, headless).

    MUJOCO_GL=egl .venv/bin/python scripts/robot_picture.py docs/robot.png
"""

import sys

import imageio.v2 as imageio
import numpy as np

from hopftrack.evaluate.protocol import run_policy
from hopftrack.learn.policy import load_policy
from hopftrack.render import FrameRenderer

policy = load_policy(None)
qpos = []
run_policy(policy, np.array([1.0]), 3.0, on_step=lambda k, env: qpos.append(env.physics.qpos[0].copy()))
renderer = FrameRenderer(policy.make_env(num_envs=1).robot.model, width=960, height=540, camera="track",
                         shadows=True, what="the picture")
frame = renderer.render(qpos[262])
renderer.close()
imageio.imwrite(sys.argv[1] if len(sys.argv) > 1 else "robot.png", frame)
