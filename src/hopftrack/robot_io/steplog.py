"""The step log of ``run`` (JSON lines) and ``hopftrack plot LOG``.

| line | content |
|---|---|
| first | `{"format": "hopftrack-steplog-v1", "controller", "robot", "transport", "dt", "sensors": [names], "joint_order"}` |
| one per control period | `t` (s since start), `k`, `phase`, `tick`, `new` (a new LowState this period), `v` (target, m/s, walk only), `sensors` ({name: values}), `estimate` (the controller's speed estimate: the `base_linvel` channels of its observation), `truth_vx` (the sim-robot's true forward speed, when it sends one), `action` (14, walk only), `q` (12 targets sent; null in damping / connect), `kp`, `kd`, `lateness_ms` (wake-up after the schedule), `compute_ms` (wake-up to send), `period_ms` (since the previous send) |
| last | `{"end": reason, "exit": code, "summary": {...}}` |
"""

from __future__ import annotations

import json

import numpy as np

from hopftrack.errors import UsageError

FORMAT = "hopftrack-steplog-v1"


def _plain(x):
    if isinstance(x, np.ndarray):
        return np.round(x.astype(np.float64).ravel(), 6).tolist()
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (np.floating, float)):
        return round(float(x), 6)
    if isinstance(x, np.integer):
        return int(x)
    return x


class StepLog:
    def __init__(self, path: str, header: dict):
        self.f = open(path, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self.buf = [json.dumps({"format": FORMAT, **_plain(header)})]

    def write(self, row: dict) -> None:
        self.buf.append(json.dumps(_plain(row), allow_nan=True))
        if len(self.buf) >= 100:
            self.flush()

    def flush(self) -> None:
        if self.buf:
            self.f.write("\n".join(self.buf) + "\n")
            self.f.flush()
            self.buf = []

    def close(self, end: dict) -> None:
        self.buf.append(json.dumps(_plain(end)))
        self.flush()
        self.f.close()


def read_log(path: str) -> tuple[dict, list[dict], dict | None]:
    """(header, rows, end) of a step log; UsageError if it is not one."""
    try:
        with open(path, encoding="utf-8") as f:
            lines = [json.loads(line) for line in f if line.strip()]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"{path!r} is not a readable step log ({type(exc).__name__})") from None
    if not lines or not isinstance(lines[0], dict) or lines[0].get("format") != FORMAT:
        raise UsageError(f"{path!r} is not a hopftrack step log (format {FORMAT}); write one with `hopftrack run --log`")
    end = lines[-1] if "end" in lines[-1] else None
    rows = [r for r in lines[1:] if "k" in r]
    return lines[0], rows, end


def plot_log(path: str, out: str) -> str:
    """Speed (target, estimate, truth), joint targets vs measured (FR leg), timing; a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hopftrack.files import atomic_savefig

    header, rows, end = read_log(path)
    if not rows:
        raise UsageError(f"{path!r} has no steps to plot")
    t = np.array([r["t"] for r in rows])
    nan = float("nan")
    fig, ax = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    ax[0].plot(t, [r.get("v") if r.get("v") is not None else nan for r in rows], label="target")
    ax[0].plot(t, [r["estimate"][0] if r.get("estimate") else nan for r in rows], label="estimate (observation)")
    ax[0].plot(t, [r.get("truth_vx") if r.get("truth_vx") is not None else nan for r in rows], label="true (sim-robot)")
    ax[0].set_ylabel("forward speed (m/s)")
    ax[0].legend(loc="upper left")
    for j, name in enumerate(("FR hip", "FR thigh", "FR knee")):
        line, = ax[1].plot(t, [r["q"][j] if r.get("q") else nan for r in rows], "--", label=f"{name} target")
        ax[1].plot(t, [r["sensors"]["joint_pos"][j] if r.get("sensors") else nan for r in rows],
                   color=line.get_color(), label=f"{name} measured")
    ax[1].set_ylabel("joint (rad)")
    ax[1].legend(loc="upper left", fontsize=7, ncol=3)
    phases = sorted({r["phase"] for r in rows}, key=[r["phase"] for r in rows].index)
    ax[2].plot(t, [phases.index(r["phase"]) for r in rows], drawstyle="steps-post")
    ax[2].set_yticks(range(len(phases)), phases)
    ax[2].set_ylabel("phase")
    ax[3].plot(t, [r["period_ms"] if r.get("period_ms") is not None else nan for r in rows], label="period")
    ax[3].plot(t, [r["compute_ms"] for r in rows], label="wake-up to send")
    ax[3].set_ylabel("ms")
    ax[3].set_xlabel("time (s)")
    ax[3].legend(loc="upper left")
    title = f"{header.get('controller')} on {header.get('robot')} ({header.get('transport')})"
    if end:
        title += f": {end.get('end')}"
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    atomic_savefig(fig, out)
    plt.close(fig)
    return out
