"""hopftrack: speed tracking for a quadruped with a policy-modulated Hopf trajectory generator.

Data flows one way: robot -> control (TG, controller core) -> env (and rewards) -> learn -> evaluate
-> deploy (docs/ARCHITECTURE.md).
"""

from hopftrack.version import __version__  # noqa: F401

# registers the Gymnasium id "hopftrack/Go1Speed-v0" (entry-point strings only: imports
# gymnasium, not mujoco, so the CLI can still choose MUJOCO_GL before mujoco is imported)
from hopftrack import env as _env  # noqa: E402,F401
