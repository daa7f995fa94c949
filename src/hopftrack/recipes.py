"""Recipes: how each shipped policy is made, declared once as data (``recipes.json``).

A recipe is an ordered list of steps, each ``train`` (a preset, method, seed, steps, dotted-path
overrides and an optional ``init_from`` naming an earlier step of the same recipe or
``RECIPE:STEP`` of another, or ``init_from_policy`` naming a shipped policy, whose actor starts
the run) or ``configure`` (env overrides applied to the previous step's policy,
no training). ``hopftrack recipe NAME --out DIR`` runs the plan, the steps another recipe's step
needs first, each into ``DIR/<step>``, through the same code as ``hopftrack train`` (the
:class:`~hopftrack.learn.trainer.Trainer`, its ``--resume``) and ``hopftrack configure``
(:func:`~hopftrack.learn.policy.configure_policy`); a finished step is skipped (after checking
that it was run with the recipe's settings), a half-finished train step resumes from its
checkpoint; the final policy is copied to ``DIR/policy``. ``was`` records the run folder a step
stands for in the shipped policies' ``config.json`` (their ``init_from`` and ``configured.from``).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import sys
from dataclasses import dataclass, field
from typing import Any, Callable

from hopftrack.config import ConfigError, load_config_text, presets
from hopftrack.errors import UsageError
from hopftrack.evaluate.protocol import evaluate
from hopftrack.files import atomic_write_json, check_out_dir, move_folder_into_place
from hopftrack.outdir import check_owned, take
from hopftrack.learn.checkpoint import load_run_checkpoint, previous_generation
from hopftrack.learn.config import METHODS, TrainConfig, changed_fields, from_saved
from hopftrack.learn.policy import configure_policy, load_policy
from hopftrack.learn.trainer import CHECKPOINT, Trainer

RECIPES_FILE = os.path.join(os.path.dirname(__file__), "recipes.json")
FINAL = "policy"  # DIR/policy: the recipe's final policy
STEP_NAME = re.compile(r"^[a-z0-9][a-z0-9_]*$")
TRAIN_KEYS = {"preset", "method", "seed", "steps", "overrides", "init_from", "init_from_policy"}
#: fields a step may have run with other values than the recipe's: speed only (threads, logging)
BOOKKEEPING = ("runner.", "env.physics.nthread")


@dataclass(frozen=True)
class Step:
    recipe: str
    name: str
    kind: str  # "train" or "configure"
    preset: str | None = None
    method: str = "full"
    seed: int = 0
    steps: int = 0
    overrides: dict[str, Any] = field(default_factory=dict)  # train: dotted paths; configure: env.* paths
    init_from: tuple[str, str] | None = None  # (recipe, step) whose run starts this one
    init_from_policy: str | None = None  # or a shipped policy (its actor)
    was: str | None = None  # the run folder this step stands for in the shipped config.json
    note: str | None = None


@dataclass(frozen=True)
class Recipe:
    name: str
    about: str
    steps: tuple[Step, ...]

    @property
    def train_steps(self) -> int:
        return sum(s.steps for s in self.steps if s.kind == "train")


def _bad(where: str, what: str) -> ConfigError:
    return ConfigError(f"recipes: {where}: {what}")


def _parse_step(recipe: str, i: int, raw: Any, earlier: dict[str, Step]) -> Step:
    where = f"{recipe} step {i + 1}"
    if not isinstance(raw, dict):
        raise _bad(where, "must be a JSON object")
    extra = set(raw) - {"name", "train", "configure", "was", "note"}
    if extra:
        raise _bad(where, f"unknown key {sorted(extra)[0]!r} (keys: name, train or configure, was, note)")
    name = raw.get("name")
    if not isinstance(name, str) or not STEP_NAME.match(name) or name == FINAL:
        raise _bad(where, f"name {name!r} must be lower-case letters, digits and _ (and not {FINAL!r})")
    where = f"{recipe} step {name!r}"
    kinds = [k for k in ("train", "configure") if k in raw]
    if len(kinds) != 1:
        raise _bad(where, "give exactly one of train or configure")
    for k in ("was", "note"):
        if raw.get(k) is not None and not isinstance(raw[k], str):
            raise _bad(where, f"{k} must be a string")
    common = {"recipe": recipe, "name": name, "was": raw.get("was"), "note": raw.get("note")}
    body = raw[kinds[0]]
    if not isinstance(body, dict):
        raise _bad(where, f"{kinds[0]} must be a JSON object")
    if kinds[0] == "configure":
        if not earlier:
            raise _bad(where, "a configure step needs an earlier step whose policy it configures")
        if not body or not all(isinstance(k, str) and k.startswith("env.") for k in body):
            raise _bad(where, "configure holds env settings (dotted paths below env.), at least one")
        return Step(kind="configure", overrides=dict(body), **common)
    extra = set(body) - TRAIN_KEYS
    if extra:
        raise _bad(where, f"unknown train key {sorted(extra)[0]!r} (keys: {', '.join(sorted(TRAIN_KEYS))})")
    preset, method, seed, steps = body.get("preset"), body.get("method", "full"), body.get("seed"), body.get("steps")
    if preset not in presets():
        raise _bad(where, f"preset {preset!r} is not a preset ({', '.join(presets())})")
    if method not in METHODS:
        raise _bad(where, f"method {method!r} is not one of {', '.join(METHODS)}")
    for k, v in (("seed", seed), ("steps", steps)):
        if not isinstance(v, int) or isinstance(v, bool) or v < (1 if k == "steps" else 0):
            raise _bad(where, f"{k} must be a {'positive' if k == 'steps' else 'non-negative'} integer, not {v!r}")
    overrides = body.get("overrides", {})
    if not isinstance(overrides, dict) or not all(isinstance(k, str) for k in overrides):
        raise _bad(where, "overrides must be a JSON object of dotted paths")
    own = [k for k in overrides if k in ("method", "seed", "steps", "init_from")]
    if own:
        raise _bad(where, f"overrides: give {own[0]} as the train step's own key")
    ref = body.get("init_from")
    init = None
    if ref is not None:
        if not isinstance(ref, str):
            raise _bad(where, f"init_from {ref!r} must name a step (STEP or RECIPE:STEP)")
        other, _, step = ref.rpartition(":")
        if not other and step not in earlier:
            raise _bad(where, f"init_from {ref!r} is not an earlier step of {recipe} "
                              f"({', '.join(earlier) or 'none'}); another recipe's step is RECIPE:STEP")
        if not other and earlier[step].kind != "train":
            raise _bad(where, f"init_from {ref!r} is a configure step; name a train step")
        init = (other or recipe, step)
    policy = body.get("init_from_policy")
    if policy is not None:
        from hopftrack.learn.policy import shipped_policies

        if ref is not None or policy not in shipped_policies():
            raise _bad(where, f"init_from_policy {policy!r}: name one shipped policy ({', '.join(shipped_policies())}), "
                              "without init_from")
    return Step(kind="train", preset=preset, method=method, seed=seed, steps=steps, overrides=dict(overrides),
                init_from=init, init_from_policy=policy, **common)


def parse_recipes(data: Any) -> dict[str, Recipe]:
    """Validates recipes data (the JSON of ``recipes.json``); every problem is one ConfigError line."""
    if not isinstance(data, dict) or not data:
        raise ConfigError("recipes: must be a JSON object of recipes")
    recipes: dict[str, Recipe] = {}
    owner: dict[str, str] = {}  # step name -> recipe: a step's folder DIR/<step> is unique
    for name, raw in data.items():
        if not STEP_NAME.match(name):
            raise _bad(repr(name), "a recipe name is lower-case letters, digits and _")
        if not isinstance(raw, dict) or set(raw) - {"about", "steps"} or not isinstance(raw.get("steps"), list) \
                or not raw["steps"]:
            raise _bad(name, "must be an object with about (text) and steps (a non-empty list)")
        earlier: dict[str, Step] = {}
        for i, s in enumerate(raw["steps"]):
            step = _parse_step(name, i, s, earlier)
            if step.name in owner:
                raise _bad(f"{name} step {step.name!r}", f"the name is already a step of {owner[step.name]} "
                                                         "(step names are folder names: unique over all recipes)")
            owner[step.name] = name
            earlier[step.name] = step
        recipes[name] = Recipe(name, str(raw.get("about", "")), tuple(earlier.values()))
    for r in recipes.values():  # cross-recipe references
        for s in r.steps:
            if s.init_from and s.init_from[0] != r.name:
                other, step = s.init_from
                target = recipes.get(other)
                hit = next((t for t in target.steps if t.name == step), None) if target else None
                if hit is None or hit.kind != "train":
                    raise _bad(f"{r.name} step {s.name!r}", f"init_from {other}:{step} is not a train step of a recipe")
    for name in recipes:
        plan(recipes, name)  # no circle
    return recipes


def load_recipes(path: str = RECIPES_FILE) -> dict[str, Recipe]:
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"recipes: cannot read {path!r} ({exc})") from None
    return parse_recipes(data)


def get_recipe(recipes: dict[str, Recipe], name: str) -> Recipe:
    if name not in recipes:
        raise UsageError(f"unknown recipe {name!r}; recipes: {', '.join(recipes)} (hopftrack recipe --list)")
    return recipes[name]


def plan(recipes: dict[str, Recipe], name: str, _chain: tuple = ()) -> list[Step]:
    """The steps ``recipe name`` runs, in order: before a step that starts from another recipe's
    step, that recipe's steps up to it (and what they need)."""
    if name in _chain:
        raise ConfigError(f"recipes: recipes start from each other in a circle ({' -> '.join(_chain + (name,))})")
    out: list[Step] = []
    for s in recipes[name].steps:
        if s.init_from and s.init_from[0] != name:
            other, upto = s.init_from
            for dep in plan(recipes, other, _chain + (name,)):
                if dep not in out:
                    out.append(dep)
                if dep.recipe == other and dep.name == upto:
                    break
        out.append(s)
    return out


