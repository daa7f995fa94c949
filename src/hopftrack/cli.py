"""The ``hopftrack`` command line. Every subcommand answers bad input with one line, exit 2.

The configuration flags of ``train``, ``ablate``, ``sweep``, ``tg`` and ``configure`` are
generated from the configuration tree (``hopftrack.cli_flags``): one ``--path.to.field VALUE``
per field, kebab-case like every flag (``--env.tg.knee-amplitude 0.3``; the underscore spelling
is the same flag), with its help and default, on top of ``--config FILE|JSON``; ``--help`` is
short, ``--help SECTION`` and ``--help-all`` list them.
Exit codes: 0 done, 2 bad input (one line), 1 an environment failure (one line), 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys

from hopftrack.cli_flags import (  # noqa: F401  (CFG, normalise_flags: re-exported for the recipes and tests)
    CFG, SectionHelp, add_config_flags, config_overrides, normalise_flags,
)
from hopftrack.errors import UsageError
from hopftrack.extras import require
from hopftrack.learn.writers import LOGGERS
from hopftrack.manual import add_parser as _docs_parser

DESCRIPTION = ("Speed tracking for a Go1-class quadruped: a policy-modulated Hopf trajectory generator (PMTG) "
               "in MuJoCo, trained with PPO (rsl_rl).")
EPILOG = ("`hopftrack COMMAND --help` shows a command's flags; `hopftrack docs NAME` prints docs/NAME.md, which "
          "a help text points to. Exit codes: 0 done, 2 bad input (one line), 1 an environment failure (one line), "
          "130 interrupted.")


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, add_help=True, **kwargs):
        super().__init__(*args, add_help=False, **kwargs)
        if add_help:  # -h, --help [SECTION] (see hopftrack.cli_flags)
            self.add_argument("-h", "--help", action=SectionHelp)

    def error(self, message):  # one line, exit 2, no usage dump
        import re

        message = re.sub(r"'([^']{60})[^']{20,}'", r"'\1...'", message)  # a 5000-digit value is not echoed whole
        sys.stderr.write(f"hopftrack: error: {message} (see `{self.prog} --help`)\n")
        sys.exit(2)


def _robot_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default=None, metavar="MJCF", help="path of a 12-joint quadruped MJCF (default: our Go1)")
    p.add_argument("--joint-map", default=None, metavar="JSON|FILE",
                   help="JSON object (or file) mapping FR_hip..RL_calf to the file's joint names")


def load_robot_from_args(args, physics=None, **kw):
    """The --robot file with the physics settings (``physics``) and ``load_robot``'s ``kw``
    (``terrain``, ``robot_sensors``)."""
    from hopftrack.robot import load_robot

    joint_map = parse_joint_map(args.joint_map)
    if physics is not None:
        kw |= {"kp": physics.kp, "kd": physics.kd, "timestep": physics.timestep}
    return load_robot(args.robot, joint_map, **kw)


def check_robot_args(args) -> None:
    """``--joint-map`` validated before any work, and only beside ``--robot``."""
    if args.joint_map is not None and args.robot is None:
        raise UsageError("--joint-map belongs to --robot (the joints of that MJCF file)")
    parse_joint_map(args.joint_map)


def parse_joint_map(text: str | None) -> dict | None:
    """``--joint-map``: a JSON object (inline or a file) from canonical joint names (FR_hip ..
    RL_calf, each once) to the file's joint names (non-empty strings); anything else one line."""
    from hopftrack.config import ConfigError, load_config_text
    from hopftrack.robot import JOINT_NAMES

    if text is None:
        return None
    stripped = text.strip()
    if not stripped:
        raise UsageError("--joint-map '': give a JSON object (or a file of one) mapping FR_hip..RL_calf")
    if not stripped.startswith("{") and not os.path.isfile(text):
        raise UsageError(f"--joint-map {text[:60]!r}: neither a JSON object nor an existing file")
    try:
        joint_map = load_config_text(text if stripped.startswith("{") else os.path.abspath(text), "--joint-map")
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    unknown = [k for k in joint_map if k not in JOINT_NAMES]
    if unknown:
        raise UsageError(f"--joint-map: unknown joint {unknown[0]!r}; the keys are {', '.join(JOINT_NAMES)}")
    bad = [k for k, v in joint_map.items() if not isinstance(v, str) or not v.strip()]
    if bad:
        raise UsageError(f"--joint-map: {bad[0]} -> {joint_map[bad[0]]!r}; each value must be a joint name of "
                         "the MJCF file (a non-empty string)")
    missing = [n for n in JOINT_NAMES if n not in joint_map]
    if missing:
        raise UsageError(f"--joint-map lacks {', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''}; map "
                         f"each of {', '.join(JOINT_NAMES)}")
    if len(set(joint_map.values())) != len(joint_map):
        raise UsageError("--joint-map maps two joints to the same name of the file")
    return joint_map


def _finite(value: float, flag: str, lo: float, hi: float) -> float:
    import math

    if not (math.isfinite(value) and lo <= value <= hi):
        raise UsageError(f"{flag} {value:g}: must be a finite number in [{lo:g}, {hi:g}]")
    return value


