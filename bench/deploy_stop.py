"""What a stop does in simulation: the exported controller walks, then the nominal pose is sent.

    .venv/bin/python bench/deploy_stop.py           # the record deploy_stop of bench/results/results.jsonl

The shipped policy (or ``--policy``) is exported; its runtime (``hopftrack_runtime.Controller``)
walks the simulated robot from standing at each target speed, and at one of ``--phases`` moments
(3.00 s, 3.04 s, ... : different points of the gait cycle) the loop stops calling ``step()`` and
sends a stop for 2 s: ``stand`` = ``Controller.stand_targets()`` (the nominal pose) at once, or
``ramp`` = a linear blend from the last targets to the nominal pose over ``--ramp`` s. Reported per
variant: falls (``Controller.fallen`` or a trunk / hip / thigh floor contact), the largest
|roll| / |pitch| during the stop, the largest |v_x| 2 s after it, the peak joint torque.
Simulation only: nothing here was run on hardware.
"""

from __future__ import annotations

import importlib
import os
import sys
import tempfile

import numpy as np

from _runner import Bench, shown
from hopftrack.errors import UsageError

BENCH = Bench(__file__, __doc__)


def run(policy, runtime, folder, speed, walk_steps, stop_steps, ramp_steps):
    from hopftrack.deploy.export import sensors

    env = policy.make_env(**{"num_envs": 1, "episode.length": 10 ** 6, "episode.init_joint_noise": 0.0,
                             "physics.nthread": 1})
    env.reset_all()
    ctl = runtime.Controller(folder)
    ctl.reset(sensors(env))
    q = ctl.stand_targets()
    for _ in range(walk_steps):
        q = ctl.step(sensors(env), speed)
        env.physics.step(q[None])
    walking_fell = bool(ctl.fallen(sensors(env)))
    stand, fell, roll, pitch, torque = ctl.stand_targets(), False, 0.0, 0.0, 0.0
    for k in range(stop_steps):
        w = 1.0 if ramp_steps == 0 else min(1.0, (k + 1) / ramp_steps)
        env.physics.step(((1.0 - w) * q + w * stand)[None])
        s = sensors(env)
        fell |= bool(ctl.fallen(s)) or bool(env.state.body_contact[0])
        roll, pitch = max(roll, abs(float(s["rpy"][0]))), max(pitch, abs(float(s["rpy"][1])))
        torque = max(torque, float(np.abs(env.state.torque[0]).max()))
    v_end = abs(float(sensors(env)["base_linvel"][0]))
    env.close()
    return {"walking_fell": walking_fell, "fell": fell, "max_roll": roll, "max_pitch": pitch,
            "v_end": v_end, "max_torque": torque}


def main(argv=None) -> int:
    ap = BENCH.parser(policies="option")
    ap.add_argument("--speeds", default="0.2,0.6,1.0,1.2")
    ap.add_argument("--phases", type=int, default=10, help="stop moments, 0.04 s apart from 3 s on")
    ap.add_argument("--ramp", type=float, default=0.5, help="seconds of the ramp variant")
    args = BENCH.parse(ap, argv)
    try:
        speeds = [float(v) for v in args.speeds.split(",")]
    except ValueError:
        raise UsageError(f"--speeds {args.speeds!r}: give comma-separated speeds (m/s)") from None
    if args.phases < 1:
        raise UsageError(f"--phases {args.phases}: give at least 1")

    from hopftrack.deploy.export import export_controller
    from hopftrack.evaluate.demo import torch_threads

    policy = BENCH.policy(args.policy)
    variants = {"stand": 0, "ramp": int(round(args.ramp * 100))}
    rows = []
    with tempfile.TemporaryDirectory() as tmp, torch_threads(1):
        folder = os.path.join(tmp, "controller")
        export_controller(policy, folder)
        sys.path.insert(0, folder)
        runtime = importlib.import_module("hopftrack_runtime")
        for name, ramp in variants.items():
            for v in speeds:
                for p in range(args.phases):
                    r = run(policy, runtime, folder, v, 300 + 4 * p, 200, ramp)
                    rows.append({"variant": name, "speed": v, "stop_time": (300 + 4 * p) / 100, **r})
    summary = {}
    for name in variants:
        rs = [r for r in rows if r["variant"] == name and not r["walking_fell"]]
        summary[name] = {"stops": len(rs), "falls": sum(r["fell"] for r in rs),
                         "max_roll": max(r["max_roll"] for r in rs), "max_pitch": max(r["max_pitch"] for r in rs),
                         "max_v_end": max(r["v_end"] for r in rs), "max_torque": max(r["max_torque"] for r in rs)}
    result = {"command": "python bench/deploy_stop.py" + (f" --policy {args.policy}" if args.policy else ""),
              "policy": shown(policy.source), "speeds": speeds, "phases": args.phases, "ramp_seconds": args.ramp,
              "stop_seconds": 2.0, "summary": summary, "runs": rows}
    for name, s in summary.items():
        print(f"{name:6s}: {s['falls']}/{s['stops']} falls, max |roll| {s['max_roll']:.2f} rad, "
              f"max |pitch| {s['max_pitch']:.2f} rad, |v_x| after 2 s <= {s['max_v_end']:.3f} m/s, "
              f"peak torque {s['max_torque']:.1f} N m")
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
