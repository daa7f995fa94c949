"""How the Hopf TG turns and side-steps: the twist stride alone, and with the policy.

Each variant runs the commands of ``COMMANDS`` (v_x, v_y, yaw rate) for ``--seconds`` on the
nominal robot, true sensors, and reports the mean yaw rate (heading change over the run after
its first 2 s / time), the mean lateral and forward speeds, and falls:

* ``TG alone, twist stride``: the zero residual with the TG's stride for the commanded twist
  (``action.steer_stride_gain`` 1, ``hopftrack.control.terms.twist_strides``), the TG amplitude
  action chosen for the commanded v_x by the TG's own speed model (v_ref), the shortest period;
* ``TG alone, no stride``: the same without the twist stride (gain 0): what the TG does with the
  steering command when only the heading reference turns;
* each policy given (positional, optional): the policy with its own config (its TG stride gain).

Writes the record ``steer_tg`` of bench/results/results.jsonl.

    .venv/bin/python bench/steer_tg.py go1_steer
"""

from __future__ import annotations

import numpy as np

from _runner import Bench, check_positive
from hopftrack.control.params import reference_speed
from hopftrack.env.config import CONTROL_HZ, EnvConfig
from hopftrack.env.locomotion import make_env
from hopftrack.errors import UsageError
from hopftrack.evaluate.protocol import evaluation_env
from hopftrack.evaluate.steer import run_commands, window_metrics

BENCH = Bench(__file__, __doc__)
COMMANDS = ((0.0, 0.0, 1.0), (0.0, 0.0, -0.5), (0.5, 0.0, 1.0), (0.5, 0.0, -1.5), (1.0, 0.0, 0.5),
            (0.0, 0.3, 0.0), (0.0, -0.2, 0.0), (0.5, 0.2, 0.0), (0.5, 0.0, 0.0))


class TGAlone:
    """A "policy" of the zero residual and the TG actions whose v_ref is the commanded v_x."""

    def __init__(self, cfg: EnvConfig, commands, gain: float):
        self.config = type("C", (), {"env": cfg.replace(**{"observation.steer": True,
                                                           "action.steer_stride_gain": gain})})()
        self.source = f"TG alone, gain {gain:g}"
        env = make_env(self.config.env.replace(num_envs=1, **{"physics.nthread": 1}))
        box, r, beta = env.control.box, env.robot, env.control.params.tg.beta
        env.close()
        a = np.linspace(0.0, 1.0, 2001)
        v = reference_speed(box.amplitude(a), box.period(0.0), beta, r.link_length, r.theta0)
        self.action = np.zeros((len(commands), 14))
        self.action[:, 12] = [a[np.argmin(np.abs(v - c[0]))] for c in commands]

    def __call__(self, obs):
        return self.action


def measure(policy, commands, seconds: float, env_cfg=None) -> list[dict]:
    cmds = np.array(commands, float)
    s = run_commands(policy, len(cmds), seconds, lambda k, odo: cmds.T, env_cfg=env_cfg)
    rows = [window_metrics(s, i, 2 * CONTROL_HZ, len(s["yaw"]), c) for i, c in enumerate(cmds)]
    return [{"command": r["command"], "yaw_rate": r["mean_yaw_rate"], "lateral": r["mean_lateral"],
             "forward": r["mean_forward"], "fell": r["fell"]} for r in rows]


def main(argv=None) -> int:
    ap = BENCH.parser(policies=None)
    ap.add_argument("policies", nargs="*", help="steering policies to measure too (folders or shipped names)")
    ap.add_argument("--seconds", type=float, default=8.0, help="seconds per run (default 8)")
    args = BENCH.parse(ap, argv)
    check_positive(args.seconds, "--seconds", "number of seconds, e.g. 8")
    if args.seconds <= 3.0:
        raise UsageError(f"--seconds {args.seconds:g}: give more than 3 s (the first 2 s are left out)")
    base = EnvConfig().replace(**{"tg.scaling": "go1_wide", "tg.start_phase": 0.25})
    result = {"seconds": args.seconds, "commands": [list(c) for c in COMMANDS], "variants": {}}
    runs = [(f"TG alone, {'twist stride' if g else 'no stride'}", TGAlone(base, COMMANDS, g)) for g in (1.0, 0.0)]
    runs += list(BENCH.policies(args.policies))
    for name, policy in runs:
        cfg = policy.config.env if isinstance(policy, TGAlone) else evaluation_env(policy, **{"sensors.scale": 0.0})
        if not cfg.observation.steer:
            raise UsageError(f"policy {name!r} takes forward-speed commands only; give steering policies")
        rows = measure(policy, COMMANDS, args.seconds, env_cfg=cfg)
        result["variants"][name] = rows
        print(name)
        for r in rows:
            vx, vy, w = r["command"]
            print(f"  command ({vx:+.1f}, {vy:+.1f}, {w:+.1f}): yaw rate {r['yaw_rate']:+.3f} rad/s, lateral "
                  f"{r['lateral']:+.3f}, forward {r['forward']:+.3f} m/s{', FELL' if r['fell'] else ''}")
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
