"""``python -m hopftrack.docs [--check]``: writes the generated tables into docs/env.md and
docs/deploy.md.

Each table sits between ``<!-- generated:NAME -->`` and ``<!-- /generated:NAME -->``; its only
source is the code (``hopftrack.env.tables``). ``--check`` changes nothing and exits 1 when a
table is out of date (the test suite runs it).
"""

from __future__ import annotations

import os
import re
import sys

from hopftrack.control.layout import action_layout
from hopftrack.env.observation import OBS_LAYOUT
from hopftrack.env.rewards import reward_table
from hopftrack.env.tables import config_table, layout_table, optional_channels_table, sensors_table, terms_table
from hopftrack.files import atomic_write_text
from hopftrack.learn.config import PolicyNetConfig, PPOConfig, RunnerConfig

DOCS = os.path.join(os.path.dirname(__file__), "..", "..", "docs")


def generated() -> dict[str, dict[str, str]]:
    """doc file -> {table name -> table}."""
    env = {
        "observation": layout_table(OBS_LAYOUT, "obs") + optional_channels_table(),
        "action": layout_table(action_layout(lift=True), "action"),
        "reward": reward_table(),
        "controller-terms": terms_table(),
        "env-config": config_table(prefix="env."),
        "train-config": config_table(PPOConfig, "ppo.") + "\n" + config_table(PolicyNetConfig, "policy.")
        + "\n" + config_table(RunnerConfig, "runner."),
    }
    from hopftrack.robot_io import sensors as robot_sensors
    from hopftrack.robot_io import wire

    return {"env.md": env, "deploy.md": {"sensors": sensors_table(), "robot-sensors": sensors_table(robot=True),
                                         "controller-terms": env["controller-terms"],
                                         "lowcmd": wire.layout_table(wire.LOW_CMD),
                                         "lowstate": wire.layout_table(wire.LOW_STATE),
                                         "lowstate-sensors": robot_sensors.sensors_table()}}


def render(doc: str, text: str, tables: dict[str, str]) -> str:
    for name, table in tables.items():
        pattern = re.compile(rf"(<!-- generated:{name} -->\n).*?(<!-- /generated:{name} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"docs/{doc} lacks the markers of the generated table {name!r}")
        text = pattern.sub(lambda m: m.group(1) + table + m.group(2), text)
    return text


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    stale = []
    for doc, tables in generated().items():
        path = os.path.join(DOCS, doc)
        with open(path) as f:
            old = f.read()
        new = render(doc, old, tables)
        if new == old:
            continue
        if "--check" in argv:
            stale.append(doc)
        else:
            atomic_write_text(path, new)
            print(f"updated docs/{doc}")
    if stale:
        print(f"{', '.join('docs/' + d for d in stale)} out of date: run `python -m hopftrack.docs`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
