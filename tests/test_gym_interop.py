"""The env from outside hopftrack: registration, TimeLimit, rendering, check_env, RecordVideo, SB3.

Headless: the ``rgb_array`` frames come from EGL (conftest sets ``MUJOCO_GL=egl``), the
``human`` mode is checked for its one-line refusal without a display (tests/test_play.py runs
the viewer under Xvfb where Xvfb is installed).
"""

import os
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest

import hopftrack  # noqa: F401  (registers the id)
from hopftrack.env import ENV_ID, EPISODE_STEPS
from hopftrack.env.gym_env import Go1SpeedEnv
from hopftrack.errors import UsageError

SMALL = {"width": 96, "height": 64}  # small frames: fast, and the pictures still differ


def _actions(n, seed=0):
    """A fixed, smooth action sequence (the robot trots and does not fall in 10 s)."""
    t = np.arange(n)[:, None]
    a = 0.2 * np.sin(0.05 * t + np.arange(14)[None, :])
    return a.astype(np.float32)


@pytest.fixture
def no_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def _free_x_display() -> str:
    n = 99
    while os.path.exists(f"/tmp/.X11-unix/X{n}") or os.path.exists(f"/tmp/.X{n}-lock"):
        n += 1
    return f":{n}"


# ------------------------------------------------------------------------------ registration
def test_import_hopftrack_registers_the_id_once_without_mujoco():
    code = (
        "import sys, importlib, gymnasium\n"
        "import hopftrack\n"
        "assert 'mujoco' not in sys.modules, 'import hopftrack imported mujoco'\n"
        f"spec = gymnasium.spec({ENV_ID!r})\n"
        "import hopftrack.env as e\n"
        "e.register(); importlib.reload(e)\n"  # idempotent: no re-registration, no warning
        "print(spec.max_episode_steps, spec.vector_entry_point)\n"
    )
    r = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert r.stdout.split() == ["1000", "hopftrack.env.gym_env:Go1SpeedVectorEnv"]


def test_spec_max_episode_steps_is_the_env_episode_length():
    env = Go1SpeedEnv()
    assert gymnasium.spec(ENV_ID).max_episode_steps == EPISODE_STEPS == env.max_episode_steps == 1000
    env.close()


@pytest.mark.slow
def test_time_limit_wrapper_truncates_on_the_same_step_as_the_env():
    wrapped = gymnasium.make(ENV_ID)
    bare = gymnasium.make(ENV_ID, max_episode_steps=-1)  # gymnasium's way to leave TimeLimit out
    assert isinstance(wrapped, gymnasium.wrappers.TimeLimit)
    assert not isinstance(bare, gymnasium.wrappers.TimeLimit)
    ends = []
    for env in (wrapped, bare):
        env.reset(seed=3, options={"target_speed": 0.6})
        out = []
        for k, a in enumerate(_actions(EPISODE_STEPS)):
            obs, reward, term, trunc, info = env.step(a)
            out.append((obs, reward, term, trunc, info["time_outs"]))
            if term or trunc:
                break
        ends.append(out)
        env.close()
    assert len(ends[0]) == len(ends[1]) == EPISODE_STEPS  # no fall: both run to the limit
    for (o1, r1, te1, tr1, to1), (o2, r2, te2, tr2, to2) in zip(*ends):
        np.testing.assert_array_equal(o1, o2)
        assert (r1, te1, tr1, to1) == (r2, te2, tr2, to2)
    assert ends[0][-1][3] and ends[0][-1][4] and not any(s[3] for s in ends[0][:-1])


def test_make_vec_keeps_the_episode_length():
    # make_vec hands the spec's max_episode_steps (1000) to the vector env: episode_length wins
    for kwargs, length in (({"episode_length": 5}, 5), ({"max_episode_steps": 7}, 7)):
        vec = gymnasium.make_vec(ENV_ID, num_envs=2, nthread=1, **kwargs)
        vec.reset(seed=0)
        for k in range(length):
            _, _, term, trunc, _ = vec.step(np.zeros((2, 14), np.float32))
            assert trunc.all() == (k == length - 1) and not term.any()
        vec.close()


# ------------------------------------------------------------------------------- rendering
@pytest.mark.slow
def test_check_env_passes_with_rgb_array(no_display):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(ENV_ID, render_mode="rgb_array", **SMALL)
    # no display: this instance offers rgb_array only, so check_env renders exactly that
    assert env.unwrapped.metadata["render_modes"] == ["rgb_array"]
    assert Go1SpeedEnv.metadata["render_modes"] == ["rgb_array", "human"]
    assert env.metadata["render_fps"] == 100
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every warning but the deliberate infinite bounds fails
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value")
        check_env(env.unwrapped)
    env.close()


@pytest.mark.slow
def test_rgb_array_frames_show_the_state():
    env = gymnasium.make(ENV_ID, render_mode="rgb_array", **SMALL)
    env.reset(seed=0, options={"target_speed": 0.8})
    first = env.render()
    assert first.shape == (64, 96, 3) and first.dtype == np.uint8
    assert first.std() > 10  # a picture, not a blank buffer
    np.testing.assert_array_equal(env.render(), first)  # same state, same frame
    for a in _actions(60):
        env.step(a)
    later = env.render()
    assert np.abs(later.astype(int) - first).mean() > 1.0  # the robot has moved
    env.reset(seed=0, options={"target_speed": 0.8})
    np.testing.assert_array_equal(env.render(), first)  # back to the same start
    env.close()
    env.close()  # twice is fine
    default = gymnasium.make(ENV_ID, render_mode="rgb_array")
    default.reset(seed=0)
    assert default.render().shape == (360, 640, 3)
    default.close()


