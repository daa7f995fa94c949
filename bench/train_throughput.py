"""Training throughput: samples/s of PPO training beside the physics limit, torch threads, the
mirror loss's forward pass; every comparison interleaved in one process (same machine state).

    .venv/bin/python bench/train_throughput.py [--iterations 8] [--rounds 3] [--envs 64,256]

* **physics limit**: while the default configuration trains, every control step's physics input
  (the MuJoCo states and joint targets of all envs) is recorded; the limit is the same work
  replayed through ``BatchedPhysics.step`` (``mujoco.rollout``, same threads) and nothing else.
  ``ratio_to_physics_limit`` = training samples/s / limit samples/s.
* **torch threads** (collecting / updating): 1/1, 2/2, torch's default in both phases (when it
  is not 1 or 2) and 1/2, under the env's physics threads (``env.physics.nthread`` default), at
  each ``--envs``, method ``full``; ``auto_torch_threads`` says which of them the trainer's auto
  rule (``runner.torch_threads`` null) picks here.
* **mirror loss**: ``PaperSymmetry.reuse_ppo_forward`` on (one actor forward on the mirrored
  half; the default) and off (rsl_rl's two-halves forward), and method ``shaping`` (no mirror loss).
* **Adam**: the multi-tensor (foreach) step (the default, same floats) against the single-tensor one.
* **PPO update** (``--updates EPOCHSxMINIBATCHES``): cheaper updates than the default 8 x 4.
* **overlap** (``ppo.overlap``): the next rollout collected while the update runs (on 2 or on
  1 MuJoCo thread). Its pipeline drains at each checkpoint and at the end of each of the bench's
  runs: ``--iterations 20`` drains as often as a training does (``runner.save_every`` 20).
* **load** (``--load 0,1``): every variant runs quiet and beside one competing CPU-bound process
  (``python -c "while True: pass"``), in each round; ``loaded_over_quiet`` is the ratio.
* **before / after**: the old defaults (torch's default threads in both phases, two-halves
  forward, single-tensor Adam) against today's (auto threads, reused forward, foreach Adam),
  same rounds. ``after`` and the auto row of the threads comparison are the same configuration
  in two trainers: their difference is the measurement's noise.

Each variant is a Trainer of its own; the rounds visit the variants in turn (``--iterations``
training iterations each, the first round's first iteration dropped as warm-up), and a variant's
samples/s is its total samples over its iterations' total wall time (collection + update, or
less when they overlap). Writes the record
``train_throughput`` (``--name``) of bench/results/results.jsonl (key ``samples_per_second``: the
default configuration).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np
import torch

TORCH_DEFAULT_THREADS = torch.get_num_threads()  # before anything sets it

from _runner import Bench, check_loads, competing  # noqa: E402
from hopftrack.env.physics import BatchedPhysics  # noqa: E402
from hopftrack.errors import UsageError  # noqa: E402
from hopftrack.learn import ppo  # noqa: E402
from hopftrack.learn.config import TrainConfig  # noqa: E402
from hopftrack.learn.trainer import Trainer, torch_threads_for  # noqa: E402

AUTO = "auto"
BENCH = Bench(__file__, __doc__)


class Variant:
    """One Trainer, run a few iterations at a time with its own torch threads and mirror path."""

    def __init__(self, name: str, tmp: str, method: str = "full", num_envs: int = 64, threads=AUTO,
                 reuse: bool = True, foreach: bool = True, record_physics: bool = False, changes: dict | None = None):
        """``threads``: AUTO (the trainer's rule) or (collecting, updating) torch threads;
        ``changes``: more configuration fields (path: value)."""
        self.name, self.reuse = name, reuse
        cfg = TrainConfig.build({}, {"method": method, "env.num_envs": num_envs, "runner.save_every": 10 ** 9,
                                     "runner.torch_threads": None, **(changes or {})})
        self.trainer = Trainer(cfg, os.path.join(tmp, name), quiet=True)
        if threads != AUTO:
            self.trainer.threads = tuple(threads)  # the trainer sets these before each phase
        self.threads = self.trainer.threads
        if not foreach:
            for g in self.trainer.alg.optimizer.param_groups:
                g["foreach"] = None  # torch's default on CPU: the single-tensor loop
        self.foreach = foreach
        self.collect: dict[int, float] = {}  # per --load: seconds, samples
        self.update: dict[int, float] = {}
        self.wall: dict[int, float] = {}  # the iterations' wall time (below collection + update with ppo.overlap)
        self.samples: dict[int, int] = {}
        self.recorded: list[tuple[np.ndarray, np.ndarray]] | None = [] if record_physics else None
        if record_physics:
            phys = self.trainer.env.physics
            step = phys.step

            def recording(targets):
                self.recorded.append((phys.state.copy(), np.array(targets, copy=True)))
                step(targets)

            phys.step = recording

    def run(self, iterations: int, warmup: int = 0, load: int = 0) -> None:
        t = self.trainer
        ppo.PaperSymmetry.reuse_ppo_forward = self.reuse
        spi = t.cfg.samples_per_iteration
        t.cfg = t.cfg.replace(steps=(t.iteration + iterations) * spi)
        start = len(t.history) + warmup
        if self.recorded is not None:
            del self.recorded[:]
        t.train()
        rows = t.history[start:]
        self.collect[load] = self.collect.get(load, 0.0) + sum(r["collect_s"] for r in rows)
        self.update[load] = self.update.get(load, 0.0) + sum(r["update_s"] for r in rows)
        self.wall[load] = self.wall.get(load, 0.0) + sum(r["iteration_s"] for r in rows)
        self.samples[load] = self.samples.get(load, 0) + len(rows) * spi

    def samples_per_second(self, load: int = 0) -> float:
        return self.samples.get(load, 0) / max(self.wall.get(load, 0.0), 1e-9)

    def result(self, load: int = 0) -> dict:
        cfg = self.trainer.cfg
        collect, update, samples, total = self.collect[load], self.update[load], self.samples[load], self.wall[load]
        return {"variant": self.name, "load": load, "method": cfg.method, "num_envs": cfg.env.num_envs,
                "num_steps_per_env": cfg.ppo.num_steps_per_env, "num_learning_epochs": cfg.ppo.num_learning_epochs,
                "num_mini_batches": cfg.ppo.num_mini_batches,
                "torch_threads_collect": self.threads[0], "torch_threads_update": self.threads[1],
                "physics_threads": self.trainer.env.physics.nthread, "reuse_ppo_forward": self.reuse,
                "adam_foreach": self.foreach, "overlap": cfg.ppo.overlap,
                "samples": samples, "samples_per_second": samples / total,
                "collection_samples_per_second": samples / collect,
                "update_samples_per_second": samples / update,
                "collection_fraction": collect / (collect + update),
                "wall_s_for_800k": 800_000 * total / samples}

    def close(self) -> None:
        self.trainer.close()


def physics_limit(v: Variant) -> dict:
    """The recorded physics input of ``v``'s last run, replayed through BatchedPhysics alone."""
    env = v.trainer.env
    phys = BatchedPhysics(env.robot, env.num_envs, env.physics.nthread)
    try:
        for state, targets in v.recorded[:3]:  # warm-up
            phys.state[:] = state
            phys.step(targets)
        t0 = time.perf_counter()
        for state, targets in v.recorded:
            phys.state[:] = state
            phys.step(targets)
        dt = time.perf_counter() - t0
    finally:
        phys.close()
    n = len(v.recorded) * env.num_envs
    return {"num_envs": env.num_envs, "physics_threads": phys.nthread, "control_steps": len(v.recorded),
            "substeps": phys.substeps, "samples_per_second": n / dt}


def main(argv=None) -> int:
    p = BENCH.parser()
    p.add_argument("--iterations", type=int, default=8, help="training iterations per variant per round (64 envs)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--envs", default="64,256", help="env counts of the torch-threads comparison")
    p.add_argument("--variants", default=None,
                   help="comma-separated subset of the variants (e.g. after,full-64env-old-mirror) for a longer "
                        "look at a few")
    p.add_argument("--updates", default="4x2",
                   help="comma-separated EPOCHSxMINIBATCHES of the PPO update beside the default's, as variants "
                        "full-64env-EPOCHSxMINIBATCHES ('' for none)")
    p.add_argument("--load", default="0",
                   help="comma-separated numbers of competing CPU-bound processes; every variant runs under each "
                        "in every round (0,1: quiet against one competing process, in one run)")
    args = BENCH.parse(p, argv)
    try:
        envs = [int(e) for e in args.envs.split(",")]
    except ValueError:
        raise UsageError(f"--envs {args.envs!r}: give comma-separated env counts, e.g. 64,256") from None
    updates = parse_updates(args.updates)
    loads = check_loads(args.load)
    auto = {n: torch_threads_for(TrainConfig.build({}, {"env.num_envs": n})) for n in envs}
    d = TORCH_DEFAULT_THREADS
    kinds = {"1-1": (1, 1), "2-2": (2, 2), f"{d}-{d}": (d, d), "1-2": (1, 2)}  # the default once only
    with tempfile.TemporaryDirectory() as tmp:
        vs: dict[str, Variant] = {}
        for n in envs:
            for k, th in kinds.items():
                name = f"full-{n}env-{k}thr"
                vs[name] = Variant(name, tmp, num_envs=n, threads=th, record_physics=k == "1-1")
        vs["full-64env-old-mirror"] = Variant("full-64env-old-mirror", tmp, reuse=False)
        vs["full-64env-adam-single"] = Variant("full-64env-adam-single", tmp, foreach=False)
        vs["shaping-64env"] = Variant("shaping-64env", tmp, method="shaping")
        vs["after-1physthr"] = Variant("after-1physthr", tmp, changes={"env.physics.nthread": 1})
        vs["full-64env-overlap"] = Variant("full-64env-overlap", tmp, changes={"ppo.overlap": True})
        vs["full-64env-overlap-1physthr"] = Variant("full-64env-overlap-1physthr", tmp,
                                                    changes={"ppo.overlap": True, "env.physics.nthread": 1})
        for e, m in updates:
            name = f"full-64env-{e}x{m}"
            vs[name] = Variant(name, tmp, changes={"ppo.num_learning_epochs": e, "ppo.num_mini_batches": m})
        vs["before"] = Variant("before", tmp, threads=(d, d), reuse=False, foreach=False)
        vs["after"] = Variant("after", tmp)  # today's defaults
        if args.variants:
            keep = [v.strip() for v in args.variants.split(",")]
            unknown = [k for k in keep if k not in vs]
            if unknown:
                for v in vs.values():
                    v.close()
                raise UsageError(f"--variants: unknown variant {unknown[0]!r}; choose from {', '.join(vs)}")
            for k in [k for k in vs if k not in keep]:
                vs.pop(k).close()
        limits: dict[tuple[int, int], list[dict]] = {}
        for r in range(args.rounds):
            for load in loads:
                for name, v in vs.items():
                    its = max(3, args.iterations * 64 // v.trainer.cfg.env.num_envs)
                    with competing(load):
                        v.run(its, warmup=1 if r == 0 and load == loads[0] else 0, load=load)
                        if v.recorded is not None:
                            limits.setdefault((v.trainer.cfg.env.num_envs, load), []).append(physics_limit(v))
                print(f"round {r + 1}/{args.rounds}, {load} competing, done: load average {os.getloadavg()[0]:.2f}, "
                      + ", ".join(f"{k} {v.samples_per_second(load):.0f}" for k, v in vs.items()), flush=True)
            res = summary(vs, limits, kinds, envs, auto, args, loads, r + 1)
            BENCH.save(args, res, quiet=True)  # after every round: a cut-short run still leaves its numbers
        for v in vs.values():
            v.close()
    for load in loads:
        part = res if load == loads[0] else res["loaded"][str(load)]
        print(f"-- {load} competing process(es)")
        for r in part["runs"]:
            print(f"{r['variant']:24s} {r['samples_per_second']:7.0f} samples/s  (collect "
                  f"{r['collection_samples_per_second']:6.0f}/s, update {r['update_samples_per_second']:6.0f}/s, torch "
                  f"{r['torch_threads_collect']}/{r['torch_threads_update']}, "
                  f"{r['ratio_to_physics_limit'] or float('nan'):.2f} of the physics limit, "
                  f"800k in {r['wall_s_for_800k']:.0f} s)")
        for n, lim in part["physics_limit"].items():
            print(f"physics limit at {n} envs ({lim['physics_threads']} threads): {lim['samples_per_second']:.0f} samples/s")
    print("ratios: " + ", ".join(f"{k} {v:.2f}x" for k, v in (
        ("before -> after", res["before_after"]["speedup"]), ("mirror forward reused", res["mirror_reuse_speedup"]),
        ("foreach Adam", res["adam_foreach_speedup"]), ("same configuration twice", res["same_config_noise"]))
        if v is not None))
    for k, v in res["loaded_over_quiet"].items():
        print(f"loaded / quiet ({k}): " + ", ".join(f"{n} {x:.2f}" for n, x in v.items()))
    BENCH.save(args, res)
    return 0


def parse_updates(text: str) -> list[tuple[int, int]]:
    """``--updates`` ("4x2,4x1") as (epochs, mini-batches) pairs; each must divide 64 x 25 samples."""
    out = []
    for part in filter(None, (x.strip() for x in text.split(","))):
        try:
            e, m = (int(x) for x in part.split("x"))
        except ValueError:
            raise UsageError(f"--updates {text!r}: give EPOCHSxMINIBATCHES pairs, e.g. 4x2,4x1") from None
        if e < 1 or m < 1 or (64 * 25) % m:
            raise UsageError(f"--updates {part!r}: epochs and mini-batches must be >= 1, and the mini-batches "
                             f"must divide the 1,600 samples of a rollout")
        out.append((e, m))
    return out


def summary(vs: dict, limits: dict, kinds: dict, envs: list, auto: dict, args, loads: list, rounds_done: int) -> dict:
    """The first load's numbers at the top level (the quiet machine in ``--load 0,1``), each other
    load's under ``loaded``, and each variant's loaded / quiet samples/s under ``loaded_over_quiet``."""
    parts = {load: summary_at(vs, limits, kinds, envs, load) for load in loads}
    first = loads[0]
    res = parts[first]
    res["load"] = first
    res["loaded"] = {str(load): parts[load] for load in loads[1:]}
    res["loaded_over_quiet"] = {
        f"{load} vs {first} competing": {name: v.samples_per_second(load) / v.samples_per_second(first)
                                         for name, v in vs.items()} for load in loads[1:]}
    res |= {"torch_default_threads": TORCH_DEFAULT_THREADS, "auto_torch_threads": auto,
            "note": "thread rows are collecting-updating torch threads; torch's default here is %d-%d; "
                    "auto picks %s" % (TORCH_DEFAULT_THREADS, TORCH_DEFAULT_THREADS,
                                       {n: "-".join(map(str, a)) for n, a in auto.items()}),
            "iterations_per_round": args.iterations, "rounds": args.rounds, "rounds_done": rounds_done,
            "cpu_count": os.cpu_count(), "load_average": os.getloadavg(),
            "command": "python bench/train_throughput.py " + " ".join(sys.argv[1:])}
    return res


def same_threads(vs: dict, a: str, b: str) -> bool:
    """Both variants are there and run the same torch threads (then they are one configuration)."""
    return a in vs and b in vs and tuple(vs[a].threads) == tuple(vs[b].threads)


def summary_at(vs: dict, limits: dict, kinds: dict, envs: list, load: int) -> dict:
    rows = {name: v.result(load) for name, v in vs.items()}
    limit = {n: {**ls[0], "samples_per_second": float(np.median([x["samples_per_second"] for x in ls])),
                 "rounds": [x["samples_per_second"] for x in ls]} for (n, ld), ls in limits.items() if ld == load}
    for r in rows.values():
        lim = limit.get(r["num_envs"])
        r["ratio_to_physics_limit"] = r["samples_per_second"] / lim["samples_per_second"] if lim else None
    sps = {name: r["samples_per_second"] for name, r in rows.items()}

    def ratio(a, b):
        return sps[a] / sps[b] if a in sps and b in sps else None

    return {
        "samples_per_second": sps.get("after"),
        "before_after": {"before": rows.get("before"), "after": rows.get("after"), "speedup": ratio("after", "before")},
        "physics_limit": limit,
        "torch_threads": {n: {k: sps.get(f"full-{n}env-{k}thr") for k in kinds} for n in envs},
        "mirror_reuse_speedup": ratio("after", "full-64env-old-mirror"),
        "adam_foreach_speedup": ratio("after", "full-64env-adam-single"),
        "same_config_noise": ratio("after", "full-64env-1-1thr") if same_threads(vs, "after", "full-64env-1-1thr")
        else None,
        "runs": list(rows.values()),
    }


if __name__ == "__main__":
    BENCH.run(main)