# ------------------------------------------------------------------------------------ tg
def cmd_tg(args) -> int:
    from hopftrack.env.config import EnvConfig
    from hopftrack.evaluate.openloop import check_tg_setting, run_tg_alone

    _finite(args.seconds, "--seconds", 2.01, 3600.0)
    cfg = EnvConfig.build({}, {k.removeprefix("env."): v for k, v in config_overrides(args).items()})
    check_tg_setting(cfg.tg, args.amplitude, args.period)
    check_robot_args(args)
    robot = load_robot_from_args(args, cfg.physics)
    res = run_tg_alone(cfg, args.amplitude, args.period, seconds=args.seconds, robot=robot)
    out = {k: v[0].item() for k, v in res.items()}
    out = {"amplitude": args.amplitude, "period": args.period, "beta": cfg.tg.beta, "gait": cfg.tg.gait,
           **{k: out[k] for k in ("v_ref", "v_measured", "v_displacement", "fell", "fall_time",
                                  "yaw_drift", "mean_abs_roll", "mean_abs_pitch")}}
    out["fell"] = bool(out["fell"])
    out["fall_time"] = None if out["fall_time"] != out["fall_time"] else out["fall_time"]
    out["ratio"] = out["v_measured"] / out["v_ref"]
    if args.json:
        print(json.dumps(out))
    else:
        print(f"TG alone: gait {cfg.tg.gait}, A_h' {args.amplitude:.3f} rad, T' {args.period:.3f} s, "
              f"beta {cfg.tg.beta:.2f}, {args.seconds:g} s (scored from 2 s)")
        print(f"  v_ref       {out['v_ref']:.3f} m/s")
        print(f"  v_measured  {out['v_measured']:.3f} m/s  ({100 * out['ratio']:.0f} % of v_ref)")
        print(f"  fell        {'yes at %.2f s' % out['fall_time'] if out['fell'] else 'no'}")
        print(f"  yaw drift   {out['yaw_drift']:.3f} rad")
        print(f"  mean |roll| {out['mean_abs_roll']:.3f} rad, mean |pitch| {out['mean_abs_pitch']:.3f} rad")
    return 0


# ------------------------------------------------------------------------------------ train
def train_config(args):
    """(TrainConfig, changes) of ``train``: a new run's from the defaults, ``--config`` and the
    flags; a resumed run's from its checkpoint, changed only where a flag says so (the changes)."""
    from hopftrack.config import deep_merge, load_config_text
    from hopftrack.env.rewards import PAPER_REWARD
    from hopftrack.learn.checkpoint import load_run_checkpoint
    from hopftrack.learn.config import TrainConfig, changed_fields, from_saved
    from hopftrack.learn.trainer import CHECKPOINT

    extra = load_config_text(args.config)
    if args.paper_reward:
        extra = deep_merge(extra, {"env": {"reward": dict(PAPER_REWARD)}})
    flags = config_overrides(args)
    if args.resume:
        ckpt, _ = load_run_checkpoint(os.path.join(args.out, CHECKPOINT))
        saved = from_saved(ckpt["config"], f"checkpoint in {args.out!r}")
        cfg = TrainConfig.build(deep_merge(saved.to_dict(), extra), flags)
        return cfg, changed_fields(saved, cfg)
    return TrainConfig.build(extra, flags), []


def cmd_train(args) -> int:
    from hopftrack.evaluate.protocol import evaluate
    from hopftrack.files import check_out_dir
    from hopftrack.learn.trainer import Trainer
    from hopftrack.learn.writers import check_logger

    check_logger(args.logger)  # wandb not installed: one line, before any work
    if args.out is None:
        from hopftrack.learn.config import TrainConfig

        given = {k: v for k, v in config_overrides(args).items() if k in ("method", "seed")}
        probe = TrainConfig.build({}, given)
        args.out = f"runs/{probe.method}-{probe.seed}"
    check_out_dir(args.out)
    cfg, changes = train_config(args)
    trainer = Trainer(cfg, args.out, resume=args.resume, evaluate=evaluate, force=args.force, logger=args.logger)
    if changes:
        print("resume: changed " + ", ".join(f"{p} {a!r} -> {b!r}" for p, a, b in changes), file=sys.stderr)
    for note in trainer.notes:
        print(note, file=sys.stderr)
    try:
        last = trainer.train()
    finally:
        trainer.close()
    print(f"trained {cfg.method} seed {cfg.seed}: {last.get('env_steps', 0)} env steps, "
          f"last iteration reward {last.get('reward', float('nan')):.3f}, "
          f"tracking error {last.get('tracking_error', float('nan')):.3f} m/s; policy in {args.out}/policy")
    return 0


