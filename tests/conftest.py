import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def robot():
    from hopftrack.robot import load_robot

    return load_robot()
