"""The Hopf TG against the paper's equations: limit cycle, stance fraction, signals."""

import json

import numpy as np
import pytest

from hopftrack.errors import UsageError
from hopftrack.tg import HopfTG, TGConfig, reference_speed, initial_state, phase_angle
from hopftrack.tg.generator import TGError

DT = 0.01

#: the paper's form of the oscillator (radius A_h), which these tests check against its equations
PAPER = dict(oscillator="amplitude", knee_lift_ramp=0.0)


def _run(tg, amps, periods):
    xs, zs = [], []
    for a, t in zip(amps, periods):
        tg.step(a, t, DT)
        xs.append(tg.x[0].copy())
        zs.append(tg.z[0].copy())
    return np.array(xs), np.array(zs)


def _measure(xs, zs):
    """Amplitude, period (upward z zero-crossings, interpolated) and stance fraction, leg FR."""
    x, z = xs[:, 0], zs[:, 0]
    r = np.hypot(x, z)
    up = np.flatnonzero((z[:-1] < 0) & (z[1:] >= 0))
    tc = (up + z[up] / (z[up] - z[up + 1])) * DT
    period = np.diff(tc).mean()
    whole = slice(up[0] + 1, up[-1] + 1)  # whole cycles only
    return r.mean(), r.min(), r.max(), period, np.mean(z[whole] > 0)


@pytest.mark.parametrize("amp,period,beta", [(0.1, 1.0, 0.5), (0.2, 0.4, 0.5), (0.3, 0.3, 0.6), (0.35, 0.25, 0.4)])
def test_limit_cycle_amplitude_period_stance(amp, period, beta):
    tg = HopfTG(1, TGConfig(beta=beta, **PAPER))
    tg.reset(amp)
    xs, zs = _run(tg, [amp] * 1500, [period] * 1500)
    r_mean, r_min, r_max, T, b = _measure(xs[300:], zs[300:])
    assert r_min == pytest.approx(amp, rel=0.01) and r_max == pytest.approx(amp, rel=0.01)
    assert T == pytest.approx(period, rel=0.01)
    assert b == pytest.approx(beta, rel=0.01)


def test_limit_cycle_tracks_parameters_that_change_during_the_run():
    tg = HopfTG(1, TGConfig(beta=0.5, **PAPER))
    tg.reset(0.1)
    # 3 s at (0.1, 0.5), then a ramp over 1 s to (0.3, 0.3), then 4 s there
    amps = np.r_[np.full(300, 0.1), np.linspace(0.1, 0.3, 100), np.full(400, 0.3)]
    periods = np.r_[np.full(300, 0.5), np.linspace(0.5, 0.3, 100), np.full(400, 0.3)]
    xs, zs = _run(tg, amps, periods)
    a1 = _measure(xs[100:300], zs[100:300])
    a2 = _measure(xs[450:], zs[450:])
    assert a1[0] == pytest.approx(0.1, rel=0.01) and a1[3] == pytest.approx(0.5, rel=0.01)
    assert a2[0] == pytest.approx(0.3, rel=0.01) and a2[3] == pytest.approx(0.3, rel=0.01)
    assert a2[4] == pytest.approx(0.5, rel=0.01)
    # during the ramp the radius lags the command (rate 2 alpha mu) but never runs away
    r = np.hypot(xs[:, 0], zs[:, 0])
    assert np.all(np.abs(r - amps) < 0.05)


def test_limit_cycle_holds_when_parameters_change_every_control_step():
    tg = HopfTG(1, TGConfig(beta=0.5, **PAPER))
    tg.reset(0.2)
    n = 1200
    amps = np.where(np.arange(n) % 2 == 0, 0.19, 0.21)  # jitter every control step
    xs, zs = _run(tg, amps, np.full(n, 0.4))
    r_mean, _, _, T, b = _measure(xs[200:], zs[200:])
    assert r_mean == pytest.approx(0.2, rel=0.01)
    assert T == pytest.approx(0.4, rel=0.01)
    assert b == pytest.approx(0.5, rel=0.01)


def test_knee_offset_is_zero_in_stance_and_flexes_in_swing(robot):
    tg = HopfTG(1, TGConfig(knee_amplitude=0.4, **PAPER))
    tg.reset(0.25)
    knee_stance, knee_swing = [], []
    for _ in range(200):
        tg.step(0.25, 0.4, DT)
        off = tg.joint_offsets(robot.thigh_sign, robot.knee_sign).reshape(4, 3)
        for leg in range(4):
            (knee_stance if tg.z[0, leg] > 0 else knee_swing).append(off[leg, 2])
        assert np.all(off[:, 0] == 0.0)  # no ab/ad signal
    assert np.all(np.array(knee_stance) == 0.0)
    swing = np.array(knee_swing)
    assert np.all(swing <= 0.0)  # Go1: more negative calf angle = more flexion
    assert swing.min() == pytest.approx(-0.4, abs=0.01)  # peaks at A_k mid-swing


