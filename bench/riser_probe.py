"""Where a swing foot meets a stair's riser: each policy on the curriculum's stairs (a preset's
terrain, default robust_terrain_lift's: risers of 3-10 cm over 10 levels) at levels x target
speeds, ``--episodes`` staircases each (one training episode, the policy's ``episode.length``),
with the suite's fall criterion. It asks why a policy climbs a riser at one speed and stalls at it
at another (docs/terrain.md): what the front feet do at the risers of the first staircase.

Per episode whose first staircase goes up, from the contacts MuJoCo makes at every control step
(``mj_forward`` on the env's state):

* a **riser hit**: a front foot's first contact, in a TG swing, with a riser's face (a terrain box
  contact whose normal is within 45 degrees of horizontal);
* when in the swing it came (the share of that swing's duration elapsed, 0 at lift-off) and how
  high the foot's bottom was over the lower tread then, as a share of the riser;
* the **gap at lift-off**: how far (cm) the foot's front was from the riser's face when that swing
  began (0: the foot stood against the face);
* the **free lift**: how high (cm) a front foot rises over its lift-off point in a swing that
  neither begins nor ends within 15 cm of a riser (the gait's own lift, on a tread or a landing);
* the **knee lift** the TG swung each foot with (A_k' averaged over the swing: the policy's
  where it sets it, ``env.tg.lift_range``; else the fixed A_k), in the free swings and in the
  swings that begin near a riser;
* the risers the trunk passed (of the first staircase) and the share of the commanded distance
  walked;
* for an episode that fell, how: the trunk's pitch and roll at the fall (+ pitch: nose down)
  against the fall criterion's limits (``pitch``, ``roll``, else ``other``: trunk low or a body on
  the ground), and where: on the first flight's way up (the risers it had passed) or past its top.

Per policy and cell: the episodes, hits per front-foot swing that began within 15 cm of a riser,
the medians of the hit's swing share, height (cm and share of the riser) and gap, of the free
lift, of the knee lift in free and near swings, the risers passed, the walked share,
the falls, and the falls per cause and place. Writes the record ``riser_probe`` of bench/results/results.jsonl (``--name``).

    .venv/bin/python bench/riser_probe.py go1_sense runs/x/policy --levels 6 --speeds 0.2,0.4,0.6
"""

from __future__ import annotations

import mujoco
import numpy as np

from _runner import Bench, check_positive, episode_ends, terrain_cells
from hopftrack.env.config import CONTROL_HZ
from hopftrack.evaluate.protocol import evaluation_env, run_policy
from hopftrack.evaluate.terrain import SUITE_FALL
from hopftrack.robot.model import LEGS

BENCH = Bench(__file__, __doc__)
FRONT = (0, 1)  # FR, FL
NEAR = 0.15  # m: a swing that begins this close to a riser's face is one that meets it


def up_edges(knots: np.ndarray) -> np.ndarray:
    """The risers going up of the first staircase of a stairs profile: rows (x, lower, upper)."""
    out = []
    for (xa, ha), (xb, hb) in zip(knots[:-1], knots[1:]):
        if xa == xb and hb > ha:
            out.append((xa, ha, hb))
        elif xa == xb and hb < ha and out:
            break  # the staircase turns down: its first flight is over
    return np.array(out).reshape(-1, 3)


