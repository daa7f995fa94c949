"""Terrain: the heightfield each env walks on (its profiles at their sizes, the height lookup
against MuJoCo's own surface), heights relative to the ground, the curriculum's rule, leaving the
lane, checkpoints, the ground-plane speed and tilt, and the inputs' checks."""

import mujoco
import numpy as np
import pytest

from hopftrack.config import ConfigError
from hopftrack.env.config import EnvConfig
from hopftrack.env.locomotion import LocomotionEnv, robot_for
from hopftrack.env.terrain import PAD_X, TERRAIN_TYPES, TerrainConfig, difficulty, level_change, parse_terrain


def slope_ground(*a):
    return TERRAIN_TYPES["slope"].ground(*a)


def step_ground(*a):
    return TERRAIN_TYPES["steps"].ground(*a)


def stair_ground(*a):
    return TERRAIN_TYPES["stairs"].ground(*a)
from hopftrack.errors import UsageError
from hopftrack.learn.config import TrainConfig

ALL = {t: 1.0 for t in TERRAIN_TYPES}


def terrain_env(types=None, n=5, seed=0, **terrain):
    cfg = EnvConfig().replace(**{"num_envs": n, "physics.nthread": 1, "episode.init_joint_noise": 0.0,
                                 "terrain": {"types": types or ALL, "levels": 10, "init_level": 9} | terrain})
    return LocomotionEnv(cfg, seed=seed)


# ------------------------------------------------------------------------------- the ground
def test_profiles_have_their_sizes():
    cfg = TerrainConfig(types=ALL)
    g = cfg.grid()
    rng = np.random.default_rng(0)
    for d in (0.3, 1.0):
        # slopes: every grade along the lane is 0 or +-tan(d * slope_max)
        h = slope_ground(d, cfg, g, rng)[0]
        grade = np.abs(np.diff(h)) / g.res
        target = np.tan(np.radians(d * cfg.slope_max))
        on_slope = grade > 1e-6
        assert on_slope.mean() > 0.4 and grade.max() <= target * (1 + 1e-6)
        assert np.mean(np.abs(grade[on_slope] - target) < 1e-6 * target) > 0.95  # the rest: knots between grid points
        # steps: heights are multiples of the step, each edge one step up or down
        s = d * cfg.step_max
        h = step_ground(d, cfg, g, rng)[0]
        assert np.allclose(h / s, np.round(h / s)) and set(np.round(h / s).astype(int)) <= {-1, 0, 1}
        jumps = np.abs(np.diff(h))
        assert np.allclose(jumps[jumps > 1e-9], s)
        # stairs: every riser lerp(stair_riser, d), the treads within stair_tread (grid-rounded)
        lo, hi = cfg.stair_riser
        h = stair_ground(d, cfg, g, rng)[0]
        edges = np.flatnonzero(np.abs(np.diff(h)) > 1e-9)
        assert np.allclose(np.abs(np.diff(h))[edges], lo + d * (hi - lo))
        treads = np.diff(g.x[edges + 1])
        up_steps = treads[treads < 1.0]  # the landings are 1.5-2.5 m
        assert up_steps.min() >= cfg.stair_tread[0] - g.res and up_steps.max() <= cfg.stair_tread[1] + g.res
    # rough: within [0, d * roughness_max]
    h = TERRAIN_TYPES["rough"].ground(1.0, cfg, g, rng)
    assert h.min() >= 0 and h.max() <= cfg.roughness_max + 1e-12 and h.max() > 0.8 * cfg.roughness_max


def test_every_type_starts_on_a_flat_pad_at_height_zero():
    cfg = TerrainConfig(types=ALL)
    g = cfg.grid()
    pad = g.x <= cfg.start_pad
    for name, t in TERRAIN_TYPES.items():
        h = t.ground(1.0, cfg, g, np.random.default_rng(1))
        assert h.shape == (g.nrow, g.ncol) and np.all(h[:, pad] == 0.0), name


def test_difficulty_levels():
    assert difficulty(0, 10) == pytest.approx(0.1) and difficulty(9, 10) == pytest.approx(1.0)


