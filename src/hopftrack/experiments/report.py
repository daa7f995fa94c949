"""The ablation's report: a JSON summary, plots and docs/RESULTS.md beside the paper's table."""

from __future__ import annotations

import json
import os

import numpy as np

from hopftrack.experiments.ablation import LABELS, PAPER
from hopftrack.files import atomic_savefig, atomic_write_text

ORDER = ("full", "shaping", "symmetry", "original")


def plot_per_speed(agg: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    methods = [m for m in ORDER if m in agg]
    w = 0.8 / max(len(methods), 1)
    for k, m in enumerate(methods):
        a = agg[m]
        x = np.arange(len(a["speeds"])) + (k - (len(methods) - 1) / 2) * w
        ax.bar(x, a["per_speed_mean"], w, yerr=a["per_speed_std"], capsize=2, label=m)
    ax.set_xticks(np.arange(len(agg[methods[0]]["speeds"])), [f"{v:.1f}" for v in agg[methods[0]]["speeds"]])
    ax.set_xlabel("target speed [m/s]")
    ax.set_ylabel("tracking error |v_x - v_T| [m/s]")
    ax.set_title("tracking error per target speed (mean +- std over seeds)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_savefig(fig, path)
    plt.close(fig)


def _band(ax, steps, values, label, smooth: int = 1) -> None:
    """Mean +- std over seeds (rows of ``values``), optionally a running mean over ``smooth`` points."""
    kernel = np.ones(smooth) / smooth
    mean = np.convolve(values.mean(0), kernel, mode="valid")
    std = np.convolve(values.std(0), kernel, mode="valid")
    s = steps[smooth - 1:]
    ax.plot(s, mean, label=label)
    ax.fill_between(s, mean - std, mean + std, alpha=0.2)


def plot_curves(agg: dict, path: str) -> None:
    """Learning curves, mean +- std over seeds: the periodic protocol evaluation (deterministic
    policy; when the trials had ``runner.eval_every``) and the training batches' tracking error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in ORDER if m in agg]
    has_eval = any(any(c) for m in methods for c in agg[m].get("eval_curves", []))
    fig, axes = plt.subplots(1, 2 if has_eval else 1, figsize=(12 if has_eval else 7, 4), squeeze=False)
    for m in methods:
        curves = [c for c in agg[m]["curves"] if c]
        if curves:
            n = min(len(c) for c in curves)
            _band(axes[0, -1], np.array([p[0] for p in curves[0][:n]]),
                  np.array([[p[1] for p in c[:n]] for c in curves]), m, smooth=max(1, n // 40))
        ev = [c for c in agg[m].get("eval_curves", []) if c]
        if has_eval and ev:
            n = min(len(c) for c in ev)
            _band(axes[0, 0], np.array([p[0] for p in ev[0][:n]]), np.array([[p[1] for p in c[:n]] for c in ev]), m)
    if has_eval:
        axes[0, 0].axhline(PAPER["full"][0], color="k", lw=0.8, ls="--", label="paper, full (0.041)")
        axes[0, 0].set_ylabel("protocol tracking error [m/s]")
        axes[0, 0].set_title("periodic evaluation (mean +- std over seeds)")
        axes[0, 0].set_ylim(bottom=0.0)
    axes[0, -1].set_ylabel("training tracking error [m/s]")
    axes[0, -1].set_title("training batches (mean +- std over seeds)")
    for ax in axes[0]:
        ax.set_xlabel("environment steps")
        ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_savefig(fig, path)
    plt.close(fig)


def results_table(agg: dict) -> str:
    lines = ["| method | tracking error (m/s), ours | per seed | yaw deviation (rad), ours | falls | "
             "iterations at the lr floor | steps to <= 0.041 | tracking error, paper | yaw deviation, paper |",
             "|---|---|---|---|---|---|---|---|---|"]
    for m in [m for m in ORDER if m in agg]:
        a = agg[m]
        p = PAPER[m]
        floor = [f for f in a.get("lr_floor_fraction_per_seed", []) if f is not None]
        floor_txt = f"{100 * min(floor):.0f}-{100 * max(floor):.0f} %" if floor else "not recorded"
        seeds = ", ".join(f"{v:.3f}" for v in a["tracking_error_per_seed"])
        reach = a.get("steps_to_paper_error_per_seed", [])
        got = sorted(r for r in reach if r is not None)
        reach_txt = (f"{len(got)}/{len(reach)} seeds" + (f", median {np.median(got) / 1e3:.0f}k" if got else "")
                     if any(a.get("eval_curves", [])) else "not evaluated")
        lines.append(f"| {LABELS[m]} | {a['tracking_error_mean']:.3f} +- {a['tracking_error_std']:.3f} | {seeds} | "
                     f"{a['yaw_deviation_mean']:.3f} +- {a['yaw_deviation_std']:.3f} | {a['falls']} | {floor_txt} | {reach_txt} | "
                     f"{p[0]:.3f} | {p[1]:.3f} |")
    return "\n".join(lines) + "\n"


def tg_use_table(agg: dict) -> str:
    """The TG box the policies use at each target: mean A_h' and T' over seeds, beside the box."""
    methods = [m for m in ORDER if m in agg]
    speeds = agg[methods[0]]["speeds"]
    lines = ["| method | box A_h' (rad), T' (s) | " + " | ".join(f"{v:.1f} m/s" for v in speeds) + " |",
             "|---|---|" + "---|" * len(speeds)]
    for m in methods:
        a = agg[m]
        if "amplitude_per_speed" not in a:
            continue
        box = a.get("box")
        box_txt = (f"{box['amplitude'][0]:.2f}-{box['amplitude'][1]:.2f}, {box['period'][0]:.2f}-{box['period'][1]:.2f}"
                   if box else "?")
        cells = [f"{x:.3f}, {t:.3f}" for x, t in zip(a["amplitude_per_speed"], a["period_per_speed"])]
        lines.append(f"| {m} | {box_txt} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


BEGIN, END = "<!-- ablation:begin -->", "<!-- ablation:end -->"


def seed_range(agg: dict) -> str:
    """"seeds 0-4" (the first method's seeds; ``collect`` gives every method the same)."""
    seeds = next(iter(agg.values()), {}).get("seeds") or [0]
    return f"seeds {seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else f"seed {seeds[0]}"


def write_report(agg: dict, out: str, seeds: int, steps: int, command: str, results_md: str | None) -> str:
    """Writes summary.json and the plots into ``out``; in ``results_md`` replaces the part between
    the ablation markers (the rest, e.g. the discussion, is kept) or writes a new file."""
    os.makedirs(out, exist_ok=True)
    summary = os.path.join(out, "summary.json")
    atomic_write_text(summary, json.dumps({"seeds": seeds, "steps": steps, "methods": agg}, indent=1))
    plot_per_speed(agg, os.path.join(out, "per_speed.png"))
    plot_curves(agg, os.path.join(out, "learning_curves.png"))
    table = results_table(agg)
    if results_md:
        rel = os.path.relpath(out, os.path.dirname(os.path.abspath(results_md)))
        block = (
            f"Measured on our Go1 in MuJoCo, {seeds} seeds per method ({seed_range(agg)}), {steps:,} environment "
            "steps each, "
            "evaluated with the paper's protocol (6 target speeds x 50 s, deterministic policy). "
            "The paper's numbers are from RaiSim on its own robot. *Steps to <= 0.041*: the first "
            "periodic evaluation during training (`runner.eval_every`; its speeds x seconds, deterministic) "
            "at or below the paper's 0.041 m/s, and on how many seeds that happened.\n\n"
            f"Reproduce: `{command}`\n\n" + table +
            "\nThe TG parameters the policies choose (A_h', T'; mean over seeds and over each 50 s run):\n\n"
            + tg_use_table(agg) +
            f"\n![per-speed tracking error]({rel}/per_speed.png)\n\n"
            f"![learning curves]({rel}/learning_curves.png)\n")
        old = open(results_md).read() if os.path.isfile(results_md) else ""
        if BEGIN in old and END in old:
            text = old[: old.index(BEGIN) + len(BEGIN)] + "\n" + block + old[old.index(END):]
        else:
            text = f"# Results: the four-method ablation\n\n{BEGIN}\n{block}{END}\n"
        atomic_write_text(results_md, text)
    return table
