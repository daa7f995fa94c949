"""Terrain: a lane of uneven ground per env, a terrain type and a difficulty level per env, and
the curriculum that moves each env to harder ground as it succeeds (legged_gym's
``terrain_levels``).

Off by default (``env.terrain.types`` empty: the flat plane, every number as before). On, the robot
model gets a heightfield geom (``hopftrack_terrain``) and a pool of box geoms in place of the
floor plane (``hopftrack.robot.model._add_ground``), and each env its own ``MjModel`` copy whose
ground is the env's own, drawn anew at every reset:

* the ground is a lane along +x (the direction the robot walks): it covers x in
  [-``BACK``, ``length``] and y in [-``width``/2, ``width``/2]; the first ``start_pad`` metres
  ahead of the start are flat at height 0 (the robot starts standing at the origin, as on the
  plane);
* each env has a type (a share of the envs per type, as legged_gym's terrain columns) and a level
  ``0 .. levels - 1``; the difficulty is ``d = (level + 1) / levels`` and each type's function
  (the registry :data:`TERRAIN_TYPES`) makes its ground at ``d``:

========  ===============================================================================
type      ground at difficulty d
========  ===============================================================================
flat      height 0
slope     slopes of ``d * slope_max`` degrees, up and down, sections of 3-6 m between 1-2 m flats
rough     uniform height noise in [0, ``d * roughness_max``] on a 0.1 m grid (bilinear between)
steps     flat blocks 1-2 m long whose heights move by +-``d * step_max`` (a step up or down)
stairs    4-8 steps of riser ``lerp(stair_riser, d)`` and tread in ``stair_tread``, up then down
          (or down then up), 1.5-2.5 m landings
========  ===============================================================================

* every type but rough ground is a profile along x (the same across the lane) made of box geoms,
  one per piece (exact edges, one contact per foot; a slope is a tilted box); rough ground is the
  heightfield on a ``resolution`` grid. What a lane does not use is parked below the ground or
  does not collide;
* the curriculum (``curriculum``): at the end of an episode an env that walked at least
  ``promote_fraction`` of its commanded distance (and was commanded at least
  ``PROMOTE_MIN_DISTANCE``) goes one level up, even if it fell after that; one that fell before,
  or walked less than half that, goes one down; both distances count past the start pad, on the
  uneven ground only (a slow episode is not promoted for walking the pad); past the top level it
  draws a random level (so the top envs do not forget the easier ground; legged_gym's rule, with
  the commanded distance in place of the lane's length). The commanded distance is the whole
  episode's: what was commanded until the episode ended plus the last target speed over the steps
  it had left (legged_gym's ``|v_c| x episode length``), so an episode that falls at the first
  riser is not promoted for having walked, until then, what it was commanded until then; with
  ``speed_cap`` the target speeds drawn on an uneven lane shrink with its difficulty, to
  ``speed_cap`` at the top level; with ``speed_max`` a type's lanes draw their targets from a
  lower range at every level (a fast draw on stairs is a fall at any riser, which would hold its
  lanes at level 0);
* "height" is relative to the ground under the trunk (:meth:`Terrain.height_at`): the critic's
  base height and the fall criterion's read it; the robot's own estimator measures it from the
  stance feet, as on flat ground. The reward's roll and pitch (``R_roll``, ``R_pitch``) are the
  trunk's relative to the ground's mean plane (:meth:`Terrain.tilt`): standing square on a slope
  costs nothing; ``info["v_ground"]`` is the speed along the heading on the ground
  (:meth:`Terrain.ground_speed`), what the terrain suite scores;
* leaving the lane (0.5 m from its edge) ends an episode as a time-out, not a fall.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np
from pydantic import Field, field_validator, model_validator

from hopftrack.config import Section

#: Metres of ground behind the start; the lowest and highest ground height (m) the heightfield holds.
BACK = 1.5
HEIGHT_RANGE = (-2.0, 2.0)
#: An episode must have been commanded at least this distance (m) past the start pad for its
#: success to promote it.
PROMOTE_MIN_DISTANCE = 1.0
#: How close (m) to the lane's edge the trunk may come before the episode ends as a time-out.
EDGE_MARGIN = 0.5
#: Where the boxes a lane does not use wait (m, far below any ground).
PARKED_Z = -10.0
#: A padded knot's x (m, beyond any lane), and the shift between envs' rows in a joint search.
PAD_X, ROW_SHIFT = 1e5, 1e6
#: Thickness (m) of a sloped piece's box.
SLOPE_BOX = 0.5
#: Half the window (m) over which the ground's mean grade is measured (:meth:`Terrain.grade`).
GRADE_HALF_WINDOW = 0.3
#: The rough ground's noise grid (m).
ROUGH_CELL = 0.1
#: The least elevation range (m) a lane's heightfield is given (a flat field still has a top).
FIELD_MIN_ELEVATION = 1e-3


def level_change(distance, commanded, fell, promote_fraction: float, pad=0.0) -> np.ndarray:
    """The curriculum's verdict on finished episodes (int array: +1 up, 0 stay, -1 down), on the
    lane's uneven ground, past the ``pad`` (m) of flat ground ahead of the start: up when the
    ``distance`` walked there (m) is at least ``promote_fraction`` of what the whole episode
    commanded there (``commanded`` less the pad, and that at least ``PROMOTE_MIN_DISTANCE``), even
    after a fall; down when it fell before that, or walked less than half of that fraction. (Counted
    from the start, a slow episode was promoted for walking the flat pad: at 0.2 m/s for 10 s the
    1 m pad is half of the 2 m commanded.)"""
    pad = np.asarray(pad, float)
    distance = np.maximum(np.asarray(distance, float) - pad, 0.0)
    commanded = np.maximum(np.asarray(commanded, float) - pad, 0.0)
    fell = np.asarray(fell, bool)
    f = promote_fraction
    up = (commanded >= PROMOTE_MIN_DISTANCE) & (distance >= f * commanded)
    down = ~up & (fell | ((commanded >= PROMOTE_MIN_DISTANCE) & (distance < 0.5 * f * commanded)))
    return up.astype(np.int64) - down.astype(np.int64)


def _per_type(values: dict, ok, message: str) -> dict:
    """``values`` (terrain type -> number) if every key is a terrain type and every value finite
    and ``ok``; else ValueError (``message`` formatted with the type and the value)."""
    for name, x in values.items():
        if name not in TERRAIN_TYPES:
            raise ValueError(f"unknown terrain type {name!r}; choose from {', '.join(TERRAIN_TYPES)}")
        if not (np.isfinite(x) and ok(x)):
            raise ValueError(message.format(name, x))
    return values


class TerrainConfig(Section):
    """Uneven ground (``hopftrack.env.terrain``; off: the flat plane)."""

    types: dict[str, float] = {}
    """terrain type -> share of the envs, e.g. {"slope": 1, "rough": 1, "stairs": 1} (types: flat, slope, rough,
    steps, stairs; empty: the flat plane)"""
    levels: int = Field(10, ge=1, le=100)
    """difficulty levels per type: level k has difficulty (k + 1) / levels"""
    init_level: int = Field(0, ge=0, le=99)
    """each env starts at a level drawn from 0 .. init_level"""
    curriculum: bool = True
    """move an env one level up when it walks promote_fraction of the distance its whole episode is
    commanded, one down when it falls before that or walks less than half of it (both past the
    start pad)"""
    promote_fraction: float = Field(0.5, gt=0.0, le=1.0)
    """fraction of the commanded distance an episode must walk to go one level up"""
    length: float = Field(24.0, ge=4.0, le=200.0)
    """m of ground ahead of the start"""
    width: float = Field(4.0, ge=2.0, le=50.0)
    """m, the lane's width"""
    resolution: float = Field(0.04, ge=0.01, le=0.2)
    """m between heightfield points (rough ground; the height lookups of the other types are exact)"""
    start_pad: float = Field(1.0, ge=0.3, le=10.0)
    """m of flat ground ahead of the start"""
    slope_max: float = Field(15.0, ge=0.0, le=35.0)
    """degrees, the slope at the top level"""
    roughness_max: float = Field(0.04, ge=0.0, le=0.3)
    """m, peak-to-peak height noise at the top level"""
    step_max: float = Field(0.08, ge=0.0, le=0.3)
    """m, the step height at the top level"""
    stair_riser: tuple[float, float] = (0.05, 0.10)
    """m, the stairs' riser at difficulty 0 and at the top level"""
    stair_tread: tuple[float, float] = (0.25, 0.35)
    """m, the stairs' tread, uniform in [lo, hi] per staircase"""
    speed_cap: float | None = Field(None, ge=0.0, le=10.0)
    """m/s: the highest target speed drawn on a lane at the top level, from the command range's top at difficulty 0
    down (linear in the difficulty; flat lanes and fixed commands are not capped; null: no cap)"""

    speed_max: dict[str, float] = {}
    """terrain type -> m/s: the highest target speed drawn on its lanes at every level (the command
    range's uniform draw scaled into lo .. this), e.g. {"stairs": 0.6, "steps": 0.8}; types not named:
    the command range"""

    @field_validator("speed_max")
    @classmethod
    def _speed_max(cls, v):
        return _per_type(v, lambda top: 0 < top <= 10, "speed_max {}={}: must be a speed in (0, 10] m/s")

    @field_validator("types")
    @classmethod
    def _known_types(cls, v):
        _per_type(v, lambda share: share >= 0, "terrain share {}={}: must be a number >= 0")
        if v and sum(v.values()) <= 0:
            raise ValueError("terrain shares sum to 0; give at least one type a share > 0")
        return v

    @field_validator("stair_riser", "stair_tread")
    @classmethod
    def _range(cls, v):
        if not (0 < v[0] <= v[1] <= 1.0):
            raise ValueError(f"{list(v)}: need 0 < lo <= hi <= 1 m")
        return v

    @model_validator(mode="after")
    def _init_level(self):
        if self.init_level >= self.levels:
            raise ValueError(f"terrain.init_level {self.init_level} must be below terrain.levels {self.levels}")
        return self

    @property
    def active(self) -> bool:
        return bool(self.types)

    def grid(self) -> "TerrainGrid":
        return TerrainGrid.of(self)


