"""When an episode ends by a fall: the criteria (a config section) and the test."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from hopftrack.config import Section
from hopftrack.robot.model import CONTACT_BODIES


class FallCriteria(Section):
    """When an episode ends by a fall."""

    min_height: float = Field(0.15, ge=0.0, le=1.0)
    """trunk origin height (m) below which the robot has fallen (standing: 0.30)"""
    max_roll: float = Field(0.8, gt=0.0, le=3.15)
    """|roll| (rad) above which the robot has fallen"""
    max_pitch: float = Field(0.8, gt=0.0, le=3.15)
    """|pitch| (rad) above which the robot has fallen"""
    thigh_contact: bool = True
    """a thigh touching anything is a fall (the flat floor's criterion: there only a robot on its
    knees touches it). false: only the trunk and the hips count, as legged_gym and walk-these-ways
    terminate on base contact alone: on steps and stairs a thigh brushing an edge is a collision
    (``reward.weights.collision`` charges it), not a fall"""


def fallen(height, rpy, body_contact, criteria: FallCriteria = FallCriteria()) -> np.ndarray:
    """A fall: trunk too low, roll or pitch too large, or trunk / hip / thigh on the ground.
    ``body_contact``: (N,) the bodies that count touching; or (N, 9) each of
    ``robot.model.CONTACT_BODIES``, the thighs counted as ``criteria.thigh_contact`` says."""
    body_contact = np.asarray(body_contact, bool)
    if body_contact.ndim == 2:
        counted = [i for i, b in enumerate(CONTACT_BODIES) if criteria.thigh_contact or not b.endswith("_thigh")]
        body_contact = body_contact[:, counted].any(axis=1)
    return (
        (height < criteria.min_height)
        | (np.abs(rpy[:, 0]) > criteria.max_roll)
        | (np.abs(rpy[:, 1]) > criteria.max_pitch)
        | np.asarray(body_contact, bool)
    )
