"""When an episode ends by a fall (SPEC section 4)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class FallCriteria:
    min_height: float = 0.15  # trunk origin height (m); standing is 0.30
    max_roll: float = 0.8  # rad
    max_pitch: float = 0.8  # rad


def fallen(height, rpy, body_contact, criteria: FallCriteria = FallCriteria()) -> np.ndarray:
    """A fall: trunk too low, roll or pitch too large, or trunk / hip / thigh on the ground."""
    return (
        (height < criteria.min_height)
        | (np.abs(rpy[:, 0]) > criteria.max_roll)
        | (np.abs(rpy[:, 1]) > criteria.max_pitch)
        | np.asarray(body_contact, bool)
    )