@dataclasses.dataclass(frozen=True)
class TerrainGrid:
    """The heightfield's geometry: ``nrow`` points along y, ``ncol`` along x (MuJoCo's order:
    ``data[r * ncol + c]`` is the height at ``x = x0 + c * res``, ``y = y0 + r * res``)."""

    nrow: int
    ncol: int
    res: float
    x0: float
    y0: float
    boxes: int = 0
    """box geoms the model holds for the profile types (:func:`box_count`)"""

    @classmethod
    def of(cls, cfg: TerrainConfig) -> "TerrainGrid":
        ncol = int(round((cfg.length + BACK) / cfg.resolution)) + 1
        nrow = int(round(cfg.width / cfg.resolution)) + 1
        return cls(nrow=nrow, ncol=ncol, res=cfg.resolution, x0=-BACK, y0=-(nrow - 1) * cfg.resolution / 2,
                   boxes=box_count(cfg))

    @property
    def x(self) -> np.ndarray:
        return self.x0 + self.res * np.arange(self.ncol)

    @property
    def x_end(self) -> float:
        """The lane's last x (m)."""
        return self.x0 + self.res * (self.ncol - 1)

    @property
    def y(self) -> np.ndarray:
        return self.y0 + self.res * np.arange(self.nrow)

    @property
    def half_size(self) -> tuple[float, float]:
        return (self.ncol - 1) * self.res / 2, (self.nrow - 1) * self.res / 2

    @property
    def center(self) -> tuple[float, float]:
        hx, hy = self.half_size
        return self.x0 + hx, self.y0 + hy

    def mjcf_size(self) -> list[float]:
        """MuJoCo's hfield size: (radius x, radius y, elevation range, base depth)."""
        hx, hy = self.half_size
        return [hx, hy, HEIGHT_RANGE[1] - HEIGHT_RANGE[0], 0.1]


