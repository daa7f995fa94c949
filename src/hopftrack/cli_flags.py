"""The CLI's configuration flags, generated from the configuration tree (``hopftrack.config``).

One flag per leaf field, in kebab-case (``--env.tg.knee-amplitude 0.3``; the underscore
spelling, ``--env.tg.knee_amplitude``, is the same flag: :func:`normalise_flags`), with a
readable metavar (``FLOAT``, ``{unit,amplitude}``, ``FLOAT,FLOAT|null``), the field's help and
default, in one argument group per section of the tree (``env.tg``, ``ppo``, ...). A parser with
such flags shows a short ``--help`` (its own options, the top-level fields, the list of
sections); ``--help SECTION`` shows a section's flags (and those of the sections under it),
``--help-all`` every flag.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import types
import typing

from hopftrack.errors import UsageError

CFG = "cfg:"  # argparse dest prefix of the generated configuration flags
_SEQUENCE_FIELDS: set[str] = set()  # tuple-typed fields: a single value is a sequence of one


def flag_name(path: str) -> str:
    """``env.tg.knee_amplitude`` -> ``--env.tg.knee-amplitude``."""
    return "--" + path.replace("_", "-")


def normalise_flags(argv: list[str]) -> list[str]:
    """The underscore spelling of any long flag is its kebab-case one (``--init_from`` ->
    ``--init-from``, ``--env.tg.knee_amplitude`` -> ``--env.tg.knee-amplitude``); values, and
    everything after ``--``, are left as they are."""
    out = []
    for i, tok in enumerate(argv):
        if tok == "--":
            return out + argv[i:]
        if tok.startswith("--") and len(tok) > 2:
            name, eq, val = tok.partition("=")
            tok = name.replace("_", "-") + eq + val
        out.append(tok)
    return out


def metavar(annotation) -> str:
    """A readable metavar of a field's type: INT, FLOAT, TEXT, true|false, JSON, {a,b} for a
    choice, FLOAT,FLOAT for a pair, INT,... for a sequence, X|null where null is allowed."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Literal:
        return "{" + ",".join(str(a) for a in args) + "}"
    if origin in (typing.Union, types.UnionType):
        kept = [a for a in args if a is not type(None)]
        return "|".join(metavar(a) for a in kept) + ("|null" if len(kept) < len(args) else "")
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"{metavar(args[0])},..."
        return ",".join(metavar(a) for a in args)
    if origin in (dict, list) or annotation in (dict, list, typing.Any):
        return "JSON"
    return {int: "INT", float: "FLOAT", bool: "true|false", str: "TEXT"}.get(annotation, "VALUE")


def plain(text: str) -> str:
    """Help text without reStructuredText markup (````x````, ``:func:`x```) or line breaks."""
    text = re.sub(r":\w+:`~?([^`]*)`", r"\1", text or "")
    text = re.sub(r"``([^`]*)``", r"\1", text)
    return " ".join(text.split())


def _summary(cls) -> str:
    """The first sentence of a section class's docstring."""
    para = plain((cls.__doc__ or "").strip().split("\n\n")[0])
    m = re.match(r"(.+?)\.(\s|$)", para)
    return m.group(1) if m else para


def add_config_flags(p: argparse.ArgumentParser, cls, prefix: str = "", skip=(), aliases=None) -> None:
    """One flag per leaf field of the section ``cls`` (``--<prefix><path>``, kebab-case), help and
    default from the field, grouped by section; unset flags stay absent, so explicit values are
    known."""
    from hopftrack.config import _section_at, default_of, leaf_fields

    aliases = aliases or {}
    top = prefix.rstrip(".")
    groups: dict[str, argparse._ArgumentGroup] = {}
    for path, field in leaf_fields(cls):
        full = prefix + path
        if full in skip:
            continue
        section = full.rpartition(".")[0]
        if section not in groups:
            sub = _section_at(cls, tuple(path.split(".")[:-1]))
            title = section or "run"
            groups[section] = g = p.add_argument_group(f"{title}: {_summary(sub)}" if sub is not None else title)
            g.config_section = section
        if typing.get_origin(field.annotation) is tuple:
            _SEQUENCE_FIELDS.add(full)
        help_ = f"{plain(field.description)} (default: {json.dumps(default_of(field))})"
        groups[section].add_argument(flag_name(full), *aliases.get(full, ()), dest=CFG + full,
                                     default=argparse.SUPPRESS, metavar=metavar(field.annotation),
                                     help=help_.replace("%", "%%"))
    p.config_sections = {s: (len(g._group_actions), re.split(r": |; | \(", g.title.partition(": ")[2])[0])
                         for s, g in groups.items()}
    p.config_top = top
    for a in p._actions:  # -h, --help takes an optional SECTION now
        if isinstance(a, SectionHelp):
            a.nargs, a.metavar = "?", "SECTION"
            a.help = "show the short help (SECTION: that section's flags, e.g. env.tg) and exit"
    p.add_argument("--help-all", action=_HelpAll, help="show every flag of every section and exit")


