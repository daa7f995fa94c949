"""Why a blind policy fails on steps and stairs, measured: (1) how far the knee lifts the foot
(the TG's fixed knee flexion A_k, and what the knee residual can add at its scale); (2) the
terrain suite's parts 2 and 3 (8 runs on 8 cm steps at 0.5 m/s, 10 runs on stairs with 10 cm
risers at 0.4 m/s) with the policy's weights unchanged, at knee flexions A_k of 0.4 and 0.6 rad,
each judged by the flat floor's fall criterion (a thigh touching is a fall) and by the suite's
(only trunk or hip contact, height and tilt); (3) on 15-degree slopes (the suite's top level)
at 0.2-1.0 m/s, the speed along the ground up and down the slopes, with the integral speed
correction as shipped and with a wider band and limit. docs/terrain.md quotes it.

    .venv/bin/python bench/terrain_diagnosis.py --policy go1_steer
"""

from __future__ import annotations

import mujoco
import numpy as np

from _runner import Bench
from hopftrack.evaluate.terrain import SUITE_FALL, run_on_terrain, special
from hopftrack.robot import load_robot
from hopftrack.robot.model import KNEE_JOINTS

BENCH = Bench(__file__, __doc__)
FLAT_FALL = {"episode.fall.thigh_contact": True}
KNEE_AMPLITUDES = (0.4, 0.6)
SLOPE_SPEEDS = (0.2, 0.4, 0.6, 0.8, 1.0)
BANDS = ({}, {"env.command.speed_integral_band": 1.0, "env.command.speed_integral_limit": 0.8})


def foot_lift(flexions) -> list[float]:
    """Height (m) the front-right foot rises when the knee flexes by each of ``flexions`` (rad)
    from the standing pose, the thigh held (the TG's mid-swing)."""
    robot = load_robot()
    m, d = robot.model, mujoco.MjData(robot.model)
    foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "FR_foot")
    knee = robot.qpos_adr[KNEE_JOINTS[0]]

    def z(flex):
        d.qpos[:] = robot.home_qpos
        d.qpos[knee] += robot.knee_sign * flex
        mujoco.mj_kinematics(m, d)
        return float(d.geom_xpos[foot, 2])

    return [z(f) - z(0.0) for f in flexions]


def slope_speeds(policy) -> dict:
    """Mean |v - v_T| along the ground, and the mean speed on the up- and down-slopes, per speed."""
    n = len(SLOPE_SPEEDS)
    s = run_on_terrain(policy, ["slope"] * n, [9] * n, list(SLOPE_SPEEDS), 20.0)
    grade = np.gradient(s["heights"], s["lane_x"], axis=1)
    out = []
    for i, v in enumerate(SLOPE_SPEEDS):
        a = s["alive"][:, i].copy()
        a[:200] = False  # after the start
        vg, x = s["v_ground"][a, i], s["x"][a, i]
        g = grade[i][np.clip(np.searchsorted(s["lane_x"], x), 0, grade.shape[1] - 1)]
        out.append({"target": v, "error": float(np.mean(np.abs(vg - v))),
                    "up": float(vg[g > 0.2].mean()) if (g > 0.2).any() else None,
                    "down": float(vg[g < -0.2].mean()) if (g < -0.2).any() else None,
                    "fell": bool(not s["alive"][-1, i])})
    return {"runs": out, "error": float(np.mean([r["error"] for r in out]))}


def _speed(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def main(argv=None) -> int:
    ap = BENCH.parser(policies="option", default_policy="go1_steer")
    args = BENCH.parse(ap, argv)
    base = BENCH.policy(args.policy)
    scale = float(base.config.env.action.joint_residual_scales()[KNEE_JOINTS[0]])
    a_k = float(base.config.env.tg.knee_amplitude)
    lift = foot_lift([a_k, a_k + scale, a_k + 0.3])
    result = {"policy": args.policy, "foot_lift": {"knee_amplitude": a_k, "residual_scale": scale,
                                                   "tg_m": lift[0], "tg_and_residual_m": lift[1],
                                                   "tg_and_residual_0.3_m": lift[2]}}
    print(f"foot lift: A_k {a_k} rad {100 * lift[0]:.1f} cm; with the full residual ({scale} rad) "
          f"{100 * lift[1]:.1f} cm; with 0.3 rad {100 * lift[2]:.1f} cm", flush=True)
    result["special"] = []
    for knee in KNEE_AMPLITUDES:
        for label, fall in (("flat floor", FLAT_FALL), ("suite", SUITE_FALL)):
            r = special(base.with_changes(**{"env.tg.knee_amplitude": knee}), fall=fall)
            result["special"].append({"knee_amplitude": knee, "criterion": label, **r})
            print(f"A_k {knee}, {label} criterion: steps {r['steps']['crossings']} crossings, {r['steps']['falls']} "
                  f"falls; stairs {r['stairs']['successes']}/{r['stairs']['runs']}", flush=True)
    result["slopes"] = []
    for changes in BANDS:
        r = slope_speeds(base.with_changes(**changes))
        result["slopes"].append({"changes": changes, **r})
        print(f"15-degree slopes, {changes or 'as shipped'}: error {r['error']:.3f}; " + ", ".join(
            f"{x['target']}: up {_speed(x['up'])} down {_speed(x['down'])}" for x in r["runs"]), flush=True)
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
