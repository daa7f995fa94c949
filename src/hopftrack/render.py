"""Pictures of the simulation: offscreen RGB frames and MuJoCo's interactive viewer.

Used by the Gymnasium env's render modes (``hopftrack.env.gym_env``), ``hopftrack demo --video``
(``hopftrack.evaluate.video``) and ``hopftrack play``. Imports mujoco only when a renderer or a
viewer is created, so the CLI can still choose ``MUJOCO_GL`` first (``video.select_gl_backend``).

``FrameRenderer``: offscreen frames. The OpenGL context is MuJoCo's own choice from ``MUJOCO_GL``
(read once, when mujoco is imported) when that variable is set. When it is unset (mujoco's
default is GLFW, which needs a display) the context is GLFW if a display opens, else EGL, else
OSMesa, tried in this process; so rendering works headless without setting anything. Every
failure is one line (:class:`~hopftrack.errors.UsageError`).

``display_problem()``: ``None`` if a window can be opened here, else why not, in a few words:
it opens the X display itself (``XOpenDisplay``, or ``wl_display_connect`` for Wayland) rather
than trusting ``DISPLAY``, so ``DISPLAY=:99`` with no X server is caught before GLFW fails.

``Viewer``: ``mujoco.viewer.launch_passive`` with both side panels closed and the ``track``
camera; ``show(qpos, texts)`` draws a state (and an overlay), ``close()`` closes the window and
waits for the viewer's threads. The viewer handle's ``set_texts`` waits until the viewer has
drawn the text (about one frame: ~130 ms with Mesa's software renderer here), so a thread of
ours hands it the latest text; the simulation loop never waits for it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import threading
import time
import warnings

import numpy as np

from hopftrack.errors import UsageError

DEFAULT_CAMERA = "track"
_OFF_VALUES = ("disable", "disabled", "off", "false", "0")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return (text.splitlines()[0] if text else type(exc).__name__)[:160]


# ------------------------------------------------------------------------------------ display
def _load(name: str, fallback: str):
    try:
        return ctypes.CDLL(ctypes.util.find_library(name) or fallback)
    except OSError:
        return None


def _x11_opens(display: str) -> bool | None:
    """True / False: whether ``XOpenDisplay(display)`` succeeds; None: libX11 is not installed."""
    lib = _load("X11", "libX11.so.6")
    if lib is None:
        return None
    lib.XOpenDisplay.restype = ctypes.c_void_p
    lib.XOpenDisplay.argtypes = [ctypes.c_char_p]
    lib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    handle = lib.XOpenDisplay(display.encode())
    if not handle:
        return False
    lib.XCloseDisplay(handle)
    return True


def _wayland_connects(name: str) -> bool | None:
    lib = _load("wayland-client", "libwayland-client.so.0")
    if lib is None:
        return None
    lib.wl_display_connect.restype = ctypes.c_void_p
    lib.wl_display_connect.argtypes = [ctypes.c_char_p]
    lib.wl_display_disconnect.argtypes = [ctypes.c_void_p]
    handle = lib.wl_display_connect(name.encode())
    if not handle:
        return False
    lib.wl_display_disconnect(handle)
    return True


def display_problem() -> str | None:
    """None if a window can be opened (or this is not Linux, where we cannot tell cheaply);
    otherwise the reason, e.g. ``"no display: cannot open X display ':99'"``."""
    if not sys.platform.startswith("linux"):
        return None
    x11, wayland = os.environ.get("DISPLAY", ""), os.environ.get("WAYLAND_DISPLAY", "")
    if not x11 and not wayland:
        return "no display (DISPLAY / WAYLAND_DISPLAY unset)"
    tried = []
    if x11:
        ok = _x11_opens(x11)
        if ok is not False:  # it opens, or libX11 is missing and GLFW will say more
            return None
        tried.append(f"cannot open X display {x11!r}")
    if wayland:
        ok = _wayland_connects(wayland)
        if ok is not False:
            return None
        tried.append(f"cannot connect to Wayland display {wayland!r}")
    return "no display: " + " and ".join(tried) + " (no server answers)"


def available_render_modes() -> list[str]:
    """``["rgb_array", "human"]`` where a window can be opened, else ``["rgb_array"]``."""
    return ["rgb_array"] if display_problem() else ["rgb_array", "human"]


# --------------------------------------------------------------------------------- offscreen
def _context_classes(what: str) -> list[tuple[str, object]]:
    """(name, GLContext class) to try in turn."""
    import mujoco

    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen in _OFF_VALUES:
        raise UsageError(f"{what}: rendering is disabled (MUJOCO_GL={chosen!r})")
    if chosen:  # the user's choice, which mujoco made when it was imported
        cls = getattr(mujoco, "GLContext", None)
        if cls is None:
            raise UsageError(f"{what}: mujoco has no OpenGL context for MUJOCO_GL={chosen!r}")
        return [(chosen, cls)]
    names = ([] if display_problem() else ["glfw"]) + ["egl", "osmesa"]
    out = []
    for name in names:
        try:
            module = __import__(f"mujoco.{name}", fromlist=["GLContext"])
            out.append((name, module.GLContext))
        except Exception:  # missing library, or PyOpenGL already bound to another platform
            continue
    if not out:
        raise UsageError(f"{what}: no OpenGL backend can be loaded here (tried {', '.join(names)}); "
                         "install libegl1 libgl1-mesa-dri libosmesa6 (scripts/setup.sh) or set MUJOCO_GL")
    return out


class FrameRenderer:
    """Offscreen RGB frames of ``model`` from one camera: ``render(qpos)`` -> uint8 (height, width, 3).

    The same pipeline as ``mujoco.Renderer`` (``mjv_updateScene`` with default options, the
    offscreen buffer, ``mjr_readPixels``, rows flipped), with the context chosen as the module
    docstring says. ``shadows`` off by default: with Mesa's software renderer they make a frame
    several times slower (floor reflections stay on). ``what`` starts every error message.
    """

    def __init__(self, model, width: int = 640, height: int = 360, camera: str | int = DEFAULT_CAMERA,
                 shadows: bool = False, what: str = "render"):
        import mujoco

        self._mj = mujoco
        self.model, self.width, self.height, self.shadows = model, int(width), int(height), shadows
        self.backend = None
        check_frame_size(model, self.width, self.height, what)
        self.camera = mujoco.MjvCamera()
        if camera in (-1, None):
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
            mujoco.mjv_defaultFreeCamera(model, self.camera)
        else:
            cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) if isinstance(camera, str) else int(camera)
            if not 0 <= cam_id < model.ncam:
                raise UsageError(f"{what}: no camera {camera!r} in the model")
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            self.camera.fixedcamid = cam_id
        self._data = mujoco.MjData(model)
        self._option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._gl = self._con = None
        errors = []
        for name, cls in _context_classes(what):
            try:
                self._open(cls)
                self.backend = name
                break
            except Exception as exc:  # this backend cannot create a context here: the next one
                self._free()
                errors.append(f"{name}: {_first_line(exc)}")
        if self.backend is None:
            raise UsageError(f"{what}: cannot create an offscreen renderer ({'; '.join(errors)})")
        self._scene = mujoco.MjvScene(model, maxgeom=10000)

    def _open(self, cls) -> None:
        mj = self._mj
        # a subclass without __del__ (as mujoco.Renderer does): this renderer frees the context
        # itself, and a context left for process exit is not freed after GLFW has terminated
        owned = type(f"_Owned{cls.__name__}", (cls,), {"__del__": lambda self: None}) if isinstance(cls, type) else cls
        self._gl = owned(self.width, self.height)
        self._gl.make_current()
        self._con = mj.MjrContext(self.model, mj.mjtFontScale.mjFONTSCALE_150.value)
        mj.mjr_setBuffer(mj.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)

    def render(self, qpos) -> np.ndarray:
        """The frame of the state with these joint positions (kinematics only: ``mj_forward``)."""
        mj = self._mj
        if self._con is None:
            raise RuntimeError("FrameRenderer.render after close()")
        self._data.qpos[:] = qpos
        mj.mj_forward(self.model, self._data)
        mj.mjv_updateScene(self.model, self._data, self._option, None, self.camera,
                           mj.mjtCatBit.mjCAT_ALL.value, self._scene)
        self._scene.flags[mj.mjtRndFlag.mjRND_SHADOW] = self.shadows
        self._gl.make_current()
        mj.mjr_render(self._rect, self._scene, self._con)
        frame = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mj.mjr_readPixels(frame, None, self._rect, self._con)
        return np.ascontiguousarray(frame[::-1])

    def _free(self) -> None:
        if self._con is not None:
            try:
                with self._gl.as_current():
                    self._con.free()
            except Exception:  # pragma: no cover - a context that is already gone
                pass
        if self._gl is not None:
            try:
                self._gl.free()
            except Exception:  # pragma: no cover
                pass
        self._gl = self._con = None

    def close(self) -> None:
        """Frees the OpenGL context; safe to call twice."""
        self._free()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):  # pragma: no cover - a renderer dropped without close()
        if sys.is_finalizing():  # the process is ending (GLFW may be terminated already): nothing to free
            return
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # GLFW reports a context that is already gone
            try:
                self._free()
            except Exception:
                pass


def check_frame_size(model, width: int, height: int, what: str = "render") -> None:
    """UsageError unless 1 <= width, height <= the model's offscreen buffer (``<global offwidth>``)."""
    w, h = model.vis.global_.offwidth, model.vis.global_.offheight
    if not (1 <= width <= w and 1 <= height <= h):
        raise UsageError(f"{what}: frame size {width}x{height} must be between 1x1 and the model's "
                         f"offscreen buffer {w}x{h}")


