"""The configuration tree's machinery: validated sections, one-line errors, merging, dotted paths.

Every setting of hopftrack lives in one tree of :class:`Section` models (pydantic v2), each
section beside the code it configures: ``TrainConfig`` (``hopftrack.learn.config``) holds
``env: EnvConfig`` (``hopftrack.env.config``: physics, tg, action, command, reward, episode),
``ppo`` and ``policy``. A field's default, type, bounds and one-line help (its attribute
docstring) are written once, on the field; the CLI flags (``hopftrack.cli``), a policy's
``config.json`` and the tables in ``docs/env.md`` are all generated from them.

Why pydantic: it validates type *and* range of every field when the tree is built (strings for
numbers, NaN / inf, negative sizes, unknown keys), reports the field path of each error, dumps
and reloads JSON exactly, and attribute docstrings become field descriptions. The errors are
turned into one line here (:func:`format_error`), so the CLI's contract (one line, exit 2) holds.
"""

from __future__ import annotations

import copy
import json
import math
import os
import typing
from typing import Any

import pydantic
from pydantic import BaseModel, ConfigDict, ValidationError

from hopftrack.errors import UsageError


class ConfigError(UsageError):
    """A bad configuration value or key (one line: field path, value, what is allowed)."""


class Section(BaseModel):
    """A frozen, strictly validated configuration section (unknown keys refused)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False,
                              use_attribute_docstrings=True, validate_default=False)

    #: every Section subclass by name (to name the valid keys of a ValidationError's model)
    registry: typing.ClassVar[dict[str, type]] = {}

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        Section.registry[cls.__name__] = cls

    @pydantic.field_validator("*", mode="before")
    @classmethod
    def _no_switch_for_a_number(cls, value, info):
        """``true`` / ``false`` given for a field that is not a switch (pydantic would read 1 / 0)."""
        annotation = cls.model_fields[info.field_name].annotation
        if isinstance(value, bool) and not _admits_bool(annotation):
            raise ValueError(f"a number expected, not {json.dumps(value)} (this field is no switch)")
        origin, args = typing.get_origin(annotation), typing.get_args(annotation)
        items = value if origin is tuple and isinstance(value, (list, tuple)) else \
            value.values() if origin is dict and isinstance(value, dict) else ()
        if items and not _admits_bool(args[0 if origin is tuple else 1]) and any(isinstance(v, bool) for v in items):
            raise ValueError("numbers expected, not true / false")
        return value

    @classmethod
    def build(cls, data: dict | None = None, overrides: dict | None = None):
        """``data`` (a nested dict, e.g. from JSON) with dotted ``overrides`` applied, validated."""
        tree = deep_merge({}, data or {})
        for path, value in (overrides or {}).items():
            set_path(tree, path, copy.deepcopy(value))  # a later dotted path writes into it: never the caller's
        if not isinstance(tree, dict):
            raise ConfigError("config: expected a JSON object of fields")
        try:
            return cls.model_validate(tree)
        except ValidationError as exc:
            raise ConfigError(format_error(exc, cls)) from None

    def to_dict(self) -> dict:
        return self.model_dump(mode="json")

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    def replace(self, **changes: Any):
        """A validated copy with ``changes`` applied; keys may be dotted paths (``"tg.beta"``)."""
        return type(self).build(self.to_dict(), changes)


def _admits_bool(annotation) -> bool:
    """Whether a field of type ``annotation`` takes ``true`` / ``false`` as such (``bool``, a union
    or literal holding it, or a type that is no plain number)."""
    if annotation is bool or annotation is Any:
        return True
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is typing.Literal:
        return any(isinstance(a, bool) for a in args)
    if args and typing.get_origin(annotation) is not tuple:
        return any(_admits_bool(a) for a in args if a is not type(None))
    return annotation not in (int, float)


# ----------------------------------------------------------------------------- errors
def _section_at(cls: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    for key in loc:
        field = cls.model_fields.get(key) if isinstance(key, str) else None
        sub = _model_type(field.annotation) if field is not None else None
        if sub is None:
            return None
        cls = sub
    return cls


def _model_type(annotation) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
    return None


def _show(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, (str, int, float, bool, list, dict, type(None))) else repr(value)
    if isinstance(value, float) and not math.isfinite(value):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def format_error(exc: ValidationError, root: type[BaseModel] | None = None) -> str:
    """One line for the first error: ``config: <path> = <value>: <what is allowed>``."""
    root = root or Section.registry.get(exc.title)
    errors = exc.errors(include_url=False)
    e = errors[0]
    loc = tuple(k for k in e["loc"] if not str(k).startswith("function-"))
    path = ".".join(str(k) for k in loc) or "(root)"
    more = f" (and {len(errors) - 1} more error(s))" if len(errors) > 1 else ""
    if e["type"] == "extra_forbidden":
        section = _section_at(root, loc[:-1]) if root is not None else None
        keys = ", ".join(section.model_fields) if section is not None else "?"
        where = ".".join(str(k) for k in loc[:-1]) or "the top level"
        return f"config: unknown key {path!r}; valid keys of {where}: {keys}{more}"
    msg = e["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    if e["type"] == "finite_number":
        msg = "must be a finite number"
    if "input" in e and e["type"] != "missing":
        return f"config: {path} = {_show(e['input'])}: {msg[0].lower() + msg[1:]}{more}"
    return f"config: {path}: {msg[0].lower() + msg[1:]}{more}"


# ----------------------------------------------------------------------------- trees
def deep_merge(base: dict, extra: dict) -> dict:
    """``base`` updated by ``extra`` recursively (nested dicts merged, other values replaced)."""
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def get_path(section, path: str) -> Any:
    """The value at dotted ``path`` of a section (``get_path(cfg, "env.tg.beta")``)."""
    for k in path.split("."):
        section = getattr(section, k)
    return section


def set_path(tree: dict, path: str, value: Any) -> None:
    """Sets ``tree["a"]["b"] = value`` for ``path = "a.b"``, creating dicts on the way."""
    keys = path.split(".")
    node = tree
    for i, k in enumerate(keys[:-1]):
        nxt = node.get(k)
        if nxt is None:
            nxt = node[k] = {}
        elif not isinstance(nxt, dict):  # a section given as a value: refused, never replaced by defaults
            raise ConfigError(f"config: {'.'.join(keys[:i + 1])} = {_show(nxt)}: must be a section "
                              f"(a JSON object of fields), not a {type(nxt).__name__}")
        node = nxt
    node[keys[-1]] = value


def leaf_fields(cls: type[BaseModel], prefix: str = ""):
    """Yields ``(path, FieldInfo)`` for every leaf field of a section tree, in declaration order."""
    for name, field in cls.model_fields.items():
        sub = _model_type(field.annotation)
        path = f"{prefix}{name}"
        if sub is not None:
            yield from leaf_fields(sub, path + ".")
        else:
            yield path, field


def default_of(field: pydantic.fields.FieldInfo) -> Any:
    value = field.get_default(call_default_factory=True)
    return list(value) if isinstance(value, tuple) else value


def type_name(annotation) -> str:
    text = getattr(annotation, "__name__", None) if typing.get_origin(annotation) is None else None
    return text or str(annotation).replace("typing.", "")


#: Named configurations shipped with the package (``--config robust``): src/hopftrack/configs/.
PRESETS_DIR = os.path.join(os.path.dirname(__file__), "configs")


def presets() -> list[str]:
    return sorted(f[:-5] for f in os.listdir(PRESETS_DIR) if f.endswith(".json"))


def load_config_text(text: str | None, flag: str = "--config", _chain: tuple = ()) -> dict:
    """``--config NAME|FILE|JSON``: a shipped preset by name, a JSON file, or a JSON object; one
    with ``"extends": PRESET`` is that preset's fields with its own merged over them. Presets are
    flat: a preset extends at most one preset, which itself extends none (a chain deeper than
    that, or a circle, is a ConfigError naming it)."""
    if not text:
        return {}
    src = "inline JSON"
    if text in presets() and not _chain:
        _chain = (text,)  # a preset asked for by name: the first link of its chain
    if text in presets():
        text = os.path.join(PRESETS_DIR, f"{text}.json")
    if not text.lstrip().startswith("{"):
        if not os.path.isfile(text):
            raise ConfigError(f"{flag} {text!r}: neither a JSON object, an existing file, nor a preset "
                              f"({', '.join(presets())})")
        src = text
        try:
            with open(text) as f:
                text = f.read()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{flag} {src!r}: cannot read it ({exc})") from None
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:  # ValueError: also an integer of > 4300 digits
        raise ConfigError(f"{flag} ({src}): not valid JSON ({getattr(exc, 'msg', exc)})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{flag} ({src}): must be a JSON object of fields")
    base = data.pop("extends", None)  # a preset built on another: its fields, then these
    if base is not None:
        if not isinstance(base, str) or base not in presets():
            raise ConfigError(f"{flag} ({src}): extends {base!r}, which is not a preset ({', '.join(presets())})")
        if base in _chain:
            raise ConfigError(f"{flag} ({src}): presets extend each other in a circle ({' -> '.join(_chain + (base,))})")
        if len(_chain) >= 2:
            raise ConfigError(f"{flag} ({src}): preset {_chain[-2]!r} extends {_chain[-1]!r}, which extends {base!r}; "
                              "a preset may extend only a preset that extends nothing")
        data = deep_merge(load_config_text(base, flag, _chain + (base,)), data)
    return data


def parse_cli_value(text: str) -> Any:
    """A command-line value: JSON where it parses (numbers, true/false, lists), else the string;
    ``a,b,c`` (no brackets) is a list."""
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        pass
    except ValueError:  # an integer of > 4300 digits (Python's int limit)
        raise ConfigError(f"{text[:20]}... ({len(text)} characters): a number too long to be a value") from None
    if "," in text:
        return [parse_cli_value(t) for t in text.split(",")]
    return text