# ------------------------------------------------------------------------------ profiles
# The lane types are profiles along x, the same across the lane: a polyline of knots (x, h),
# a vertical edge being two knots at one x. They become boxes in the env's model (one per piece:
# exact edges, one contact per foot); rough ground is a heightfield.
def _segments(rng, x_start: float, x_end: float, lengths: tuple[float, float]):
    """Consecutive segment starts from x_start to past x_end, lengths uniform in ``lengths``."""
    out, x = [], x_start
    while x < x_end:
        out.append(x)
        x += rng.uniform(*lengths)
    return np.array(out + [x])


def flat_profile(d, cfg, g, rng):
    """Height 0."""
    return np.array([[g.x0, 0.0], [g.x_end, 0.0]])


def slope_profile(d, cfg, g, rng):
    """Slopes of d * slope_max degrees, up and down in turn (the first direction drawn), 3-6 m
    long, with 1-2 m flats between them."""
    grade = np.tan(np.radians(d * cfg.slope_max))
    sign = rng.choice([-1.0, 1.0])
    knots = [(g.x0, 0.0), (cfg.start_pad, 0.0)]
    h = 0.0
    while knots[-1][0] < g.x_end:
        run = rng.uniform(3.0, 6.0)
        h += sign * grade * run
        knots.append((knots[-1][0] + run, h))
        knots.append((knots[-1][0] + rng.uniform(1.0, 2.0), h))
        sign = -sign
    return np.array(knots)


def step_profile(d, cfg, g, rng):
    """Flat blocks 1-2 m long after the start pad; from one block to the next the height moves by
    +-d * step_max (a step up or down, drawn; held within [-1, 1] step of the start)."""
    s = d * cfg.step_max
    edges = _segments(rng, cfg.start_pad, g.x_end, (1.0, 2.0))
    level, knots = 0, [(g.x0, 0.0)]
    for e in edges[:-1]:
        knots.append((e, level * s))
        level += rng.choice([-1, 1]) if abs(level) < 1 else -level
        knots.append((e, level * s))
    knots.append((edges[-1], level * s))
    return np.array(knots)


def stair_profile(d, cfg, g, rng):
    """Staircases after the start pad: 4-8 steps of riser lerp(stair_riser, d) and a tread drawn
    from stair_tread, up then down (or down then up, drawn), landings of 1.5-2.5 m between."""
    lo, hi = cfg.stair_riser
    riser = lo + d * (hi - lo)
    pos, h = cfg.start_pad, 0.0
    knots = [(g.x0, 0.0)]
    sign = rng.choice([-1.0, 1.0])
    while pos < g.x_end:
        n, tread = int(rng.integers(4, 9)), rng.uniform(*cfg.stair_tread)
        for direction in (sign, -sign):
            for _ in range(n):
                knots.append((pos, h))
                h += direction * riser
                knots.append((pos, h))
                pos += tread
            pos += rng.uniform(1.5, 2.5)  # the landing
    knots.append((pos, h))
    return np.array(knots)


