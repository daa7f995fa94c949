"""Gymnasium interfaces to :class:`~hopftrack.env.locomotion.LocomotionEnv`.

``Go1SpeedEnv`` is one Go1 (``gymnasium.make("hopftrack/Go1Speed-v0")``);
``Go1SpeedVectorEnv`` is N of them stepped together by MuJoCo's threads
(``gymnasium.make_vec("hopftrack/Go1Speed-v0", num_envs=N)``), with same-step autoreset.
Both keep the numbers of ``LocomotionEnv`` bit for bit: observations are float64, exactly the
rows ``LocomotionEnv.observation()`` returns. Full documentation: ``docs/env.md``.

Observation ``Box(-inf, inf, (58,), float64)``, action ``Box(-1, 1, (14,), float32)`` (values
outside are clipped) and reward: the tables below are appended from their one source,
``hopftrack.env.observation`` and ``hopftrack.env.locomotion``.

The default config's layout; a shipped policy's observation has the channels of its own config
(the default policy's: 60; ``tg.lift_range`` adds the knee lift to the action, 15 values, and to
prev_action), so run a policy in ``Go1SpeedEnv(config=policy.config.env)``
(``hopftrack.learn.policy.load_policy``). With ``env.sensors.estimator`` (the default policy's)
the velocity and height channels are the state estimator's, from the simulated robot's sensors
(docs/sensors.md).

Episodes: v_T drawn uniformly from ``speed_range`` (0-1.5 m/s) at reset unless
``reset(options={"target_speed": v})`` fixes it; ``terminated`` on a fall or a broken (NaN /
exploding) simulation, ``truncated`` after ``episode_length`` (1000) steps. The env counts the
steps itself; the registration's ``max_episode_steps`` (1000) makes ``gymnasium.make`` add a
``TimeLimit`` that truncates on that same step (``hopftrack.env``).

Rendering (``render_mode``): ``"rgb_array"`` returns uint8 (height, width, 3) frames (default
640x360, the ``track`` camera) from :class:`hopftrack.render.FrameRenderer` (EGL / OSMesa
headless); ``"human"`` shows MuJoCo's viewer in real time and needs a display. One frame per
control step: ``metadata["render_fps"]`` = 100.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from hopftrack.env.config import EnvConfig
from hopftrack.env.locomotion import LocomotionEnv
from hopftrack.env.tables import env_tables

__doc__ = __doc__ + "\n" + env_tables()  # generated from the layouts and the reward registry
from hopftrack.config import leaf_fields
from hopftrack.env import EPISODE_STEPS
from hopftrack.env.observation import ACTION_DIM, OBS_DIM
from hopftrack.errors import UsageError
from hopftrack.render import (
    DEFAULT_CAMERA,
    FrameRenderer,
    Viewer,
    available_render_modes,
    check_frame_size,
    display_problem,
)
from hopftrack.robot import CONTROL_DT

try:  # gymnasium >= 1.1
    from gymnasium.vector import AutoresetMode

    _SAME_STEP: Any = AutoresetMode.SAME_STEP
except ImportError:  # pragma: no cover - older gymnasium
    _SAME_STEP = "SameStep"

#: Per-env scalar entries of ``LocomotionEnv.step``'s info passed through to the gym infos.
_SCALAR_INFO = ("v_robot", "v_target", "v_ref", "amplitude", "period", "knee_lift", "tracking_error",
                "yaw", "roll", "pitch", "fell", "time_outs", "v_lateral", "yaw_rate")
#: ... and those of an env with ``env.terrain``.
_TERRAIN_INFO = ("v_ground", "terrain_level")


#: One rendered frame per control step (100 Hz): RecordVideo's videos play in real time.
RENDER_FPS = int(round(1.0 / CONTROL_DT))


def episode_steps(cfg) -> int:
    """The configured episode length (``episode.length``, or ``episode_length`` before the
    configuration got sections)."""
    episode = getattr(cfg, "episode", None)
    return int(episode.length if episode is not None and hasattr(episode, "length") else cfg.episode_length)


def _drop_default_time_limit(options: dict) -> dict:
    """``gymnasium.make_vec`` passes the registered ``max_episode_steps`` (1000) to the vector
    entry point, which would override an episode length given otherwise; that default value is
    dropped here, any other value still sets the episode length."""
    if options.get("max_episode_steps") == EPISODE_STEPS:
        del options["max_episode_steps"]
    return options


def _check_render_mode(cls, render_mode) -> None:
    modes = cls.metadata["render_modes"]
    if render_mode is not None and render_mode not in modes:
        raise UsageError(f"render_mode {render_mode!r}: {cls.__name__} renders "
                         f"{' or '.join(map(repr, modes))} (or None)")


def _check_view(env: LocomotionEnv, render_mode: str, width: int, height: int, camera_name: str) -> None:
    """UsageError (and the env closed) for a frame size or camera the model cannot render."""
    model = env.robot.model
    try:
        check_frame_size(model, width, height, f"render_mode={render_mode!r}")
        try:
            model.camera(camera_name)
        except KeyError:
            raise UsageError(f"camera_name {camera_name!r}: no such camera in the robot's model "
                             f"({', '.join(model.camera(i).name for i in range(model.ncam))})") from None
    except UsageError:
        env.close()
        raise


def single_observation_space(dim: int = OBS_DIM) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, (dim,), np.float64)


def single_action_space(dim: int = ACTION_DIM) -> spaces.Box:
    return spaces.Box(-1.0, 1.0, (dim,), np.float32)


#: Gymnasium-style keyword names for tree fields (the rest: a dotted path, or a unique leaf name).
_ALIASES = {"max_episode_steps": "episode.length", "episode_length": "episode.length"}


def _make_config(config: EnvConfig | None, num_envs: int, overrides: dict) -> EnvConfig:
    """``config`` (default ``EnvConfig()``) with ``num_envs`` and the ``overrides`` applied.

    Keys are dotted paths of the tree (``**{"tg.beta": 0.6}``), a leaf name that is unique in the
    tree (``nthread``, ``c_gain``, ``beta``), ``max_episode_steps`` (``episode.length``) or
    ``reward_mode`` (``"shaping"`` / ``"original"``, i.e. ``reward.shaping``)."""
    cfg = config if config is not None else EnvConfig()
    leaves = [p for p, _ in leaf_fields(EnvConfig)]
    by_name: dict[str, list[str]] = {}
    for p in leaves:
        by_name.setdefault(p.rsplit(".", 1)[-1], []).append(p)
    changes: dict = {"num_envs": num_envs}
    for key, value in overrides.items():
        if key == "reward_mode":
            if value not in ("shaping", "original"):
                raise UsageError(f"reward_mode {value!r}: choose shaping or original")
            key, value = "reward.shaping", value == "shaping"
        if key in _ALIASES:
            if value is None:
                continue
            key = _ALIASES[key]
        if key not in leaves:
            if len(by_name.get(key, [])) != 1:
                raise UsageError(f"unknown environment option {key!r}; give a field of the env config tree, "
                                 f"one of {', '.join(leaves)}")
            key = by_name[key][0]
        changes[key] = value
    return cfg.replace(**changes)


RESET_OPTIONS = ("target_speed", "lateral_speed", "yaw_rate", "terrain")


def _command_options(env: LocomotionEnv, options: dict | None) -> None:
    """Applies ``options["target_speed"]`` and, for a steering config, ``"lateral_speed"`` (m/s) and
    ``"yaw_rate"`` (rad/s) (each a scalar or one per env; a steering option without the other
    is 0), or goes back to drawing the commands; with ``env.terrain``, ``"terrain"``
    (``"TYPE[:LEVEL]"``) holds every env on that ground."""
    options = options or {}
    unknown = sorted(set(options) - set(RESET_OPTIONS))
    if unknown:
        raise UsageError(f"unknown reset option(s) {', '.join(unknown)}; supported: {', '.join(RESET_OPTIONS)}")
    env.clear_target_speed()  # back to commands drawn from env.command at every reset

    def per_env(v):
        try:
            return np.broadcast_to(np.asarray(v, float), (env.num_envs,))
        except (TypeError, ValueError):
            raise UsageError(f"reset option {v!r:.40}: a number or one per env expected") from None
    if options.get("target_speed") is not None:
        env.set_target_speed(per_env(options["target_speed"]))
    if options.get("terrain") is not None:  # "TYPE[:LEVEL]": every env on that ground from now on
        if env.terrain is None:
            raise UsageError("reset option terrain: this env walks on the flat plane; make it with "
                             "the option terrain.types={'stairs': 1, ...} (env.terrain)")
        from hopftrack.env.terrain import parse_terrain

        kind, level = parse_terrain(options["terrain"], "reset option terrain", env.cfg.terrain.levels)
        env.terrain.hold([kind] * env.num_envs, level)
    if options.get("lateral_speed") is not None or options.get("yaw_rate") is not None:
        env.set_steer(per_env(options.get("lateral_speed") or 0.0), per_env(options.get("yaw_rate") or 0.0))


class Go1SpeedEnv(gymnasium.Env):
    """One Go1 tracking a target forward speed with the PMTG architecture (Hopf TG + residuals).

    ``Go1SpeedEnv(config=None, **options)``: ``config`` is an :class:`EnvConfig` (its
    ``num_envs`` is ignored: always 1) and ``options`` override its fields, e.g.
    ``gymnasium.make("hopftrack/Go1Speed-v0", reward_mode="original", episode_length=500)``.
    Physics runs on one thread unless ``nthread`` says otherwise.

    ``reset(seed=None, options=None)``: ``seed`` seeds the env's generator (initial joint noise,
    target speeds); ``options={"target_speed": v}`` fixes v_T (m/s, inside ``speed_range``,
    else :class:`~hopftrack.errors.UsageError`) for the episode, without it v_T is drawn; with
    ``observation.steer``, ``"lateral_speed"`` (m/s) and ``"yaw_rate"`` (rad/s) fix the steering
    command too.

    ``step(action)`` returns ``(obs, reward, terminated, truncated, info)``; on the step that
    ends an episode ``obs`` is that episode's last observation. ``info``: ``reward_terms``
    (dict of the eleven unweighted terms above), ``v_robot``, ``v_target``, ``v_ref``, ``v_lateral``,
    ``yaw_rate``, ``steer_target`` (v_y,c, omega_c),
    ``amplitude`` (A_h', rad), ``period`` (T', s), ``tracking_error`` (|v_R - v_T|), ``yaw``,
    ``roll``, ``pitch``, ``foot_contact`` (4,), ``fell``, ``time_outs``, ``nan_reset``; with
    ``terrain.types`` also ``v_ground`` (the speed along the heading on the ground) and
    ``terrain_level``.
    The layout, action and reward tables are in the module docstring and ``docs/env.md``.

    ``render_mode``: ``"rgb_array"``: ``render()`` returns the current state as uint8
    (``height``, ``width``, 3) seen from ``camera_name`` (default 640x360, ``track``; at most the
    model's 1280x720 offscreen buffer); on the step that ends an episode it shows the state the
    episode ended in, like the returned observation. ``"human"``: MuJoCo's viewer, updated by
    every ``reset`` and ``step`` in real time (100 Hz); without a display the constructor raises
    a one-line UsageError. The class's ``metadata["render_modes"]`` lists both; an instance's
    lists ``"human"`` only where a display opens (so ``check_env`` tries only what works here).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": RENDER_FPS}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, width: int = 640,
                 height: int = 360, camera_name: str = DEFAULT_CAMERA, **options):
        _check_render_mode(type(self), render_mode)
        if render_mode == "human" and display_problem():
            raise UsageError(f"{display_problem()}: render_mode='human' needs one (MuJoCo's viewer); "
                             "use render_mode='rgb_array' for frames")
        options.setdefault("nthread", 1)
        self.config = _make_config(config, 1, options)
        self.env = LocomotionEnv(self.config)
        self.observation_space = single_observation_space(self.env.obs_dim)
        self.action_space = single_action_space(self.env.action_dim)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_modes": available_render_modes()}
        self.width, self.height, self.camera_name = int(width), int(height), camera_name
        self._renderer: FrameRenderer | None = None
        self._viewer: Viewer | None = None
        self._shown_qpos = None  # the state an episode ended in, while the env shows it
        self._before_reset = None
        if render_mode is not None:
            _check_view(self.env, render_mode, self.width, self.height, camera_name)
            self._keep_final_state()

    @property
    def max_episode_steps(self) -> int:
        """Steps after which the env truncates (the configured episode length)."""
        return episode_steps(self.config)

    def _keep_final_state(self) -> None:
        """LocomotionEnv resets an ended episode inside ``step``; to render the state the episode
        ended in (as the returned observation is), the qpos is kept just before the reset."""
        physics = self.env.physics
        set_state = physics.set_state

        def keep_then_set(rows, qpos, qvel):
            self._before_reset = physics.qpos[0].copy()
            set_state(rows, qpos, qvel)

        physics.set_state = keep_then_set

    @property
    def mirror(self):
        """The mirror maps psi_o / psi_a (:class:`~hopftrack.env.mirror.MirrorMaps`)."""
        return self.env.mirror

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.env.rng = self.np_random  # one generator: gymnasium's seeding drives the env
        _command_options(self.env, options)
        obs = self.env.reset_all()
        self._shown_qpos = None
        if self.render_mode == "human":
            self.render()
        return obs[0], {"v_target": float(self.env.target_speed[0])}

    def step(self, action):
        self._before_reset = None
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(action, float).reshape(1, self.env.action_dim))
        term, trunc = bool(terminated[0]), bool(truncated[0])
        self._shown_qpos = None
        if term or trunc:  # LocomotionEnv already began the next episode: report the last obs
            obs = info["final_obs"]
            self._shown_qpos = self._before_reset
        out = {"reward_terms": {k: float(v[0]) for k, v in info["reward_terms"].items()}}
        for k in _SCALAR_INFO + (_TERRAIN_INFO if "v_ground" in info else ()):
            out[k] = info[k][0].item()
        out["foot_contact"] = info["foot_contact"][0].copy()
        out["steer_target"] = info["steer_target"][0].copy()
        out["nan_reset"] = bool(info["nan_resets"] > 0)
        if self.render_mode == "human":
            self.render()
        return obs[0], float(reward[0]), term, trunc, out

    def render(self):
        """``rgb_array``: the frame (uint8, (height, width, 3)); ``human``: updates the viewer
        (sleeping to keep real time) and returns None; no render_mode: warns, returns None."""
        if self.render_mode is None:
            gymnasium.logger.warn("Go1SpeedEnv.render() without a render_mode: pass render_mode='rgb_array' "
                                  "or 'human' to gymnasium.make")
            return None
        qpos = self.env.physics.qpos[0] if self._shown_qpos is None else self._shown_qpos
        model = self.env.physics.models[0]  # the env's own (with terrain: its ground)
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                self._renderer = FrameRenderer(model, self.width, self.height, self.camera_name,
                                               what="render_mode='rgb_array'")
            return self._renderer.render(qpos)
        if self._viewer is None:
            self._viewer = Viewer(model, camera=self.camera_name, what="render_mode='human'")
        if self._viewer.show(qpos):  # False once the user has closed the window
            self._viewer.pace(1.0 / self.metadata["render_fps"])
        return None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        self.env.close()


