"""Stand up, walk, lie down, again: the robot process's whole sequence from random start poses.

Each cycle is one ``hopftrack run`` sequence in process (``robot_io.loop.run_offline``: the
sim-robot stepped synchronously, a LowState read every period, no UDP and no clock; the
real-time path is the same ``Session``): the sim-robot starts lying (``--start lying``) with
every joint moved by a uniform random offset in +-``--start-noise`` rad, the supervisor stands
it up, the policy walks the profile ``--profile``, the supervisor lays it down. A cycle passes
when it ends with exit code 0, in the ``done`` phase, and the sim-robot never counted as fallen.
Reported per cycle: exit code, last phase, fallen, the true mean speed over the last second of
each profile segment. Goal (issue 23): 0 falls in 20 cycles. Writes the record ``robot_cycles``
(``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/robot_cycles.py --cycles 20
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from _runner import Bench, check_positive
from hopftrack.deploy.export import export_controller
from hopftrack.errors import UsageError
from hopftrack.robot_io.loop import RunOptions, run_offline
from hopftrack.robot_io.sim_robot import SimRobot

BENCH = Bench(__file__, __doc__)


def main(argv=None) -> int:
    ap = BENCH.parser(policies="option")
    ap.add_argument("--cycles", type=int, default=20, help="cycles, seeds 0..N-1 (default 20)")
    ap.add_argument("--profile", default="0.5:3,1.0:3", help="the walk of each cycle, V:S,... (default 0.5:3,1.0:3)")
    ap.add_argument("--start-noise", type=float, default=0.2, help="random start offset per joint, rad (default 0.2)")
    args = BENCH.parse(ap, argv)
    if not 1 <= args.cycles <= 1000:
        raise UsageError(f"--cycles {args.cycles}: give 1 to 1000")
    check_positive(args.start_noise, "--start-noise", "angle in rad, e.g. 0.2")
    name, policy = args.policy or "go1_sense", BENCH.policy(args.policy)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        ctl = os.path.join(tmp, "ctl")
        export_controller(policy, ctl)
        for seed in range(args.cycles):
            o = RunOptions(ctl, profile=args.profile, log=os.path.join(tmp, f"c{seed}.jsonl"), sim_truth=False,
                           stand_seconds=1.0)
            sim = SimRobot(start="lying", seed=seed, start_noise=args.start_noise)
            code, log = run_offline(o, sim)
            walk = [r for r in log if r["phase"] == "walk"]
            speeds = {}
            for v in sorted({r["v"] for r in walk}):
                seg = [r["truth_vx"] for r in walk if r["v"] == v][-100:]
                speeds[str(v)] = float(np.mean(seg)) if seg else None
            row = {"seed": seed, "code": code, "last_phase": log[-1]["phase"], "fallen": bool(sim.fallen()),
                   "true_speed": speeds}
            rows.append(row)
            print(f"cycle {seed:2d}: exit {code}, {row['last_phase']}, fallen {row['fallen']}, "
                  + ", ".join(f"{v} -> {s:.3f}" for v, s in speeds.items() if s is not None), flush=True)
    passed = sum(r["code"] == 0 and r["last_phase"] == "done" and not r["fallen"] for r in rows)
    print(f"{name}: {passed} of {len(rows)} cycles stood up, walked and lay down; falls {sum(r['fallen'] for r in rows)}")
    BENCH.save(args, {"policy": name, "cycles": rows, "passed": passed, "falls": sum(r["fallen"] for r in rows),
                      "profile": args.profile, "start_noise": args.start_noise})
    return 0


if __name__ == "__main__":
    BENCH.run(main)
