"""What the terrain costs the collection: env steps per second with the policy acting, flat
plane vs heightfield ground, interleaved in one process, and the contacts per physics step.

Variants (64 envs, one physics thread, one torch thread, the policy's training env without its
randomisation):

* ``flat``: the plane, one model for all envs;
* ``flat, a model per env``: the plane, each env its own ``MjModel`` copy (as training's
  randomisation and the terrain give it: the fair baseline of a robust training run);
* ``terrain``: the five terrain types in equal shares at their top level (``env.terrain``'s
  defaults: 4 cm grid);
* ``terrain 8 cm grid``: the same at ``terrain.resolution`` 0.08.

Each round runs every variant for ``--steps`` control steps after 30 steps of warm-up; the
rate is the median over ``--rounds``. The contacts are counted on the states of the last round
(``mj_forward`` on each env's state: MuJoCo's hfield collision makes a contact per prism a
foot touches, the plane one per foot).

Then, per lane type (and the plane), where the physics time goes: MuJoCo's own timers over
``--physics-steps`` physics steps of one env of each type, from its state at the end (one
``MjData`` each, the control targets held): the physics step and the collision's narrow phase and
midphase (``mjTIMER_COL_NARROW``), in microseconds per physics step.

Writes the record ``terrain_cost`` of bench/results/results.jsonl.

    .venv/bin/python bench/terrain_cost.py
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from _runner import Bench, check_positive
from hopftrack.env.locomotion import make_env
from hopftrack.env.terrain import TERRAIN_TYPES
from hopftrack.evaluate.protocol import torch_threads

BENCH = Bench(__file__, __doc__)
TOP = {"types": {t: 1.0 for t in TERRAIN_TYPES}, "levels": 10, "init_level": 9, "curriculum": False}
VARIANTS = {"flat": {}, "flat, a model per env": {}, "terrain": {"terrain": TOP},
            "terrain 8 cm grid": {"terrain": TOP | {"resolution": 0.08}}}


def contacts(env) -> float:
    """Mean contacts per env over the current states."""
    out = []
    for i, m in enumerate(env.physics.models):
        d = mujoco.MjData(m)
        mujoco.mj_setState(m, d, env.physics.state[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(m, d)
        out.append(d.ncon)
    return float(np.mean(out))


def physics_timers(env, i: int, steps: int) -> dict:
    """MuJoCo's timers (us per physics step) of env ``i``'s model from its current state, its last
    joint targets held (the robot stands or stumbles on: the ground under it is what is timed)."""
    m = env.physics.models[i]
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, env.physics.state[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    d.ctrl[:] = env.physics.controls[i]  # the last control step's targets, held
    mujoco.mj_forward(m, d)
    for t in range(len(d.timer)):
        d.timer[t].duration, d.timer[t].number = 0.0, 0
    for _ in range(steps):
        mujoco.mj_step(m, d)
    us = {k: 1e6 * d.timer[t].duration / steps for k, t in
          (("step", mujoco.mjtTimer.mjTIMER_STEP), ("narrow", mujoco.mjtTimer.mjTIMER_COL_NARROW))}
    return us | {"contacts": int(d.ncon)}


def main(argv=None) -> int:
    ap = BENCH.parser(policies="option")
    ap.add_argument("--steps", type=int, default=300, help="control steps per variant and round (default 300)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    ap.add_argument("--physics-steps", type=int, default=2000,
                    help="physics steps per lane type for MuJoCo's timers (default 2000)")
    args = BENCH.parse(ap, argv)
    check_positive(args.physics_steps, "--physics-steps", "number of physics steps, e.g. 2000")
    check_positive(args.steps, "--steps", "number of control steps, e.g. 300")
    check_positive(args.rounds, "--rounds", "number of rounds, e.g. 3")
    name, policy = next(iter(BENCH.policies([args.policy] if args.policy else [None])))
    base = policy.config.env.replace(**{"num_envs": 64, "physics.nthread": 1, "randomization": {}})
    envs = {k: make_env(base.replace(**ch), seed=0) for k, ch in VARIANTS.items()}
    envs["flat, a model per env"].physics.own_models()
    obs = {k: e.reset_all() for k, e in envs.items()}
    rates = {k: [] for k in envs}
    with torch_threads(1):
        for k, e in envs.items():
            for _ in range(30):
                obs[k] = e.step(np.asarray(policy(obs[k]), float))[0]
        for r in range(args.rounds):
            for k, e in envs.items():
                t = time.perf_counter()
                for _ in range(args.steps):
                    obs[k] = e.step(np.asarray(policy(obs[k]), float))[0]
                rates[k].append(e.num_envs * args.steps / (time.perf_counter() - t))
    result = {"policy": name, "num_envs": 64, "steps": args.steps, "rounds": args.rounds, "variants": {}}
    flat = float(np.median(rates["flat"]))
    own = float(np.median(rates["flat, a model per env"]))
    for k, e in envs.items():
        rate = float(np.median(rates[k]))
        result["variants"][k] = {"env_steps_per_s": rate, "rates": rates[k], "vs_flat": rate / flat,
                                 "vs_flat_model_per_env": rate / own, "contacts_per_env": contacts(e)}
        print(f"{k:<24} {rate:8.0f} env steps/s  ({rate / flat:.2f} x flat, {rate / own:.2f} x flat with a model "
              f"per env)  contacts per env {contacts(e):.1f}")
    timers = {"plane": physics_timers(envs["flat, a model per env"], 0, args.physics_steps)}
    t = envs["terrain"].terrain
    for k, name in enumerate(t.names):
        timers[name] = physics_timers(envs["terrain"], int(np.flatnonzero(t.type == k)[0]), args.physics_steps)
    result["physics_us_per_step"] = timers
    for name, v in timers.items():
        print(f"{name:<8} physics step {v['step']:6.1f} us, of it narrow phase and midphase {v['narrow']:5.1f} us "
              f"({v['contacts']} contacts)")
    for e in envs.values():
        e.close()
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