# ------------------------------------------------------------------------------------ eval
def cmd_eval(args) -> int:
    from hopftrack.evaluate.protocol import check_seconds, evaluate, markdown_table, parse_speeds
    from hopftrack.files import atomic_write_text, writable_file
    from hopftrack.learn.policy import load_policy

    speeds = parse_speeds(args.speeds)
    seconds = check_seconds(args.seconds if args.seconds is not None
                            else (20.0 if args.suite in ("robust", "steer", "terrain") else 50.0))
    for flag, suffix in (("json", None), ("markdown", None), ("plot", ".png")):
        if getattr(args, flag) is not None:  # --json '' is refused, not ignored
            writable_file(getattr(args, flag), f"--{flag}", suffix)
    if args.plot and not args.suite:
        raise UsageError("--plot belongs to a suite: add --suite robust, range, steer or terrain")
    check_robot_args(args)
    policy = load_policy(args.policy)
    from hopftrack.runinfo import mujoco_mismatch

    note = mujoco_mismatch(policy.source) if os.path.isdir(policy.source) else None
    if note:
        print(note, file=sys.stderr)
    robot = None
    if args.robot:
        grid = None
        if args.suite == "terrain":
            from hopftrack.evaluate.terrain import suite_terrain

            grid = suite_terrain().grid()
        robot = load_robot_from_args(args, policy.config.env.physics, terrain=grid,
                                     robot_sensors=policy.config.env.sensors.estimator)
        for change in robot.changes:
            print(f"--robot: {change}", file=sys.stderr)
    if args.suite == "terrain":
        from hopftrack.evaluate.terrain import plot_terrain, terrain_suite, terrain_table

        print(f"policy {policy.source} ({policy.config.method}): terrain suite, {seconds:g} s per run",
              file=sys.stderr)
        result = terrain_suite(policy, seconds, robot=robot,
                               progress=lambda part, text: print(f"  {part:<6} {text}", file=sys.stderr, flush=True))
        table = terrain_table(result)
        if args.plot:
            plot_terrain(result, args.plot)
    elif args.suite == "steer":
        from hopftrack.evaluate.steer import check_steering, plot_tracks, steer_suite, steer_table

        check_steering(policy)
        print(f"policy {policy.source} ({policy.config.method}): steer suite, {seconds:g} s per command",
              file=sys.stderr)

        def progress(part, rows):
            worst = max((r.get("cross_track_max", r.get("yaw_rate_error", 0.0)) for r in rows), default=0.0)
            print(f"  {part:<10} {len(rows)} runs, falls {sum(r['fell'] for r in rows)}, worst "
                  f"{'cross-track' if 'cross_track_max' in rows[0] else 'yaw-rate error'} {worst:.3f}"
                  + (f" ({rows[0]['condition']})" if "condition" in rows[0] else ""), file=sys.stderr, flush=True)

        result = steer_suite(policy, seconds, robot=robot, progress=progress)
        table = steer_table(result)
        if args.plot:
            plot_tracks(result["tracks"], args.plot, policy.source)
        result["tracks"] = {k: {"path": v["path"].tolist(), "speeds": v["speeds"].tolist(),
                                "xy": v["xy"][::10].tolist()} for k, v in result["tracks"].items()}
    elif args.suite == "range":
        from hopftrack.evaluate.speed_range import plot_range, range_suite, range_table

        result = range_suite(policy, seconds, robot=robot)
        table = range_table(result)
        if args.plot:
            plot_range(result, args.plot)
    elif args.suite:
        from hopftrack.evaluate.robustness import plot_suite, robustness_suite, suite_table

        def progress(c):
            print(f"  {c['condition']:<24} tracking error {c['tracking_error']:.3f} m/s, falls {c['falls']}"
                  + (f", recovery max {c['recovery_max_s']:.2f} s" if c.get("recovery_max_s") is not None else ""),
                  file=sys.stderr, flush=True)

        print(f"policy {policy.source} ({policy.config.method}): robustness suite, {seconds:g} s per target",
              file=sys.stderr)
        result = robustness_suite(policy, speeds, seconds, robot=robot, progress=progress)
        table = suite_table(result)
        if args.plot:
            plot_suite({policy.source: result}, args.plot)
    else:
        result = evaluate(policy, speeds, seconds, robot=robot)
        table = markdown_table(result)
        print(f"policy {policy.source} ({policy.config.method}), {seconds:g} s per target")
    print(table, end="")
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=1))
    if args.markdown:
        atomic_write_text(args.markdown, table)
    return 0


# ------------------------------------------------------------------------------------ ablate
def cmd_ablate(args) -> int:
    from hopftrack.config import load_config_text
    from hopftrack.evaluate.protocol import check_seconds
    from hopftrack.experiments.ablation import collect, parse_methods, plan, run_ablation
    from hopftrack.experiments.raycluster import check_address
    from hopftrack.experiments.report import write_report
    from hopftrack.files import check_out_dir, writable_file
    from hopftrack.learn.config import TrainConfig
    from hopftrack.outdir import check_owned, take

    require("sweep", "hopftrack ablate", ("ray",))
    methods = parse_methods(args.methods)
    trials = plan(methods, args.seeds, args.first_seed)
    check_seconds(args.eval_seconds, "--eval-seconds")
    if not 1 <= args.cpus_per_trial <= 1024:
        raise UsageError(f"--cpus-per-trial {args.cpus_per_trial}: must be in 1..1024")
    check_out_dir(args.out)
    check_owned(args.out, "ablation", args.force)
    report_dir = args.report_dir
    if report_dir and os.path.abspath(report_dir) == os.path.abspath(args.out):
        report_dir = None
    if report_dir:
        check_out_dir(report_dir, "--report-dir")
        check_owned(report_dir, "report", args.force, "--report-dir")
    if args.results is not None:
        writable_file(args.results, "--results", ".md")
    extra = load_config_text(args.config)
    for key, flag in (("method", "--methods"), ("seed", "--seeds")):
        if key in extra:
            raise UsageError(f"--config: {key} is set by {flag} for each trial; drop it from --config "
                             f"(e.g. {flag} {extra[key]!r})")
    base = TrainConfig.build(extra, config_overrides(args) | {"method": "full"})
    check_address(args.address)
    lock = take(args.out, "ablation", base.to_dict())
    try:
        status = run_ablation(args.out, trials, base, eval_seconds=args.eval_seconds, address=args.address,
                              cpus_per_trial=args.cpus_per_trial, rerun_changed=args.rerun_changed)
        if status["skipped"]:
            print(f"skipped finished trials: {', '.join(status['skipped'])}")
        agg = collect(args.out, methods, args.seeds, args.first_seed)
        command = " ".join(["hopftrack", *sys.argv[1:]]) if sys.argv[1:2] == ["ablate"] else "hopftrack ablate"
        report_lock = take(report_dir, "report", what="--report-dir") if report_dir else None
        try:
            table = write_report(agg, report_dir or args.out, args.seeds, base.steps, command, args.results)
        finally:
            if report_lock is not None:
                report_lock.release()
    finally:
        lock.release()
    print(table, end="")
    print(f"wrote {args.report_dir or args.out}/summary.json, per_speed.png, learning_curves.png"
          + (f" and {args.results}" if args.results else ""))
    return 0


