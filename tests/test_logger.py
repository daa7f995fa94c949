"""``hopftrack train --logger``: TensorBoard (the default) or Weights & Biases through rsl_rl's
writer (the ``wandb`` extra), offline here; a bad value or a missing wandb is one line, before
anything is written."""

import os
import subprocess
import sys

import pytest

from conftest import TINY

ROOT = os.path.join(os.path.dirname(__file__), "..")


def _tiny_argv() -> list[str]:
    argv = []
    for k, v in TINY.items():
        argv += [f"--{k}", ",".join(map(str, v)) if isinstance(v, list) else str(v)]
    return argv


def test_a_bad_logger_is_one_line_and_writes_nothing(cli, tmp_path):
    for value in ("nope", "", "Wandb", "x" * 5000):
        r = cli("train", "--logger", value, "--out", tmp_path / "r")
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "--logger" in r.stderr and len(r.stderr) < 300 and r.stdout == ""
    assert not os.path.exists(tmp_path / "r")


def test_a_bad_logger_in_code_is_a_usage_error():
    from hopftrack.errors import UsageError
    from hopftrack.learn.writers import check_logger

    assert check_logger("tensorboard") == "tensorboard"
    with pytest.raises(UsageError, match="must be one of tensorboard, wandb"):
        check_logger("neptune")


def test_wandb_not_installed_is_one_line_and_writes_nothing(monkeypatch, cli, tmp_path):
    import hopftrack.extras as extras

    monkeypatch.setattr(extras, "find_spec", lambda name: None)
    r = cli("train", "--logger", "wandb", "--out", tmp_path / "r")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "hopftrack[wandb]" in r.stderr
    assert not os.path.exists(tmp_path / "r")


def test_a_wandb_failure_is_one_line(monkeypatch, tmp_path):
    """wandb.init failing (no login, no network) is an EnvironmentFailure of one line."""
    pytest.importorskip("wandb")
    import rsl_rl.utils

    from hopftrack.errors import EnvironmentFailure
    from hopftrack.learn.writers import make_writer

    def refuse(self, log_dir, project_name):
        raise RuntimeError("api_key not configured (no-tty). call wandb.login(key=[your_api_key])\nmore")

    monkeypatch.setattr(rsl_rl.utils.WandbLogWriter, "__init__", refuse)
    with pytest.raises(EnvironmentFailure) as e:
        make_writer("wandb", str(tmp_path / "tb"))
    assert "\n" not in str(e.value) and "api_key not configured" in str(e.value)
    assert "WANDB_MODE=offline" in str(e.value)


@pytest.mark.slow
def test_wandb_offline_logs_rsl_rl_s_tags_beside_tensorboard(tmp_path):
    """A tiny run with ``--logger wandb`` and WANDB_MODE=offline: the W&B run sits in OUT/wandb
    with rsl_rl's tags, our groups and the config, and the TensorBoard files are written too."""
    pytest.importorskip("wandb")
    out = tmp_path / "wb-run"
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src"), WANDB_MODE="offline", WANDB_SILENT="true",
               OMP_NUM_THREADS="1")
    for k in ("WANDB_DIR", "WANDB_PROJECT", "WANDB_API_KEY"):
        env.pop(k, None)
    r = subprocess.run([sys.executable, "-m", "hopftrack", "train", "--logger", "wandb", "--out", str(out),
                        *_tiny_argv()], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    runs = list((out / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(runs) == 1, list((out / "wandb").iterdir())
    data = runs[0].read_bytes()  # protobuf records: the keys are plain bytes in it
    for key in (b"Loss/learning_rate", b"Policy/mean_std", b"Perf/total_fps", b"reward/total", b"train_cfg",
                b"env_cfg", b"hopftrack"):
        assert key in data, key
    assert list((out / "tb").glob("events.out.tfevents.*"))
    assert not (tmp_path / "wandb").exists()  # nothing beside the run folder
