"""Wall and CPU time of ``eval --suite robust`` and ``--suite range``: this code against a baseline
checkout, quiet and beside competing CPU-bound processes, in one run.

Each measurement is a fresh Python process running the suite's function (``robustness_suite``,
``range_suite``) on the policy, as ``hopftrack eval --suite`` does, with ``PYTHONPATH`` set to
the variant's source: ``after`` (this checkout), and with ``--baseline-src DIR`` (the ``src`` of
an older checkout, e.g. ``git worktree add /tmp/base HEAD~3``) ``before`` (the environment as
given: torch's default threads, as the CLI ran) and ``before-1thread`` (``OMP_NUM_THREADS=1``,
which gives the same numbers as ``after`` where the code only batches); ``--variants`` picks
some (``after`` always). ``--load 0,1`` runs every
variant with no and with one competing process (``python -c "while True: pass"``, ended after
each measurement), interleaved within each round. ``--threads-envs 16,32`` also times 300
control steps of that many envs (the policy on one torch thread, friction randomised: per-env
models, as the suites' largest batch) on 1 and on 2 MuJoCo threads under each load (``threads``:
steps/s, best of the rounds), the measurement behind ``protocol.physics_threads``. Every result is compared with ``after``'s
under the same load (``same_as_after``: the whole suite's JSON but the policy path). Writes the
record ``suite_speed`` (``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/suite_speed.py --baseline-src /tmp/base/src --load 0,1
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

from _runner import ROOT, Bench, check_loads, competing

from hopftrack.errors import UsageError

BENCH = Bench(__file__, __doc__)

CHILD = r"""
import json, resource, sys, time
from hopftrack.learn.policy import load_policy
suite, policy, seconds, out = sys.argv[1:5]


def cpu_s():  # this process and its finished children (the suite's worker processes)
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


if suite == "robust":
    from hopftrack.evaluate.robustness import robustness_suite as run
else:
    from hopftrack.evaluate.speed_range import range_suite as run
p = load_policy(None if policy == "default" else policy)
kw = {} if seconds == "default" else {"seconds": float(seconds)}
t, c = time.perf_counter(), cpu_s()
r = run(p, **kw)
wall, cpu = time.perf_counter() - t, cpu_s() - c
r.pop("policy", None)
if isinstance(r.get("protocol"), dict):
    r["protocol"].pop("policy", None)  # the paths differ between checkouts
json.dump({"wall_s": wall, "cpu_s": cpu, "result": r}, open(out, "w"))
"""


def measure(src: str, env_changes: dict, suite: str, policy: str, seconds: str, load: int) -> dict:
    env = os.environ | {"PYTHONPATH": src} | env_changes
    with competing(load), tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "r.json")
        subprocess.run([sys.executable, "-c", CHILD, suite, policy, seconds, out], env=env, check=True, cwd=tmp)
        with open(out) as f:
            return json.load(f)


THREADS_CHILD = r"""
import json, sys, time
import numpy as np
from hopftrack.env.locomotion import make_env
from hopftrack.evaluate.protocol import evaluation_env, torch_threads
from hopftrack.learn.policy import load_policy
policy, n, nthread, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
p = load_policy(None if policy == "default" else policy)
cfg = evaluation_env(p, **{"randomization.friction": [0.4, 1.2]}).replace(num_envs=n, **{"physics.nthread": nthread})
env = make_env(cfg, seed=0)
env.set_target_speed(np.linspace(0.2, 1.2, n))
obs = env.reset_all()
with torch_threads(1):
    for k in range(330):
        if k == 30:
            t = time.perf_counter()
        obs = env.step(p(obs))[0]
json.dump({"steps_per_s": 300 / (time.perf_counter() - t)}, open(out, "w"))
"""


def measure_threads(policy: str, n: int, nthread: int, load: int) -> float:
    with competing(load), tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "t.json")
        subprocess.run([sys.executable, "-c", THREADS_CHILD, policy, str(n), str(nthread), out], check=True,
                       cwd=tmp, env=os.environ | {"PYTHONPATH": os.path.join(ROOT, "src")})
        with open(out) as f:
            return json.load(f)["steps_per_s"]


def summary(suite: str, r: dict) -> dict:
    """The suite's headline numbers (what the docs quote)."""
    if suite == "robust":
        return {k: r[k] for k in ("tracking_error_mean", "tracking_error_max", "falls", "recovery_max_s")}
    p = r["protocol"]
    return {"tracking_error": p["tracking_error"], "yaw_deviation": p["yaw_deviation"], "falls": p["falls"],
            "settle_max_s": r["settle_max_s"], "unsettled": r["unsettled"]}


