"""LocomotionEnv throughput against bare ``mujoco.mj_step`` on the same model.

    .venv/bin/python bench/env_throughput.py            # the record env_throughput of bench/results/results.jsonl

Env steps/s (one env step = one 100 Hz control step of one env = ``substeps`` physics steps plus
TG, observation, reward, termination and resets) for N in {1, 16, 64} envs with 1 and 2 physics
threads (``EnvConfig.physics.nthread``), uniform random actions in [-1, 1] from a seeded generator.
Baseline: bare ``mj_step`` on ``load_robot().model`` for N=64 MjData replaying the joint targets
and resets the env produced in the same benchmark (so the physics does the same work: walking,
falling, resetting), split over 1 or 2 ``ThreadPoolExecutor`` threads (``mj_step`` releases the
GIL), each thread stepping its share for the whole run (no per-step synchronisation).
``ratio_to_mj_step`` = env steps/s (N=64, 2 threads) / (bare 2-thread mj_step/s / substeps).
Each number is the best of ``--repeats`` timed runs (the machine may be shared); the load
average is recorded with the results.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from hopftrack.env.config import EnvConfig
from hopftrack.env.locomotion import LocomotionEnv
from _runner import Bench
from hopftrack.robot import load_robot

BENCH = Bench(__file__, __doc__)


def bench_env(robot, n: int, nthread: int, steps: int, warmup: int, repeats: int, seed: int = 0) -> float:
    env = LocomotionEnv(EnvConfig.build({"num_envs": n, "physics": {"nthread": nthread}}), robot=robot, seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (warmup + steps, n, 14))
    for k in range(warmup):
        env.step(actions[k])
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(warmup, warmup + steps):
            env.step(actions[k])
        best = min(best, time.perf_counter() - t0)
    env.close()
    return n * steps / best


def record_env(robot, n: int, steps: int, seed: int = 0) -> dict:
    """Runs the env (1 thread) as the N=n benchmark does and records, per control step, the
    joint targets it sent to MuJoCo and the states it reset envs to, for the bare replay."""
    env = LocomotionEnv(EnvConfig.build({"num_envs": n, "physics": {"nthread": 1}}), robot=robot, seed=seed)
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, n, 14))
    ctrl = np.zeros((steps, n, robot.model.nu))
    resets = []
    qpos0, qvel0 = env.physics.qpos.copy(), env.physics.qvel.copy()
    for k in range(steps):
        _, _, _, _, info = env.step(actions[k])
        ctrl[k] = env.physics._control[:, 0]
        done = info.get("final_envs", np.zeros(0, int))
        resets.append({int(i): (env.physics.qpos[i].copy(), env.physics.qvel[i].copy()) for i in done})
    env.close()
    return {"ctrl": ctrl, "resets": resets, "qpos0": qpos0, "qvel0": qvel0}


def bench_mj_step(robot, rec: dict, nthread: int, warmup: int, repeats: int) -> float:
    """Bare mj_step/s replaying the env's recorded joint targets and resets on N MjData (same
    physics regime: walking, falling, resetting), split over ``nthread`` threads."""
    m = robot.model
    n = rec["ctrl"].shape[1]
    steps = rec["ctrl"].shape[0] - warmup
    datas = [mujoco.MjData(m) for _ in range(n)]
    sub = robot.substeps
    ctrl, resets = rec["ctrl"], rec["resets"]

    def init(rows):
        for i in rows:
            d = datas[i]
            mujoco.mj_resetData(m, d)
            d.qpos[:], d.qvel[:] = rec["qpos0"][i], rec["qvel0"][i]

    def run(rows, k0, k1):
        step = mujoco.mj_step
        for k in range(k0, k1):
            rk, ck = resets[k], ctrl[k]
            for i in rows:
                d = datas[i]
                d.ctrl[:] = ck[i]
                for _ in range(sub):
                    step(m, d)
                if i in rk:
                    d.qpos[:], d.qvel[:] = rk[i]
    chunks = [list(range(i, n, nthread)) for i in range(nthread)]
    best = float("inf")
    with ThreadPoolExecutor(nthread) as pool:
        for _ in range(repeats):
            init(range(n))
            list(pool.map(lambda c: run(c, 0, warmup), chunks))
            t0 = time.perf_counter()
            list(pool.map(lambda c: run(c, warmup, warmup + steps), chunks))
            best = min(best, time.perf_counter() - t0)
    return n * steps * sub / best


def main(argv=None) -> int:
    ap = BENCH.parser()
    ap.add_argument("--steps", type=int, default=300, help="timed control steps per run")
    ap.add_argument("--warmup", type=int, default=50, help="untimed control steps first")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per config (best is kept)")
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 16, 64])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = BENCH.parse(ap, argv)

    robot = load_robot()
    load_before = os.getloadavg()
    env_rows = []
    for n in args.envs:
        for t in args.threads:
            sps = bench_env(robot, n, t, args.steps, args.warmup, args.repeats)
            env_rows.append({"num_envs": n, "nthread": t, "env_steps_per_s": sps})
            print(f"env      N={n:3d} threads={t}: {sps:10.0f} env steps/s", flush=True)
    n_bare = max(args.envs)
    bare_rows = []
    rec = record_env(robot, n_bare, args.warmup + args.steps)
    for t in args.threads:
        mjs = bench_mj_step(robot, rec, t, args.warmup, args.repeats)
        bare_rows.append({"num_envs": n_bare, "nthread": t, "mj_steps_per_s": mjs,
                          "control_steps_per_s": mjs / robot.substeps})
        print(f"mj_step  N={n_bare:3d} threads={t}: {mjs:10.0f} mj_step/s = "
              f"{mjs / robot.substeps:10.0f} control steps/s", flush=True)
    load_after = os.getloadavg()

    t_ref = max(args.threads)
    env_ref = next(r for r in env_rows if r["num_envs"] == n_bare and r["nthread"] == t_ref)
    bare_ref = next(r for r in bare_rows if r["nthread"] == t_ref)
    ratio = env_ref["env_steps_per_s"] / bare_ref["control_steps_per_s"]

    print()
    print(f"{'config':<24}{'steps/s':>12}{'per thread':>12}")
    for r in env_rows:
        print(f"{'env N=%d x%d' % (r['num_envs'], r['nthread']):<24}"
              f"{r['env_steps_per_s']:12.0f}{r['env_steps_per_s'] / r['nthread']:12.0f}")
    for r in bare_rows:
        print(f"{'bare mj_step/%d N=%d x%d' % (robot.substeps, r['num_envs'], r['nthread']):<24}"
              f"{r['control_steps_per_s']:12.0f}{r['control_steps_per_s'] / r['nthread']:12.0f}")
    print(f"ratio_to_mj_step (N={n_bare}, {t_ref} threads): {ratio:.3f}   (target >= 0.6)")
    print(f"load average before/after: {load_before[0]:.2f} / {load_after[0]:.2f} on {os.cpu_count()} cores")

    BENCH.save(args, {
        "command": " ".join(["python bench/env_throughput.py", *(argv if argv is not None else sys.argv[1:])]),
        "substeps": robot.substeps,
        "timestep": robot.timestep,
        "steps": args.steps, "warmup": args.warmup, "repeats": args.repeats,
        "env": env_rows,
        "bare_mj_step": bare_rows,
        "ratio_to_mj_step": ratio,
        "ratio_config": {"num_envs": n_bare, "nthread": t_ref},
        "loadavg_before": load_before, "loadavg_after": load_after,
        "cpu_count": os.cpu_count(),
        "mujoco": mujoco.__version__, "numpy": np.__version__, "python": platform.python_version(),
        "machine": platform.machine(),
    })
    return 0


if __name__ == "__main__":
    BENCH.run(main)