def test_height_lookup_is_mujocos_surface():
    """The env's height lookup against rays cast down onto its own model's ground (the
    heightfield of rough ground, the boxes of the other types, tilted boxes on slopes)."""
    env = terrain_env(ALL, n=5, seed=3)
    env.terrain.hold(list(TERRAIN_TYPES), 9)
    env.reset_all()
    rng = np.random.default_rng(0)
    for i in range(5):
        m = env.physics.models[i]
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        xy = rng.uniform([1.0, -1.5], [20.0, 1.5], (300, 2))
        geom = np.zeros(1, np.int32)
        ray = np.array([3.0 - mujoco.mj_ray(m, d, np.array([x, y, 3.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geom)
                        for x, y in xy])
        assert np.abs(env.terrain.height_at(xy, np.full(len(xy), i)) - ray).max() < 1e-5
    env.close()


def _contacts(m, d, midphase: bool) -> list:
    if midphase:
        m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    else:
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    mujoco.mj_forward(m, d)
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    return sorted((int(c.geom1), int(c.geom2), *np.round(c.pos, 9), round(float(c.dist), 9))
                  for c in d.contact[:d.ncon])


def test_the_midphase_finds_every_contact_of_the_moved_ground():
    """The ground moves at every reset (boxes placed, the heightfield given the lane's own
    elevation range or parked), and the world body's bounding-volume tree is refreshed over it by
    hand: with it MuJoCo's midphase must find exactly the contacts the all-pairs search finds (a
    stale or too tight bound would drop some), for a robot pressed into the ground at many places
    of each lane, after a reset onto another type (parked pieces left behind)."""
    env = terrain_env(ALL, n=5, seed=4)
    t = env.terrain
    for hold in (list(TERRAIN_TYPES), list(TERRAIN_TYPES)[::-1]):
        t.hold(hold, 9)
        env.reset_all()
        rng = np.random.default_rng(1)
        for i in range(5):
            m = env.physics.models[i]
            d = mujoco.MjData(m)
            touched = set()
            for x in rng.uniform(1.0, 20.0, 12):
                d.qpos[:] = env.robot.home_qpos
                d.qpos[0], d.qpos[1] = x, rng.uniform(-1.0, 1.0)
                sink = rng.uniform(0.05, 0.2)  # from the feet into the ground to the trunk on it
                d.qpos[2] = t.height_at(np.array([[x, d.qpos[1]]]), np.array([i]))[0] + env.robot.standing_height - sink
                with_tree, all_pairs = _contacts(m, d, True), _contacts(m, d, False)
                assert with_tree == all_pairs and with_tree, (hold[i], x)
                touched |= {g for c in with_tree for g in c[:2]}
            ground = set(env.robot.ground_geoms)
            assert touched & ground, hold[i]
            assert (t.field_geom in touched) == (hold[i] == "rough"), hold[i]
    env.close()


def test_each_env_has_its_own_ground_and_a_reset_draws_a_new_one():
    env = terrain_env({"rough": 1.0}, n=2)
    h0 = env.terrain.heights.copy()
    assert not np.allclose(h0[0], h0[1])
    env.reset_envs(np.array([0]))
    assert not np.allclose(env.terrain.heights[0], h0[0]) and np.array_equal(env.terrain.heights[1], h0[1])
    adr = env.terrain.adr
    a, b = (env.physics.models[i].hfield_data[adr:adr + 100] for i in range(2))
    assert not np.allclose(a, b)
    env.close()


def test_held_ground_with_a_seed_is_the_same_after_every_reset():
    env = terrain_env({"steps": 1.0}, n=2)
    env.terrain.hold(["steps", "stairs"], [9, 4], seed=5)
    env.reset_all()
    first = env.terrain.heights.copy()
    env.reset_all()
    assert np.array_equal(env.terrain.heights, first)
    assert list(env.terrain.level) == [9, 4] and [env.terrain.names[t] for t in env.terrain.type] == ["steps", "stairs"]
    env.close()


# ------------------------------------------------------------------------------- the env on it
def test_height_is_above_the_ground_and_the_robot_stands_as_on_the_plane():
    flat = LocomotionEnv(EnvConfig().replace(num_envs=1, **{"physics.nthread": 1, "episode.init_joint_noise": 0.0}))
    env = terrain_env(n=5)
    assert np.allclose(env.base_height(), flat.base_height()[0])
    # lift every trunk onto a raised ground: the height above it stays
    st = env.state
    env.terrain.heights[:] += 0.25
    env.terrain.knots[:, :, 1] += 0.25
    assert np.allclose(env.base_height(), st.base_pos[:, 2] - 0.25)
    flat.close()
    env.close()


def test_flat_config_keeps_the_plane():
    robot = robot_for(EnvConfig())
    m = robot.model
    assert m.nhfield == 0 and m.geom_type[robot.ground_geom] == mujoco.mjtGeom.mjGEOM_PLANE


def test_terrain_model_contacts_only_the_heightfield():
    robot = robot_for(EnvConfig().replace(terrain={"types": {"slope": 1.0}}))
    m = robot.model
    floor = int(np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)[0])
    assert m.geom_type[robot.ground_geom] == mujoco.mjtGeom.mjGEOM_HFIELD
    assert m.geom_contype[floor] == 0 and m.geom_conaffinity[floor] == 0
    assert m.geom_contype[robot.ground_geom] == 1 and m.geom_conaffinity[robot.ground_geom] == 2


def test_the_policy_walks_up_a_slope_and_its_feet_touch_the_heightfield(robot):
    """A standing robot on a slope's start pad, commanded forward with zero residuals: its feet's
    contact sensors read the heightfield, and it stays up."""
    env = terrain_env({"slope": 1.0}, n=1)
    obs = env.reset_all()
    contacts = 0.0
    for _ in range(200):
        obs, _, term, _, info = env.step(np.zeros((1, 14)))
        contacts += info["foot_contact"].sum()
        assert not term[0]
    assert contacts > 200  # feet on the ground
    env.close()


def test_leaving_the_lane_is_a_time_out_not_a_fall():
    env = terrain_env({"flat": 1.0}, n=2)
    env.physics.qpos[1, env.state.free_q + 1] = 1.8  # 0.2 m from the edge of a 4 m lane
    _, _, term, trunc, info = env.step(np.zeros((2, 14)))
    assert not term.any() and bool(trunc[1]) and not trunc[0]
    assert list(info["final_envs"]) == [1]
    env.close()


def test_curriculum_rule():
    env = terrain_env({"stairs": 1.0}, n=6, init_level=0)
    t = env.terrain
    t.level[:] = [3, 3, 3, 3, 9, 0]
    t.commanded[:] = [10, 10, 10, 10, 10, 10]
    walked = np.array([6.0, 6.0, 3.0, 1.0, 6.0, 0.5])
    fell = np.array([False, True, True, False, False, False])
    t.update_levels(np.arange(6), walked, fell, np.random.default_rng(0))
    # up (walked half), up (fell after walking half), down (fell before), down (stuck), top -> random, floor at 0
    assert list(t.level[:4]) == [4, 4, 2, 2] and 0 <= t.level[4] <= 9 and t.level[5] == 0
    # too short a command says nothing; a fall still demotes
    t.level[:] = 5
    t.commanded[:] = 0.5
    t.update_levels(np.arange(6), np.zeros(6), np.array([True] + [False] * 5), np.random.default_rng(0))
    assert list(t.level) == [4, 5, 5, 5, 5, 5]
    # an early fall: 1.5 m walked of the 2 m commanded until then, but 5 m of the whole episode's
    t.level[:] = 3
    t.commanded[:] = 2.0
    fell = np.ones(6, bool)
    t.update_levels(np.arange(3), np.full(3, 1.5), fell[:3], np.random.default_rng(0), to_come=3.0)
    t.update_levels(np.arange(3, 6), np.full(3, 1.5), fell[3:], np.random.default_rng(0))
    assert list(t.level) == [2, 2, 2, 4, 4, 4]
    env.close()


def test_the_curriculum_counts_only_the_uneven_ground_past_the_start_pad():
    """A slow episode that walks the flat start pad and stops at the first riser is not promoted
    (at 0.2 m/s for 10 s the 1 m pad is half of the 2 m commanded); one that walks half of what it
    was commanded past the pad is; the pad is the flat ground ahead of where the env started."""
    env = terrain_env({"stairs": 1.0}, n=4, init_level=0)
    t = env.terrain
    assert t.cfg.start_pad == 1.0
    t.level[:] = 5
    t.commanded[:] = 2.0
    t.start_x[:] = [0.0, 0.0, 0.0, 0.5]
    # the pad only (stuck at the riser); half of the 1 m commanded past it; a quarter (stays); from
    # 0.5 m ahead of the usual start, 1 m walked is 0.5 m past the pad (commanded there: 1.5 m)
    t.update_levels(np.arange(4), np.array([1.0, 1.5, 1.25, 1.0]), np.zeros(4, bool), np.random.default_rng(0))
    assert t.level.tolist() == [4, 6, 5, 5]
    # the rule itself, with and without a pad
    assert level_change([1.0], [2.0], [False], 0.5).tolist() == [1]
    assert level_change([1.0], [2.0], [False], 0.5, pad=1.0).tolist() == [-1]
    assert level_change([3.0], [5.0], [False], 0.5, pad=1.0).tolist() == [1]
    env.close()


def test_the_curriculum_counts_the_whole_episode_s_command():
    """The env passes the distance still to come (target speed x the steps left) at an early end:
    a robot that falls right after the start pad is demoted, not promoted."""
    env = terrain_env({"stairs": 1.0}, n=2, init_level=0)
    env.terrain.level[:] = 5
    env.target_speed[:] = 0.5
    env.terrain.commanded[:] = 0.0
    env.episode_length[:] = 300  # 3 s into an episode of 10 s
    env.terrain.commanded[:] = 1.5  # it was commanded 1.5 m, and walked 1 m: two thirds of it
    env.physics.qpos[:, env.state.free_q] = env.terrain.start_x + 1.0
    env._auto_reset(np.array([True, False]), np.array([True, False]), {})
    assert env.terrain.level.tolist() == [4, 5]
    env.close()


def test_checkpoint_state_restores_the_ground():
    env = terrain_env(n=3, seed=1)
    for _ in range(5):
        env.step(np.zeros((3, 14)))
    s = env.get_state()
    heights = env.terrain.heights.copy()
    other = terrain_env(n=3, seed=9)
    other.set_state(s)
    assert np.array_equal(other.terrain.heights, heights) and np.array_equal(other.terrain.level, env.terrain.level)
    a = env.step(np.zeros((3, 14)))[0]
    b = other.step(np.zeros((3, 14)))[0]
    assert np.array_equal(a, b)
    env.close()
    other.close()


def test_ground_speed_and_tilt_on_a_slope():
    env = terrain_env({"slope": 1.0}, n=1)
    t = env.terrain
    grade = 0.2
    t.knots[0] = (PAD_X, grade * PAD_X)
    t.knots[0, 0] = (-PAD_X, -grade * PAD_X)  # one straight slope through the origin
    xy, yaw = np.array([[3.0, 0.0]]), np.array([0.0])
    roll, pitch = t.tilt(t.grades(xy, yaw))
    assert pitch[0] == pytest.approx(-np.arctan(grade), abs=1e-6) and roll[0] == pytest.approx(0.0, abs=1e-6)
    v = np.array([[1.0, 0.0, grade]]) / np.hypot(1.0, grade) * 0.7  # 0.7 m/s up the slope
    assert t.speed_along_ground(xy, yaw, v)[0] == pytest.approx(0.7)
    # heading across the slope (to +y): the ground rises to the right, the lean is a roll, left side down
    roll, pitch = t.tilt(t.grades(xy, np.array([np.pi / 2])))
    assert roll[0] == pytest.approx(-np.arctan(grade), abs=1e-6) and pitch[0] == pytest.approx(0.0, abs=1e-6)
    env.close()


def test_profile_lanes_are_boxes_and_rough_ground_the_heightfield():
    env = terrain_env(ALL, n=5)
    env.terrain.hold(list(TERRAIN_TYPES), 9)
    env.reset_all()
    t = env.terrain
    for i, name in enumerate(TERRAIN_TYPES):
        m = env.physics.models[i]
        boxes_on = int((m.geom_contype[t.boxes] > 0).sum())
        field_on = bool(m.geom_contype[t.field_geom] > 0)
        assert (boxes_on == 0) == (name == "rough") and field_on == (name == "rough"), name
    env.close()


# ------------------------------------------------------------------------------- inputs
@pytest.mark.parametrize("terrain, words", [
    ({"types": {"lava": 1}}, "unknown terrain type 'lava'"),
    ({"types": {"slope": -1}}, "must be a number >= 0"),
    ({"types": {"slope": 0}}, "sum to 0"),
    ({"types": {"slope": 1}, "init_level": 10}, "must be below terrain.levels"),
    ({"types": {"slope": 1}, "stair_riser": [0.1, 0.05]}, "lo <= hi"),
    ({"types": {"slope": 1}, "resolution": 0}, "resolution"),
])
def test_bad_terrain_config_is_one_line(terrain, words):
    with pytest.raises(ConfigError) as e:
        EnvConfig.build({"terrain": terrain})
    assert words in str(e.value) and "\n" not in str(e.value)


def test_parse_terrain():
    assert parse_terrain("stairs") == ("stairs", 9) and parse_terrain("slope:3") == ("slope", 3)
    for bad in ("lava", "slope:10", "slope:-1", "slope:x", ""):
        with pytest.raises(UsageError):
            parse_terrain(bad)


def test_hold_refuses_bad_types_and_levels():
    env = terrain_env({"rough": 1.0}, n=2)
    with pytest.raises(ValueError):
        env.terrain.hold(["lava", "rough"], 1)
    with pytest.raises(ValueError):
        env.terrain.hold(["rough", "rough"], 10)
    env.close()


def _one_line(r):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, r.stderr)
    return lines[0]


