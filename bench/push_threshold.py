"""How large a push a policy survives: falls per push speed, and the median peak |roll|.

For each push speed (m/s added to the trunk's velocity, every 5 s from t = 5 s, along the
named axis, random sign), the protocol's six target speeds x ``--seeds`` seeds, 16 s each from
standing (so three pushes per run): the number of runs that fell, and the median over the runs
of the largest |roll| before a fall. ``--foot-placement GAIN[,TAU]`` evaluates the policy with
the foot-placement feedback switched on (``env.action.foot_placement_gain`` / ``_tau``) without
retraining it. Writes bench/results/push_threshold_<label>.json.

    .venv/bin/python bench/push_threshold.py --policy go1_robust --axis lateral
    .venv/bin/python bench/push_threshold.py --policy go1_robust --foot-placement 0.58,0.03
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from hopftrack.evaluate.protocol import PAPER_SPEEDS, evaluation_env, run_policy
from hopftrack.files import atomic_write_json
from hopftrack.learn.policy import load_policy

OUT = os.path.join(os.path.dirname(__file__), "results")


def threshold(policy, pushes, axis: str, seeds: int, seconds: float = 16.0, action: dict | None = None) -> list[dict]:
    rows = []
    for p in pushes:
        changes = {"randomization.push_velocity": [p, p], "randomization.push_interval": [5.0, 5.0],
                   "randomization.push_direction": axis} | {f"action.{k}": v for k, v in (action or {}).items()}
        cfg = evaluation_env(policy, **changes)
        falls, peaks = 0, []
        for seed in range(seeds):
            s = run_policy(policy, np.asarray(PAPER_SPEEDS), seconds, env_cfg=cfg, seed=seed)
            falls += int((~s["alive"][-1]).sum())
            peaks.extend(np.abs(np.where(s["alive"], s["roll"], 0.0)).max(axis=0).tolist())
        rows.append({"push": p, "runs": seeds * len(PAPER_SPEEDS), "falls": falls,
                     "median_peak_roll": float(np.median(peaks))})
        print(f"push {p:.2f} m/s {axis}: {falls}/{seeds * len(PAPER_SPEEDS)} fell, "
              f"median peak |roll| {np.median(peaks):.2f} rad", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="go1_robust")
    ap.add_argument("--axis", default="lateral", choices=["lateral", "longitudinal", "any"])
    ap.add_argument("--pushes", default="0.6,0.7,0.8,0.9,1.0,1.2")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--foot-placement", default=None, help="GAIN[,TAU]: evaluate with the foot placement on")
    args = ap.parse_args()
    action = None
    if args.foot_placement:
        parts = [float(v) for v in args.foot_placement.split(",")]
        action = {"foot_placement_gain": parts[0]} | ({"foot_placement_tau": parts[1]} if len(parts) > 1 else {})
    policy = load_policy(args.policy)
    rows = threshold(policy, [float(v) for v in args.pushes.split(",")], args.axis, args.seeds, action=action)
    name = os.path.normpath(args.policy)
    if os.path.basename(name) == "policy":  # a run's policy/ folder: the run's name
        name = os.path.dirname(name)
    label = os.path.basename(name) + ("_fp" if action else "") + f"_{args.axis}"
    os.makedirs(OUT, exist_ok=True)
    atomic_write_json(os.path.join(OUT, f"push_threshold_{label}.json"),
                      {"policy": args.policy, "axis": args.axis, "foot_placement": action, "rows": rows})


if __name__ == "__main__":
    main()
