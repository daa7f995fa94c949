"""Plots of a policy run (matplotlib, Agg backend). Each function writes one PNG atomically.

Inputs are the time series of ``protocol.run_policy`` (dict of (steps, N) arrays, 100 Hz) or
the result dict of ``protocol.evaluate``. ``env`` picks the column of the series to plot.
A PNG is rendered to ``<path>.tmp.png`` and moved into place with ``os.replace``.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hopftrack.files import atomic_savefig  # noqa: E402
from hopftrack.robot import CONTROL_DT  # noqa: E402

LEGS = ("FR", "FL", "RR", "RL")


def _save(fig, path: str) -> str:
    try:
        atomic_savefig(fig, path)
    finally:
        plt.close(fig)
    return path


def _time(series: dict, dt: float = CONTROL_DT) -> np.ndarray:
    return np.arange(1, len(series["v_robot"]) + 1) * dt


def plot_speed(series: dict, path: str, env: int = 0, title: str | None = None) -> str:
    """Forward speed v_x vs time, with the target v_T and the TG's reference speed v_ref."""
    t = _time(series)
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.plot(t, series["v_robot"][:, env], lw=0.8, color="tab:blue", label="forward speed $v_x$")
    ax.plot(t, series["v_target"][:, env], lw=1.6, color="black", ls="--", label="target $v_T$")
    ax.plot(t, series["v_ref"][:, env], lw=1.0, color="tab:orange", label="TG reference $v_{ref}$")
    _mark_fall(ax, series, env, t)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (m/s)")
    ax.set_title(title or "Forward speed tracking")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_tg_params(result: dict, path: str) -> str:
    """The TG parameters the policy chose (mean A_h', T' and v_ref) vs the target speed."""
    rows = result["speeds"]
    v = np.array([r["target"] for r in rows])
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(10, 3.4))
    a1.plot(v, [r["amplitude"] for r in rows], "o-", color="tab:green")
    a1.set_ylabel("A_h' (rad)")
    a1.set_title("thigh amplitude")
    a2.plot(v, [r["period"] for r in rows], "o-", color="tab:purple")
    a2.set_ylabel("T' (s)")
    a2.set_title("gait period")
    a3.plot(v, [r["v_ref"] for r in rows], "o-", color="tab:orange", label="$v_{ref}$")
    a3.plot(v, [r["mean_speed"] for r in rows], "s-", color="tab:blue", label="mean $v_x$")
    a3.plot(v, v, "k--", lw=0.8, label="target")
    a3.set_ylabel("speed (m/s)")
    a3.set_title("speeds")
    a3.legend(fontsize=7)
    for a in (a1, a2, a3):
        a.set_xlabel("target speed (m/s)")
        a.grid(alpha=0.3)
    fig.suptitle(f"TG parameters chosen by the policy ({result.get('seconds', 0):g} s per target)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_gait(series: dict, path: str, env: int = 0, start: float | None = None,
              window: float = 2.0, title: str | None = None) -> str:
    """Gait diagram: a bar per leg (FR FL RR RL) where the foot is on the ground, over ``window``
    seconds from ``start`` (default: the last ``window`` seconds of the run)."""
    contact = np.asarray(series["foot_contact"])[:, env, :] > 0.5
    t = _time(series)
    steps = len(t)
    n = max(1, min(steps, int(round(window / CONTROL_DT))))
    k0 = steps - n if start is None else int(np.clip(round(start / CONTROL_DT), 0, steps - n))
    fig, ax = plt.subplots(figsize=(8, 2.6))
    for j, leg in enumerate(LEGS):
        c = contact[k0:k0 + n, j]
        runs, k = [], 0
        while k < n:
            if c[k]:
                e = k
                while e < n and c[e]:
                    e += 1
                runs.append((t[k0 + k] - CONTROL_DT, (e - k) * CONTROL_DT))
                k = e
            else:
                k += 1
        ax.broken_barh(runs, (len(LEGS) - 1 - j - 0.35, 0.7), color="tab:gray")
    ax.set_yticks(range(len(LEGS)))
    ax.set_yticklabels(LEGS[::-1])
    ax.set_xlim(t[k0] - CONTROL_DT, t[k0 + n - 1])
    ax.set_xlabel("time (s)")
    ax.set_title(title or "Gait diagram (grey: foot in contact)")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_attitude(series: dict, path: str, env: int = 0) -> str:
    """Roll, pitch and yaw (relative to the start) vs time."""
    t = _time(series)
    fig, ax = plt.subplots(figsize=(8, 3.2))
    for key, color in (("roll", "tab:red"), ("pitch", "tab:green"), ("yaw", "tab:blue")):
        ax.plot(t, series[key][:, env], lw=0.9, color=color, label=key)
    _mark_fall(ax, series, env, t)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (rad)")
    ax.set_title("Trunk attitude (yaw relative to the start)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_ground(series: dict, path: str) -> str:
    """Side view of a terrain run (``series["ground"]``, :func:`hopftrack.evaluate.demo.run_profile`):
    the lane's ground along its centre line, the trunk's height over it, and the speed along the
    ground against the target, both over the distance walked."""
    g = series["ground"]
    alive = np.asarray(series.get("alive", np.ones_like(series["v_robot"], bool)))[:, 0]
    n = int(np.argmin(alive)) if not alive.all() else alive.size  # the track before a fall
    x, z = g["x"][:n], g["z"][:n]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 4.8), sharex=True)
    reach = (g["lane_x"] >= min(x.min(), 0) - 0.5) & (g["lane_x"] <= x.max() + 1.0)
    a1.fill_between(g["lane_x"][reach], g["lane_h"][reach] - 0.1, g["lane_h"][reach], color="0.7", label="ground")
    a1.plot(x, z, lw=1.0, color="tab:blue", label="trunk")
    a1.set_ylabel("height (m)")
    a1.set_title(f"{g['type']} ground, level {g['level']}" + ("" if n == alive.size else " (fell)"))
    a1.legend(loc="upper left", fontsize=8)
    a1.grid(alpha=0.3)
    a2.plot(x, series["v_robot"][:n, 0], lw=0.8, color="tab:blue", label="speed along the ground")
    a2.plot(x, series["v_target"][:n, 0], lw=1.4, color="black", ls="--", label="target $v_T$")
    a2.set_xlabel("distance along the lane (m)")
    a2.set_ylabel("speed (m/s)")
    a2.grid(alpha=0.3)
    a2.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _mark_fall(ax, series, env, t):
    alive = np.asarray(series.get("alive", np.ones_like(series["v_robot"], bool)))[:, env]
    if not alive.all():
        k = int(np.argmin(alive))
        ax.axvline(t[k], color="red", lw=1.0, ls=":", label="fall")


def plot_all(series: dict, result: dict | None, out: str, env: int = 0) -> list[str]:
    """Writes speed.png, attitude.png, gait.png (and tg_params.png given ``result``) into ``out``."""
    paths = [
        plot_speed(series, os.path.join(out, "speed.png"), env),
        plot_attitude(series, os.path.join(out, "attitude.png"), env),
        plot_gait(series, os.path.join(out, "gait.png"), env),
    ]
    if result is not None:
        paths.append(plot_tg_params(result, os.path.join(out, "tg_params.png")))
    return paths
