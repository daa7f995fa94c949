import os

import pytest
from hypothesis import settings

# the property-based tests draw the same examples on every run (deterministic tests; CI fails
# only on a change, never on a draw)
settings.register_profile("hopftrack", derandomize=True)
settings.load_profile("hopftrack")

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def robot():
    from hopftrack.robot import load_robot

    return load_robot()


class CliResult:
    def __init__(self, code, out, err):
        self.returncode, self.stdout, self.stderr = code, out, err


@pytest.fixture
def cli(capsys):
    """Runs ``hopftrack.cli.main(argv)`` in-process; returns returncode, stdout, stderr."""
    from hopftrack import cli as _cli

    def run(*args):
        capsys.readouterr()
        code = _cli.main([str(a) for a in args])
        out, err = capsys.readouterr()
        return CliResult(code, out, err)

    return run


#: A training run of two tiny iterations (dotted paths of the config tree).
TINY = {"steps": 2 * 16 * 8, "env.num_envs": 16, "env.physics.nthread": 1, "ppo.num_steps_per_env": 8,
        "ppo.num_mini_batches": 2, "ppo.num_learning_epochs": 2, "policy.hidden_dims": [32, 32],
        "runner.torch_threads": 1, "runner.save_every": 1}


def tiny_config(**kw):
    """TrainConfig of a tiny run; ``kw``: dotted paths (``**{"env.tg.beta": 0.6}``) or top-level fields."""
    from hopftrack.learn.config import TrainConfig

    return TrainConfig.build({}, TINY | kw)


@pytest.fixture(scope="session")
def tiny_policy(tmp_path_factory):
    """A policy folder trained here for two tiny iterations (shared by the tests that need one)."""
    from hopftrack.learn.trainer import Trainer

    out = tmp_path_factory.mktemp("tiny")
    t = Trainer(tiny_config(), str(out), quiet=True)
    try:
        t.train()
    finally:
        t.close()
    return str(out / "policy")


@pytest.fixture(scope="module")
def export_dir(tiny_policy, tmp_path_factory):
    """An export folder (``hopftrack export --out``) of the tiny policy, one per test module."""
    from hopftrack import cli

    out = str(tmp_path_factory.mktemp("export") / "ctl")
    assert cli.main(["export", "--policy", tiny_policy, "--out", out]) == 0
    return out
