"""The state estimator against the simulator's truth, with the policy walking on its estimate.

For each policy that reads the robot's sensors (``env.sensors.estimator``; another policy is
run with it switched on, the same weights), runs the range suite's targets (0-1.5 m/s, one env
each, ``--seconds`` from standing) under conditions: nominal, friction 0.4, payload +3 kg, a
1.0 m/s push sideways and fore-aft every 4 s, and a step change of the target (0.2 <-> 1.2 m/s
at half time). Per condition and target, after the first second: the RMSE and mean bias of the
estimated v_x, the RMSE of v_y and of the height; for the pushes, the time from each push until
the estimate's |v_x error| stays under 0.05 m/s for 0.2 s (the estimate's recovery); and the
true tracking error. Writes the record ``estimator_error`` (``--name``) of
bench/results/results.jsonl.

    .venv/bin/python bench/estimator_error.py go1_sense --seconds 10
"""

from __future__ import annotations

import numpy as np

from _runner import Bench, check_positive
from hopftrack.env.config import CONTROL_HZ
from hopftrack.evaluate.protocol import evaluation_env, run_policy
from hopftrack.evaluate.robustness import fixed_condition, push_condition
from hopftrack.evaluate.speed_range import RANGE_SPEEDS

BENCH = Bench(__file__, __doc__)
CONDITIONS = (
    ("nominal", {}),
    ("friction 0.4", fixed_condition("friction", [0.4, 0.4])),
    ("payload +3 kg", fixed_condition("payload", [3.0, 3.0])),
    ("push 1.0 m/s sideways", push_condition(1.0, "lateral", interval=4.0)),
    ("push 1.0 m/s fore-aft", push_condition(1.0, "longitudinal", interval=4.0)),
    ("step 0.2 <-> 1.2 m/s", None),
)


def _recovery(err: np.ndarray, pushes: np.ndarray, dt: float, tol: float = 0.05, hold: float = 0.2) -> list:
    """Seconds from each push until |err| < tol holds for ``hold`` s (None: never)."""
    out, need = [], int(round(hold / dt))
    for k in np.flatnonzero(np.diff(pushes, prepend=0) > 0):
        ok = np.abs(err[k:]) < tol
        run = np.convolve(ok, np.ones(need), "valid") >= need  # windows that hold
        hit = np.flatnonzero(run)
        out.append(float(hit[0] * dt) if hit.size else None)
    return out


def condition(policy, overrides, seconds: float, seed: int) -> dict:
    targets = np.asarray(RANGE_SPEEDS, float)
    rec = {k: [] for k in ("vx", "vx_true", "vy", "vy_true", "h", "h_true", "pushes")}

    def on_step(k, env):
        est, true = env.control.trunk, env.true_state()
        rec["vx"].append(est["base_linvel"][:, 0].copy())
        rec["vx_true"].append(true["base_linvel"][:, 0].copy())
        rec["vy"].append(est["base_linvel"][:, 1].copy())
        rec["vy_true"].append(true["base_linvel"][:, 1].copy())
        rec["h"].append(np.array(est["base_height"]).copy())
        rec["h_true"].append(true["base_height"].copy())
        rec["pushes"].append(env.randomizer.pushes.copy() if env.randomizer is not None else np.zeros(len(targets)))

    schedule = None
    if overrides is None:  # the step change: every env between 0.2 and 1.2 m/s
        targets = np.array([0.2, 1.2])
        schedule = lambda t: targets if t < seconds / 2 else targets[::-1]  # noqa: E731
        overrides = {}
    cfg = evaluation_env(policy, **({"sensors.estimator": True} | overrides))
    s = run_policy(policy, targets, seconds, env_cfg=cfg, seed=seed, on_step=on_step, schedule=schedule)
    a = {k: np.array(v) for k, v in rec.items()}
    first = CONTROL_HZ
    rows = []
    for i, v in enumerate(targets):
        alive = s["alive"][first:, i]
        ex = (a["vx"] - a["vx_true"])[first:, i][alive]
        row = {"target": float(v), "vx_rmse": float(np.sqrt(np.mean(ex ** 2))), "vx_bias": float(ex.mean()),
               "vy_rmse": float(np.sqrt(np.mean(((a["vy"] - a["vy_true"])[first:, i][alive]) ** 2))),
               "height_rmse": float(np.sqrt(np.mean(((a["h"] - a["h_true"])[first:, i][alive]) ** 2))),
               "tracking_error": float(np.mean(np.abs(s["v_robot"][first:, i] - s["v_target"][first:, i])[alive])),
               "fell": bool(not s["alive"][-1, i])}
        if a["pushes"][-1, i] > 0:
            row["estimate_recovery_s"] = _recovery((a["vx"] - a["vx_true"])[:, i], a["pushes"][:, i], 1.0 / CONTROL_HZ)
        rows.append(row)
    return {"rows": rows, "vx_rmse_max": max(r["vx_rmse"] for r in rows),
            "vx_bias_max_abs": max(abs(r["vx_bias"]) for r in rows), "falls": sum(r["fell"] for r in rows)}


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional")
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds per run (default 10)")
    ap.add_argument("--seed", type=int, default=0, help="env seed (default 0)")
    args = BENCH.parse(ap, argv)
    check_positive(args.seconds, "--seconds", "number of seconds, e.g. 10")
    result = {"seconds": args.seconds, "seed": args.seed, "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        out = {}
        for label, overrides in CONDITIONS:
            r = condition(policy, overrides, args.seconds, args.seed)
            out[label] = r
            rec = [x for row in r["rows"] for x in row.get("estimate_recovery_s", [])]
            print(f"{name:14s} {label:24s} vx RMSE max {r['vx_rmse_max']:.3f}  |bias| max {r['vx_bias_max_abs']:.3f}  "
                  f"falls {r['falls']}" + (f"  estimate recovery max {max((x for x in rec if x is not None), default=0):.2f} s"
                                           f" (never: {sum(x is None for x in rec)})" if rec else ""), flush=True)
        result["policies"][name] = out
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