def test_cli_terrain_flags_refuse_bad_values(cli, tmp_path):
    out = str(tmp_path / "demo")
    assert "unknown terrain type 'lava'" in _one_line(cli("demo", "--out", out, "--terrain", "lava"))
    assert "from 0 to 9" in _one_line(cli("demo", "--out", out, "--terrain", "stairs:12"))
    assert "unknown terrain type" in _one_line(cli("play", "--terrain", "mud"))
    assert not (tmp_path / "demo").exists()
    assert "invalid choice" in _one_line(cli("eval", "--suite", "terrains"))


def test_gym_env_on_terrain():
    from hopftrack.env.gym_env import Go1SpeedEnv

    env = Go1SpeedEnv(**{"terrain.types": {"stairs": 1.0, "slope": 1.0}})
    obs, _ = env.reset(seed=0, options={"terrain": "stairs:7", "target_speed": 0.4})
    t = env.unwrapped.env.terrain
    assert env.unwrapped.env.terrain.names[t.type[0]] == "stairs" and t.level[0] == 7
    obs, r, term, trunc, info = env.step(np.zeros(14))
    assert np.isfinite(r) and "v_ground" in info
    with pytest.raises(UsageError):
        env.reset(options={"terrain": "lava"})
    env.close()
    flat = Go1SpeedEnv()
    with pytest.raises(UsageError, match="the flat plane"):
        flat.reset(options={"terrain": "stairs"})
    flat.close()