def profile_heights(knots: np.ndarray, g) -> np.ndarray:
    """The heightfield (nrow, ncol) of a profile: the polyline at each grid x (at an edge, the
    height after it), the same across the lane."""
    x, h = knots[:, 0].copy(), knots[:, 1]
    for k in range(1, x.size):  # a vertical edge: the second knot a hair later (np.interp needs x rising)
        x[k] = max(x[k], x[k - 1] + 1e-9)
    return np.tile(np.interp(g.x, x, h), (g.nrow, 1))


def profile_boxes(knots: np.ndarray) -> np.ndarray:
    """The boxes of a profile, one per piece between knots of different x: rows (centre x,
    centre z, half length, half height, pitch angle of the top face (rad, + rising)). A flat
    piece reaches down to the lowest ground (HEIGHT_RANGE[0]); a sloped one is SLOPE_BOX thick."""
    out = []
    for (xa, ha), (xb, hb) in zip(knots[:-1], knots[1:]):
        if xb - xa < 1e-9:
            continue
        if abs(hb - ha) < 1e-12:
            out.append(((xa + xb) / 2, (ha + HEIGHT_RANGE[0]) / 2, (xb - xa) / 2, (ha - HEIGHT_RANGE[0]) / 2, 0.0))
        else:
            theta = np.arctan2(hb - ha, xb - xa)
            mx, mz = (xa + xb) / 2, (ha + hb) / 2
            t = SLOPE_BOX / 2  # the top face's centre is the piece's midpoint
            out.append((mx + t * np.sin(theta), mz - t * np.cos(theta), np.hypot(xb - xa, hb - ha) / 2, t, theta))
    return np.array(out)


def box_count(cfg: "TerrainConfig") -> int:
    """Boxes a lane of ``cfg`` may need: the densest profile is stairs of 8 steps up and 8 down
    at the shortest tread with the shortest landings (1.5 m), 18 pieces per such stretch, plus
    the pad, the lane's end and one stretch cut short."""
    stretch = 16 * cfg.stair_tread[0] + 2 * 1.5
    return int(np.ceil((cfg.length + BACK) / stretch)) * 18 + 4


def rough_ground(d, cfg, g, rng):
    """Uniform height noise in [0, d * roughness_max] on a ROUGH_CELL grid, bilinear between
    its points; flat (0) on the start pad, rising to full noise over one cell after it."""
    r = d * cfg.roughness_max
    cx = np.arange(g.x0, g.x_end + 2 * ROUGH_CELL, ROUGH_CELL)
    cy = np.arange(g.y0, g.y[-1] + 2 * ROUGH_CELL, ROUGH_CELL)
    coarse = rng.uniform(0.0, r, (cy.size, cx.size))
    fx = np.interp(g.x, cx, np.arange(cx.size))
    fy = np.interp(g.y, cy, np.arange(cy.size))
    ix, iy = np.minimum(fx.astype(int), cx.size - 2), np.minimum(fy.astype(int), cy.size - 2)
    tx, ty = fx - ix, fy - iy
    c = coarse
    h = ((1 - ty)[:, None] * ((1 - tx) * c[iy][:, ix] + tx * c[iy][:, ix + 1])
         + ty[:, None] * ((1 - tx) * c[iy + 1][:, ix] + tx * c[iy + 1][:, ix + 1]))
    ramp = np.clip((g.x - cfg.start_pad) / ROUGH_CELL, 0.0, 1.0)
    return h * ramp


@dataclasses.dataclass(frozen=True)
class TerrainType:
    name: str
    make: Callable
    """(difficulty, TerrainConfig, TerrainGrid, rng) -> a profile's knots (K, 2) (``profile``) or
    heights (nrow, ncol) (``field``)"""
    form: str
    """profile: boxes in the model; field: the heightfield"""
    meaning: str

    def ground(self, d, cfg, g, rng) -> np.ndarray:
        """The type's heights (nrow, ncol) at difficulty ``d``."""
        out = self.make(d, cfg, g, rng)
        return profile_heights(out, g) if self.form == "profile" else out


#: The terrain types, by name (the table of the module docstring).
TERRAIN_TYPES = {t.name: t for t in (
    TerrainType("flat", flat_profile, "profile", "height 0"),
    TerrainType("slope", slope_profile, "profile", "slopes up and down of d x slope_max degrees"),
    TerrainType("rough", rough_ground, "field", "height noise in [0, d x roughness_max]"),
    TerrainType("steps", step_profile, "profile", "steps up and down of d x step_max"),
    TerrainType("stairs", stair_profile, "profile", "stairs up and down, riser lerp(stair_riser, d)"),
)}


