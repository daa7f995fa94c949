"""Leg odometry alone (no IMU, no filter), perfect sensors: how the foot point and the contact
weights that the state estimator uses were chosen.

Each policy (run on its estimate) walks at ``--speeds`` for ``--seconds``;
at every step after the first second each variant's velocity measurement
``z = sum c_i v_i / sum c_i`` (``v_i = -(pdot_i + w x p_i)``, hopftrack.control.estimator) is
compared with the true trunk v_x, over the steps where ``sum c_i >= 0.3``:

* ``centre, 0.08-0.32 mg``: the foot sphere's centre, weights ramped on the force from 10 to 40 N
  (0.08-0.32 of the robot's weight);
* ``contact point, 0.08-0.32 mg``: the sphere's lowest point (a rolling sphere's centre moves);
* ``contact point, 0.5-0.8 mg`` (the estimator's): only feet that carry about half the weight;
* ``contact point, load share 0.3-0.45``: weights on each foot's share of the total force.

Also the true velocity of the feet's contact points while MuJoCo reports them in contact (the
slip that leg odometry cannot see). Writes the record ``leg_odometry`` (``--name``) of
bench/results/results.jsonl.

    .venv/bin/python bench/leg_odometry.py go1_range
"""

from __future__ import annotations

import mujoco
import numpy as np

from _runner import Bench, check_positive
from hopftrack.control.rotations import cross, world_z_in_trunk
from hopftrack.env.config import CONTROL_HZ
from hopftrack.evaluate.protocol import evaluation_env, parse_speeds, run_policy
from hopftrack.robot.model import LEGS

BENCH = Bench(__file__, __doc__)


def _ramp(f, lo, hi):
    return np.clip((f - lo) / (hi - lo), 0.0, 1.0)


def variants(weight):
    """name -> (use the lowest point, weights of the foot forces (N, 4))."""
    return {
        "centre, 0.08-0.32 mg": (False, lambda f: _ramp(f, 0.08 * weight, 0.32 * weight)),
        "contact point, 0.08-0.32 mg": (True, lambda f: _ramp(f, 0.08 * weight, 0.32 * weight)),
        "contact point, 0.5-0.8 mg (the estimator's)": (True, lambda f: _ramp(f, 0.5 * weight, 0.8 * weight)),
        "contact point, load share 0.3-0.45": (True, lambda f: _ramp(f / np.maximum(f.sum(1, keepdims=True), 1e-9),
                                                                     0.3, 0.45)),
    }


def foot_slip(env) -> np.ndarray:
    """(N, 4) world v_x of each foot's lowest point (NaN where MuJoCo reports no contact)."""
    m = env.robot.model
    d = mujoco.MjData(m)
    out = np.full((env.num_envs, 4), np.nan)
    contact = env.state.foot_contact
    for i in range(env.num_envs):
        d.qpos[:], d.qvel[:] = env.physics.qpos[i], env.physics.qvel[i]
        mujoco.mj_forward(m, d)
        for leg, name in enumerate(LEGS):
            if not contact[i, leg]:
                continue
            g = m.geom(f"{name}_foot").id
            v = np.zeros(6)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_GEOM, g, v, 0)
            out[i, leg] = v[3] + np.cross(v[:3], [0.0, 0.0, -m.geom_size[g, 0]])[0]
    return out


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional", name=None)
    ap.add_argument("--speeds", default="0.2,0.6,1.0,1.4", help="target speeds (m/s), comma-separated")
    ap.add_argument("--seconds", type=float, default=6.0, help="seconds per run (default 6)")
    args = BENCH.parse(ap, argv)
    check_positive(args.seconds, "--seconds", "number of seconds, e.g. 6")
    speeds = parse_speeds(args.speeds)
    result = {"speeds": speeds.tolist(), "seconds": args.seconds, "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        cfg = evaluation_env(policy, **{"sensors.estimator": True, "sensors.scale": 0.0, "physics.nthread": 1})
        est = {}
        weight = None

        def on_step(k, env):
            nonlocal weight
            kin = env.control.estimator.kin
            weight = env.control.estimator.p.contact_force[0] / 0.5
            s = env.sensors()
            up = world_z_in_trunk(s["imu_quaternion"])
            for label, (low, w) in variants(weight).items():
                foot, fv = kin.feet(s["joint_pos"], s["joint_vel"], down=-up if low else None)
                v = -(fv + cross(s["imu_gyroscope"][:, None, :], foot))
                c = w(s["foot_force"])
                est.setdefault(label, []).append(((c[..., None] * v).sum(1)[:, 0] / np.maximum(c.sum(1), 1e-9), c.sum(1)))
            est.setdefault("true", []).append(env.true_state()["base_linvel"][:, 0].copy())
            est.setdefault("slip", []).append(foot_slip(env))

        run_policy(policy, speeds, args.seconds, env_cfg=cfg, on_step=on_step)
        true = np.array(est.pop("true"))[CONTROL_HZ:]
        slip = np.array(est.pop("slip"))[CONTROL_HZ:]
        out = {"slip_mean": np.nanmean(slip, axis=(0, 2)).tolist(), "variants": {}}
        print(f"{name}: v_x of the feet's contact points in contact (slip), mean per speed "
              + " ".join(f"{v:+.3f}" for v in out["slip_mean"]))
        for label, rows in est.items():
            z = np.array([r[0] for r in rows])[CONTROL_HZ:]
            c = np.array([r[1] for r in rows])[CONTROL_HZ:]
            per = []
            for i in range(len(speeds)):
                on = c[:, i] >= 0.3
                e = z[on, i] - true[on, i]
                per.append({"bias": float(e.mean()), "std": float(e.std()), "share_used": float(on.mean())})
            out["variants"][label] = per
            print(f"  {label:46s} bias " + " ".join(f"{p['bias']:+.3f}" for p in per)
                  + "   std " + " ".join(f"{p['std']:.3f}" for p in per))
        result["policies"][name] = out
    BENCH.save(args, result, name=args.name or "leg_odometry")
    return 0


if __name__ == "__main__":
    BENCH.run(main)