class Go1SpeedVectorEnv(gymnasium.vector.VectorEnv):
    """N Go1s in one :class:`LocomotionEnv` (MuJoCo threads), as a Gymnasium ``VectorEnv``.

    ``Go1SpeedVectorEnv(num_envs=16, config=None, **options)`` (``options`` override
    :class:`EnvConfig` fields, e.g. ``nthread=2``). Autoreset is same-step
    (``metadata["autoreset_mode"] = AutoresetMode.SAME_STEP``): an env whose episode ends in
    a step is reset in that step; the returned observation is the new episode's first and
    ``infos["final_obs"]`` (object array, ``None`` where no episode ended; mask
    ``infos["_final_obs"]``) holds the last one. The other infos describe the step just taken
    (before any reset) as arrays over envs, each with its ``_key`` mask (all True):
    ``reward_terms`` (dict), the scalar entries of :class:`Go1SpeedEnv`, ``foot_contact``
    (N, 4) and ``nan_reset``.

    ``reset(seed=None, options=None)``: ``seed`` an int; ``options={"target_speed": v}`` with
    ``v`` a scalar or one speed per env fixes v_T (also across autoresets) until the next reset
    without it.

    ``render_mode="rgb_array"``: ``render()`` returns a tuple of N frames (as ``SyncVectorEnv``
    does), each the current state of one env (after same-step autoreset: the new episode's
    first, like the returned observation); ``width``, ``height``, ``camera_name`` as for
    :class:`Go1SpeedEnv`. ``max_episode_steps`` (which ``gymnasium.make_vec`` passes) sets the
    episode length unless it is the registered default 1000 (then the configured length holds).
    """

    metadata = {"autoreset_mode": _SAME_STEP, "render_modes": ["rgb_array"], "render_fps": RENDER_FPS}

    def __init__(self, num_envs: int = 16, config: EnvConfig | None = None,
                 render_mode: str | None = None, width: int = 640, height: int = 360,
                 camera_name: str = DEFAULT_CAMERA, **options):
        _check_render_mode(type(self), render_mode)
        self.config = _make_config(config, int(num_envs), _drop_default_time_limit(options))
        self.env = LocomotionEnv(self.config)
        self.num_envs = self.config.num_envs
        self.single_observation_space = single_observation_space(self.env.obs_dim)
        self.single_action_space = single_action_space(self.env.action_dim)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = render_mode
        self.width, self.height, self.camera_name = int(width), int(height), camera_name
        self._renderer: FrameRenderer | None = None
        if render_mode is not None:
            _check_view(self.env, render_mode, self.width, self.height, camera_name)
        self._all = np.ones(self.num_envs, dtype=bool)

    @property
    def mirror(self):
        return self.env.mirror

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise UsageError("Go1SpeedVectorEnv.reset: seed must be one int (the envs share a generator)")
        super().reset(seed=seed)
        self.env.rng = self.np_random
        _command_options(self.env, options)
        obs = self.env.reset_all()
        return obs, {"v_target": self.env.target_speed.copy(), "_v_target": self._all.copy()}

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(actions, float))
        infos: dict[str, Any] = {
            "reward_terms": dict(info["reward_terms"]),
            "_reward_terms": self._all.copy(),
        }
        infos["reward_terms"].update({f"_{k}": self._all.copy() for k in info["reward_terms"]})
        for k in (*_SCALAR_INFO, "foot_contact", "steer_target", *(_TERRAIN_INFO if "v_ground" in info else ())):
            infos[k], infos[f"_{k}"] = info[k], self._all.copy()
        infos["nan_reset"], infos["_nan_reset"] = terminated & ~info["fell"], self._all.copy()
        if "final_obs" in info:
            final = np.full(self.num_envs, None, dtype=object)
            mask = np.zeros(self.num_envs, dtype=bool)
            for row, i in zip(info["final_obs"], info["final_envs"]):
                final[i] = row
                mask[i] = True
            infos["final_obs"], infos["_final_obs"] = final, mask
        return obs, reward, terminated, truncated, infos

    def render(self):
        """``rgb_array``: a tuple of one frame per env; no render_mode: warns, returns None."""
        if self.render_mode is None:
            gymnasium.logger.warn("Go1SpeedVectorEnv.render() without a render_mode: pass render_mode='rgb_array'")
            return None
        if self.env.terrain is not None:  # each env on its own ground: a renderer per env model
            if not isinstance(self._renderer, list):
                self._renderer = [FrameRenderer(m, self.width, self.height, self.camera_name,
                                                what="render_mode='rgb_array'") for m in self.env.physics.models]
            return tuple(r.render(q) for r, q in zip(self._renderer, self.env.physics.qpos))
        if self._renderer is None:
            self._renderer = FrameRenderer(self.env.robot.model, self.width, self.height, self.camera_name,
                                           what="render_mode='rgb_array'")
        return tuple(self._renderer.render(q) for q in self.env.physics.qpos)

    def close_extras(self, **kwargs):
        for r in (self._renderer if isinstance(self._renderer, list) else [self._renderer]):
            if r is not None:
                r.close()
        self._renderer = None
        self.env.close()