def config_overrides(args) -> dict:
    """{dotted path: parsed value} of the configuration flags given on the command line."""
    from hopftrack.config import parse_cli_value

    out = {}
    for k, v in vars(args).items():
        if k.startswith(CFG):
            path = k[len(CFG):]
            try:
                value = parse_cli_value(v)
            except UsageError as exc:
                raise UsageError(f"{flag_name(path)}: {exc}") from None
            if path in _SEQUENCE_FIELDS and not isinstance(value, list):
                value = [value]
            out[path] = value
    return out


# ------------------------------------------------------------------------------------ help
class SectionHelp(argparse.Action):
    """``-h, --help``: the help; on a parser with configuration flags ``--help [SECTION]``, the
    short help or one section's flags (:func:`add_config_flags` makes SECTION allowed)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest, nargs=0, default=default,
                         help=help or "show this help and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        sections = getattr(parser, "config_sections", None)
        values = values or None  # nargs 0: []
        if values is not None and not any(_under(s, values) for s in sections):
            parser.error(f"{option_string} {values!r}: not a section; the sections: "
                         + ", ".join(s or "run" for s in sections))
        sys.stdout.write(format_help(parser, values))
        parser.exit()


class _HelpAll(argparse.Action):
    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        sys.stdout.write(format_help(parser, "all"))
        parser.exit()


def _under(section: str, asked: str) -> bool:
    asked = "" if asked == "run" else asked
    return section == asked or (asked != "" and section.startswith(asked + "."))


def format_help(parser: argparse.ArgumentParser, section: str | None = None) -> str:
    """The help of ``parser``: every group but the configuration sections, then the sections
    ``section`` selects: None the top level (the short help), "all" every one, else that one and
    those under it; the short help ends with the list of sections."""
    sections = getattr(parser, "config_sections", None)
    if not sections:
        return parser.format_help()

    def shown(s: str) -> bool:
        return section == "all" or (s == parser.config_top if section is None else _under(s, section))

    plain_actions = [a for a in parser._actions if not a.dest.startswith(CFG)]
    fields = argparse.Action(["--SECTION.FIELD"], dest="fields", metavar="VALUE")  # stands for them all
    fmt = parser._get_formatter()
    fmt.add_usage(None, plain_actions + [fields], parser._mutually_exclusive_groups)
    usage = fmt.format_help()
    fmt = parser._get_formatter()
    fmt.add_text(parser.description)
    for g in parser._action_groups:
        s = getattr(g, "config_section", None)
        if s is not None and not shown(s):
            continue
        fmt.start_section(g.title)
        fmt.add_text(g.description)
        fmt.add_arguments(g._group_actions)
        fmt.end_section()
    text = usage + "\n" + fmt.format_help().lstrip("\n")
    if section is None:
        width = max(len(s or "run") for s in sections)
        room = 60
        also = "; or --config FILE|JSON" if "--config" in parser._option_string_actions else ""
        text += (f"\nconfiguration sections (`{parser.prog} --help SECTION`: a section's flags,\n"
                 f"`{parser.prog} --help-all`: every flag{also}):\n")
        text += "".join(f"  {s or 'run':<{width}}  {n:>2} flag{'s' if n != 1 else ' '}  "
                        f"{what if len(what) <= room else what[:room - 3] + '...'}\n"
                        for s, (n, what) in sections.items() if s != parser.config_top)
    return text