def test_speed_cap_shrinks_the_draws_with_the_difficulty():
    env = terrain_env({"flat": 1.0, "stairs": 1.0}, n=4, speed_cap=0.5)
    t = env.terrain
    t.level[:] = [9, 9, 9, 0]  # envs 0, 1 flat lanes; 2, 3 stairs
    caps = t.speed_cap(np.arange(4), 1.5)
    assert caps[0] == caps[1] == 1.5 and caps[2] == pytest.approx(0.5) and caps[3] == pytest.approx(1.5 - 0.1 * 1.0)
    v = np.concatenate([env.draw_targets(np.arange(4)) for _ in range(200)]).reshape(200, 4)
    assert v[:, 2].max() <= 0.5 + 1e-12 and v[:, 0].max() > 1.0
    env.set_target_speed(1.2)  # a fixed command is not capped
    assert np.allclose(env.draw_targets(np.arange(4)), 1.2)
    env.close()


def test_speed_max_draws_a_type_s_targets_from_a_lower_range_at_every_level():
    """A type's ``speed_max`` scales the uniform draw into 0 .. speed_max on its lanes (spread over
    that range, not piled at its top), at every level; other lanes draw as before, the same numbers."""
    kw = dict(n=4, init_level=0)
    env, ref = (terrain_env({"flat": 1.0, "stairs": 1.0}, **kw, **extra) for extra in ({"speed_max": {"stairs": 0.6}}, {}))
    stairs = env.terrain.type == env.terrain.names.index("stairs")
    assert stairs.any() and (~stairs).any() and np.array_equal(stairs, ref.terrain.type == ref.terrain.names.index("stairs"))
    for t in (env.terrain, ref.terrain):
        t.level[:] = [0, 9, 0, 9]
    v = np.array([env.draw_targets(np.arange(4)) for _ in range(300)])
    w = np.array([ref.draw_targets(np.arange(4)) for _ in range(300)])
    assert np.array_equal(v[:, ~stairs], w[:, ~stairs])  # the other lanes: untouched
    on = v[:, stairs]
    assert on.max() <= 0.6 + 1e-12 and np.mean(on > 0.5) < 0.3 and 0.2 < on[on > 0].mean() < 0.4
    assert np.allclose(on[w[:, stairs] > 0], (0.6 / 1.5) * w[:, stairs][w[:, stairs] > 0])  # the same draw, scaled
    env.close(), ref.close()
    for bad in ({"stairz": 0.5}, {"stairs": 0.0}, {"stairs": -1.0}, {"stairs": float("nan")}, {"stairs": True}):
        with pytest.raises(ConfigError, match="speed_max"):
            TrainConfig.build({}, {"env.terrain.speed_max": bad, "env.terrain.types": {"stairs": 1.0}})


