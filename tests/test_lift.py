"""The TG's knee lift as an action of the policy (``env.tg.lift_range``): the action sets A_k'
of the TG's swing as it sets A_h' and T'; its middle is the fixed-lift TG, the mirror keeps it,
a fine-tune from a policy without it starts acting as its source, and the export runs it."""

import numpy as np
import pytest

from hopftrack.control import ControllerCore
from hopftrack.control.layout import action_layout, obs_layout
from hopftrack.env.config import EnvConfig
from hopftrack.env.control import control_params

LIFT = (0.1, 0.7)


def _core(robot, n, **tg):
    cfg = EnvConfig().replace(**{f"tg.{k}": v for k, v in tg.items()})
    core = ControllerCore(control_params(cfg, robot), n)
    core.reset(np.arange(n), np.zeros(n))
    return core


def test_the_lift_action_sets_the_knee_lift_of_a_fixed_lift_tg(robot):
    """Joint targets with the lift action ``a`` are those of the TG whose fixed A_k is
    ``(lo + hi) / 2 + (hi - lo) / 2 a`` (the zero action: the middle), for random residual and TG
    actions over 300 control steps; the action's ends are the range's ends."""
    rng = np.random.default_rng(0)
    lifts = np.array([-1.0, -0.3, 0.0, 0.5, 1.0])
    moved = _core(robot, lifts.size, lift_range=LIFT)
    fixed = [_core(robot, 1, knee_amplitude=0.4 + 0.3 * a) for a in lifts]
    assert moved.action_dim == 15 and fixed[0].action_dim == 14
    for _ in range(300):
        a = rng.uniform(-1.2, 1.2, (lifts.size, 14))
        q = moved.act(np.concatenate([a, lifts[:, None]], axis=1))
        for i, core in enumerate(fixed):
            np.testing.assert_allclose(q[i], core.act(a[i:i + 1])[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(moved.knee_lift, 0.4 + 0.3 * lifts)
    assert moved.params.tg.knee_lift(np.array([-5.0, 5.0])).tolist() == pytest.approx(list(LIFT))  # clipped


def test_the_knee_peaks_at_the_lift_the_action_sets(robot):
    """In a steady trot with zero residuals the knee's TG offset peaks (mid-swing) at the lift
    the action sets, and is 0 in stance."""
    core = _core(robot, 3, lift_range=LIFT)
    a = np.zeros((3, 15))
    a[:, 12] = 1.0  # the largest stride: lift_scale 1
    a[:, 14] = [-1.0, 0.0, 1.0]
    knee, nominal = core.robot.knee, np.asarray(core.robot.nominal)
    deepest = np.zeros(3)
    for _ in range(200):
        q = core.act(a) - nominal
        assert np.all(np.abs(q[:, knee][core.tg.z >= 0]) < 1e-12)
        deepest = np.maximum(deepest, np.abs(q[:, knee]).max(axis=1))
    np.testing.assert_allclose(deepest, [0.1, 0.4, 0.7], atol=0.01)


def test_the_lift_channel_is_kept_by_the_mirror_and_the_maps_are_involutions(robot):
    from hopftrack.env.mirror import MirrorMaps

    rows = obs_layout(foot_force=True, lift=True)
    m = MirrorMaps(robot, rows)
    assert len(m.act_perm) == 15 and m.act_perm[14] == 14 and m.act_sign[14] == 1.0
    rng = np.random.default_rng(1)
    o, a = rng.normal(size=(6, sum(r[1] for r in rows))), rng.normal(size=(6, 15))
    np.testing.assert_array_equal(m.mirror_observation(m.mirror_observation(o)), o)
    np.testing.assert_array_equal(m.mirror_action(m.mirror_action(a)), a)
    prev = {r[0]: r[1] for r in rows}["prev_action"]
    start = sum(r[1] for r in rows[:[r[0] for r in rows].index("prev_action")])
    cols = slice(start, start + prev)
    np.testing.assert_array_equal(m.mirror_observation(o)[:, cols], m.mirror_action(o[:, cols]))
    assert [r[0] for r in action_layout(lift=True)][-1] == "tg_lift"


def test_a_grown_actor_acts_as_its_source_with_the_lift_at_the_middle():
    """grow_inputs + grow_outputs: the source's 14 actions whatever the new prev_action column,
    the lift action's mean 0 (the source's fixed A_k at the range's middle), its std the one
    given; a source with more actions than the run's is refused."""
    import torch

    from hopftrack.learn.config import PolicyNetConfig
    from hopftrack.learn.network import build_actor, grow_inputs, grow_outputs, observation_td

    old, new = obs_layout(), obs_layout(lift=True)
    n_old, n_new = sum(r[1] for r in old), sum(r[1] for r in new)
    torch.manual_seed(0)
    a0, a1 = build_actor(PolicyNetConfig(), n_old, 14), build_actor(PolicyNetConfig(), n_new, 15)
    a0.obs_normalizer.train()
    a0.obs_normalizer(torch.randn(64, n_old) * 3 + 1)
    a1.load_state_dict(grow_outputs(grow_inputs(a0.state_dict(), old, new), 14, 15, 0.3))
    a0.eval(), a1.eval()
    y = torch.randn(8, n_old)
    grown = torch.cat([y, torch.randn(8, 1)], dim=1)  # prev_action is the last channel: its new value
    with torch.no_grad():
        out = a1(observation_td(grown))
        np.testing.assert_allclose(out[:, :14].numpy(), a0(observation_td(y)).numpy(), atol=1e-6)
        assert torch.all(out[:, 14] == 0.0)
    std = a1.state_dict()["distribution.std_param"]
    assert float(std[14]) == pytest.approx(0.3) and torch.equal(std[:14], a0.state_dict()["distribution.std_param"])
    with pytest.raises(ValueError):
        grow_inputs(a1.state_dict(), new, old)  # prev_action shrinks
    with pytest.raises(ValueError):
        grow_outputs(a0.state_dict(), 15, 16, 0.3)


def _one_line(r):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, r.stderr)
    return lines[0]


@pytest.mark.parametrize("value", ["[0.8, 0.2]", "[-0.1, 0.5]", "[0.2, 1.6]", "[0.3]", "high"])
def test_a_bad_lift_range_is_one_line(cli, tmp_path, value):
    r = cli("train", "--out", tmp_path / "run", "--env.tg.lift-range", value, "--steps", "128")
    assert "lift_range" in _one_line(r)
    assert not (tmp_path / "run").exists()


@pytest.fixture(scope="module")
def lift_policy(tmp_path_factory):
    """A tiny policy fine-tuned from a tiny forward one into the lift action (two iterations)."""
    from conftest import tiny_config
    from hopftrack.learn.trainer import Trainer

    runs = tmp_path_factory.mktemp("lift")
    grown = {"env.tg.lift_range": LIFT, "init_from": str(runs / "source" / "policy")}
    for name, kw in (("source", {}), ("lift", grown)):
        t = Trainer(tiny_config(**kw), str(runs / name), quiet=True)
        try:
            t.train()
        finally:
            t.close()
        if name == "lift":
            assert any("new actions (after the source's 14)" in n for n in t.notes), t.notes
    return str(runs / "lift" / "policy"), str(runs / "source" / "policy")


def test_a_lift_policy_loads_exports_and_replays_and_its_layout_is_fixed(lift_policy, export_dir, cli, tmp_path):
    """The policy acts with 15 values; the export's replay check (runtime against env) passes and
    controller.json holds the lift (an export without it has none, as before); configure cannot
    switch the lift off, nor can a run without it start from it."""
    import json

    from hopftrack.learn.policy import load_policy

    lift, _ = lift_policy
    p = load_policy(lift)
    env = p.make_env(**{"num_envs": 2})
    assert env.action_dim == 15 and p(np.zeros((2, env.obs_dim))).shape == (2, 15)
    out = tmp_path / "export"
    r = cli("export", "--policy", lift, "--out", out)
    assert r.returncode == 0, r.stderr
    spec = json.loads((out / "controller.json").read_text())
    assert spec["action"]["size"] == 15 and spec["control"]["tg"]["lift_range"] == list(LIFT)
    assert spec["action"]["layout"][-1]["name"] == "tg_lift"
    plain = json.loads(open(f"{export_dir}/controller.json").read())
    assert plain["action"]["size"] == 14 and "lift_range" not in plain["control"]["tg"]
    r = cli("configure", "--policy", lift, "--out", tmp_path / "c", "--env.tg.lift-range", "null")
    assert "layout" in _one_line(r) and not (tmp_path / "c").exists()
    r = cli("train", "--out", tmp_path / "back", "--init-from", lift, "--steps", "128")
    assert "env.tg.lift_range" in _one_line(r)
