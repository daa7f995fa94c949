"""hopftrack: speed tracking for a quadruped with a policy-modulated Hopf trajectory generator.

Data flows one way: robot -> tg -> env (and rewards) -> learn -> evaluate.
"""

__version__ = "0.1.0"

# registers the Gymnasium id "hopftrack/Go1Speed-v0" (entry-point strings only: imports
# gymnasium, not mujoco, so the CLI can still choose MUJOCO_GL before mujoco is imported)
from hopftrack import env as _env  # noqa: E402,F401