@pytest.mark.slow
def test_render_at_episode_end_shows_the_state_the_episode_ended_in():
    short = Go1SpeedEnv(render_mode="rgb_array", episode_length=20, **SMALL)
    long = Go1SpeedEnv(render_mode="rgb_array", episode_length=100, **SMALL)
    for env in (short, long):
        env.reset(seed=5)
    for a in _actions(20):
        *_, trunc_s, _ = short.step(a)
        *_, trunc_l, _ = long.step(a)
    assert trunc_s and not trunc_l
    end = short.render()
    np.testing.assert_array_equal(end, long.render())  # the 20th state, not the next episode's first
    short.step(np.zeros(14, np.float32))  # the next episode goes on from its reset state
    assert np.abs(short.render().astype(int) - end).mean() > 1.0
    short.close()
    long.close()


@pytest.mark.slow
def test_vector_env_renders_one_frame_per_env():
    vec = gymnasium.make_vec(ENV_ID, num_envs=2, nthread=1, render_mode="rgb_array", **SMALL)
    assert vec.metadata["render_modes"] == ["rgb_array"] and vec.render_mode == "rgb_array"
    vec.reset(seed=1, options={"target_speed": [0.3, 1.1]})
    for a in _actions(80):
        vec.step(np.stack([a, -a]))
    frames = vec.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    assert all(f.shape == (64, 96, 3) and f.dtype == np.uint8 for f in frames)
    assert np.abs(frames[0].astype(int) - frames[1]).mean() > 1.0
    vec.close()


@pytest.mark.parametrize("kwargs, match", [
    ({"render_mode": "ansi"}, "renders 'rgb_array' or 'human'"),
    ({"render_mode": "rgb_array", "width": 5000}, "frame size 5000x360"),
    ({"render_mode": "rgb_array", "camera_name": "nope"}, "camera_name 'nope'"),
])
def test_bad_render_options_are_one_line(kwargs, match):
    with warnings.catch_warnings(), pytest.raises(UsageError, match=match) as exc:
        warnings.simplefilter("ignore")  # gymnasium's own warning about the unknown mode
        gymnasium.make(ENV_ID, **kwargs)
    assert "\n" not in str(exc.value)


def test_human_mode_without_a_display_is_one_line(no_display, monkeypatch):
    with pytest.raises(UsageError, match=r"^no display \(DISPLAY / WAYLAND_DISPLAY unset\): render_mode='human'"):
        gymnasium.make(ENV_ID, render_mode="human")
    display = _free_x_display()
    monkeypatch.setenv("DISPLAY", display)  # set, but no X server answers there
    with pytest.raises(UsageError, match=f"cannot open X display '{display}'") as exc:
        gymnasium.make(ENV_ID, render_mode="human")
    assert "\n" not in str(exc.value)


@pytest.mark.slow
def test_record_video_writes_an_mp4(tmp_path):
    import imageio.v2 as imageio

    env = gymnasium.make(ENV_ID, render_mode="rgb_array", width=160, height=96, episode_length=30)
    env = gymnasium.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda e: e == 0,
                                         name_prefix="go1", disable_logger=True)
    env.reset(seed=0)
    steps = 0
    for a in _actions(100):
        steps += 1
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    env.close()
    assert steps == 30
    videos = sorted((tmp_path / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == ["go1-episode-0.mp4"]
    reader = imageio.get_reader(str(videos[0]))
    frames = [f for f in reader]
    assert reader.get_meta_data()["fps"] == 100
    reader.close()
    assert len(frames) == steps + 1  # the reset frame and one per step
    assert frames[0].shape == (96, 160, 3)
    assert np.abs(frames[-1].astype(int) - frames[0]).mean() > 1.0


@pytest.mark.slow
def test_sb3_make_vec_env_and_ppo(no_display):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    # SB3 passes render_mode="rgb_array" to gymnasium.make; 200-step episodes so some end
    vec = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs={"episode_length": 200, **SMALL})
    assert vec.render_mode == "rgb_array"
    model = PPO("MlpPolicy", vec, n_steps=128, batch_size=64, n_epochs=2, seed=0, device="cpu",
                policy_kwargs={"net_arch": [32, 32]}, verbose=0)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=2048)
    assert model.num_timesteps == 2048
    assert any(not torch.equal(b, p) for b, p in zip(before, model.policy.parameters()))
    lengths = [ep["l"] for ep in model.ep_info_buffer]
    assert lengths and max(lengths) <= 200  # episodes end (fall or truncation at 200) and are logged
    assert np.isfinite(model.logger.name_to_value["train/value_loss"])
    images = vec.get_images()
    assert len(images) == 2 and images[0].shape == (64, 96, 3)
    obs = vec.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (2, 14) and np.all(np.abs(action) <= 1.0)
    vec.close()