# ------------------------------------------------------------------------------------ sweep
def cmd_sweep(args) -> int:
    from hopftrack.experiments.sweep import run_from_args

    require("sweep", "hopftrack sweep")
    return run_from_args(args, config_overrides(args))


# ------------------------------------------------------------------------------------ demo, play, export
def cmd_demo(args) -> int:
    from hopftrack.evaluate.video import check_video_path, select_gl_backend

    from hopftrack.evaluate import demo as _demo  # imports no mujoco yet: the GL backend comes first

    from hopftrack.evaluate.protocol import MAX_SECONDS

    _demo.check_seconds(args.seconds_per_step, args.eval_seconds)
    _demo.check_path(args.path)
    terrain = None if args.terrain is None else _terrain_arg(args.terrain)
    profile = None if args.profile is None else _demo.parse_profile(args.profile)
    n = len(_demo.DEFAULT_PROFILE) if profile is None else len(profile)
    if args.seconds_per_step * n > MAX_SECONDS:
        raise UsageError(f"--profile of {n} speeds x --seconds-per-step {args.seconds_per_step:g} s "
                         f"is longer than {MAX_SECONDS:g} s")
    _demo.check_out(args.out, args.force)
    if args.video is not None:
        check_video_path(args.video)
        select_gl_backend()  # before anything imports mujoco
    _demo.run_demo(args.policy, args.out, profile, args.seconds_per_step, args.eval_seconds, args.video,
                   force=args.force, path=args.path, terrain=terrain)
    return 0


def _terrain_arg(text):
    from hopftrack.env.terrain import TerrainConfig, parse_terrain  # no MuJoCo yet (the GL backend comes first)

    return parse_terrain(text, "--terrain", TerrainConfig().levels)  # the terrain suite's levels


def cmd_play(args) -> int:
    from hopftrack.evaluate.play import play

    _finite(args.speed, "--speed", -1e9, 1e9)
    terrain = None if args.terrain is None else _terrain_arg(args.terrain)
    return play(args.policy, speed=args.speed, terrain=terrain)


def cmd_export(args) -> int:
    from hopftrack.evaluate.onnx_export import TOLERANCE, check_onnx_path, export_onnx, verify
    from hopftrack.learn.policy import load_policy

    if args.out is not None:
        return _export_folder(args)
    check_onnx_path(args.onnx)
    policy = load_policy(args.policy)
    export_onnx(policy, args.onnx)
    diff = verify(policy, args.onnx)
    if not diff <= TOLERANCE:
        raise UsageError(f"ONNX Runtime's actions differ from PyTorch's by {diff:.3g} (> {TOLERANCE:g}) "
                         f"on recorded observations; {args.onnx} is not trustworthy")
    print(f"exported {policy.source} to {args.onnx}; ONNX Runtime vs PyTorch on 200 recorded "
          f"observations: max abs difference {diff:.3g} (tolerance {TOLERANCE:g})")
    return 0


def _export_folder(args) -> int:
    from hopftrack.deploy.export import check_export_dir, export_controller
    from hopftrack.learn.policy import load_policy

    check_export_dir(args.out, args.force)
    policy = load_policy(args.policy)
    v = export_controller(policy, args.out, force=args.force)["verification"]
    print(f"exported {policy.source} to {args.out}/ (actor.onnx, controller.json, hopftrack_runtime/); "
          f"ONNX Runtime vs PyTorch: max abs action difference {v['onnx_vs_pytorch_max_abs_action']:.3g}; "
          f"runtime vs env on a {v['replay_seconds']:g} s run: max joint-target difference "
          f"{v['replay_max_abs_joint_target_rad']:.3g} rad")
    return 0


def cmd_configure(args) -> int:
    from hopftrack.learn.policy import configure_policy

    diff = configure_policy(args.policy, args.out, config_overrides(args))
    print(f"wrote {args.out}/ (the same weights): " + ", ".join(f"{p} {a!r} -> {b!r}" for p, (a, b) in diff.items()))
    return 0


