"""Randomised dynamics, latency, noise and pushes (env.randomization), the robustness suite,
and load_robot applying our physics settings to another MJCF."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hopftrack.env.config import EnvConfig
from hopftrack.env.locomotion import make_env
from hopftrack.env.metrics import recovery_time, running_mean

R = "randomization."


def env_with(**changes):
    base = {"num_envs": 4, "physics.nthread": 1}
    return make_env(EnvConfig().replace(**(base | {R + k: v for k, v in changes.items()})), seed=3)


def zero_action(env):
    return np.zeros((env.num_envs, 14))


def test_off_by_default_and_then_bit_identical_to_no_randomization():
    a, b = make_env(EnvConfig().replace(num_envs=3, **{"physics.nthread": 1})), env_with()
    assert a.randomizer is None and b.randomizer is None
    a.close(), b.close()


def test_dynamics_are_drawn_per_env_and_per_episode():
    env = env_with(friction=[0.4, 1.2], payload=[0.0, 3.0], kp_scale=[0.8, 1.2], kd_scale=[0.5, 0.6],
                   motor_strength=[0.9, 1.1], com_offset=0.02)
    rz, models = env.randomizer, env.physics.models
    assert len({id(m) for m in models}) == 4  # one model per env
    m0 = env.robot.model
    for i, m in enumerate(models):
        assert m.geom_friction[rz.floor, 0] == pytest.approx(rz.p["friction"][i])
        assert 0.4 <= m.geom_friction[rz.floor, 0] <= 1.2
        assert m.body_mass[rz.trunk] == pytest.approx(m0.body_mass[rz.trunk] + rz.p["payload"][i])
        np.testing.assert_allclose(m.actuator_gainprm[rz.act, 0], env.robot.kp * rz.p["kp"][i])
        np.testing.assert_allclose(-m.actuator_biasprm[rz.act, 2], env.robot.kd * rz.p["kd"][i])
        assert np.all(np.abs(m.body_ipos[rz.trunk, :2] - m0.body_ipos[rz.trunk, :2]) <= 0.02 + 1e-12)
    assert np.unique(np.round(rz.p["friction"], 6)).size == 4  # different per env
    before = rz.p["payload"].copy()
    env.reset_envs(np.array([1]))
    assert rz.p["payload"][1] != before[1] and np.array_equal(rz.p["payload"][[0, 2, 3]], before[[0, 2, 3]])
    env.close()


def test_latency_applies_the_targets_of_earlier_steps():
    env = env_with(latency_steps=[2, 2])
    rng = np.random.default_rng(0)
    computed, applied = [], []
    for k in range(6):
        a = rng.uniform(-1, 1, (4, 14))
        q = env.apply_action(a)  # what reaches the servos
        applied.append(q.copy())
        computed.append(env.randomizer.history[:, 0].copy())
        env.simulate(q)
    for k in range(2, 6):
        np.testing.assert_array_equal(applied[k], computed[k - 2])
    np.testing.assert_array_equal(applied[0], computed[0])  # a fresh episode starts undelayed
    env.close()


def test_pushes_add_the_velocity_in_the_heading_frame_at_the_interval():
    env = env_with(push_velocity=[1.0, 1.0], push_interval=[0.5, 0.5], push_direction="lateral")
    fv = env.state.free_v
    for k in range(50):  # pushes come when 0.5 s (50 steps) have passed: before the 51st step
        env.step(zero_action(env))
    v_before = env.physics.qvel[:, fv:fv + 2].copy()
    assert env.randomizer.pushes.sum() == 0
    env.randomizer.push(env.episode_length, env.state.rpy[:, 2], env.state, env.rng)
    dv = env.physics.qvel[:, fv:fv + 2] - v_before
    np.testing.assert_allclose(np.hypot(dv[:, 0], dv[:, 1]), 1.0, atol=1e-12)
    yaw = env.state.rpy[:, 2]
    along = np.abs(dv[:, 0] * np.cos(yaw) + dv[:, 1] * np.sin(yaw))
    assert np.all(along < 1e-9)  # sideways in the trunk's heading frame
    assert np.all(env.randomizer.pushes == 1)
    env.close()


def test_noise_reaches_the_actor_only_and_at_the_configured_scale():
    from hopftrack.env.observation import obs_slices
    from hopftrack.env.randomization import NOISE_SCALES

    env = make_env(EnvConfig().replace(num_envs=256, **{"physics.nthread": 1, R + "obs_noise": 1.0}), seed=1)
    obs, _, _, _, info = env.step(np.zeros((256, 14)))
    clean = info["critic_obs"]
    np.testing.assert_array_equal(clean, env.observation())
    d = obs - clean
    s = obs_slices()
    for name, scale in NOISE_SCALES.items():
        assert np.std(d[:, s[name]]) == pytest.approx(scale, rel=0.1), name
    assert np.all(d[:, s["target_speed"]] == 0) and np.all(d[:, s["prev_action"]] == 0)
    env.close()


def test_state_round_trip_with_randomization_continues_exactly():
    kw = dict(friction=[0.4, 1.2], payload=[0.0, 2.0], latency_steps=[0, 2], obs_noise=0.5,
              push_velocity=[0.3, 0.8], push_interval=[0.2, 0.4])
    a, b = env_with(**kw), env_with(**kw)
    rng = np.random.default_rng(0)
    for _ in range(30):
        a.step(rng.uniform(-1, 1, (4, 14)))
    b.set_state(a.get_state())
    acts = rng.uniform(-1, 1, (40, 4, 14))
    for act in acts:
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
    a.close(), b.close()


def test_bad_randomization_values_are_refused():
    from hopftrack.config import ConfigError

    for k, v in (("friction", [1.0, 0.5]), ("payload", [0, 50]), ("latency_steps", [0, 9]),
                 ("obs_noise", -1), ("push_direction", "up"), ("kp_scale", [0, 1])):
        with pytest.raises(ConfigError, match=f"randomization.{k}"):
            EnvConfig.build({"randomization": {k: v}})


def test_recovery_time_by_hand():
    dt = 0.01
    v = np.r_[np.full(100, 0.5), np.full(50, 1.5), np.full(200, 0.5)]  # a push at step 100, back at 150
    assert running_mean(np.arange(5.0), 2).tolist() == [0.0, 0.5, 1.5, 2.5, 3.5]
    t = recovery_time(v, 0.5, 100, dt)
    # the 30-sample mean is within 0.05 of 0.5 once at most 1 of its samples is 1.5: the window
    # [149, 178] ends 79 samples after the push (sample 100 is the first after it): 0.79 s
    assert t == pytest.approx(0.79, abs=1e-9)
    assert recovery_time(np.full(100, 1.0), 0.5, 10, dt) is None
    alive = np.r_[np.ones(120, bool), np.zeros(230, bool)]
    assert recovery_time(v, 0.5, 100, dt, alive=alive) is None  # fell before recovering


def test_suite_cli_writes_json_markdown_and_plot(cli, tmp_path, tiny_policy, monkeypatch):
    from hopftrack.evaluate import robustness

    monkeypatch.setattr(robustness, "CONDITIONS", robustness.CONDITIONS[:1] + robustness.CONDITIONS[-1:])
    monkeypatch.setattr(robustness.robustness_suite, "__defaults__",
                        (robustness.PAPER_SPEEDS, 20.0, 0, None, robustness.CONDITIONS[:1] + robustness.CONDITIONS[-1:], None,
                         None))
    r = cli("eval", "--policy", tiny_policy, "--suite", "robust", "--seconds", "0.6", "--speeds", "0.4,1.0",
            "--json", tmp_path / "s.json", "--markdown", tmp_path / "s.md", "--plot", tmp_path / "s.png")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "s.json").read_text())
    assert [c["condition"] for c in res["conditions"]] == ["nominal", "push 1.0 m/s fore-aft"]
    assert "| nominal |" in (tmp_path / "s.md").read_text()
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"


def test_suite_conditions_are_valid_env_configs():
    from hopftrack.evaluate.robustness import CONDITIONS

    names = [n for n, _ in CONDITIONS]
    assert len(set(names)) == len(names) >= 13
    for _, overrides in CONDITIONS:
        EnvConfig().replace(**overrides)


def test_hold_fixes_per_env_values_over_the_draws_and_refuses_what_it_cannot_hold():
    env = make_env(EnvConfig().replace(**{"num_envs": 3, "randomization.friction": [0.4, 1.2],
                                          "randomization.latency_steps": [0, 2]}), seed=0)
    r = env.randomizer
    r.hold(friction=[0.5, 0.8, 1.1], kp=[1.0, 0.9, 1.2], latency=[0, 2, 1])
    env.reset_all()
    assert r.p["friction"].tolist() == [0.5, 0.8, 1.1] and r.p["latency"].tolist() == [0, 2, 1]
    assert r.p["kp"][:, 0].tolist() == [1.0, 0.9, 1.2] and (r.p["kp"] == r.p["kp"][:, :1]).all()
    assert [m.geom_friction[r.floor, 0] for m in env.physics.models] == [0.5, 0.8, 1.1]
    for bad, match in (({"com": [0.0] * 3}, "not one of"), ({"friction": [0.5]}, "one value per env"),
                       ({"latency": [0, 3, 0]}, "latency must be in 0..2")):
        with pytest.raises(ValueError, match=match):
            r.hold(**bad)
    plain = make_env(EnvConfig().replace(**{"num_envs": 2, "randomization.latency_steps": [0, 1]}), seed=0)
    with pytest.raises(ValueError, match="per-env models"):
        plain.randomizer.hold(payload=[0.0, 1.0])


def test_suite_batches_only_the_conditions_that_draw_nothing_and_their_numbers_do_not_change(tiny_policy):
    from hopftrack.evaluate.robustness import CONDITIONS, plan_batches, run_batch, run_condition
    from hopftrack.learn.policy import load_policy

    policy = load_policy(tiny_policy)
    names = [[CONDITIONS[i][0] for i in b] for b in plan_batches(policy, CONDITIONS)]
    assert names[:2] == [["nominal", "latency 10 ms", "latency 20 ms"],
                         ["friction 0.4", "friction 1.2", "payload +3 kg", "kp, kd x 0.85", "kp, kd x 1.15"]]
    assert all(len(b) == 1 for b in names[2:]) and len(names) == 7  # noise and the four pushes: alone
    picked = [CONDITIONS[i] for i in (1, 3, 4)]  # friction 0.4, payload, gains (one batch: per-env models)
    speeds = (0.2, 0.4, 0.8, 1.2)  # MIN_SHARED_SPEEDS: below 4 rows torch's kernels round otherwise
    together = run_batch(policy, picked, speeds, 0.5)
    assert together == [run_condition(policy, o, speeds, 0.5) for _, o in picked]
    picked = [CONDITIONS[i] for i in (0, 7)]  # nominal, latency 20 ms (no per-env models)
    assert run_batch(policy, picked, speeds, 0.5) == [run_condition(policy, o, speeds, 0.5) for _, o in picked]
    assert all(len(b) == 1 for b in plan_batches(policy, CONDITIONS, 3))


def test_suite_on_two_processes_gives_the_numbers_of_one(tiny_policy):
    """The batches on forked worker processes: the same suite, float for float, in the same order
    (and the progress callback sees the conditions in their order)."""
    from hopftrack.evaluate.robustness import CONDITIONS, robustness_suite
    from hopftrack.learn.policy import load_policy

    policy = load_policy(tiny_policy)
    picked = [CONDITIONS[i] for i in (0, 1, 8, 9)]  # nominal, friction 0.4, noise, a push: three batches
    seen = []
    two = robustness_suite(policy, (0.2, 0.6), 0.6, conditions=picked, workers=2,
                           progress=lambda r: seen.append(r["condition"]))
    assert two == robustness_suite(policy, (0.2, 0.6), 0.6, conditions=picked, workers=1)
    assert seen == [c[0] for c in picked]


def test_load_robot_applies_our_physics_to_another_mjcf_and_says_what_changed(tmp_path):
    from hopftrack.robot import default_xml, load_robot

    text = open(default_xml()).read()
    text = text.replace('integrator="implicitfast"', 'integrator="Euler"').replace('armature="0.00906"', 'armature="0"')
    text = text.replace('timestep="0.005"', 'timestep="0.002"')
    p = tmp_path / "other.xml"
    p.write_text(text)
    r = load_robot(p)
    joined = " | ".join(r.changes)
    assert "integrator EULER -> IMPLICITFAST" in joined and "timestep 0.002 -> 0.005 s" in joined
    assert "FR_calf armature 0 -> 0.00906" in joined and "FR_thigh armature" not in joined
    ours = load_robot()
    assert ours.changes == ()
    np.testing.assert_allclose(r.model.dof_armature, ours.model.dof_armature)
    assert r.model.opt.integrator == ours.model.opt.integrator


def test_free_cores_and_the_evaluation_physics_threads(monkeypatch):
    from hopftrack import cores
    from hopftrack.evaluate import protocol

    assert 1 <= cores.free_cores(0.01) <= len(cores.usable_cpus())
    monkeypatch.setattr(cores, "free_cores", lambda: 2)
    assert [protocol.physics_threads(n) for n in (6, 2 * protocol.ENVS_PER_THREAD - 1, 2 * protocol.ENVS_PER_THREAD, 500)] \
        == [1, 1, 2, 2]
    monkeypatch.setattr(cores, "free_cores", lambda: 1)  # one core busy: one thread, whatever the batch
    assert protocol.physics_threads(500) == 1
    monkeypatch.undo()

    def no_proc(cpus):
        raise OSError("no /proc/stat")

    monkeypatch.setattr(cores, "_idle_and_total", no_proc)
    assert cores.free_cores(0.0) == len(cores.usable_cpus())  # nothing to measure: the CPU count


def _square(x):
    return x * x


def _fail(x):
    raise ValueError(f"task {x} failed")


def test_run_tasks_on_workers_gives_every_result_and_raises_a_task_s_error():
    from hopftrack.evaluate.workers import in_order, run_tasks

    tasks = [(_square, (k,), {}) for k in range(6)]
    seen = []
    done = in_order(run_tasks(tasks, workers=2), lambda k, got: seen.append((k, sorted(got)[:k + 1] == list(range(k + 1)))))
    assert done == {k: k * k for k in range(6)} and seen == [(k, True) for k in range(6)]  # each after those before
    assert dict(run_tasks(tasks, workers=1)) == done
    with pytest.raises(ValueError, match="task 1 failed"):
        dict(run_tasks([(_square, (0,), {}), (_fail, (1,), {})], workers=2))