def test_trot_pairs_diagonal_legs():
    x, z = initial_state("trot", 0.2, 0.5)
    np.testing.assert_allclose([x[0], z[0]], [x[3], z[3]])  # FR == RL
    np.testing.assert_allclose([x[1], z[1]], [x[2], z[2]])  # FL == RR
    np.testing.assert_allclose([x[0], z[0]], [-x[1], -z[1]], atol=1e-12)  # half a cycle apart
    # stance covers angles (0, pi) in beta of the cycle
    assert phase_angle(0.3, 0.6) == pytest.approx(np.pi * 0.5)


@pytest.mark.parametrize("beta", [0.5, 0.6])
def test_start_phase_puts_the_legs_at_that_cycle_fraction(beta):
    """start_phase s: leg i at cycle fraction s + offset_i. s = beta / 2 puts FR, RL mid-stance
    and FL, RR mid-swing (when swing and stance take the same share: half a cycle apart), with
    every thigh signal x = 0; s = 0 is the old reset, FR at touch-down (x = r, z = 0)."""
    r = 0.2
    x0, z0 = initial_state("trot", r, beta)
    np.testing.assert_allclose([x0[0], z0[0]], [r, 0.0], atol=1e-12)
    x, z = initial_state("trot", r, beta, beta / 2)
    np.testing.assert_allclose(np.arctan2(z, x)[[0, 3]], np.pi / 2)  # FR, RL mid-stance
    np.testing.assert_allclose(x[[0, 3]], 0.0, atol=1e-12)
    np.testing.assert_allclose(z[[0, 3]], r)
    swing_mid = phase_angle(beta / 2 + 0.5, beta)  # FL, RR half a cycle later
    np.testing.assert_allclose(np.arctan2(z, x)[[1, 2]] % (2 * np.pi), swing_mid)
    assert np.all(z[[1, 2]] < 0)  # in swing
    if beta == 0.5:
        np.testing.assert_allclose(x, 0.0, atol=1e-12)
    tg = HopfTG(3, TGConfig(start_phase=beta / 2, beta=beta))
    tg.reset(r)  # the env's TG resets there too (on its limit cycle, whatever its radius)
    np.testing.assert_allclose(np.arctan2(tg.z, tg.x), np.broadcast_to(np.arctan2(z, x), (3, 4)), atol=1e-12)


def _foot_x_in_trunk(robot, q12):
    import mujoco

    d = mujoco.MjData(robot.model)
    d.qpos[:] = robot.home_qpos
    d.qpos[robot.qpos_adr] = q12
    mujoco.mj_kinematics(robot.model, d)
    feet = []
    for leg in ("FR", "FL", "RR", "RL"):
        calf = robot.model.joint(f"{leg}_calf_joint").bodyid[0]
        g = [i for i in range(robot.model.ngeom) if robot.model.geom_bodyid[i] == calf
             and robot.model.geom_type[i] == mujoco.mjtGeom.mjGEOM_SPHERE][0]
        rel = d.geom_xpos[g] - d.xpos[robot.trunk_body]
        feet.append(d.xmat[robot.trunk_body].reshape(3, 3).T @ rel)
    return np.array(feet)


def test_stance_sweeps_the_foot_backward_by_the_stride_of_v_ref(robot):
    """Forward kinematics of our model: over one stance the foot moves backward (-x) by
    S = 4 l cos(theta0) sin(A_h), the stride that v_ref = S / (beta T) is built on."""
    amp, period, beta = 0.3, 0.4, 0.5
    tg = HopfTG(1, TGConfig(beta=beta, **PAPER))
    tg.reset(amp)
    xs = []
    in_stance = []
    for _ in range(int(2 * period / DT) + 1):
        tg.step(amp, period, DT)
        q = robot.nominal + tg.joint_offsets(robot.thigh_sign, robot.knee_sign)[0]
        xs.append(_foot_x_in_trunk(robot, q)[:, 0])
        in_stance.append(tg.z[0] > 0)
    xs, in_stance = np.array(xs), np.array(in_stance)
    for leg in range(4):
        dx = np.diff(xs[:, leg])[in_stance[1:, leg] & in_stance[:-1, leg]]
        assert np.all(dx < 0), "stance must sweep the foot backward"
    stance_x = xs[in_stance[:, 0], 0]
    stride = stance_x.max() - stance_x.min()
    expected = 4 * robot.link_length * np.cos(robot.theta0) * np.sin(amp)
    assert stride == pytest.approx(expected, rel=0.02)
    assert reference_speed(amp, period, beta, robot.link_length, robot.theta0) == pytest.approx(
        expected / (beta * period))