# ------------------------------------------------------------------------------------ recipe
def cmd_recipe(args) -> int:
    from hopftrack.files import check_out_dir
    from hopftrack.recipes import dry_run, get_recipe, list_recipes, load_recipes, markdown_table, run_recipe

    recipes = load_recipes()
    if args.list:
        if args.name is not None:
            raise UsageError("--list takes no recipe name")
    elif args.markdown:
        raise UsageError("--markdown belongs to --list")
    if args.list:
        print(markdown_table(recipes) if args.markdown else list_recipes(recipes), end="")
        return 0
    if args.name is None:
        raise UsageError(f"give a recipe name ({', '.join(recipes)}) or --list")
    get_recipe(recipes, args.name)
    if args.threads is not None and not 1 <= args.threads <= 256:
        raise UsageError(f"--threads {args.threads}: must be in 1..256")
    if args.out is not None:
        check_out_dir(args.out)
    if args.dry_run:
        print(dry_run(recipes, args.name, args.out, args.threads), end="")
        return 0
    if args.out is None:
        raise UsageError("give --out DIR: the folder the recipe's steps run into (DIR/<step>, DIR/policy)")
    final = run_recipe(recipes, args.name, args.out, args.threads, force=args.force)
    print(f"recipe {args.name}: done; the policy is in {final} (each step's run in {args.out}/<step>)")
    return 0


# ------------------------------------------------------------------------------------ sim-robot, run, plot
def cmd_sim_robot(args) -> int:
    from hopftrack.files import writable_file
    from hopftrack.robot_io.sim_server import ServerOptions, check_options, parse_fault, parse_push, serve

    o = check_options(ServerOptions(port=args.port, seconds=args.seconds, start=args.start,
                                    start_noise=args.start_noise, seed=args.seed, payload=args.payload,
                                    pushes=[parse_push(p) for p in args.push], faults=[parse_fault(f) for f in args.fault],
                                    events=args.events, viewer=args.viewer))
    if o.events:
        writable_file(o.events, "--events")
    if o.viewer and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise UsageError("--viewer needs a display (DISPLAY is not set)")
    n = serve(o)
    print(f"sim-robot: {n['seconds']:.2f} s simulated, {n['cmds']} LowCmd received ({n['rejected']} rejected), "
          f"{n['states_sent']} LowState sent ({n['dropped']} dropped on purpose), {n['slips']} schedule slips"
          + (", the robot fell" if n["fell"] else ""))
    return 0


def cmd_run(args) -> int:
    from hopftrack.robot_io.loop import RunOptions, prepare, run

    o = RunOptions(controller=args.controller, robot=args.robot, profile=args.profile, log=args.log,
                   transport=args.transport, sim_truth=args.sim_truth, stand_seconds=args.stand_seconds,
                   lie_seconds=args.lie_seconds, damping_kd=args.damping_kd, connect_timeout=args.connect_timeout,
                   rt_priority=args.rt_priority)
    prepared = prepare(o)
    code, s = run(o, prepared)
    timing = (f"period median {s['period_ms_median']:.2f} ms, p99 {s['period_ms_p99']:.2f} ms"
              if "period_ms_median" in s else "no command sent")
    line = (f"run: {s['reason']}; {s['steps']} periods, {timing}, {s['misses']} deadline misses, {s['late']} late "
            f"wake-ups, {s['stale_periods']} periods without a new LowState; log {o.log}")
    print(line, file=sys.stderr if code else sys.stdout)
    return code


def cmd_plot(args) -> int:
    from hopftrack.files import writable_file
    from hopftrack.robot_io.steplog import plot_log, read_log

    out = args.out or os.path.splitext(args.log)[0] + ".png"
    writable_file(out, "--out", ".png")
    read_log(args.log)
    print(f"wrote {plot_log(args.log, out)}")
    return 0


# ------------------------------------------------------------------------------------ parser
def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("hopftrack")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "unknown"


FORCE_HELP = ("write into --out even if it is not empty and was not written by hopftrack (no .hopftrack marker); "
              "nothing is deleted")
POLICY_HELP = ("policy folder, run folder, checkpoint.pt, export folder (export --out) or the name of a "
               "shipped policy (go1_steer, go1_sense, go1_range, go1_track, go1_level, go1_robust_fp, go1_robust, "
               "go1_full); default: go1_steer")


def _tg_parser(sub) -> None:
    """``hopftrack tg``."""
    from hopftrack.env.config import EnvConfig

    tg = sub.add_parser("tg", help="run the Hopf TG alone (no policy) on the robot and measure its speed")
    tg.add_argument("--amplitude", type=float, required=True, metavar="RAD", help="A_h' (rad), physical thigh amplitude")
    tg.add_argument("--period", type=float, required=True, metavar="S", help="T' (s), gait period")
    tg.add_argument("--seconds", type=float, default=10.0, metavar="S", help="run length (s), > 2 (scored from 2 s)")
    tg.add_argument("--json", action="store_true", help="print one JSON object")
    _robot_args(tg)
    add_config_flags(tg, EnvConfig, "env.", skip=("env.num_envs",),
                     aliases={"env.tg.beta": ["--beta"], "env.tg.gait": ["--gait"],
                              "env.tg.knee_amplitude": ["--knee-amplitude"]})
    tg.set_defaults(func=cmd_tg)