def test_suite_scoring_pieces():
    """The suite's pass rule, the step edges a lane has, and where its first staircase ends."""
    from hopftrack.evaluate import terrain as suite

    rows = [{"type": t, "level": lv, "value": 1.0, "unit": "cm", "target": v, "tracking_error": 0.05,
             "mean_speed_error": err, "fell": fell}
            for t in ("flat",) + suite.SUITE_TYPES for lv, err, fell in ((1, 0.02, False), (3, 0.2, False), (5, 0.0, True))
            for v in (0.2, 0.6)]
    s = suite._summaries(rows)
    assert all(s[t]["highest_passed"] == 1 for t in s) and s["slope"]["levels"][5]["falls"] == 2
    x = np.arange(0.0, 5.0, 0.5)
    h = np.array([0, 0, 0.1, 0.1, 0.2, 0.2, 0.1, 0.0, 0.0, 0.0])
    assert list(suite._edges(h, x, 0.05)) == [1.0, 2.0, 3.0, 3.5]
    assert suite._first_staircase_end(h, x) == 3.5
    assert suite._first_staircase_end(np.zeros(10), x) == 0.0


def test_run_on_terrain_records_the_ground_and_the_track(tiny_policy):
    from hopftrack.evaluate.terrain import run_on_terrain
    from hopftrack.learn.policy import load_policy

    s = run_on_terrain(load_policy(tiny_policy), ["slope", "stairs"], [9, 0], [0.5, 0.3], 0.5)
    assert s["v_ground"].shape == (50, 2) and s["x"].shape == (50, 2) and np.all(np.isfinite(s["v_ground"]))
    assert s["heights"].shape[0] == 2 and s["heights"].shape[1] == s["lane_x"].size
    assert s["heights"][0].max() > 0.5 or s["heights"][0].min() < -0.5  # a 15-degree slope lane rises or falls