# ------------------------------------------------------------------------------------ trees
def step_dir(out: str, step: Step) -> str:
    return os.path.join(out, step.name)


def train_config(step: Step, out: str, threads: int | None = None):
    """The TrainConfig of a train step run into ``out``: the preset, then method, seed, steps, the
    overrides and ``init_from`` = the named step's folder (``threads``: runner.torch_threads and
    env.physics.nthread, which change only the speed)."""
    flags = {"method": step.method, "seed": step.seed, "steps": step.steps, **step.overrides}
    if step.init_from is not None:
        flags["init_from"] = os.path.join(out, step.init_from[1])
    if step.init_from_policy is not None:
        flags["init_from"] = step.init_from_policy
    if threads is not None:
        flags |= {"runner.torch_threads": threads, "env.physics.nthread": threads}
    try:
        return TrainConfig.build(load_config_text(step.preset), flags)
    except ConfigError as exc:
        raise ConfigError(f"recipe step {step.recipe}:{step.name}: {exc}") from None


def step_configs(steps: list[Step], out: str, threads: int | None = None) -> dict[str, Any]:
    """{step name: the TrainConfig its run (train) or policy (configure) holds}: a configure
    step's is the previous step's with its env overrides."""
    cfgs: dict[str, Any] = {}
    last: dict[str, Any] = {}  # recipe -> its latest step's config
    for s in steps:
        if s.kind == "train":
            cfgs[s.name] = train_config(s, out, threads)
        else:
            try:
                cfgs[s.name] = last[s.recipe].replace(**s.overrides)
            except ConfigError as exc:
                raise ConfigError(f"recipe step {s.recipe}:{s.name}: {exc}") from None
        last[s.recipe] = cfgs[s.name]
    return cfgs