def _train_parser(sub) -> None:
    """``hopftrack train``."""
    from hopftrack.learn.config import TrainConfig

    tr = sub.add_parser("train", help="train a PMTG policy with PPO")
    tr.add_argument("--out", default=None, metavar="DIR", help="run folder (default runs/METHOD-SEED)")
    tr.add_argument("--force", action="store_true", help=FORCE_HELP)
    tr.add_argument("--resume", action="store_true",
                    help="continue the run in --out from its checkpoint, with its own settings "
                         "(a flag given changes that field, and is reported)")
    tr.add_argument("--config", default=None, metavar="NAME|FILE|JSON", help="JSON object (inline or a file) of config fields, nested "
                                                    'like config.json: \'{"env": {"reward": {"c_gain": 1}}}\'')
    tr.add_argument("--paper-reward", action="store_true",
                    help="the paper's literal velocity kernel C = 1/(2|v_R|) and yaw-rate command 0")
    tr.add_argument("--logger", choices=LOGGERS, default="tensorboard",
                    help="tensorboard (OUT/tb), or wandb: Weights & Biases beside it through rsl_rl's writer (the "
                         "wandb extra; WANDB_MODE=offline keeps the run on disk) (default: tensorboard)")
    add_config_flags(tr, TrainConfig, aliases={"env.num_envs": ["--num-envs"]})
    tr.set_defaults(func=cmd_train)


def _eval_parser(sub) -> None:
    """``hopftrack eval``."""
    ev = sub.add_parser("eval", help="evaluate a policy with the paper's protocol")
    ev.add_argument("--policy", default=None, help=POLICY_HELP)
    ev.add_argument("--speeds", metavar="V,V,...", default="0.2,0.4,0.6,0.8,1.0,1.2", help="comma-separated target speeds (m/s)")
    ev.add_argument("--seconds", type=float, default=None, metavar="S", help="seconds per target (default: 50, the paper's; "
                                                                 "20 with --suite)")
    ev.add_argument("--suite", choices=["robust", "range", "steer", "terrain"], default=None,
                    help="robust: the protocol under friction, payload, servo gains, latency, noise and pushes; "
                         "range: every target 0-1.5 m/s (the policy's range) and step responses; "
                         "steer: yaw rates and lateral speeds, step changes, turning on the spot, and following "
                         "two paths (also under the robust conditions; a steering policy); "
                         "terrain: slopes, rough ground, steps and stairs at five levels x the speeds, step crossings "
                         "and stair climbs (docs/terrain.md)")
    ev.add_argument("--json", default=None, metavar="FILE", help="write the results as JSON here")
    ev.add_argument("--markdown", default=None, metavar="FILE", help="write the table as Markdown here")
    ev.add_argument("--plot", default=None, metavar="PNG", help="with --suite: write the suite's plot (PNG) here")
    _robot_args(ev)
    ev.set_defaults(func=cmd_eval)


def _ablate_parser(sub) -> None:
    """``hopftrack ablate``."""
    from hopftrack.learn.config import TrainConfig

    ab = sub.add_parser("ablate", help="train and evaluate the four methods x seeds on Ray")
    ab.add_argument("--seeds", type=int, default=3, metavar="N",
                    help="seeds per method (--first-seed .. --first-seed + N - 1) (default: 3)")
    ab.add_argument("--first-seed", type=int, default=0, metavar="K",
                    help="the first seed (default: 0); report on seeds that chose nothing, e.g. 2000 "
                         "(docs/training.md: which seeds chose what)")
    ab.add_argument("--methods", default="original,shaping,symmetry,full", metavar="M,M,...",
                    help="the methods to train (default: original,shaping,symmetry,full)")
    ab.add_argument("--out", default="runs/ablation", metavar="DIR", help="the trials' runs and the report (default: runs/ablation)")
    ab.add_argument("--force", action="store_true", help=FORCE_HELP)
    ab.add_argument("--eval-seconds", type=float, default=50.0, metavar="S",
                    help="seconds per target of the protocol (default: 50, the paper's)")
    ab.add_argument("--address", default=None, metavar="ADDR", help="join an existing Ray cluster (e.g. auto)")
    ab.add_argument("--cpus-per-trial", type=int, default=2, metavar="N", help="CPUs of one trial (default: 2)")
    ab.add_argument("--config", default=None, metavar="NAME|FILE|JSON", help="JSON object (inline or a file) of config fields for every trial")
    ab.add_argument("--rerun-changed", action="store_true",
                    help="retrain trials whose stored config differs from the one asked for (default: refuse)")
    ab.add_argument("--results", default=None, metavar="MD", help="also write the report into this Markdown file")
    ab.add_argument("--report-dir", default=None, metavar="DIR",
                    help="folder for summary.json and the plots (default: --out); e.g. a folder you commit")
    add_config_flags(ab, TrainConfig, skip=("method", "seed"))
    ab.set_defaults(func=cmd_ablate)


def _sweep_parser(sub) -> None:
    """``hopftrack sweep``."""
    from hopftrack.experiments.sweep_args import add_arguments as sweep_arguments
    from hopftrack.learn.config import TrainConfig

    sw = sub.add_parser("sweep", help="hyperparameter search on Ray Tune + Optuna, objective = tracking error "
                                      "over seeds at --steps (docs/sweep.md)")
    sweep_arguments(sw)
    add_config_flags(sw, TrainConfig, skip=("seed",))
    sw.set_defaults(func=cmd_sweep)


TERRAIN_HELP = ("TYPE[:LEVEL]: walk on the terrain suite's ground of that type (slope, rough, steps, stairs, flat) "
                "at that level (0-9, default 9: 15-degree slopes, 4 cm roughness, 8 cm steps, 10 cm stair risers)")


