"""What the terrain curriculum sees: each policy on the curriculum's own ground (a preset's terrain,
default robust_terrain_lift's: risers of 3-10 cm over 10 levels) at levels x target speeds, one
whole training episode (the policy's ``episode.length``: 10 s for the shipped ones) per cell, with
the suite's fall criterion; per cell the share of the commanded distance walked, the fall, and
the curriculum's verdict on that episode (``level_change``: up, stay, down). A lane type whose
fast draws fall at every level holds its lanes at level 0 whatever the policy learns at the speeds
the goals ask for. docs/terrain.md quotes it.

    .venv/bin/python bench/curriculum_probe.py runs/x/policy go1_sense --type stairs
"""

from __future__ import annotations

import numpy as np

from _runner import Bench, episode_ends, terrain_cells
from hopftrack.env.config import CONTROL_HZ
from hopftrack.env.terrain import TERRAIN_TYPES, level_change
from hopftrack.errors import UsageError
from hopftrack.evaluate.protocol import evaluation_env, run_policy
from hopftrack.evaluate.terrain import SUITE_FALL

BENCH = Bench(__file__, __doc__)


def probe(policy, terrain: dict, kind: str, levels, speeds, seed: int = 3) -> list[dict]:
    """One batch: every level x speed on lanes of ``kind`` (``terrain``: a TerrainConfig's fields)."""
    cells = [(lv, v) for lv in levels for v in speeds]
    steps = policy.config.env.episode.length  # the episode the curriculum judges in training
    seconds = steps / CONTROL_HZ
    cfg = evaluation_env(policy, terrain=terrain | {"curriculum": False}, **SUITE_FALL)
    x = np.zeros((steps + 1, len(cells)))

    def setup(env):
        env.terrain.hold([kind] * len(cells), [lv for lv, _ in cells])

    def on_step(k, env):
        x[min(k, steps)] = env.state.base_pos[:, 0]

    s = run_policy(policy, np.array([v for _, v in cells]), seconds, env_cfg=cfg, seed=seed, on_step=on_step,
                   setup=setup)
    rows = []
    for i, ((lv, v), (last, end, fell)) in enumerate(zip(cells, episode_ends(s["alive"], x))):
        walked = float(x[end, i] - x[0, i])
        verdict = int(level_change([walked], [v * seconds], [fell], terrain["promote_fraction"],
                                   terrain["start_pad"] - x[0, i])[0])
        rows.append({"level": lv, "target": v, "walked_fraction": round(walked / (v * seconds), 3), "fell": fell,
                     "seconds": round(last / CONTROL_HZ, 2), "verdict": verdict})
    return rows


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional", name=None)
    ap.add_argument("--type", default="stairs", help="lane type (default stairs)")
    ap.add_argument("--config", default="robust_terrain_lift", help="the preset or file whose terrain is probed")
    ap.add_argument("--levels", default="0,1,2,4,6,9", help="comma-separated levels")
    ap.add_argument("--speeds", default="0.3,0.6,1.0,1.4", help="comma-separated target speeds (m/s)")
    args = BENCH.parse(ap, argv)
    if args.type not in TERRAIN_TYPES or args.type == "flat":
        raise UsageError(f"--type {args.type!r}: choose from {', '.join(t for t in TERRAIN_TYPES if t != 'flat')}")
    terrain, levels, speeds = terrain_cells(args.config, args.levels, args.speeds)
    args.name = args.name or f"curriculum_probe_{args.type}"
    fields = terrain.to_dict() | {"types": {args.type: 1.0}}
    result = {"type": args.type, "config": args.config, "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        rows = probe(policy, fields, args.type, levels, speeds)
        result["policies"][name] = rows
        print(f"{name} on {args.type} (walked share of the commanded distance; F fell; verdict +/=/-):")
        for lv in levels:
            cells = [r for r in rows if r["level"] == lv]
            print(f"  level {lv}: " + "  ".join(
                f"{r['target']:.1f} m/s {r['walked_fraction']:.2f}{' F' if r['fell'] else ''} "
                f"{'+=-'[1 - r['verdict']]}" for r in cells), flush=True)
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
