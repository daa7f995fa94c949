"""``hopftrack docs [NAME]``: the docs the help texts point to (``docs/NAME.md``), readable from
an installed wheel too.

A wheel carries ``docs/*.md`` as ``hopftrack/docs_files/*.md`` (setup.py's build step copies
them; the pictures and the data they cite stay in the repository); a checkout or an editable
install reads ``docs/`` itself.
"""

from __future__ import annotations

import os
import re
import sys

from hopftrack.errors import UsageError

HERE = os.path.dirname(os.path.abspath(__file__))
#: where the docs are: the wheel's copy first, else the checkout's docs/
PLACES = (os.path.join(HERE, "docs_files"), os.path.join(HERE, "..", "..", "docs"))


def docs_dir() -> str | None:
    """The folder holding the docs, or None (an install without them)."""
    for place in PLACES:
        if os.path.isfile(os.path.join(place, "env.md")):
            return os.path.normpath(place)
    return None


def names() -> list[str]:
    """The docs' names (``env`` for docs/env.md), sorted."""
    where = docs_dir()
    if where is None:
        return []
    return sorted(f[:-3] for f in os.listdir(where) if f.endswith(".md"))


def _missing():
    from hopftrack.errors import EnvironmentFailure

    return EnvironmentFailure("this install has no docs (hopftrack/docs_files is missing); "
                              "reinstall hopftrack or read them in its repository")


def resolve(name: str) -> str:
    """The file of doc ``name`` (``sweep``, ``sweep.md`` or ``docs/sweep.md``); UsageError (one
    line, exit 2) for a name that is not one."""
    where = docs_dir()
    if where is None:
        raise _missing()
    key = re.sub(r"^(\./)?docs/", "", name.strip()).removesuffix(".md")
    known = names()
    if key not in known:
        shown = name if len(name) <= 60 else name[:57] + "..."
        raise UsageError(f"no doc {shown!r}; the docs are {', '.join(known)}")
    return os.path.join(where, key + ".md")


def title(path: str) -> str:
    """The first heading of a Markdown file (without the #s), or ''."""
    with open(path, encoding="utf-8") as f:
        for line in f:
            if line.startswith("#"):
                return line.lstrip("#").strip()
    return ""


def add_parser(sub) -> None:
    """``hopftrack docs``."""
    do = sub.add_parser("docs", help="print a doc the help texts point to (docs/NAME.md; the wheel ships them)")
    do.add_argument("name", nargs="?", default=None, metavar="NAME",
                    help="the doc (e.g. sweep for docs/sweep.md); none: list them")
    do.add_argument("--path", action="store_true", help="print the doc's file path (no NAME: the folder) instead")
    do.set_defaults(func=cmd_docs)


def cmd_docs(args) -> int:
    if args.name is not None:
        path = resolve(args.name)
        if args.path:
            print(path)
        else:
            with open(path, encoding="utf-8") as f:
                sys.stdout.write(f.read())
        return 0
    where = docs_dir()
    if where is None:
        raise _missing()
    if args.path:
        print(where)
        return 0
    known = names()
    width = max(len(n) for n in known)
    for n in known:
        print(f"{n:<{width}}  {title(os.path.join(where, n + '.md'))}")
    return 0