def recipe_config(recipes: dict[str, Recipe], name: str, out: str = "DIR"):
    """The config tree of recipe ``name``'s final policy, were it run into ``out``."""
    steps = plan(recipes, name)
    return step_configs(steps, out)[steps[-1].name]


# ------------------------------------------------------------------------------------ commands
def _flag_value(v: Any) -> str:
    if isinstance(v, str):
        return shlex.quote(v)
    if isinstance(v, (list, tuple)):
        return ",".join(_flag_value(x) for x in v)
    return shlex.quote(json.dumps(v))


def command(recipes: dict[str, Recipe], step: Step, out: str, resume: bool = False,
            threads: int | None = None) -> str:
    """The equivalent ``hopftrack train`` / ``hopftrack configure`` command line of a step."""
    d = shlex.quote(step_dir(out, step))
    if step.kind == "configure":
        src = shlex.quote(step_dir(out, previous(recipes, step)))
        return " ".join([f"hopftrack configure --policy {src} --out {d}",
                         *(f"--{k} {_flag_value(v)}" for k, v in step.overrides.items())])
    overrides = step.overrides | ({} if threads is None else {"runner.torch_threads": threads,
                                                               "env.physics.nthread": threads})
    parts = [f"hopftrack train --config {step.preset} --method {step.method} --seed {step.seed} --steps {step.steps}",
             *(f"--{k} {_flag_value(v)}" for k, v in overrides.items())]
    if step.init_from is not None:
        parts.append(f"--init_from {shlex.quote(os.path.join(out, step.init_from[1]))}")
    if step.init_from_policy is not None:
        parts.append(f"--init_from {step.init_from_policy}")
    parts.append(f"--out {d}")
    if resume:
        parts.append("--resume")
    return " ".join(parts)


