"""Speed map of the TG alone (no policy) on our Go1: measured speed vs the computable v_ref.

Sweeps (A_h', T') over the first shipped policy's box (go1, paper-form oscillator) and the paper's,
the go1_wide box with the unit-radius oscillator from A_h' = 0 (standing), runs every setting open-loop for 10 s
(scored on 2-10 s, through LocomotionEnv with a TG-only controller: hopftrack.evaluate.openloop),
a physics-timestep study on a sub-grid, and a study of servo gains and knee lift over our box.
Writes the record ``tg_speed_map`` (``--name``) of bench/results/results.jsonl and the figure
bench/results/tg_speed_map.png (``--plot``).

    .venv/bin/python bench/tg_speed_map.py
"""

from __future__ import annotations

import os
import time

import numpy as np

from _runner import BENCH_DIR, Bench
from hopftrack.env.config import EnvConfig
from hopftrack.evaluate.openloop import run_tg_alone
from hopftrack.files import atomic_savefig, writable_file
from hopftrack.robot import load_robot

BENCH = Bench(__file__, __doc__)


def grid(scaling, na=7, nt=6):
    a = np.linspace(*scaling.amplitude_range, na)
    t = np.linspace(*scaling.period_range, nt)
    aa, tt = np.meshgrid(a, t, indexing="ij")
    return aa.ravel(), tt.ravel()


def sweep(cfg: EnvConfig):
    a, t = grid(cfg.tg.box)
    t0 = time.perf_counter()
    res = run_tg_alone(cfg, a, t, seconds=10.0)
    wall = time.perf_counter() - t0
    ratio = res["v_measured"] / res["v_ref"]
    ok = ~res["fell"]
    return {
        "points": [
            {k: (bool(res[k][i]) if k == "fell" else float(res[k][i]))
             for k in ("amplitude", "period", "v_ref", "v_measured", "fell", "yaw_drift",
                       "mean_abs_roll", "mean_abs_pitch")}
            | {"ratio": float(ratio[i])}
            for i in range(a.size)
        ],
        "v_ref_range": [float(res["v_ref"].min()), float(res["v_ref"].max())],
        "ratio_mean": float(ratio[ok].mean()) if ok.any() else None,
        "ratio_min": float(ratio[ok].min()) if ok.any() else None,
        "ratio_max": float(ratio[ok].max()) if ok.any() else None,
        "fraction_at_least_80pct": float(np.mean((ratio >= 0.8) & ok)),
        "falls": int(res["fell"].sum()),
        "wall_s": wall,
    }


def timestep_study(cfg: EnvConfig):
    a, t = np.meshgrid([0.15, 0.25, 0.35], [0.25, 0.35, 0.5], indexing="ij")
    rows = []
    for dt in (0.002, 0.0025, 0.005, 0.01):
        robot = load_robot(timestep=dt)
        t0 = time.perf_counter()
        res = run_tg_alone(cfg.replace(**{"physics.timestep": dt, "physics.nthread": 1}), a.ravel(), t.ravel(),
                           seconds=10.0)
        wall = time.perf_counter() - t0
        rows.append({
            "timestep": dt, "substeps": robot.substeps,
            "v_measured": [float(v) for v in res["v_measured"]],
            "falls": int(res["fell"].sum()),
            "env_steps_per_s_1thread": a.size * 1000 / wall,
        })
    ref = np.array(rows[0]["v_measured"])
    for r in rows:
        r["max_speed_diff_vs_0.002"] = float(np.abs(np.array(r["v_measured"]) - ref).max())
    return rows


def wide_study():
    """The go1_wide box with the unit-radius oscillator: A_h' from 0 (standing) to 0.40 rad."""
    a = np.array([0.0, 0.01, 0.02, 0.03, 0.05, 0.08, 0.12, 0.2, 0.3, 0.4])
    t = np.array([0.22, 0.3, 0.4, 0.5])
    aa, tt = np.meshgrid(a, t, indexing="ij")
    cfg = EnvConfig().replace(**{"tg.scaling": "go1_wide", "tg.oscillator": "unit"})
    res = run_tg_alone(cfg, aa.ravel(), tt.ravel(), seconds=10.0)
    return {"tg": cfg.tg.to_dict(), "points": [
        {"amplitude": float(aa.ravel()[i]), "period": float(tt.ravel()[i]), "v_ref": float(res["v_ref"][i]),
         "v_measured": float(res["v_measured"][i]), "fell": bool(res["fell"][i]),
         "mean_abs_pitch": float(res["mean_abs_pitch"][i])} for i in range(aa.size)]}


