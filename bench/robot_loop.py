"""The controller as a robot process: ``hopftrack run`` against ``hopftrack sim-robot`` on 127.0.0.1.

    .venv/bin/python bench/robot_loop.py --seconds 60          # record robot_loop of bench/results/results.jsonl
    .venv/bin/python bench/robot_loop.py --seconds 60 --load 1 --name robot_loop_load1

The shipped policy is exported (a temporary folder), a sim-robot process is started, and the
loop walks it through stand-up, ``--seconds`` at ``--speed`` and lie-down, in real time, through
the Go1 SDK where it is installed (else hopftrack's own wire encoder). Reported: the loop's period
(median, p1, p99, max, and p99 of |period - 10 ms|), the deadline misses (a command sent after the
next period's start), late wake-ups (> 2 ms after the schedule), periods without a new LowState,
the time from wake-up to send, the mean tracking error over the walk (true speed from the
sim-robot) and, beside it, the same sequence run in process (no UDP, no clock). ``--load N`` runs
N CPU-bound competing processes (a busy loop each) during the measurement.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile

import numpy as np

from _runner import ROOT, Bench
from hopftrack.errors import UsageError

BENCH = Bench(__file__, __doc__)


def _error(rows, speed, skip=3.0):
    walk = [r for r in rows if r["phase"] == "walk"]
    t0 = walk[0]["t"]
    vx = [r["truth_vx"] for r in walk if r.get("v") == speed and r["t"] - t0 >= skip and "truth_vx" in r]
    return float(np.mean(np.abs(np.array(vx) - speed))), float(np.mean(vx))


def main(argv=None) -> int:
    ap = BENCH.parser()
    ap.add_argument("--seconds", type=float, default=60.0, help="walking time (s)")
    ap.add_argument("--speed", type=float, default=0.6, help="walking speed (m/s)")
    ap.add_argument("--load", type=int, default=0, help="competing CPU-bound processes")
    ap.add_argument("--rt-priority", type=int, default=0, help="the loop's SCHED_FIFO priority (0: normal)")
    args = BENCH.parse(ap, argv)
    if not 5 <= args.seconds <= 600:
        raise UsageError(f"--seconds {args.seconds:g}: must be in [5, 600]")
    if not 0 <= args.load <= 8:
        raise UsageError(f"--load {args.load}: must be in 0..8")
    from hopftrack.deploy.export import export_controller
    from hopftrack.learn.policy import load_policy
    from hopftrack.robot_io.loop import RunOptions, prepare, run, run_offline
    from hopftrack.robot_io.sim_robot import SimRobot

    tmp = tempfile.mkdtemp(prefix="robot_loop-")
    ctl = os.path.join(tmp, "ctl")
    export_controller(load_policy(None), ctl)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "src") + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OMP_NUM_THREADS="1")
    sim = subprocess.Popen([sys.executable, "-m", "hopftrack.cli", "sim-robot", "--port", str(port), "--seconds",
                            str(args.seconds + 30)], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    sim.stderr.readline()
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    profile = f"{args.speed}:{args.seconds}"
    log = os.path.join(tmp, "steps.jsonl")
    o = RunOptions(ctl, robot=f"udp://127.0.0.1:{port}", profile=profile, log=log, sim_truth=True,
                   rt_priority=args.rt_priority)
    try:
        code, summary = run(o, prepare(o))
    finally:
        for h in hogs:
            h.terminate()
            h.wait()
        sim.terminate()
        sim.wait()
        sim.stderr.close()
    rows = [json.loads(x) for x in open(log, encoding="utf-8")][1:-1]
    walk = [r for r in rows if r["phase"] == "walk"]
    wp = np.array([r["period_ms"] for r in walk if "period_ms" in r])
    err, mean_vx = _error(rows, args.speed)
    ref_err, ref_vx = _error(run_offline(RunOptions(ctl, profile=profile, log=log, sim_truth=True), SimRobot())[1],
                             args.speed)
    from hopftrack.robot_io.link import sdk_module

    result = {"seconds": args.seconds, "speed": args.speed, "load": args.load, "rt_priority": args.rt_priority,
              "transport": "sdk" if sdk_module() is not None else "wire", "exit": code, "reason": summary["reason"],
              "whole_run": summary,
              "walk": {"periods": int(wp.size), "median_ms": float(np.median(wp)), "p1_ms": float(np.percentile(wp, 1)),
                       "p99_ms": float(np.percentile(wp, 99)), "max_ms": float(wp.max()),
                       "abs_dev_p99_ms": float(np.percentile(np.abs(wp - 10.0), 99)),
                       "misses": int(sum(r["compute_ms"] + r["lateness_ms"] > 10.0 for r in walk)),
                       "late_2ms": int(sum(r["lateness_ms"] > 2.0 for r in walk)),
                       "no_new_state": int(sum(not r["new"] for r in walk))},
              "tracking": {"interface_error": err, "interface_mean_vx": mean_vx, "in_process_error": ref_err,
                           "in_process_mean_vx": ref_vx, "difference": abs(err - ref_err)},
              "cpu": os.cpu_count(), "loadavg_before": os.getloadavg()}
    print(json.dumps(result["walk"]), json.dumps(result["tracking"]))
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