def test_evaluations_of_a_terrain_trained_policy_run_on_the_plane(tiny_policy, tmp_path):
    """The protocol (and every suite built on evaluation_env) leaves a policy's training terrain
    out, as it leaves its randomisation out; the terrain suite sets its own ground."""
    from hopftrack.evaluate.protocol import evaluation_env
    from hopftrack.learn.policy import configure_policy, load_policy

    out = str(tmp_path / "on_terrain")
    configure_policy(tiny_policy, out, {"env.terrain.types": {"stairs": 1.0}})
    policy = load_policy(out)
    assert policy.config.env.terrain.active and not evaluation_env(policy).terrain.active
    assert evaluation_env(policy, terrain={"types": {"slope": 1.0}}).terrain.types == {"slope": 1.0}


# ------------------------------------------------------------------------------ stumble reflex
def test_stumble_trigger_fires_in_the_swing_window_and_holds_until_touchdown():
    from hopftrack.control.terms import stumble_trigger

    def phase(u, swing=True):  # the unit oscillator at x = u, in swing (z < 0) or stance
        return np.array([u]), np.array([-np.sqrt(1 - u * u) if swing else np.sqrt(1 - u * u)])

    fire = lambda st, u, f, swing=True: stumble_trigger(np.array([st]), *phase(u, swing), np.array([f]), 25.0, -0.7, 0.6)[0]  # noqa: E731
    assert fire(0, 0.0, 40.0) == 1.0  # mid-swing, a contact: stumbled
    assert fire(0, 0.0, 20.0) == 0.0  # below the force threshold
    assert fire(0, -0.9, 80.0) == 0.0  # just after lift-off: the foot still unloading
    assert fire(0, 0.8, 80.0) == 0.0  # the swing's end: an early touchdown on higher ground
    assert fire(1, 0.8, 0.0) == 1.0  # held through the rest of the swing
    assert fire(1, 0.5, 80.0, swing=False) == 0.0  # the stance clears it


