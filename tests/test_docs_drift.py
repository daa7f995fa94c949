"""Docs that cannot drift: every number, range and count that a docstring or a doc states about
the code is read back here and compared with the code (the generated tables of docs/env.md and
docs/training.md have tests of their own: test_config.py). A fact that changes in the code fails
its test until the text says the new value.

Each fact: (where, a regex whose groups are the stated value, the value from the code). Numbers
written as words ("six") count as numbers.
"""

import os
import re

import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..")
WORDS = {w: i for i, w in enumerate("zero one two three four five six seven eight nine ten eleven twelve".split())}


def _doc(path: str) -> str:
    with open(os.path.join(ROOT, path)) as f:
        return f.read()


def _docstring(obj) -> str:
    return " ".join((obj.__doc__ or "").split())


def _number(text: str) -> float:
    return float(WORDS.get(text.lower(), text))


def _gym_module():
    import hopftrack.env.gym_env as g
    return " ".join((g.__doc__ or "").split())


def _facts():
    from hopftrack.env import EPISODE_STEPS
    from hopftrack.env.config import EnvConfig
    from hopftrack.env.gym_env import Go1SpeedEnv
    from hopftrack.env.observation import ACTION_DIM, obs_dim
    from hopftrack.env.rewards import REWARD_TERMS
    from hopftrack.evaluate.demo import DEFAULT_PROFILE
    from hopftrack.evaluate.protocol import SPEED_RANGE

    env = EnvConfig()
    demo_md = _doc("docs/demo.md")
    return [
        pytest.param(_gym_module, r"Observation ``Box\(-inf, inf, \((\d+),\)", (obs_dim(env),),
                     id="gym-observation-dim"),
        pytest.param(_gym_module, r"action ``Box\(-1, 1, \((\d+),\)", (ACTION_DIM,), id="gym-action-dim"),
        pytest.param(_gym_module, r"``episode_length`` \((\d+)\) steps", (env.episode.length,), id="gym-episode-length"),
        pytest.param(_gym_module, r"``max_episode_steps`` \((\d+)\)", (EPISODE_STEPS,), id="gym-max-episode-steps"),
        pytest.param(_gym_module, r'``metadata\["render_fps"\]`` = (\d+)', (Go1SpeedEnv.metadata["render_fps"],),
                     id="gym-render-fps"),
        pytest.param(_gym_module, r"``speed_range`` \(([\d.]+)-([\d.]+) m/s\)", tuple(env.command.speed_range),
                     id="gym-speed-range"),
        pytest.param(lambda: _docstring(Go1SpeedEnv), r"dict of the (\w+) unweighted terms", (len(REWARD_TERMS),),
                     id="gym-reward-term-count"),
        pytest.param(lambda: demo_md, r"--profile ([\d.,]+)\]", (tuple(DEFAULT_PROFILE),),
                     id="demo-md-default-profile"),
        pytest.param(lambda: demo_md, r"a speed outside ([\d.]+)-([\d.]+) m/s in `--profile`", tuple(SPEED_RANGE),
                     id="demo-md-profile-range"),
    ]


@pytest.mark.parametrize("text, pattern, want", _facts())
def test_a_stated_number_is_the_code_s(text, pattern, want):
    m = re.search(pattern, " ".join(text().split()))
    assert m, f"the text no longer states {pattern!r}; update this test with it"
    got = tuple(tuple(map(float, g.split(","))) if "," in g else _number(g) for g in m.groups())
    assert got == tuple(tuple(map(float, w)) if isinstance(w, tuple) else float(w) for w in want)


def test_cli_help_defaults_are_the_code_s():
    """The defaults a flag's help text states (not argparse's own ``default``) are the code's."""
    from hopftrack import cli
    from hopftrack.evaluate.demo import DEFAULT_PROFILE

    demo = cli.build_parser()._subparsers._group_actions[0].choices["demo"]
    profile = next(a for a in demo._actions if "--profile" in a.option_strings)
    stated = re.search(r"default: ([\d.,]+) ", profile.help).group(1)
    assert tuple(map(float, stated.split(","))) == tuple(DEFAULT_PROFILE)


def _readme_commands():
    """(command, [flags]) of each row of the README's command table."""
    rows = []
    for line in _doc("README.md").splitlines():
        m = re.match(r"\| `hopftrack ([a-z-]+)([^|]*(?:\\\|[^|]*)*)\| ", line)
        if m:
            cells = "".join(re.findall(r"`([^`]*)`", line.split("| ")[1] if line.count("|") > 2 else line))
            rows.append((m.group(1), sorted(set(re.findall(r"(?<![\w.])--[a-z][\w.-]*", cells)))))
    return rows


def test_every_flag_in_the_readme_command_table_exists():
    from hopftrack import cli

    parser = cli.build_parser()
    commands = parser._subparsers._group_actions[0].choices
    rows = _readme_commands()
    assert len(rows) >= 10
    for command, flags in rows:
        if command not in commands:  # `hopftrack --version`
            assert command.startswith("-"), command
            continue
        known = commands[command]._option_string_actions
        for flag in cli.normalise_flags([f for f in flags if f == f.lower()]):  # not --FIELD, --env.FIELD
            assert flag in known, f"README: `hopftrack {command}` has no {flag}"
