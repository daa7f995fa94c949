"""Offscreen video of a run: the recorded qpos of one env, rendered with ``mujoco.Renderer``.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` once, when ``mujoco`` is first imported.
``select_gl_backend()`` must therefore run before anything imports mujoco: if ``MUJOCO_GL`` is
unset it tries EGL (GPU or Mesa's software EGL) in a child process, then OSMesa, and sets
``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``) to the first that can create a renderer. The CLI does
this before its lazy imports. The MP4 (H.264, yuv420p) is written by imageio's ffmpeg to
``<name>.tmp.mp4`` and moved into place with ``os.replace``. The frames come from
:class:`hopftrack.render.FrameRenderer`, which the Gymnasium env's ``rgb_array`` mode uses too.
"""

from __future__ import annotations

import os
import subprocess
import sys

from hopftrack.errors import UsageError
from hopftrack.files import writable_file

BACKENDS = ("egl", "osmesa")
_PROBE = ("import mujoco; r = mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 16, 16); "
          "r.render(); r.close()")


def _probe(backend: str, timeout: float = 60.0) -> bool:
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=timeout)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


#: MUJOCO_GL values MuJoCo accepts on Linux (mujoco/rendering/classic/gl_context.py); any other
#: value makes ``import mujoco`` raise.
KNOWN_GL = ("", "egl", "osmesa", "glfw", "glx", "enable", "enabled", "on", "true", "1",
            "disable", "disabled", "off", "false", "0")


def check_gl_variable() -> None:
    """A ``MUJOCO_GL`` MuJoCo would refuse is one line, exit 1 (the environment), before any work."""
    import platform

    from hopftrack.errors import EnvironmentFailure

    value = os.environ.get("MUJOCO_GL", "").strip().lower()
    known = KNOWN_GL + {"Windows": ("wgl",), "Darwin": ("cgl",)}.get(platform.system(), ())
    if value not in known:
        raise EnvironmentFailure(f"the environment variable MUJOCO_GL={os.environ['MUJOCO_GL']!r} is not an OpenGL "
                                 "backend MuJoCo knows (egl, osmesa, glfw, glx); unset it or set one of these")


def select_gl_backend() -> str:
    """Returns the offscreen backend to use (and sets MUJOCO_GL); UsageError if none works."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        return chosen  # the user's (or the test harness's) choice
    if "mujoco" in sys.modules:  # too late to choose: mujoco has picked its backend already
        return "default"
    for backend in BACKENDS:
        if _probe(backend):
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
    raise UsageError("--video: no offscreen OpenGL backend works here (tried EGL and OSMesa); "
                     "install libegl1 libgl1-mesa-dri libosmesa6 (scripts/setup.sh) or set MUJOCO_GL")


def check_video_path(path: str) -> str:
    return writable_file(path, "--video", ".mp4")


def frame_count(seconds: float, fps: int) -> int:
    """Frames of a video of a ``seconds`` long run at ``fps``."""
    return max(1, int(round(seconds * fps)))


def frame_steps(steps: int, dt: float, fps: int) -> list[int]:
    """Control-step indices (0-based, state after that step) shown in each frame."""
    n = frame_count(steps * dt, fps)
    return [min(steps - 1, max(0, int(round((j + 1) / fps / dt)) - 1)) for j in range(n)]


def render_video(model, qpos, path: str, dt: float, fps: int = 30, width: int = 640, height: int = 360,
                 camera: str = "track", shadows: bool = False, progress: bool = True) -> int:
    """Renders the (steps, nq) qpos trajectory (one row per control step of ``dt``) and writes
    an MP4 at ``fps``, with a progress bar on stderr (frames, frames/s) when ``progress``.
    Returns the number of frames written. The frames come from
    :class:`hopftrack.render.FrameRenderer` (shadows off by default: with Mesa's software
    renderer they make a frame ~2.5x slower; floor reflections stay on)."""
    import imageio.v2 as imageio
    from tqdm import tqdm

    from hopftrack.render import FrameRenderer

    renderer = FrameRenderer(model, width=width, height=height, camera=camera, shadows=shadows, what="--video")
    root, ext = os.path.splitext(path)
    tmp = f"{root}.tmp{ext}"
    n = 0
    try:
        writer = imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", quality=7,
                                    pixelformat="yuv420p", macro_block_size=8)
        frames = frame_steps(len(qpos), dt, fps)
        bar = tqdm(total=len(frames), unit="frame", desc=f"rendering {os.path.basename(path)}", leave=False,
                   disable=not progress)
        try:
            for k in frames:
                writer.append_data(renderer.render(qpos[k]))
                n += 1
                bar.update(1)
        finally:
            bar.close()
            writer.close()
        os.replace(tmp, path)
    except OSError as exc:  # no space left, a folder removed meanwhile, ...: one line (exit 2)
        from hopftrack.files import WriteError

        raise WriteError(f"cannot write {path!r}: {exc.strerror or exc}") from None
    finally:
        renderer.close()
        if os.path.exists(tmp):
            os.remove(tmp)
    return n