def difficulty(level, levels: int):
    """``d = (level + 1) / levels``: level 0 is already a little uneven, the top level is the
    config's maximum."""
    return (np.asarray(level) + 1.0) / levels


# ------------------------------------------------------------------------------ the envs' ground
class Terrain:
    """The ground of a batch of envs: per env a type, a level and its heightfield (written into
    the env's own ``MjModel``), the curriculum, and height lookups."""

    def __init__(self, cfg: TerrainConfig, physics, robot, rng: np.random.Generator):
        import mujoco

        self.cfg, self.physics = cfg, physics
        self.grid = g = cfg.grid()
        m = robot.model
        self.hfield = int(m.geom_dataid[robot.ground_geom])
        if robot.ground_geom < 0 or m.geom_type[robot.ground_geom] != mujoco.mjtGeom.mjGEOM_HFIELD or (
                int(m.hfield_nrow[self.hfield]), int(m.hfield_ncol[self.hfield])) != (g.nrow, g.ncol):
            raise ValueError("the robot model's ground is not this terrain's heightfield; build the robot with "
                             "hopftrack.env.robot_for(config)")
        self.adr = int(m.hfield_adr[self.hfield])
        self.field_geom = robot.ground_geom
        self.boxes = np.array(robot.ground_geoms[1:], dtype=np.int64)
        if self.boxes.size < box_count(cfg):
            raise ValueError("the robot model holds fewer terrain boxes than this terrain needs; build the robot "
                             "with hopftrack.env.robot_for(config)")
        self.collide = (int(m.geom_contype[self.field_geom]), int(m.geom_conaffinity[self.field_geom]))
        self.park_x = m.geom_pos[self.boxes, 0].copy()  # where the compiler put them (in order along the lane)
        # the world body's bounding-volume tree (the midphase): its shape is the compiler's, its
        # boxes are refreshed whenever the boxes move (_refresh_tree)
        adr, num = int(m.body_bvhadr[0]), int(m.body_bvhnum[0])
        self.tree = np.arange(adr, adr + num)
        self.tree_child = m.bvh_child[adr:adr + num] + np.where(m.bvh_child[adr:adr + num] >= 0, adr, 0)
        self.tree_depth = m.bvh_depth[adr:adr + num]
        node_geom = m.bvh_nodeid[adr:adr + num]
        self.box_leaf = self.tree[np.isin(node_geom, self.boxes)]
        self.box_leaf_geom = node_geom[np.isin(node_geom, self.boxes)]
        self.field_leaf = self.tree[node_geom == self.field_geom]
        # each profile lane's knots, padded with its last height far beyond the lane (exact lookups)
        self.knots = np.zeros((physics.num_envs, 2 * self.boxes.size + 4, 2))
        self.is_profile = np.zeros(physics.num_envs, bool)
        physics.own_models()
        n = physics.num_envs
        self.names = tuple(TERRAIN_TYPES)
        shares = np.array([cfg.types.get(name, 0.0) for name in self.names])
        # legged_gym's columns: env i's type by its place in the batch, in proportion to the shares
        edges = np.cumsum(shares) / shares.sum()
        self.type = np.searchsorted(edges, (np.arange(n) + 0.5) / n).astype(np.int64)
        self.level = rng.integers(0, cfg.init_level + 1, n)
        self.seed = np.zeros(n, dtype=np.int64)
        self.heights = np.zeros((n, g.nrow, g.ncol), np.float32)
        self.start_x = np.zeros(n)
        self.commanded = np.zeros(n)  # m, the commanded distance of the episode so far
        self.held = False
        self.fixed_seed: np.ndarray | None = None  # per env, with hold(seed=...)

    # -- levels ---------------------------------------------------------------------------
    def hold(self, types, levels, seed: int | None = None) -> None:
        """Fixes each env's type (names) and level (the evaluation's grid); the curriculum stops.
        With ``seed``, env i's ground is the same at every reset (drawn from ``seed + i``)."""
        n = self.physics.num_envs
        types = np.broadcast_to(np.asarray(types), (n,))
        levels = np.broadcast_to(np.asarray(levels, dtype=np.int64), (n,))
        bad = [t for t in types if t not in TERRAIN_TYPES]
        if bad:
            raise ValueError(f"unknown terrain type {bad[0]!r}; choose from {', '.join(TERRAIN_TYPES)}")
        if np.any(levels < 0) or np.any(levels >= self.cfg.levels):
            raise ValueError(f"terrain level must be in 0..{self.cfg.levels - 1}")
        self.type = np.array([self.names.index(t) for t in types], dtype=np.int64)
        self.level = levels.copy()
        self.held = True
        self.fixed_seed = None if seed is None else int(seed) + np.arange(n)

    def update_levels(self, envs, distance, fell, rng: np.random.Generator, to_come=0.0) -> None:
        """The curriculum at the end of the episodes of ``envs``: ``distance`` walked (m, along x),
        whether each fell, and ``to_come`` the distance (m) the episode would still have been
        commanded had it run its full length (the last target speed x the time left)."""
        if self.held or not self.cfg.curriculum or envs.size == 0:
            return
        level = self.level[envs] + level_change(distance, self.commanded[envs] + to_come, fell,
                                                self.cfg.promote_fraction, self.cfg.start_pad - self.start_x[envs])
        top = level >= self.cfg.levels
        level[top] = rng.integers(0, self.cfg.levels, int(top.sum()))
        self.level[envs] = np.clip(level, 0, self.cfg.levels - 1)

    def speed_max(self, envs: np.ndarray, top: float) -> np.ndarray:
        """The top of each env's speed draw: its type's ``speed_max`` (at most ``top``, the command
        range's), or ``top`` for a type not named."""
        tops = np.array([min(self.cfg.speed_max.get(name, top), top) for name in self.names])
        return tops[self.type[envs]]

    def speed_cap(self, envs: np.ndarray, top: float) -> np.ndarray:
        """The highest target speed drawn on each env's lane: ``top`` (the command range's) less
        the difficulty's share of ``top - speed_cap`` (flat lanes, or no ``speed_cap``: ``top``)."""
        cap = self.cfg.speed_cap
        if cap is None:
            return np.full(envs.size, top)
        d = difficulty(self.level[envs], self.cfg.levels)
        flat = self.type[envs] == self.names.index("flat")
        return np.where(flat, top, top - d * max(top - cap, 0.0))

    # -- ground ---------------------------------------------------------------------------
    def reset(self, envs: np.ndarray, rng: np.random.Generator) -> None:
        """New ground for ``envs`` at their type and level (a seed per env from ``rng``)."""
        if envs.size == 0:
            return
        self.seed[envs] = rng.integers(0, 2 ** 62, envs.size) if self.fixed_seed is None else self.fixed_seed[envs]
        self._build(envs)
        self.commanded[envs] = 0.0

    def _build(self, envs) -> None:
        """Writes each env's ground into its model: a profile lane's boxes (the heightfield parked
        below everything), or rough ground's heightfield, its elevation range the lane's own."""
        lo, hi = HEIGHT_RANGE
        for i in envs:
            t = TERRAIN_TYPES[self.names[self.type[i]]]
            out = t.make(float(difficulty(self.level[i], self.cfg.levels)), self.cfg, self.grid,
                         np.random.default_rng(int(self.seed[i])))
            m = self.physics.models[i]
            self.is_profile[i] = t.form == "profile"
            if t.form == "profile":
                out = np.clip(out, [-np.inf, lo], [np.inf, hi])
                k = len(out)
                self.knots[i, :k] = out
                self.knots[i, k:] = (PAD_X, out[-1, 1])
                self.heights[i] = profile_heights(out, self.grid)
                self._place_field(m, None)
                self._place_boxes(m, profile_boxes(out))
            else:
                self.heights[i] = np.clip(out, lo, hi)
                self._place_field(m, self.heights[i])
                self._place_boxes(m, np.zeros((0, 5)))

    def _place_field(self, m, heights: np.ndarray | None) -> None:
        """Writes ``heights`` (nrow, ncol; m) into the model ``m``'s heightfield, the field's base at
        their lowest and its elevation range theirs, so that the bounds of the midphase and of
        MuJoCo's heightfield collision (``geom_aabb``, ``geom_rbound``, the size) hold just this
        ground: a robot geom above it is dropped by one box test. ``None``: the field is parked
        below everything, colliding with nothing, its data 0. The bounds are set as the
        compiler would (the tree's leaf by :meth:`_place_boxes`' refresh)."""
        f, hid = self.field_geom, self.hfield
        n = self.grid.nrow * self.grid.ncol
        if heights is None:
            base, top = PARKED_Z - 1.0, FIELD_MIN_ELEVATION
            m.hfield_data[self.adr:self.adr + n] = 0.0
            m.geom_contype[f] = m.geom_conaffinity[f] = 0
        else:
            base = float(heights.min())
            top = max(float(heights.max()) - base, FIELD_MIN_ELEVATION)
            m.hfield_data[self.adr:self.adr + n] = (heights.ravel() - base) / top
            m.geom_contype[f], m.geom_conaffinity[f] = self.collide
        m.hfield_size[hid, 2] = top
        m.geom_pos[f, 2] = base
        hx, hy, _, depth = m.hfield_size[hid]
        m.geom_aabb[f] = (0.0, 0.0, (top - depth) / 2, hx, hy, (top + depth) / 2)
        m.geom_rbound[f] = np.linalg.norm([hx, hy, max(top, depth)])

    def _place_boxes(self, m, boxes: np.ndarray) -> None:
        """Writes the boxes (rows of :func:`profile_boxes`) into the model ``m``; parks the rest
        (below everything, colliding with nothing). The broad phase's bounds (``geom_rbound``,
        ``geom_aabb``) are set with the sizes, as the compiler would."""
        ids, k = self.boxes, len(boxes)
        if k > ids.size:
            raise ValueError(f"a lane of {k} pieces needs more than the model's {ids.size} terrain boxes")
        half_y = (self.grid.nrow - 1) * self.grid.res / 2
        used, rest = ids[:k], ids[k:]
        if k:
            cx, cz, hx, hz, theta = boxes.T
            m.geom_pos[used] = np.stack([cx, np.zeros(k), cz], axis=1)
            m.geom_size[used] = np.stack([hx, np.full(k, half_y), hz], axis=1)
            # the box's x axis along (cos theta, 0, sin theta): a rotation of -theta about y
            m.geom_quat[used] = np.stack([np.cos(-theta / 2), np.zeros(k), np.sin(-theta / 2), np.zeros(k)], axis=1)
            m.geom_contype[used], m.geom_conaffinity[used] = self.collide
        m.geom_pos[rest, 0] = self.park_x[k:]
        m.geom_pos[rest, 1:] = (0.0, PARKED_Z)
        m.geom_size[rest] = 0.1
        m.geom_quat[rest] = (1.0, 0.0, 0.0, 0.0)
        m.geom_contype[rest] = m.geom_conaffinity[rest] = 0
        m.geom_sameframe[ids] = 0  # the compiler's shortcut (frame = body's) would skip geom_quat
        m.geom_rbound[ids] = np.linalg.norm(m.geom_size[ids], axis=1)
        m.geom_aabb[ids, :3] = 0.0
        m.geom_aabb[ids, 3:] = m.geom_size[ids]
        self._refresh_tree(m)

    def _refresh_tree(self, m) -> None:
        """The world body's bounding-volume tree over the ground's new places: each box leaf the
        world-frame bounds of its box (turned about y), the heightfield's leaf its bounds, each
        inner node the union of its children's, deepest first (the tree's shape stays the
        compiler's)."""
        g = self.box_leaf_geom
        w, y = m.geom_quat[g, 0], m.geom_quat[g, 2]  # a turn about y only: cos, sin of the angle
        c, s_ = w * w - y * y, 2 * w * y
        size = m.geom_size[g]
        half = np.stack([np.abs(c) * size[:, 0] + np.abs(s_) * size[:, 2], size[:, 1],
                         np.abs(s_) * size[:, 0] + np.abs(c) * size[:, 2]], axis=1)
        aabb = m.bvh_aabb
        aabb[self.box_leaf, :3] = m.geom_pos[g]
        aabb[self.box_leaf, 3:] = half
        f = self.field_geom
        aabb[self.field_leaf, :3] = m.geom_pos[f] + m.geom_aabb[f, :3]
        aabb[self.field_leaf, 3:] = m.geom_aabb[f, 3:]
        for d in range(int(self.tree_depth.max()) - 1, -1, -1):
            nodes = self.tree[(self.tree_depth == d) & (self.tree_child[:, 0] >= 0)]
            if nodes.size == 0:
                continue
            a, b = aabb[self.tree_child[nodes - self.tree[0], 0]], aabb[self.tree_child[nodes - self.tree[0], 1]]
            lo = np.minimum(a[:, :3] - a[:, 3:], b[:, :3] - b[:, 3:])
            hi = np.maximum(a[:, :3] + a[:, 3:], b[:, :3] + b[:, 3:])
            aabb[nodes, :3] = (lo + hi) / 2
            aabb[nodes, 3:] = (hi - lo) / 2

    def height_at(self, xy: np.ndarray, envs=None) -> np.ndarray:
        """Ground height (m) under the points ``xy`` (N, 2), one per env: on a profile lane its
        polyline (the boxes' tops; at an edge, the height after it), on the heightfield MuJoCo's
        surface, two triangles per grid cell split along its (x0, y0)-(x1, y1) diagonal (both
        tested against ``mj_ray``); outside the lane, the nearest edge point's."""
        g = self.grid
        envs = np.arange(len(xy)) if envs is None else np.asarray(envs)
        out = np.empty(len(xy))
        prof = self.is_profile[envs]
        p, f = np.flatnonzero(prof), np.flatnonzero(~prof)
        if f.size:  # the heightfield's triangles
            e = envs[f]
            fx = np.clip((xy[f, 0] - g.x0) / g.res, 0, g.ncol - 1 - 1e-9)
            fy = np.clip((xy[f, 1] - g.y0) / g.res, 0, g.nrow - 1 - 1e-9)
            ix, iy = fx.astype(int), fy.astype(int)
            tx, ty = fx - ix, fy - iy
            h = self.heights
            h00, h11 = h[e, iy, ix], h[e, iy + 1, ix + 1]
            h10, h01 = h[e, iy, ix + 1], h[e, iy + 1, ix]
            out[f] = np.where(tx >= ty, h00 + tx * (h10 - h00) + ty * (h11 - h10),
                              h00 + ty * (h01 - h00) + tx * (h11 - h01))
        if p.size:  # the polylines, all envs' at once: env i's row shifted by i * ROW_SHIFT
            e = envs[p]
            k = self.knots.shape[1]
            shifted = (self.knots[:, :, 0] + (np.arange(len(self.knots)) * ROW_SHIFT)[:, None]).ravel()
            x = np.clip(xy[p, 0], g.x0, g.x_end)
            a = np.clip(np.searchsorted(shifted, x + e * ROW_SHIFT, side="right") - 1, e * k, (e + 1) * k - 2)
            (xa, ha), (xb, hb) = self.knots[e, a - e * k].T, self.knots[e, a + 1 - e * k].T
            out[p] = ha + np.clip((x - xa) / np.maximum(xb - xa, 1e-12), 0.0, 1.0) * (hb - ha)
        return out

    def grades(self, xy: np.ndarray, yaw: np.ndarray, envs=None,
               half: float = GRADE_HALF_WINDOW) -> tuple[np.ndarray, np.ndarray]:
        """The ground's mean grades dh/ds under ``xy`` along the heading ``yaw`` and to its left:
        height differences over +-``half`` m (about a stair's tread, so a staircase has its mean
        slope, a step or a bump no more than its share), in one lookup."""
        n = len(xy)
        envs = np.arange(n) if envs is None else np.asarray(envs)
        fwd = np.stack([np.cos(yaw), np.sin(yaw)], axis=1) * half
        left = np.stack([-fwd[:, 1], fwd[:, 0]], axis=1)
        pts = np.concatenate([xy + fwd, xy - fwd, xy + left, xy - left])
        h = self.height_at(pts, np.tile(envs, 4)).reshape(4, n)
        return (h[0] - h[1]) / (2 * half), (h[2] - h[3]) / (2 * half)

    @staticmethod
    def tilt(grades: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(roll, pitch) (rad) a trunk lying on the ground's mean plane would have, from
        :meth:`grades` (pitch < 0 nose up, going uphill; roll > 0 left side up)."""
        forward, left = grades
        return np.arctan(left), -np.arctan(forward)

    @staticmethod
    def ground_speed(yaw: np.ndarray, world_velocity: np.ndarray, grades: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """The trunk's speed along its heading on the ground (m/s): the world velocity projected on
        the unit vector of the heading tangent to the ground's mean plane (:meth:`grades`; on
        flat ground: the horizontal velocity along the heading)."""
        g = grades[0]
        t = np.stack([np.cos(yaw), np.sin(yaw), g], axis=1) / np.sqrt(1.0 + g ** 2)[:, None]
        return np.sum(world_velocity * t, axis=1)

    def speed_along_ground(self, xy, yaw, world_velocity, envs=None) -> np.ndarray:
        """:meth:`ground_speed` at ``xy`` (the grades looked up)."""
        return self.ground_speed(yaw, world_velocity, self.grades(xy, yaw, envs))

    def off_lane(self, xy: np.ndarray) -> np.ndarray:
        """Whether the trunk has come within EDGE_MARGIN of the lane's edge."""
        g = self.grid
        return ((xy[:, 0] < g.x0 + EDGE_MARGIN) | (xy[:, 0] > g.x_end - EDGE_MARGIN)
                | (np.abs(xy[:, 1]) > -g.y0 - EDGE_MARGIN))

    # -- checkpoints ------------------------------------------------------------------------
    def get_state(self) -> dict:
        return {"terrain_type": self.type.copy(), "terrain_level": self.level.copy(),
                "terrain_seed": self.seed.copy(), "terrain_start_x": self.start_x.copy(),
                "terrain_commanded": self.commanded.copy()}

    def set_state(self, s: dict, a) -> None:
        self.type[:] = a(s["terrain_type"])
        self.level[:] = a(s["terrain_level"])
        self.seed[:] = a(s["terrain_seed"])
        self.start_x[:] = a(s["terrain_start_x"])
        self.commanded[:] = a(s["terrain_commanded"])
        self._build(np.arange(self.physics.num_envs))


def parse_terrain(text: str, flag: str = "--terrain", levels: int = 10) -> tuple[str, int]:
    """``TYPE`` or ``TYPE:LEVEL`` (level 0 .. levels - 1; default the top) -> (type, level), or a
    UsageError naming the choices."""
    from hopftrack.errors import UsageError

    kind, _, level = str(text).partition(":")
    if kind not in TERRAIN_TYPES:
        raise UsageError(f"{flag} {text!r}: unknown terrain type {kind!r}; choose from {', '.join(TERRAIN_TYPES)} "
                         f"(TYPE or TYPE:LEVEL, level 0-{levels - 1})")
    if not level:
        return kind, levels - 1
    try:
        k = int(level)
    except ValueError:
        k = -1
    if not 0 <= k < levels:
        raise UsageError(f"{flag} {text!r}: the level must be a whole number from 0 to {levels - 1}")
    return kind, k