def _demo_parser(sub) -> None:
    """``hopftrack demo``."""
    de = sub.add_parser("demo", help="a policy following a speed profile, the evaluation protocol, plots (and a video)")
    de.add_argument("--policy", default=None, help=POLICY_HELP)
    de.add_argument("--out", default="out/demo", metavar="DIR", help="folder for the plots, eval.json and eval.md")
    de.add_argument("--force", action="store_true", help=FORCE_HELP)
    de.add_argument("--profile", default=None, metavar="V,V,...", help="comma-separated target speeds (m/s), in turn (default: "
                                                    "0,0.6,1.5,0,0.3,1.0 within the policy's range: a start and a stop)")
    de.add_argument("--seconds-per-step", type=float, default=5.0, help="seconds each profile speed is held")
    de.add_argument("--eval-seconds", type=float, default=50.0, help="seconds per target in the evaluation (paper: 50)")
    de.add_argument("--video", default=None, metavar="MP4", help="also render the profile run to this MP4 (offscreen, 640x360, 30 fps)")
    de.add_argument("--path", default=None, metavar="COURSE", help="also follow a path (a steering policy): course (20 m, two 90-degree turns and a U-turn) or circle (r 2 m); writes path.png "
                    "and path.json")
    de.add_argument("--terrain", default=None, metavar="TYPE[:LEVEL]", help=TERRAIN_HELP + "; the speed profile runs "
                    "there (the protocol stays on flat ground) and terrain.png shows the ground and the track")
    de.set_defaults(func=cmd_demo)


def _play_parser(sub) -> None:
    """``hopftrack play``."""
    pl = sub.add_parser("play", help="the policy in MuJoCo's interactive viewer; arrow keys set the speed")
    pl.add_argument("--policy", default=None, help=POLICY_HELP)
    pl.add_argument("--speed", type=float, default=0.6, help="initial target speed (m/s)")
    pl.add_argument("--terrain", default=None, metavar="TYPE[:LEVEL]", help=TERRAIN_HELP)
    pl.set_defaults(func=cmd_play)


def _export_parser(sub) -> None:
    """``hopftrack export``."""
    ex = sub.add_parser("export", help="export a deployable controller folder (--out) or the actor alone (--onnx)")
    ex.add_argument("--policy", default=None, help=POLICY_HELP)
    exo = ex.add_mutually_exclusive_group(required=True)
    exo.add_argument("--out", default=None, metavar="DIR", help="controller folder: actor.onnx, controller.json and the "
                                                 "NumPy + ONNX Runtime runtime (docs/deploy.md)")
    exo.add_argument("--onnx", default=None, metavar="FILE", help="output file (.onnx): the actor alone")
    ex.add_argument("--force", action="store_true", help="with --out: write into a folder that is not empty and "
                    "was not written by hopftrack (files of the export's names replaced, nothing deleted)")
    ex.set_defaults(func=cmd_export)


def _configure_parser(sub) -> None:
    """``hopftrack configure``."""
    from hopftrack.env.config import EnvConfig

    co = sub.add_parser("configure", help="a copy of a policy (same weights) with changed env settings that keep "
                                          "its observation layout, e.g. the outer loops around it")
    co.add_argument("--policy", default=None, help=POLICY_HELP)
    co.add_argument("--out", required=True, metavar="DIR", help="the new policy folder (new or empty)")
    add_config_flags(co, EnvConfig, "env.")
    co.set_defaults(func=cmd_configure)


def _recipe_parser(sub) -> None:
    """``hopftrack recipe``."""
    re_ = sub.add_parser("recipe", help="rebuild a shipped policy: run its recipe's train and configure steps "
                                        "(src/hopftrack/recipes.json) in order, resumable")
    re_.add_argument("name", nargs="?", default=None, help="the recipe (the shipped policy's name; --list lists them)")
    re_.add_argument("--out", default=None, help="folder of the steps' runs (DIR/<step>) and the final policy (DIR/policy)")
    re_.add_argument("--force", action="store_true", help=FORCE_HELP)
    re_.add_argument("--list", action="store_true", help="list the recipes and their steps")
    re_.add_argument("--markdown", action="store_true", help="with --list: as the Markdown table of docs/training.md")
    re_.add_argument("--dry-run", action="store_true",
                     help="print the steps as the equivalent hopftrack commands (and, with --out, each step's state)")
    re_.add_argument("--threads", type=int, default=None,
                     help="runner.torch_threads and env.physics.nthread of every train step (speed only; "
                          "default: the recipe's)")
    re_.set_defaults(func=cmd_recipe)


