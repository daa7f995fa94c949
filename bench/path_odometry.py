"""Where the path-following error comes from: the follower on the steer suite's courses
(``hopftrack.evaluate.steer.follow``, pure pursuit) reading three poses:

* ``robot odometry``: the state estimator's velocity along the IMU's yaw, with the sensor model's
  errors (the suite's setting);
* ``robot odometry, perfect sensors``: the same with ``env.sensors.scale`` 0 (no IMU yaw drift, no
  noise or bias; the estimator still runs, so the feet's slip stays);
* ``true pose``: the simulator's trunk velocity and yaw (an external localisation).

Per course and speed: cross-track RMS and max against the true pose (m). Writes the record
``path_odometry`` of bench/results/results.jsonl.

    .venv/bin/python bench/path_odometry.py --policy go1_steer
"""

from __future__ import annotations

from _runner import Bench
from hopftrack.evaluate.path import COURSES
from hopftrack.evaluate.protocol import evaluation_env
from hopftrack.evaluate.steer import check_steering, follow

BENCH = Bench(__file__, __doc__)


def main(argv=None) -> int:
    ap = BENCH.parser(policies="option", default_policy="go1_steer")
    args = BENCH.parse(ap, argv)
    policy = BENCH.policy(args.policy)
    check_steering(policy)
    variants = {"robot odometry": ({}, "robot"),
                "robot odometry, perfect sensors": ({"sensors.scale": 0.0}, "robot"),
                "true pose": ({}, "true")}
    result = {"policy": args.policy, "variants": {}}
    for name, (changes, odometry) in variants.items():
        rows = []
        for course in COURSES:
            r, _ = follow(policy, course, env_cfg=evaluation_env(policy, **changes), odometry=odometry)
            rows += r
        result["variants"][name] = rows
        print(name)
        for r in rows:
            print(f"  {r['course']:7s} {r['speed']:.1f} m/s: cross-track RMS {r['cross_track_rms']:.3f} m, max "
                  f"{r['cross_track_max']:.3f} m{', FELL' if r['fell'] else ''}")
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