def test_stumble_reflex_lifts_only_the_stumbled_swing_leg_and_needs_the_robot_s_sensors():
    from hopftrack.config import ConfigError
    from hopftrack.env.config import EnvConfig
    from hopftrack.env.locomotion import make_env

    with pytest.raises(ConfigError, match="sensors.estimator"):
        EnvConfig().replace(**{"control.terms": {"stumble_reflex": {}}})
    cfg = EnvConfig().replace(**{"num_envs": 1, "sensors.estimator": True, "control.terms": {"stumble_reflex": {"knee": 0.5}}})
    env = make_env(cfg)
    env.reset_all()
    core = env.control
    core.tg.x[:] = np.array([[0.0, 1.0, 0.0, 1.0]])  # FR and RR mid-swing (z = -1), FL and RL in stance
    core.tg.z[:] = np.array([[-1.0, 0.0, -1.0, 0.0]])
    core.state["stumbled"][:] = np.array([[1.0, 0.0, 0.0, 0.0]])  # FR met something
    term = next(t for t in core.terms if t.name == "stumble_reflex")
    offsets = np.zeros((1, 12))
    term.offsets(core, offsets)
    r = core.robot
    want = np.zeros(12)
    want[r.knee[0]] = r.knee_sign * 0.5
    np.testing.assert_allclose(offsets[0], want)
    env.close()


def test_the_foot_force_channels_read_the_robot_s_force_sensors_and_mirror_by_legs():
    """observation.foot_force: four channels, the force sensors / scale; over a trot in place the
    feet carry the robot's weight (sum over legs, time-averaged: m g / scale, within the sensors'
    per-foot gains 0.8-1.2); the mirror swaps FR<->FL, RR<->RL; refused without the estimator."""
    from hopftrack.control.terms import foot_force_channels
    from hopftrack.env.locomotion import make_env

    with pytest.raises(ConfigError, match="sensors.estimator"):
        EnvConfig().replace(**{"observation.foot_force": 100.0})
    with pytest.raises(ConfigError, match="foot_force"):
        EnvConfig().replace(**{"observation.foot_force": 0.0, "sensors.estimator": True})
    with pytest.raises(ConfigError, match="switch it on by observation.foot_force"):  # the policy's inputs follow env.observation
        EnvConfig().replace(**{"sensors.estimator": True, "control.terms": {"foot_force": {"scale": 100.0}}})
    np.testing.assert_allclose(foot_force_channels([-5.0, 50.0, 250.0, 900.0], 100.0), [0.0, 0.5, 2.5, 3.0])
    env = make_env(EnvConfig().replace(**{"num_envs": 2, "sensors.estimator": True, "observation.foot_force": 100.0}))
    sl = env.control.slices["foot_force"]
    assert env.obs_layout[-1][0] == "foot_force" and sl.stop == env.obs_dim
    env.reset_all()
    total = []
    for i in range(200):
        obs, *_ = env.step(np.zeros((2, 14)))
        np.testing.assert_allclose(obs[:, sl], foot_force_channels(env.control.sensors["foot_force"], 100.0))
        if i >= 50:
            total.append(obs[:, sl].sum(axis=1))
    weight = float(env.robot.model.body_subtreemass[env.robot.trunk_body]) * 9.81 / 100.0
    assert 0.75 * weight < np.mean(total) < 1.25 * weight, (np.mean(total), weight)
    x = np.arange(env.obs_dim, dtype=float)[None]
    np.testing.assert_array_equal(env.mirror.mirror_observation(x)[0, sl], x[0, sl][[1, 0, 3, 2]])
    env.close()