def previous(recipes: dict[str, Recipe], step: Step) -> Step:
    """The step before ``step`` in its recipe (whose policy a configure step configures)."""
    steps = recipes[step.recipe].steps
    return steps[steps.index(step) - 1]


def policy_dir(recipes: dict[str, Recipe], step: Step, out: str) -> str:
    """The policy folder a step leaves: a train step's ``DIR/<step>/policy``, a configure step's ``DIR/<step>``."""
    return step_dir(out, step) if step.kind == "configure" else os.path.join(step_dir(out, step), FINAL)


# ------------------------------------------------------------------------------------ state
def _bookkeeping_only(diffs) -> list:
    return [d for d in diffs if not d[0].startswith(BOOKKEEPING)]


def step_state(step: Step, out: str, cfg) -> tuple[str, str]:
    """(state, detail) of a step in ``out``: ``todo``, ``partial`` (a train step's checkpoint
    short of its iterations: it resumes) or ``done``. A step folder run with other settings than
    the recipe's (beyond threads and logging) is a UsageError: nothing is overwritten."""
    d = step_dir(out, step)
    if step.kind == "configure":
        if not os.path.isfile(os.path.join(d, "policy.safetensors")):
            return "todo", ""

        held = load_policy(d).config
    else:
        ckpt = os.path.join(d, CHECKPOINT)
        if not (os.path.exists(ckpt) or os.path.exists(previous_generation(ckpt))):
            return "todo", ""
        ck, _ = load_run_checkpoint(ckpt)
        held = from_saved(ck["config"], f"checkpoint in {d!r}")
    bad = _bookkeeping_only(changed_fields(held, cfg))
    if bad:
        p, a, b = bad[0]
        raise UsageError(f"{d!r} holds a run with {p}={a!r}, not the recipe's {b!r}; give another --out "
                         "or remove that folder")
    if step.kind == "train":
        it, total = int(ck["iteration"]), cfg.iterations
        if it < total or not os.path.isfile(os.path.join(d, FINAL, "policy.safetensors")):
            return "partial", f"iteration {it} of {total}"
    return "done", ""


# ------------------------------------------------------------------------------------ running
def dry_run(recipes: dict[str, Recipe], name: str, out: str | None, threads: int | None = None) -> str:
    """The recipe's steps as the equivalent CLI commands (with each step's state when ``out`` exists)."""
    recipe = get_recipe(recipes, name)
    steps = plan(recipes, name)
    base = os.path.abspath(out) if out is not None else "DIR"  # as run_recipe names the folders
    cfgs = step_configs(steps, base, threads)
    lines = [f"# recipe {name}: {recipe.about}",
             f"# {len(steps)} step{'s' if len(steps) > 1 else ''}, "
             f"{sum(s.steps for s in steps if s.kind == 'train'):,} env steps of training"]
    for i, s in enumerate(steps, 1):
        state, detail = step_state(s, base, cfgs[s.name]) if out is not None and os.path.isdir(out) else ("todo", "")
        mark = {"done": "done: skipped", "partial": f"started ({detail}): resumes", "todo": ""}[state]
        origin = f" (recipe {s.recipe})" if s.recipe != name else ""
        lines.append(f"# {i}. {s.name}{origin}{': ' + mark if mark else ''}")
        lines.append(command(recipes, s, base, resume=state == "partial", threads=threads))
    lines.append(f"# then {os.path.join(base, FINAL)}: a copy of {policy_dir(recipes, steps[-1], base)}")
    return "\n".join(lines) + "\n"


def list_recipes(recipes: dict[str, Recipe]) -> str:
    rows = []
    for name, r in recipes.items():
        steps = plan(recipes, name)
        total = sum(s.steps for s in steps if s.kind == "train")
        chain = " -> ".join(f"{s.name}" for s in steps)
        rows.append(f"{name:<14} {total / 1e6:>4.1f} M steps  {chain}\n{'':<15}{r.about}")
    return "\n".join(rows) + "\n"