def gain_study():
    """Mean measured/v_ref over our box for other servo gains and knee lifts (A_k)."""
    rows = []
    for kp, kd, ak in ((40, 1.0, 0.4), (60, 1.5, 0.4), (80, 2.0, 0.4), (100, 2.5, 0.4),
                       (100, 2.5, 0.3), (100, 2.5, 0.5)):
        r = sweep(EnvConfig().replace(**{"physics.kp": kp, "physics.kd": kd, "tg.knee_amplitude": ak,
                                         "tg.scaling": "go1", "tg.oscillator": "amplitude", "tg.knee_lift_ramp": 0.0}))
        rows.append({"kp": kp, "kd": kd, "knee_amplitude": ak, "ratio_mean": r["ratio_mean"],
                     "fraction_at_least_80pct": r["fraction_at_least_80pct"], "falls": r["falls"]})
    return rows


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, name in zip(axes, ("go1", "paper")):
        pts = results[name]["points"]
        vref = np.array([p["v_ref"] for p in pts])
        vm = np.array([p["v_measured"] for p in pts])
        fell = np.array([p["fell"] for p in pts])
        per = np.array([p["period"] for p in pts])
        sc = ax.scatter(vref[~fell], vm[~fell], c=per[~fell], cmap="viridis", s=30, label="walked")
        if fell.any():
            ax.scatter(vref[fell], vm[fell], marker="x", c="red", s=40, label="fell")
        lim = max(vref.max(), vm.max()) * 1.05
        ax.plot([0, lim], [0, lim], "k--", lw=1, label="measured = v_ref")
        ax.plot([0, lim], [0, 0.8 * lim], "k:", lw=1, label="80 % of v_ref")
        ax.axhspan(0.2, 1.2, color="orange", alpha=0.08, label="target range")
        ax.set_xlabel("v_ref = 4 l cos(theta0) sin(A_h) / (beta T)  [m/s]")
        ax.set_ylabel("measured forward speed [m/s]")
        r = results[name]
        ax.set_title(f"{name} box: ratio {r['ratio_min']:.2f}-{r['ratio_max']:.2f}, falls {r['falls']}")
        fig.colorbar(sc, ax=ax, label="T' [s]")
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    atomic_savefig(fig, path)


def main(argv=None) -> int:
    ap = BENCH.parser()
    ap.add_argument("--plot", default=os.path.join(BENCH_DIR, "results", "tg_speed_map.png"), help="the figure (PNG)")
    args = BENCH.parse(ap, argv)
    writable_file(args.plot, "--plot", ".png")
    robot = load_robot()
    cfg = EnvConfig().replace(**{"tg.scaling": "go1", "tg.oscillator": "amplitude", "tg.knee_lift_ramp": 0.0})
    results = {
        "robot": {"kp": robot.kp, "kd": robot.kd, "timestep": robot.timestep, "substeps": robot.substeps,
                  "theta0": robot.theta0, "l": robot.link_length},
        "tg": {"beta": cfg.tg.beta, "knee_amplitude": cfg.tg.knee_amplitude, "gait": cfg.tg.gait,
               "rk4_substeps": cfg.tg.rk4_substeps, "ramp": "A_h' from the box's lowest value over 1 s"},
        "go1": sweep(cfg) | {"scaling": cfg.tg.box.__dict__},
        "paper": sweep(cfg.replace(**{"tg.scaling": "paper"})) | {"scaling": cfg.replace(**{"tg.scaling": "paper"}).tg.box.__dict__},
        "timestep_study": timestep_study(cfg),
        "gain_study": gain_study(),
        "go1_wide_unit": wide_study(),
    }
    for name in ("go1", "paper"):
        r = results[name]
        print(f"{name:6s} box: v_ref {r['v_ref_range'][0]:.2f}-{r['v_ref_range'][1]:.2f} m/s, "
              f"measured/v_ref {r['ratio_min']:.2f}-{r['ratio_max']:.2f} (mean {r['ratio_mean']:.2f}), "
              f">= 80 %: {100 * r['fraction_at_least_80pct']:.0f} % of settings, falls {r['falls']}")
    for r in results["timestep_study"]:
        print(f"dt {r['timestep']:.4f} x{r['substeps']}: max |dv| vs dt 0.002 = "
              f"{r['max_speed_diff_vs_0.002']:.3f} m/s, falls {r['falls']}, "
              f"{r['env_steps_per_s_1thread']:.0f} env steps/s (1 thread)")
    for p in results["go1_wide_unit"]["points"]:
        if p["period"] == 0.3:
            print(f"go1_wide unit TG: A_h' {p['amplitude']:.2f} T' 0.30: {p['v_measured']:.3f} of v_ref "
                  f"{p['v_ref']:.3f} m/s{' (fell)' if p['fell'] else ''}")
    for r in results["gain_study"]:
        ratio = "n/a" if r["ratio_mean"] is None else f"{r['ratio_mean']:.2f}"
        print(f"kp {r['kp']:>5.1f} kd {r['kd']:.1f} A_k {r['knee_amplitude']:.1f}: mean measured/v_ref {ratio}, "
              f">= 80 %: {100 * r['fraction_at_least_80pct']:.0f} % of settings, falls {r['falls']}")
    BENCH.save(args, results)
    plot(results, args.plot)
    print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    BENCH.run(main)
