"""hopftrack: speed tracking for a quadruped with a policy-modulated Hopf trajectory generator.

Data flows one way: robot -> tg -> env (and rewards) -> learn -> evaluate.
"""

__version__ = "0.1.0"
