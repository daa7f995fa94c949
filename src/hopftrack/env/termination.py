"""When an episode ends by a fall: the criteria (a config section) and the test."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from hopftrack.config import Section


class FallCriteria(Section):
    """When an episode ends by a fall."""

    min_height: float = Field(0.15, ge=0.0, le=1.0)
    """trunk origin height (m) below which the robot has fallen (standing: 0.30)"""
    max_roll: float = Field(0.8, gt=0.0, le=3.15)
    """|roll| (rad) above which the robot has fallen"""
    max_pitch: float = Field(0.8, gt=0.0, le=3.15)
    """|pitch| (rad) above which the robot has fallen"""


def fallen(height, rpy, body_contact, criteria: FallCriteria = FallCriteria()) -> np.ndarray:
    """A fall: trunk too low, roll or pitch too large, or trunk / hip / thigh on the ground."""
    return (
        (height < criteria.min_height)
        | (np.abs(rpy[:, 0]) > criteria.max_roll)
        | (np.abs(rpy[:, 1]) > criteria.max_pitch)
        | np.asarray(body_contact, bool)
    )
