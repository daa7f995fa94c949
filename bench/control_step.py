"""One control step of the exported controller (``hopftrack export --out``): TG + observation +
ONNX inference + action -> joint targets, batch 1, one core.

    .venv/bin/python bench/control_step.py          # the record control_step of bench/results/results.jsonl

The shipped policy (or ``--policy``) is exported to a temporary folder; its runtime
(``hopftrack_runtime.Controller``, ONNX Runtime with ``intra_op_num_threads=1``, the process pinned
to one CPU core) first walks the simulated robot at 0.6 m/s for ``--record`` steps to record
realistic sensor values; then ``Controller.step(sensors, 0.6)`` is timed call by call
(``time.perf_counter_ns``) over ``--steps`` steps replaying those sensors, ``--repeats`` times after
``--warmup`` steps. Reported: median, p90, p99, max (us) of each run and, as the result, the run
with the lowest median (the machine may be shared; the load average is recorded), plus one run
timing the three stages separately (observation, ONNX, TG + joint targets). Goal: <= 100 us.
"""

from __future__ import annotations

import importlib
import os
import platform
import sys
import tempfile
import time

import numpy as np

from _runner import Bench, shown

BENCH = Bench(__file__, __doc__)
GOAL_US = 100.0
TARGET = 0.6


def stats(ns: np.ndarray) -> dict:
    us = np.asarray(ns, dtype=np.float64) / 1e3
    return {"median": float(np.median(us)), "p90": float(np.percentile(us, 90)),
            "p99": float(np.percentile(us, 99)), "mean": float(us.mean()), "max": float(us.max())}


def record_sensors(policy, controller, steps: int) -> list[dict]:
    """The runtime walks the simulated robot; the sensor values of each step, copied."""
    from hopftrack.deploy.export import sensors

    env = policy.make_env(**{"num_envs": 1, "episode.length": 10 ** 6, "episode.init_joint_noise": 0.0,
                             "physics.nthread": 1})
    env.set_target_speed([TARGET])
    env.reset_all()
    controller.reset(sensors(env))
    out = []
    for _ in range(steps):
        s = {k: np.array(v, dtype=np.float64) for k, v in sensors(env).items()}
        out.append(s)
        env.physics.step(controller.step(s, TARGET)[None])
    env.close()
    return out


def time_steps(controller, recorded: list[dict], steps: int, warmup: int) -> np.ndarray:
    controller.reset(recorded[0])
    n = len(recorded)
    for k in range(warmup):
        controller.step(recorded[k % n], TARGET)
    out = np.zeros(steps, dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(steps):
        s = recorded[k % n]
        t0 = clock()
        controller.step(s, TARGET)
        out[k] = clock() - t0
    return out


def time_stages(controller, recorded: list[dict], steps: int, warmup: int) -> dict:
    controller.reset(recorded[0])
    n = len(recorded)
    for k in range(warmup):
        controller.step(recorded[k % n], TARGET)
    t = np.zeros((steps, 3), dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(steps):
        s = recorded[k % n]
        t0 = clock()
        obs = controller.observation(s, TARGET)
        t1 = clock()
        a = controller.policy(obs)
        t2 = clock()
        controller.apply(a)
        t[k] = (t1 - t0, t2 - t1, clock() - t2)
    return {"observation": stats(t[:, 0]), "onnx_inference": stats(t[:, 1]), "tg_and_joint_targets": stats(t[:, 2])}


def main(argv=None) -> int:
    ap = BENCH.parser(policies="option")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--warmup", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--record", type=int, default=1000, help="simulated steps whose sensors are replayed")
    ap.add_argument("--core", type=int, default=None, help="CPU core to pin to (default: the last one allowed)")
    args = BENCH.parse(ap, argv)

    from hopftrack.deploy.export import export_controller
    from hopftrack.evaluate.demo import torch_threads

    policy = BENCH.policy(args.policy)
    with tempfile.TemporaryDirectory() as tmp, torch_threads(1):
        folder = os.path.join(tmp, "controller")
        export_controller(policy, folder)
        sys.path.insert(0, folder)
        runtime = importlib.import_module("hopftrack_runtime")
        recorded = record_sensors(policy, runtime.Controller(folder), args.record)
        allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        core = args.core if args.core is not None else (allowed[-1] if allowed else None)
        if core is not None:
            os.sched_setaffinity(0, {core})
        ctl = runtime.Controller(folder, threads=1)
        load_before = os.getloadavg()
        runs = [stats(time_steps(ctl, recorded, args.steps, args.warmup)) for _ in range(args.repeats)]
        stages = time_stages(ctl, recorded, args.steps, args.warmup)
        load_after = os.getloadavg()
    best = min(runs, key=lambda r: r["median"])
    import onnxruntime

    result = {
        "command": "python bench/control_step.py" + (f" --policy {args.policy}" if args.policy else ""),
        "what": "Controller.step(sensors, 0.6): observation + ONNX actor (batch 1) + TG + joint targets",
        "policy": shown(policy.source),
        "steps": args.steps, "warmup": args.warmup, "repeats": args.repeats, "recorded_sensor_steps": args.record,
        "onnxruntime_threads": 1, "pinned_core": core,
        "step_us": best, "goal_us": GOAL_US, "meets_goal_median": best["median"] <= GOAL_US,
        "meets_goal_p99": best["p99"] <= GOAL_US,
        "runs_us": runs, "stages_us": stages,
        "machine": {"cpu": _cpu(), "cores": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__, "onnxruntime": onnxruntime.__version__},
        "load_average_before": list(load_before), "load_average_after": list(load_after),
    }
    print(f"control step (batch 1, one core): median {best['median']:.1f} us, p90 {best['p90']:.1f} us, "
          f"p99 {best['p99']:.1f} us, max {best['max']:.1f} us (goal <= {GOAL_US:g} us)")
    for name, s in stages.items():
        print(f"  {name:22s} median {s['median']:.1f} us, p99 {s['p99']:.1f} us")
    print(f"load average {load_before[0]:.2f} before, {load_after[0]:.2f} after")
    BENCH.save(args, result)
    return 0


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


if __name__ == "__main__":
    BENCH.run(main)