# ------------------------------------------------------------------------------------ viewer
class Viewer:
    """MuJoCo's passive viewer showing states the caller sets, in real time if it calls ``pace``.

    Opens only where ``display_problem()`` finds none (else one-line UsageError, ``what``
    needs a display), with both side panels closed and the ``camera`` (default ``track``).
    ``key_callback(keycode)`` runs on the viewer's thread (GLFW key codes).
    """

    def __init__(self, model, camera: str | None = DEFAULT_CAMERA, key_callback=None, what: str = "the viewer"):
        problem = display_problem()
        if problem:
            raise UsageError(f"{problem}: {what} needs one; "
                             "use `hopftrack demo --video out.mp4` for an offscreen video instead")
        import mujoco
        import mujoco.viewer

        self._mj = mujoco
        self.model = model
        self.data = mujoco.MjData(model)
        before = set(threading.enumerate())
        self.handle = mujoco.viewer.launch_passive(model, self.data, key_callback=key_callback,
                                                   show_left_ui=False, show_right_ui=False)
        self._threads = [t for t in threading.enumerate() if t not in before]
        if camera is not None:
            with self.handle.lock():
                self.handle.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
                self.handle.cam.fixedcamid = model.camera(camera).id
        self._next = None
        self._texts = self._texts_sent = None
        self._closing = False
        self._texts_changed = threading.Condition()
        self._texts_thread = threading.Thread(target=self._push_texts, name="hopftrack-viewer-texts", daemon=True)
        self._texts_thread.start()

    def _push_texts(self) -> None:
        font, grid = self._mj.mjtFontScale.mjFONTSCALE_150, self._mj.mjtGridPos.mjGRID_TOPLEFT
        while True:
            with self._texts_changed:
                self._texts_changed.wait_for(lambda: self._closing or self._texts != self._texts_sent)
                if self._closing:
                    return
                texts = self._texts_sent = self._texts
            self.handle.set_texts((font, grid, texts[0], texts[1]))  # waits for the viewer to draw it

    def is_running(self) -> bool:
        return self.handle.is_running()

    def show(self, qpos, texts: tuple[str, str] | None = None) -> bool:
        """Draws the state with these joint positions and, if given, ``texts`` = (left column,
        right column) in the top-left corner. False once the window has been closed."""
        if not self.handle.is_running():
            return False
        with self.handle.lock():
            self.data.qpos[:] = qpos
            self._mj.mj_forward(self.model, self.data)
        if texts is not None:
            with self._texts_changed:
                self._texts = (str(texts[0]), str(texts[1]))
                self._texts_changed.notify()
        self.handle.sync()
        return True

    def pace(self, dt: float, max_lag: float = 0.1) -> None:
        """Sleeps so that successive calls are ``dt`` apart on average (real time): a late call
        is made up by shorter sleeps after it, but a backlog over ``max_lag`` s is dropped."""
        now = time.monotonic()
        if self._next is None or now - self._next > max_lag:
            self._next = now
        self._next += dt
        delay = self._next - now
        if delay > 0:
            time.sleep(delay)

    def close(self, timeout: float = 5.0) -> None:
        """Closes the window and waits (up to ``timeout`` s) for the viewer's threads; safe twice."""
        with self._texts_changed:
            self._closing = True
            self._texts_changed.notify()
        self.handle.close()
        for t in (*self._threads, self._texts_thread):
            if t is not threading.current_thread() and t.is_alive():
                t.join(timeout)