def main(argv=None) -> int:
    ap = BENCH.parser(policies="option")
    ap.add_argument("--suites", default="robust,range", help="comma-separated: robust, range")
    ap.add_argument("--baseline-src", default=None, help="the src folder of the checkout to compare with")
    ap.add_argument("--load", default="0", help="comma-separated numbers of competing CPU-bound processes")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--seconds", default="default", help="seconds per target (default: each suite's)")
    ap.add_argument("--variants", default=None,
                    help="comma-separated: after, before, before-1thread (the last two need --baseline-src; "
                         "default: all three with it, after without)")
    ap.add_argument("--threads-envs", default="", help="comma-separated batch sizes for the thread check")
    args = BENCH.parse(ap, argv)
    suites = args.suites.split(",") if args.suites else []
    if any(s not in ("robust", "range") for s in suites):
        raise UsageError(f"--suites {args.suites!r}: give robust, range, both or '' (none)")
    loads = check_loads(args.load)
    if not 1 <= args.rounds <= 10:
        raise UsageError(f"--rounds {args.rounds}: must be in 1..10")
    try:
        threads_envs = [int(x) for x in args.threads_envs.split(",") if x]
    except ValueError:
        raise UsageError(f"--threads-envs {args.threads_envs!r}: give comma-separated env counts") from None
    if any(not 2 <= n <= 512 for n in threads_envs):
        raise UsageError(f"--threads-envs {args.threads_envs!r}: each count must be in 2..512")
    if args.seconds != "default":
        from hopftrack.evaluate.protocol import check_seconds

        check_seconds(args.seconds)
    if args.baseline_src is not None and not os.path.isdir(os.path.join(args.baseline_src, "hopftrack")):
        raise UsageError(f"--baseline-src {args.baseline_src!r}: no hopftrack package there")
    known = {"after": (os.path.join(ROOT, "src"), {}), "before": (args.baseline_src, {}),
             "before-1thread": (args.baseline_src, {"OMP_NUM_THREADS": "1"})}
    if args.variants is None:
        args.variants = "after,before,before-1thread" if args.baseline_src else "after"
    names = [v for v in args.variants.split(",") if v]
    if not names or any(v not in known for v in names) or "after" not in names:
        raise UsageError(f"--variants {args.variants!r}: give after and any of before, before-1thread")
    if len(names) > 1 and not args.baseline_src:
        raise UsageError(f"--variants {args.variants}: before and before-1thread need --baseline-src DIR")
    variants = {v: known[v] for v in names}
    policy = args.policy or "default"
    runs: dict[str, list] = {}
    results: dict[str, dict] = {}
    threads: dict[str, float] = {}
    for r in range(args.rounds):
        for n in threads_envs:
            for load in loads:
                for nthread in (1, 2):
                    key = f"{n}envs/load{load}/{nthread}thr"
                    sps = measure_threads(policy, n, nthread, load)
                    threads[key] = max(threads.get(key, 0.0), sps)
                    print(f"round {r}: threads {key}: {sps:.0f} steps/s", flush=True)
        for suite in suites:
            for load in loads:
                for name, (src, env) in variants.items():
                    m = measure(src, env, suite, policy, args.seconds, load)
                    key = f"{suite}/load{load}/{name}"
                    runs.setdefault(key, []).append({"wall_s": m["wall_s"], "cpu_s": m["cpu_s"]})
                    results.setdefault(key, m["result"])
                    print(f"round {r}: {key}: {m['wall_s']:.1f} s wall, {m['cpu_s']:.1f} s CPU", flush=True)
    table = {}
    for key, rs in runs.items():
        suite, load, name = key.split("/")
        best = min(rs, key=lambda x: x["wall_s"])
        table[key] = {"wall_s": best["wall_s"], "cpu_s": best["cpu_s"], "runs": rs,
                      "same_as_after": results[key] == results[f"{suite}/{load}/after"],
                      "summary": summary(suite, results[key])}
    data = {"policy": policy, "seconds": args.seconds, "cpus": os.cpu_count(), "loadavg_at_start": os.getloadavg(),
            "rounds": args.rounds, "variants": table, "threads": threads}
    BENCH.save(args, data)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