def _robot_io_parsers(sub) -> None:
    """``hopftrack sim-robot``, ``run`` and ``plot`` (docs/deploy.md, Running on a robot-style interface)."""
    from hopftrack.robot_io.sim_server import FAULTS

    sr = sub.add_parser("sim-robot", help="our MuJoCo Go1 in real time behind the Go1 low-level UDP interface "
                                          "(LowCmd in, LowState out) on 127.0.0.1")
    sr.add_argument("--port", type=int, default=8007, help="UDP port on 127.0.0.1 (the Go1's: 8007)")
    sr.add_argument("--seconds", type=float, default=None, help="stop after this many seconds (wall clock; default: run until Ctrl-C)")
    sr.add_argument("--start", choices=["lying", "standing"], default="lying", help="the start pose")
    sr.add_argument("--start-noise", type=float, default=0.0, help="uniform noise on each start joint angle (rad, <= 0.3)")
    sr.add_argument("--seed", type=int, default=0, help="seed of the start noise")
    sr.add_argument("--payload", type=float, default=0.0, help="mass added to the trunk (kg, -3..10)")
    sr.add_argument("--push", action="append", default=[], metavar="VX,VY@T",
                    help="add (VX, VY) m/s to the trunk's velocity at simulated time T s (repeatable)")
    sr.add_argument("--fault", action="append", default=[], metavar="KIND@T",
                    help=f"inject a fault at simulated time T s (repeatable): {', '.join(FAULTS)}")
    sr.add_argument("--events", default=None, help="write the events (first command, faults, pushes, damping, fall) "
                                                   "here as JSON lines")
    sr.add_argument("--viewer", action="store_true", help="show MuJoCo's passive viewer (needs a display)")
    sr.set_defaults(func=cmd_sim_robot)

    ru = sub.add_parser("run", help="the exported controller in real time against a Go1-style UDP interface, "
                                    "with the safety supervisor (stand up, walk, lie down, damping stop)")
    ru.add_argument("--controller", required=True, help="an export folder (hopftrack export --out DIR)")
    ru.add_argument("--robot", default="udp://127.0.0.1:8007", help="udp://HOST:PORT of the robot's low-level interface")
    ru.add_argument("--profile", default="0.6:10,0:2",
                    help="walking speeds: V:S pairs (m/s : seconds) inline or in a file, or - for one speed per line on stdin")
    ru.add_argument("--log", default="steps.jsonl", help="the step log (JSON lines; hopftrack plot LOG)")
    ru.add_argument("--transport", choices=["auto", "sdk", "wire"], default="auto",
                    help="sdk: the Go1 SDK's robot_interface; wire: hopftrack's own encoder; auto: the SDK if installed")
    ru.add_argument("--sim-truth", action="store_true",
                    help="TEMPORARY: feed a true-state export from the sim-robot's true state (never on a robot)")
    ru.add_argument("--stand-seconds", type=float, default=2.0, help="stand-up ramp (s)")
    ru.add_argument("--lie-seconds", type=float, default=2.0, help="lie-down ramp (s)")
    ru.add_argument("--damping-kd", type=float, default=3.0, help="Kd of the damping stop (N m s/rad)")
    ru.add_argument("--connect-timeout", type=float, default=2.0, help="seconds to wait for the first LowState")
    ru.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the loop (1-99; 0: normal)")
    ru.set_defaults(func=cmd_run)

    pl = sub.add_parser("plot", help="plot a step log of `hopftrack run`")
    pl.add_argument("log", help="the step log")
    pl.add_argument("--out", default=None, help="the PNG (default: LOG with .png)")
    pl.set_defaults(func=cmd_plot)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hopftrack", description=DESCRIPTION, epilog=EPILOG)
    p.add_argument("--version", action="version", version=f"hopftrack {_version()}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser, title="commands", metavar="COMMAND")
    _tg_parser(sub)
    _train_parser(sub)
    _eval_parser(sub)
    _ablate_parser(sub)
    _sweep_parser(sub)
    _demo_parser(sub)
    _play_parser(sub)
    _export_parser(sub)
    _configure_parser(sub)
    _recipe_parser(sub)
    _robot_io_parsers(sub)
    _docs_parser(sub)
    return p


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(normalise_flags(argv))
    except SystemExit as exc:  # --help, --version (0) or a parse error (2, one line already)
        return exc.code if isinstance(exc.code, int) else 2
    from pydantic import ValidationError

    from hopftrack import outdir
    from hopftrack.config import format_error
    from hopftrack.errors import EnvironmentFailure
    from hopftrack.evaluate.video import check_gl_variable

    outdir.COMMAND = shlex.join(["hopftrack", *argv])
    try:
        check_stdout()
        check_gl_variable()
        code = args.func(args)
        sys.stdout.flush()  # a closed pipe or a full disk behind stdout: exit 1, not a lost table
        return code
    except UsageError as exc:
        sys.stderr.write(f"hopftrack {args.command}: error: {exc}\n")
        return 2
    except EnvironmentFailure as exc:
        sys.stderr.write(f"hopftrack {args.command}: error: {exc}\n")
        return 1
    except ValidationError as exc:  # a config built in code from a bad value
        sys.stderr.write(f"hopftrack {args.command}: error: {format_error(exc)}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("hopftrack: interrupted\n")
        return 130
    except (OSError, MemoryError) as exc:  # the machine, not the input: exit 1, one line
        _stderr_line(f"hopftrack {args.command}: error: {type(exc).__name__}: {exc}")
        return 1
    except RuntimeError as exc:
        if not out_of_memory(exc):
            raise
        _stderr_line(f"hopftrack {args.command}: error: out of memory ({str(exc).splitlines()[0][:160]}); "
                     "use fewer envs or a smaller network, or raise the memory limit")
        return 1


def out_of_memory(exc: BaseException) -> bool:
    """torch's allocator failing (``DefaultCPUAllocator: can't allocate memory``) is a RuntimeError."""
    return "can't allocate" in str(exc) or "out of memory" in str(exc).lower()


def check_stdout() -> None:
    """Results go to stdout: a closed stdout (``>&-``: Python's sys.stdout is None) is exit 1
    before any work, not a table silently lost."""
    from hopftrack.errors import EnvironmentFailure

    if sys.stdout is None or getattr(sys.stdout, "closed", False):
        raise EnvironmentFailure("stdout is closed; the results would be lost (redirect it to a file instead)")


def _stderr_line(text: str) -> None:
    if sys.stderr is not None:
        sys.stderr.write(text + "\n")


if __name__ == "__main__":
    sys.exit(main())