class Recorder:
    """Per control step and env: the feet's positions, the TG's stance, the riser-face contacts."""

    def __init__(self, steps: int):
        self.steps = steps

    def setup(self, env) -> None:
        """Before the run: the env's feet, ground geoms and one ``MjData`` per env model."""
        n = env.num_envs
        m0 = env.physics.models[0]
        self.feet = np.array([m0.geom(f"{leg}_foot").id for leg in LEGS])
        self.radius = float(m0.geom_size[self.feet[0], 0])
        self.ground = set(env.robot.ground_geoms)
        self.datas = [mujoco.MjData(m) for m in env.physics.models]
        self.foot = np.zeros((self.steps + 1, n, 4, 3))
        self.stance = np.zeros((self.steps + 1, n, 4), bool)
        self.face = np.zeros((self.steps + 1, n, 4), bool)
        self.base_x = np.zeros((self.steps + 1, n))
        self.knee_lift = np.zeros((self.steps + 1, n))

    def __call__(self, k, env) -> None:
        k = min(k, self.steps)
        for i, (m, d) in enumerate(zip(env.physics.models, self.datas)):
            mujoco.mj_setState(m, d, env.physics.state[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
            mujoco.mj_fwdPosition(m, d)
            self.foot[k, i] = d.geom_xpos[self.feet]
            for c in d.contact[:d.ncon]:
                g = {int(c.geom1), int(c.geom2)}
                leg = [j for j, f in enumerate(self.feet) if f in g]
                if leg and g & self.ground and abs(c.frame[2]) < np.sqrt(0.5):
                    self.face[k, i, leg[0]] = True
        self.stance[k] = env.control.tg.stance() > 0.5
        self.base_x[k] = env.state.base_pos[:, 0]
        self.knee_lift[k] = env.control.knee_lift


def analyse(rec: Recorder, i: int, edges: np.ndarray, last: int) -> dict:
    """One episode (env ``i``, steps 0..last): its riser hits, swings near a riser, risers passed."""
    hits, near_swings, apex, lift = [], 0, [], {"free": [], "near": []}
    for leg in FRONT:
        swing = ~rec.stance[: last + 1, i, leg]
        starts = np.flatnonzero(swing[1:] & ~swing[:-1]) + 1
        for s in starts:
            e = s + int(np.argmax(~swing[s:])) if (~swing[s:]).any() else last
            x0 = rec.foot[s, i, leg, 0] + rec.radius
            ahead = edges[edges[:, 0] >= x0 - 0.01]
            knee = float(rec.knee_lift[s:e + 1, i].mean())
            if not ahead.size or ahead[0, 0] - x0 > NEAR:  # a free swing: its lift over its lift-off point
                if e > s and (not ahead.size or ahead[0, 0] - rec.foot[e, i, leg, 0] > NEAR):
                    apex.append(100 * float(rec.foot[s:e + 1, i, leg, 2].max() - rec.foot[s, i, leg, 2]))
                    lift["free"].append(knee)
                continue
            near_swings += 1
            lift["near"].append(knee)
            xe, lo, hi = ahead[0]
            face = np.flatnonzero(rec.face[s:e + 1, i, leg])
            if face.size:
                k = s + int(face[0])
                bottom = rec.foot[k, i, leg, 2] - rec.radius
                hits.append({"swing_share": (k - s) / max(e - s, 1), "height_share": (bottom - lo) / (hi - lo),
                             "height_cm": 100 * (bottom - lo), "riser_cm": 100 * (hi - lo),
                             "gap_cm": 100 * max(xe - x0, 0.0)})
    passed = int((rec.base_x[: last + 1, i].max() > edges[:, 0]).sum()) if edges.size else 0
    return {"hits": hits, "near_swings": near_swings, "free_swing_lift_cm": apex, "risers": int(len(edges)),
            "passed": passed, "knee_lift_free": lift["free"], "knee_lift_near": lift["near"]}


def probe(policy, terrain: dict, levels, speeds, episodes: int, seed: int = 5) -> list[dict]:
    """One batch: every level x speed x episode on stairs lanes."""
    cells = [(lv, v) for lv in levels for v in speeds for _ in range(episodes)]
    steps = policy.config.env.episode.length
    seconds = steps / CONTROL_HZ
    cfg = evaluation_env(policy, terrain=terrain | {"curriculum": False}, **SUITE_FALL)
    rec = Recorder(steps)
    knots = {}

    def setup(env):
        env.terrain.hold(["stairs"] * len(cells), [lv for lv, _ in cells], seed=seed)
        rec.setup(env)

    def on_step(k, env):
        if k == 0:  # the held ground, the same at every reset
            knots.update({i: env.terrain.knots[i].copy() for i in range(env.num_envs)})
        rec(k, env)

    s = run_policy(policy, np.array([v for _, v in cells]), seconds, env_cfg=cfg, seed=seed, on_step=on_step,
                   setup=setup)
    limits = cfg.episode.fall
    rows = []
    for i, ((lv, v), (_, end, fell)) in enumerate(zip(cells, episode_ends(s["alive"], rec.base_x))):
        k = knots[i]
        first_up = k[1, 1] > k[0, 1] or (len(k) > 2 and k[2, 1] > k[1, 1])
        row = {"level": lv, "target": v, "up_first": bool(first_up), "fell": fell,
               "walked_fraction": round(float(rec.base_x[end, i] - rec.base_x[0, i]) / (v * seconds), 3)}
        if first_up:
            row |= analyse(rec, i, up_edges(k), end)
            if fell:
                f = min(end + 1, len(s["pitch"]) - 1)  # the step that fell (its info: before the reset)
                pitch, roll = float(s["pitch"][f, i]), float(s["roll"][f, i])
                cause = ("pitch" if abs(pitch) > limits.max_pitch else "roll" if abs(roll) > limits.max_roll
                         else "other")
                row["fall"] = {"pitch": round(pitch, 3), "roll": round(roll, 3), "cause": cause,
                               "where": "up" if row["passed"] < row["risers"] else "past the top"}
        rows.append(row)
    return rows


def summary(rows: list[dict]) -> dict:
    up = [r for r in rows if r["up_first"]]
    hits = [h for r in up for h in r["hits"]]
    near = sum(r["near_swings"] for r in up)
    lift = [a for r in up for a in r["free_swing_lift_cm"]]

    def med(key):
        return round(float(np.median([h[key] for h in hits])), 3) if hits else None

    return {"episodes": len(rows), "up_first": len(up), "near_swings": near, "hits": len(hits),
            "hits_per_near_swing": round(len(hits) / near, 3) if near else None,
            "hit_swing_share": med("swing_share"), "hit_height_share": med("height_share"),
            "hit_height_cm": med("height_cm"), "riser_cm": med("riser_cm"), "hit_gap_cm": med("gap_cm"),
            "free_swing_lift_cm": round(float(np.median(lift)), 2) if lift else None,
            **{f"knee_lift_{k}": round(float(np.median(v)), 3) if v else None
               for k, v in (("free", [a for r in up for a in r["knee_lift_free"]]),
                            ("near", [a for r in up for a in r["knee_lift_near"]]))},
            "risers_passed": [r["passed"] for r in up], "risers": [r["risers"] for r in up],
            "walked_fraction": round(float(np.median([r["walked_fraction"] for r in rows])), 3),
            "falls": sum(r["fell"] for r in rows),
            "up_falls": {f"{c}, {w}": sum(r.get("fall", {}).get("cause") == c and r["fall"]["where"] == w for r in up)
                         for c in ("pitch", "roll", "other") for w in ("up", "past the top")}}


def main(argv=None) -> int:
    ap = BENCH.parser(policies="positional")
    ap.add_argument("--config", default="robust_terrain_lift", help="the preset or file whose stairs are probed")
    ap.add_argument("--levels", default="4,6,8", help="comma-separated levels (default 4,6,8)")
    ap.add_argument("--speeds", default="0.2,0.4,0.6", help="comma-separated target speeds, m/s (default 0.2,0.4,0.6)")
    ap.add_argument("--episodes", type=int, default=6, help="staircases per level and speed (default 6)")
    args = BENCH.parse(ap, argv)
    check_positive(args.episodes, "--episodes", "number of staircases per cell, e.g. 6")
    terrain, levels, speeds = terrain_cells(args.config, args.levels, args.speeds)
    fields = terrain.to_dict() | {"types": {"stairs": 1.0}}
    result = {"config": args.config, "levels": levels, "speeds": speeds, "episodes": args.episodes, "policies": {}}
    for name, policy in BENCH.policies(args.policies):
        rows = probe(policy, fields, levels, speeds, args.episodes)
        cells = {f"{lv}@{v}": summary([r for r in rows if r["level"] == lv and r["target"] == v])
                 for lv in levels for v in speeds}
        result["policies"][name] = {"cells": cells, "rows": rows}
        print(f"{name}: level@speed  up-first episodes, hits per swing near a riser, at swing share, height share "
              f"of the riser, gap at lift-off (cm); risers passed; walked share; falls")
        for key, c in cells.items():
            print(f"  {key:>8}  {c['up_first']}/{c['episodes']} up, {c['hits']}/{c['near_swings']} hits "
                  f"({c['hits_per_near_swing']}), share {c['hit_swing_share']}, height {c['hit_height_cm']} cm of "
                  f"{c['riser_cm']}, gap {c['hit_gap_cm']}; free lift {c['free_swing_lift_cm']} cm; knee lift free / near "
                  f"{c['knee_lift_free']} / {c['knee_lift_near']} rad; passed "
                  f"{c['risers_passed']} of {c['risers']}; walked {c['walked_fraction']}; falls {c['falls']} (up-first: "
                  + (", ".join(f"{n} {k}" for k, n in c["up_falls"].items() if n) or "none") + ")", flush=True)
    BENCH.save(args, result)
    return 0


if __name__ == "__main__":
    BENCH.run(main)
