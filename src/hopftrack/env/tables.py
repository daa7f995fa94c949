"""The environment's documentation tables, generated from their one source each: the
observation and action layouts (``hopftrack.env.observation``), the reward registry
(``hopftrack.env.rewards``) and the configuration tree (``hopftrack.env.config``).
They go into the gym env's docstring and, through ``python -m hopftrack.docs``, docs/env.md.
"""

from __future__ import annotations

import json
import re

from hopftrack.config import default_of, leaf_fields, type_name
from hopftrack.control.layout import ROBOT_SENSOR_DOC, ROBOT_SENSORS, SENSOR_DOC, SENSORS, action_layout
from hopftrack.control.terms import TERMS, adds_channels
from hopftrack.env.config import TERM_CONFIG, EnvConfig
from hopftrack.env.observation import EXTRA_CHANNELS, OBS_LAYOUT
from hopftrack.env.rewards import reward_table


def _md(s: str) -> str:
    return s.replace("|", "&#124;")


def layout_table(layout, kind: str) -> str:
    rows = [f"| {kind} index | size | quantity | under left/right mirror |", "|---|---|---|---|"]
    i = 0
    for name, n, what, mirror in layout:
        idx = f"{i}" if n == 1 else f"{i}-{i + n - 1}"
        rows.append(f"| {idx} | {n} | `{name}`: {_md(what)} | {_md(mirror)} |")
        i += n
    return "\n".join(rows) + "\n"


def optional_channels_table() -> str:
    """The channels ``env.observation`` can append after the base layout (in this order)."""
    rows = ["", "Optional channels, appended in this order when `env.observation` switches them on:", "",
            "| name | size | quantity | under left/right mirror |", "|---|---|---|---|"]
    size = {"speed_error_ema": "one per `env.observation.speed_error_ema` entry",
            "foot_force": "4 (a leg each), with `env.observation.foot_force`"}
    rows += [f"| `{name}` | " + size.get(name, "1, with `env.observation.steer`") + f" | {_md(what)} | {_md(mirror)} |"
             for name, (what, mirror) in EXTRA_CHANNELS.items()]
    return "\n".join(rows) + "\n"


def terms_table() -> str:
    """The controller's terms (``hopftrack.control.terms.TERMS``, in the order they run): what
    each does, its parameters and the config field that switches it on."""
    import dataclasses


    rows = ["| term | what it does | parameters (default) | present when |", "|---|---|---|---|"]
    for name, cls in TERMS.items():
        what = re.sub(r":\w+:`([^`]+)`", r"`\1`", " ".join((cls.__doc__ or "").split())).replace("``", "`")
        params = ", ".join(f"`{f.name}`" + ("" if f.default is dataclasses.MISSING else f" ({f.default})")
                           for f in dataclasses.fields(cls.Params))
        switch = f"`env.{TERM_CONFIG[name][0]}` is set" if name in TERM_CONFIG else ""
        if not adds_channels(name):  # a term with observation channels only by its field
            switch += (", or" if switch else "") + " `env.control.terms` names it"
        rows.append(f"| `{name}` | {_md(what)} | {params} | {switch} |")
    return "\n".join(rows) + "\n"


def sensors_table(robot: bool = False) -> str:
    """The exported controller's inputs: ``hopftrack.control.SENSORS`` (the trunk state: a
    controller without the state estimator) or, with ``robot``, ``ROBOT_SENSORS`` (what a Go1
    measures: a controller with it), with their units and frames."""
    sizes, doc = (ROBOT_SENSORS, ROBOT_SENSOR_DOC) if robot else (SENSORS, SENSOR_DOC)
    rows = ["| key | size | unit | meaning, frame |", "|---|---|---|---|"]
    rows += [f"| `{k}` | {n} | {doc[k][0]} | {_md(doc[k][1])} |" for k, n in sizes.items()]
    return "\n".join(rows) + "\n"


def config_table(cls=None, prefix: str = "") -> str:
    """Every leaf field of a config section: path, type, default, help."""
    cls = cls or EnvConfig
    rows = ["| field | type | default | meaning |", "|---|---|---|---|"]
    for path, f in leaf_fields(cls):
        rows.append(f"| `{prefix}{path}` | {_md(type_name(f.annotation))} | `{json.dumps(default_of(f))}` | "
                    f"{_md(' '.join((f.description or '').split()))} |")
    return "\n".join(rows) + "\n"


def env_tables() -> str:
    return ("Observation:\n\n" + layout_table(OBS_LAYOUT, "obs") + "\nAction:\n\n"
            + layout_table(action_layout(lift=True), "action") + "\nReward (signed weights, summed):\n\n" + reward_table()
            + "\nConfiguration (``EnvConfig``):\n\n" + config_table())
