"""Waypoint paths and a pure-pursuit follower that turns them into (v_x, v_y, yaw rate) commands.

A path is a polyline (M, 2) in the world frame, densely sampled (every ``STEP`` m) from lines and
arcs. The follower reads the pose a robot would have (its odometry: the state estimator's
velocity integrated along the IMU's yaw) and steers to a point ``lookahead`` ahead on the path
(Coulter's pure pursuit): with ``alpha`` the bearing of that point in the trunk frame and ``L``
its distance, the curvature ``kappa = 2 sin(alpha) / L`` gives the yaw rate ``omega = v kappa``;
the speed drops where ``|omega|`` would exceed the largest yaw rate. The score uses the true
pose: the cross-track error is the distance from the trunk to the path.

=====================  =========================================================================
course                 shape
=====================  =========================================================================
``course``             20 m: 5 m straight, a 90-degree left turn (r 1 m), 3 m, a 90-degree right
                       turn (r 1 m), 3 m, a U-turn to the left (r 1 m), 2.7 m back
``circle``             one lap of a circle of radius 2 m, counter-clockwise (12.6 m)
=====================  =========================================================================
"""

from __future__ import annotations

import numpy as np

#: Spacing of a path's points (m).
STEP = 0.02


def _line(start, heading, length):
    n = max(int(np.ceil(length / STEP)), 1)
    s = np.linspace(0.0, length, n + 1)[1:]
    return start + s[:, None] * np.array([np.cos(heading), np.sin(heading)]), heading


def _arc(start, heading, radius, angle):
    """An arc of ``radius`` turning by ``angle`` (rad, + = left) from ``start`` at ``heading``."""
    n = max(int(np.ceil(abs(angle) * radius / STEP)), 1)
    side = np.sign(angle)
    centre = start + radius * np.array([np.cos(heading + side * np.pi / 2), np.sin(heading + side * np.pi / 2)])
    a0 = heading - side * np.pi / 2
    a = a0 + np.linspace(0.0, angle, n + 1)[1:]
    return centre + radius * np.stack([np.cos(a), np.sin(a)], axis=1), heading + angle


def build_path(pieces) -> np.ndarray:
    """The polyline (M, 2) of ``pieces``: ("line", length m) or ("arc", radius m, angle deg, + = left),
    from (0, 0) heading +x."""
    pts, p, h = [np.zeros((1, 2))], np.zeros(2), 0.0
    for piece in pieces:
        seg, h = _line(p, h, piece[1]) if piece[0] == "line" else _arc(p, h, piece[1], np.radians(piece[2]))
        pts.append(seg)
        p = seg[-1]
    return np.concatenate(pts)


#: The fixed courses (name -> pieces).
COURSES = {
    "course": (("line", 5.0), ("arc", 1.0, 90.0), ("line", 3.0), ("arc", 1.0, -90.0), ("line", 3.0),
               ("arc", 1.0, 180.0), ("line", 2.7)),
    "circle": (("arc", 2.0, 360.0),),
}


def path_length(path: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def cross_track(path: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Distance (m) from each point ``xy`` (..., 2) to the polyline ``path`` (M, 2)."""
    a, b = path[:-1], path[1:]
    ab = b - a
    p = np.asarray(xy, dtype=np.float64)[..., None, :]
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12), 0.0, 1.0)
    d = p - (a + t[..., None] * ab)
    return np.sqrt(np.min(np.sum(d * d, axis=-1), axis=-1))


class PurePursuit:
    """One follower per robot on the same ``path``: :meth:`command` from each robot's pose
    estimate. ``speed`` m/s, ``lookahead`` m, ``max_yaw_rate`` rad/s, ``goal_tolerance`` m (the
    robot has finished when its estimate is this close to the path's end, having passed its
    last ``lookahead``); a finished robot is commanded to stand. ``speed`` may differ per robot."""

    def __init__(self, path: np.ndarray, n: int, speed: float, lookahead: float = 0.5, max_yaw_rate: float = 1.5,
                 goal_tolerance: float = 0.25):
        self.path, self.lookahead = path, float(lookahead)
        self.speed = np.broadcast_to(np.asarray(speed, dtype=np.float64), (n,))
        self.max_yaw_rate, self.goal_tolerance = float(max_yaw_rate), float(goal_tolerance)
        self.index = np.zeros(n, dtype=np.int64)  # progress along the path (closest point so far)
        self.finished = np.zeros(n, bool)
        self._ahead = max(int(round(self.lookahead / STEP)), 1)

    def command(self, xy: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(v_x (n,), yaw rate (n,)) for the robots at ``xy`` (n, 2) heading ``yaw`` (n,)."""
        path, m = self.path, len(self.path)
        window = np.clip(self.index[:, None] + np.arange(0, 4 * self._ahead)[None, :], 0, m - 1)
        d = np.linalg.norm(path[window] - xy[:, None, :], axis=-1)
        self.index = window[np.arange(len(xy)), np.argmin(d, axis=1)]
        goal = np.minimum(self.index + self._ahead, m - 1)
        rel = path[goal] - xy
        c, s = np.cos(yaw), np.sin(yaw)
        fwd, left = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
        dist = np.maximum(np.hypot(fwd, left), 1e-6)
        kappa = 2.0 * left / (dist * dist)  # 2 sin(alpha) / L
        near_end = self.index >= m - 1 - self._ahead
        self.finished |= near_end & (np.linalg.norm(path[-1] - xy, axis=1) < self.goal_tolerance)
        v = self.speed.copy()
        v = np.where(near_end, np.minimum(v, np.maximum(np.linalg.norm(path[-1] - xy, axis=1), 0.2)), v)
        w = v * kappa
        too_fast = np.abs(w) > self.max_yaw_rate
        v = np.where(too_fast, self.max_yaw_rate / np.maximum(np.abs(kappa), 1e-9), v)
        w = np.clip(w, -self.max_yaw_rate, self.max_yaw_rate)
        v = np.where(self.finished, 0.0, v)
        w = np.where(self.finished, 0.0, w)
        return v, w
