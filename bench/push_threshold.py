"""How large a push a policy survives: falls per push speed, and the median peak |roll|.

For each push speed (m/s added to the trunk's velocity, every 5 s from t = 5 s, along the
named axis, random sign), the protocol's six target speeds x ``--seeds`` seeds, 16 s each from
standing (so three pushes per run): the number of runs that fell, the median over the runs
of the largest |roll| before a fall, and for each fall why (roll, pitch, or height / body
contact), how long after the last push, and whether a hip ab/ad action sat at its limit
(|a| >= 0.99) in the 0.3 s before. ``--no-fall-limits`` lifts the roll and pitch limits (to
see whether a robot past 0.8 rad would have come back or rolls over). ``--foot-placement GAIN[,TAU]`` evaluates the policy with
the foot-placement feedback switched on (``env.action.foot_placement_gain`` / ``_tau``) without
retraining it. Writes the record ``push_threshold_<label>`` (``--name``) of bench/results/results.jsonl.

    .venv/bin/python bench/push_threshold.py --policy go1_robust --axis lateral
    .venv/bin/python bench/push_threshold.py --policy go1_robust --foot-placement 0.58,0.03
"""

from __future__ import annotations

import os

import numpy as np

from _runner import Bench
from hopftrack.env.config import CONTROL_HZ
from hopftrack.errors import UsageError
from hopftrack.evaluate.protocol import PAPER_SPEEDS, evaluation_env, run_policy
from hopftrack.robot.model import ABAD_JOINTS

BENCH = Bench(__file__, __doc__)


def _why(s, i: int, k: int, fall) -> dict:
    """Why run ``i`` fell at step ``k``, how long after the last push, and the ab/ad actions."""
    roll, pitch = abs(s["roll"][k, i]), abs(s["pitch"][k, i])
    why = "roll" if roll > fall.max_roll else "pitch" if pitch > fall.max_pitch else "height or body contact"
    pushed = np.flatnonzero(np.diff(s["pushes"][: k + 1, i], prepend=0) > 0)
    abad = s["abad_action"][max(0, k - int(0.3 * CONTROL_HZ)):k, i].max() if k else 0.0
    return {"why": why, "after_push_s": float((k - pushed[-1]) / CONTROL_HZ) if pushed.size else None,
            "abad_at_limit": bool(abad >= 0.99)}


def threshold(policy, pushes, axis: str, seeds: int, seconds: float = 16.0, action: dict | None = None,
              fall_limits: bool = True) -> list[dict]:
    rows = []
    for p in pushes:
        changes = {"randomization.push_velocity": [p, p], "randomization.push_interval": [5.0, 5.0],
                   "randomization.push_direction": axis} | {f"action.{k}": v for k, v in (action or {}).items()}
        if not fall_limits:
            changes |= {"episode.fall.max_roll": 3.15, "episode.fall.max_pitch": 3.15}
        cfg = evaluation_env(policy, **changes)
        falls, peaks, why = 0, [], []
        for seed in range(seeds):
            abad = []  # per step, each run's largest |ab/ad action|
            s = run_policy(policy, np.asarray(PAPER_SPEEDS), seconds, env_cfg=cfg, seed=seed,
                           on_step=lambda k, env: abad.append(np.abs(env.actions[:, list(ABAD_JOINTS)]).max(axis=1)))
            s["abad_action"] = np.array(abad)
            dead = ~s["alive"][-1]
            falls += int(dead.sum())
            peaks.extend(np.abs(np.where(s["alive"], s["roll"], 0.0)).max(axis=0).tolist())
            why += [_why(s, i, int(np.argmin(s["alive"][:, i])), cfg.episode.fall) for i in np.flatnonzero(dead)]
        rows.append({"push": p, "runs": seeds * len(PAPER_SPEEDS), "falls": falls,
                     "median_peak_roll": float(np.median(peaks)), "fall_details": why})
        detail = ""
        if why:
            kinds = {k: sum(w["why"] == k for w in why) for k in sorted({w["why"] for w in why})}
            after = [w["after_push_s"] for w in why if w["after_push_s"] is not None]
            detail = f"; falls by {kinds}"
            if after:
                detail += f", {min(after):.2f}-{max(after):.2f} s after a push"
            detail += f", ab/ad action at its limit before {sum(w['abad_at_limit'] for w in why)} of {len(why)}"
        print(f"push {p:.2f} m/s {axis}: {falls}/{seeds * len(PAPER_SPEEDS)} fell, "
              f"median peak |roll| {np.median(peaks):.2f} rad{detail}", flush=True)
    return rows


def _numbers(text: str, flag: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"{flag} {text!r}: give comma-separated numbers") from None


def main(argv=None) -> int:
    ap = BENCH.parser(policies="option", default_policy="go1_robust", name=None)
    ap.add_argument("--axis", default="lateral", choices=["lateral", "longitudinal", "any"])
    ap.add_argument("--pushes", default="0.6,0.7,0.8,0.9,1.0,1.2,1.4")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--foot-placement", default=None, help="GAIN[,TAU]: evaluate with the foot placement on")
    ap.add_argument("--no-fall-limits", action="store_true", help="lift the roll and pitch fall limits")
    args = BENCH.parse(ap, argv)
    pushes = _numbers(args.pushes, "--pushes")
    action = None
    if args.foot_placement:
        parts = _numbers(args.foot_placement, "--foot-placement")
        action = {"foot_placement_gain": parts[0]} | ({"foot_placement_tau": parts[1]} if len(parts) > 1 else {})
    policy = BENCH.policy(args.policy)
    rows = threshold(policy, pushes, args.axis, args.seeds, action=action,
                     fall_limits=not args.no_fall_limits)
    name = os.path.normpath(args.policy)
    if os.path.basename(name) == "policy":  # a run's policy/ folder: the run's name
        name = os.path.dirname(name)
    label = (os.path.basename(name) + ("_fp" if action else "") + ("_nolimits" if args.no_fall_limits else "")
             + f"_{args.axis}")
    BENCH.save(args, {"policy": args.policy, "axis": args.axis, "foot_placement": action,
                      "fall_limits": not args.no_fall_limits, "rows": rows},
               name=args.name or f"push_threshold_{label}")
    return 0


if __name__ == "__main__":
    BENCH.run(main)