def markdown_table(recipes: dict[str, Recipe]) -> str:
    """The recipes as a Markdown table, a row per step (docs/training.md holds it; runner.* and
    thread overrides, which change only the speed, are left out: ``--dry-run`` shows them)."""
    rows = ["| recipe | step | what it runs | env steps |", "|---|---|---|---|"]
    for name in recipes:
        for s in plan(recipes, name):
            shown = {k: v for k, v in s.overrides.items() if not k.startswith(BOOKKEEPING)}
            flags = " ".join(f"--{k} {_flag_value(v)}" for k, v in shown.items())
            if s.kind == "configure":
                what = f"`configure {flags}` (the previous step's policy)"
            else:
                what = f"`train --config {s.preset} --seed {s.seed}" + (f" {flags}" if flags else "") + "`"
                if s.init_from is not None:
                    what += f" from `{s.init_from[1]}`"
                if s.init_from_policy is not None:
                    what += f" from the shipped `{s.init_from_policy}`"
            if s.recipe != name:
                what += f", {s.recipe}'s step"
            rows.append(f"| {name} | `{s.name}` | {what} | {f'{s.steps / 1e6:g} M' if s.kind == 'train' else '-'} |")
    return "\n".join(rows) + "\n"


def default_train(cfg, out: str, resume: bool) -> dict:
    """One train step: ``hopftrack train``'s Trainer, its notes on stderr and its progress bar."""
    trainer = Trainer(cfg, out, resume=resume, evaluate=evaluate)
    for note in trainer.notes:
        print(note, file=sys.stderr)
    try:
        return trainer.train()
    finally:
        trainer.close()


def run_recipe(recipes: dict[str, Recipe], name: str, out: str, threads: int | None = None,
               train: Callable | None = None, log: Callable[[str], None] | None = None, force: bool = False) -> str:
    """Runs recipe ``name`` into ``out`` (resumable); returns the final policy's folder, ``out/policy``."""
    train = train or default_train
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    get_recipe(recipes, name)
    check_out_dir(out)
    check_owned(out, "recipe", force)
    out = os.path.abspath(out)  # init_from names DIR/<step>: the same path however DIR is spelt
    steps = plan(recipes, name)
    cfgs = step_configs(steps, out, threads)  # every tree is checked before any work
    if os.path.isdir(out):
        for s in steps:  # refuse a folder of another recipe's settings before training anything
            step_state(s, out, cfgs[s.name])
    lock = take(out, "recipe", {"recipe": name})
    try:
        return _run_steps(recipes, name, out, threads, train, log, steps, cfgs)
    finally:
        lock.release()


def _run_steps(recipes, name, out, threads, train, log, steps, cfgs) -> str:
    import shutil
    import tempfile

    for i, s in enumerate(steps, 1):
        state, detail = step_state(s, out, cfgs[s.name])
        head = f"recipe {name}, step {i}/{len(steps)} {s.name}"
        if state == "done":
            log(f"{head}: done before, skipped")
            continue
        log(f"{head}: {command(recipes, s, out, resume=state == 'partial', threads=threads)}"
            + (f"   ({detail}: resuming)" if state == "partial" else ""))
        if s.kind == "train":
            train(cfgs[s.name], step_dir(out, s), state == "partial")
        else:
            configure_policy(step_dir(out, previous(recipes, s)), step_dir(out, s), s.overrides)
        if step_state(s, out, cfgs[s.name])[0] != "done":
            raise UsageError(f"step {s.name} did not finish in {step_dir(out, s)!r}")
    src = policy_dir(recipes, steps[-1], out)
    final = os.path.join(out, FINAL)
    tmp = tempfile.mkdtemp(prefix=".policy-", dir=out)
    try:
        for f in os.listdir(src):
            if os.path.isfile(os.path.join(src, f)):
                shutil.copy2(os.path.join(src, f), tmp)
        move_folder_into_place(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    atomic_write_json(os.path.join(out, "recipe.json"), {
        "recipe": name, "policy": FINAL, "from": os.path.relpath(src, out),
        "steps": [{"name": s.name, "recipe": s.recipe, "command": command(recipes, s, out, threads=threads)}
                  for s in steps]})
    return final