# ------------------------------------------------------------- thighs on edges, the knee residual
def test_a_thigh_on_an_edge_is_a_fall_only_under_the_flat_floor_criterion():
    from hopftrack.env.rewards import collision_penalty
    from hopftrack.env.termination import FallCriteria, fallen
    from hopftrack.robot.model import CONTACT_BODIES

    contacts = np.zeros((3, len(CONTACT_BODIES)), bool)
    contacts[1, CONTACT_BODIES.index("RL_thigh")] = True
    contacts[2, CONTACT_BODIES.index("FR_hip")] = True
    upright, rpy = np.full(3, 0.28), np.zeros((3, 3))
    assert fallen(upright, rpy, contacts).tolist() == [False, True, True]
    assert fallen(upright, rpy, contacts, FallCriteria(thigh_contact=False)).tolist() == [False, False, True]
    assert fallen(upright, rpy, contacts.any(axis=1)).tolist() == [False, True, True]  # the (N,) form as before
    thighs = contacts[:, [CONTACT_BODIES.index(f"{leg}_thigh") for leg in ("FR", "FL", "RR", "RL")]]
    assert collision_penalty(thighs.astype(float)).tolist() == [0.0, 1.0, 0.0]
    assert collision_penalty(0.0) == 0.0


def test_the_thigh_contact_is_read_from_mujoco_and_charged():
    """state.thigh_contact reads MuJoCo's contacts: standing, no thigh touches; the robot lowered
    until its thighs are in the floor, they all do. R_collision counts them (0 when standing)."""
    from hopftrack.env.rewards import collision_penalty

    cfg = EnvConfig().replace(**{"num_envs": 2, "physics.nthread": 1, "episode.init_joint_noise": 0.0,
                                 "episode.fall.thigh_contact": False, "reward.weights.collision": -0.5})
    env = LocomotionEnv(cfg, seed=0)
    _, _, term, _, info = env.step(np.zeros((2, 14)))
    assert not term.any() and info["reward_terms"]["collision"].tolist() == [0.0, 0.0]
    qpos, qvel = env.physics.qpos.copy(), np.zeros_like(env.physics.qvel)
    qpos[1, env.state.free_q + 2] = 0.06  # trunk origin 6 cm over the floor: the thighs reach into it
    env.physics.set_state([0, 1], qpos, qvel)
    assert env.state.thigh_contact[0].tolist() == [0.0] * 4 and env.state.thigh_contact[1].tolist() == [1.0] * 4
    assert collision_penalty(env.state.thigh_contact).tolist() == [0.0, 4.0]
    env.close()


def test_fine_tuning_to_another_knee_residual_scale_starts_with_the_same_joint_targets(tiny_policy, tmp_path):
    """``rescale_residuals``: the fine-tune's actor at its start, on the same robot state, commands
    the source's joint targets and the source's exploration in joint space."""
    import torch

    from conftest import tiny_config
    from hopftrack.control.layout import ACTION, layout_slices
    from hopftrack.env.observation import obs_layout
    from hopftrack.learn.network import observation_td
    from hopftrack.learn.policy import load_policy
    from hopftrack.learn.trainer import Trainer
    from hopftrack.robot.model import KNEE_JOINTS

    source = load_policy(tiny_policy)
    t = Trainer(tiny_config(init_from=tiny_policy, **{"env.action.knee_residual_scale": 0.3}), str(tmp_path / "k"),
                quiet=True)
    try:
        old = source.config.env.action.joint_residual_scales()
        new = t.cfg.env.action.joint_residual_scales()
        assert new[list(KNEE_JOINTS)].tolist() == [0.3] * 4 and old[list(KNEE_JOINTS)].tolist() == [0.1] * 4
        rng = np.random.default_rng(0)
        obs = rng.normal(size=(64, t.alg.actor.obs_dim)) * 0.5
        prev = layout_slices(obs_layout(t.cfg.env))["prev_action"]
        obs_new = obs.copy()
        obs_new[:, prev.start:prev.start + 12] *= old / new  # the last action in the new units
        a_old = source(obs)
        with torch.inference_mode():
            a_new = t.alg.actor(observation_td(torch.as_tensor(obs_new, dtype=torch.float32))).numpy()
        r = ACTION["residual"]
        np.testing.assert_allclose(a_new[:, r] * new, a_old[:, r] * old, atol=1e-5)
        np.testing.assert_allclose(a_new[:, 12:], a_old[:, 12:], atol=1e-5)
        std_old = source.actor.state_dict()["distribution.std_param"].numpy()[:12]
        std_new = t.alg.actor.state_dict()["distribution.std_param"].numpy()[:12]
        np.testing.assert_allclose(std_new * new, std_old * old, rtol=1e-6)
        assert not np.allclose(a_new[:, r], a_old[:, r])  # the knee rows did change
    finally:
        t.close()