@pytest.mark.parametrize("kwargs", [dict(beta=0.0), dict(beta=1.0), dict(beta=-0.2), dict(gait="gallop")])
def test_bad_tg_config_is_refused(kwargs):
    with pytest.raises(ValueError, match="beta|gait"):
        TGConfig(**kwargs)


@pytest.mark.parametrize("amp,period", [(-0.1, 0.4), (0.0, 0.4), (0.2, 0.0), (0.2, -1.0), (np.nan, 0.4)])
def test_bad_tg_parameters_are_refused(amp, period):
    tg = HopfTG(1, TGConfig(**PAPER))
    tg.reset(0.2)
    with pytest.raises(TGError):
        tg.step(amp, period, DT)


# ------------------------------------------------------------------------------- the unit-radius form
def test_unit_oscillator_gives_the_papers_signals_on_the_limit_cycle():
    """The paper's radius-A_h oscillator is the unit one scaled by A_h (with alpha A_h^2 and the
    sharpness a A_h that the scaling implies): same states, same joint signals."""
    from hopftrack.control.hopf import joint_signals

    for amp in (0.1, 0.3):
        paper = HopfTG(1, TGConfig(oscillator="amplitude", knee_lift_ramp=0.0))
        unit = HopfTG(1, TGConfig(oscillator="unit", knee_lift_ramp=0.0, sharpness=200.0 * amp,
                                  alpha=100.0 * amp ** 2))
        paper.reset(amp)
        unit.reset(amp)
        for _ in range(150):
            paper.step(amp, 0.35, DT)
            unit.step(amp, 0.35, DT)
        np.testing.assert_allclose(unit.x * amp, paper.x, atol=1e-12)
        tp, kp = joint_signals(paper.x, paper.z, amp, 0.4)
        tu, ku = joint_signals(unit.x, unit.z, amp, 0.4, unit=True)
        np.testing.assert_allclose(tu, tp, atol=1e-12)
        np.testing.assert_allclose(ku, kp, atol=1e-12)


def test_unit_oscillator_stands_at_zero_amplitude_and_keeps_its_phase():
    from hopftrack.control.hopf import lift_scale

    tg = HopfTG(2, TGConfig())
    tg.reset(0.0)
    for _ in range(100):
        tg.step(np.array([0.0, 0.025]), 0.3, DT)
    offsets = tg.joint_offsets(-1.0, -1.0).reshape(2, 4, 3)
    assert np.all(offsets[0] == 0.0)  # A_h' = 0: no thigh sweep, no knee lift: four feet down
    assert np.all(tg.stance()[0] == 1.0)  # and the TG expects every foot on the ground
    np.testing.assert_allclose(np.hypot(tg.x, tg.z), 1.0, atol=1e-3)  # the phase runs on
    assert lift_scale(0.025, 0.05) == pytest.approx(0.5)
    assert np.abs(offsets[1, :, 2]).max() <= 0.5 * 0.4 + 1e-12  # half the knee lift at half the ramp
    assert set(np.round(tg.stance()[1], 6)) <= {0.5, 1.0}  # in swing: half expected on the ground


def test_negative_amplitude_is_refused_zero_only_with_the_unit_form():
    with pytest.raises(UsageError):
        HopfTG(1, TGConfig(oscillator="amplitude")).reset(0.0)
    with pytest.raises(UsageError):
        HopfTG(1, TGConfig()).reset(-0.1)


def test_saved_configs_without_the_new_fields_keep_the_form_they_were_trained_with():
    from hopftrack.learn.config import from_saved
    from hopftrack.learn.policy import load_policy

    cfg = load_policy("go1_full").config  # saved before tg.oscillator existed
    assert (cfg.env.tg.oscillator, cfg.env.tg.knee_lift_ramp, cfg.env.tg.scaling) == ("amplitude", 0.0, "go1")
    assert cfg.env.command.speed_range == (0.2, 1.2)
    new = from_saved(json.loads(cfg.replace(**{"env.tg.oscillator": "unit"}).to_json()), "x")
    assert new.env.tg.oscillator == "unit"  # a stored value is kept
