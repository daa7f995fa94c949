"""The ``hopftrack`` command line. Every subcommand answers bad input with one line, exit 2."""

from __future__ import annotations

import argparse
import json
import sys

from hopftrack.errors import UsageError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        sys.stderr.write(f"hopftrack: error: {message} (see `{self.prog} --help`)\n")
        sys.exit(2)


def _robot_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default=None, help="path of a 12-joint quadruped MJCF (default: our Go1)")
    p.add_argument("--joint-map", default=None,
                   help="JSON object (or file) mapping FR_hip..RL_calf to the file's joint names")


def load_robot_from_args(args):
    from hopftrack.robot import load_robot

    joint_map = None
    if args.joint_map:
        text = args.joint_map
        try:
            if not text.lstrip().startswith("{"):
                with open(text) as f:
                    text = f.read()
            joint_map = json.loads(text)
        except (OSError, json.JSONDecodeError) as exc:
            raise UsageError(f"--joint-map: cannot read a JSON object ({exc})") from None
        if not isinstance(joint_map, dict):
            raise UsageError("--joint-map must be a JSON object {canonical: file joint name}")
    return load_robot(args.robot, joint_map)


def cmd_tg(args) -> int:
    from hopftrack.env.openloop import run_open_loop
    from hopftrack.tg import TGConfig

    if args.seconds <= 2.0:
        raise UsageError(f"--seconds {args.seconds}: must be > 2 (speed is scored from 2 s on)")
    robot = load_robot_from_args(args)
    cfg = TGConfig(beta=args.beta, knee_amplitude=args.knee_amplitude, gait=args.gait).validate()
    res = run_open_loop(robot, args.amplitude, args.period, cfg, seconds=args.seconds)
    out = {k: (v[0].item() if hasattr(v[0], "item") else v[0]) for k, v in res.items()}
    out = {"amplitude": args.amplitude, "period": args.period, "beta": args.beta, "gait": args.gait,
           **{k: out[k] for k in ("v_ref", "v_measured", "v_displacement", "fell", "fall_time",
                                  "yaw_drift", "mean_abs_roll", "mean_abs_pitch")}}
    out["fell"] = bool(out["fell"])
    out["fall_time"] = None if out["fall_time"] != out["fall_time"] else out["fall_time"]
    out["ratio"] = out["v_measured"] / out["v_ref"]
    if args.json:
        print(json.dumps(out))
    else:
        print(f"TG alone: gait {args.gait}, A_h' {args.amplitude:.3f} rad, T' {args.period:.3f} s, "
              f"beta {args.beta:.2f}, {args.seconds:g} s (scored from 2 s)")
        print(f"  v_ref       {out['v_ref']:.3f} m/s")
        print(f"  v_measured  {out['v_measured']:.3f} m/s  ({100 * out['ratio']:.0f} % of v_ref)")
        print(f"  fell        {'yes at %.2f s' % out['fall_time'] if out['fell'] else 'no'}")
        print(f"  yaw drift   {out['yaw_drift']:.3f} rad")
        print(f"  mean |roll| {out['mean_abs_roll']:.3f} rad, mean |pitch| {out['mean_abs_pitch']:.3f} rad")
    return 0


def _config_overrides(text: str | None) -> dict:
    if not text:
        return {}
    try:
        extra = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"--config: not a JSON object ({exc.msg})") from None
    if not isinstance(extra, dict):
        raise UsageError("--config must be a JSON object of TrainConfig fields")
    return extra


def cmd_train(args) -> int:
    from hopftrack.learn.config import PAPER_REWARD, TrainConfig
    from hopftrack.learn.trainer import Trainer

    extra = dict(PAPER_REWARD) if args.paper_reward else {}
    extra |= _config_overrides(args.config)
    fixed = {"method", "seed", "steps", "num_envs", "save_every", "snapshot_every"} & set(extra)
    if fixed:
        raise UsageError(f"--config: set {sorted(fixed)} with their own flags")
    try:
        cfg = TrainConfig.from_dict(dict(method=args.method, seed=args.seed, steps=args.steps,
                                         num_envs=args.num_envs, save_every=args.save_every,
                                         snapshot_every=args.snapshot_every) | extra).validate()
    except TypeError as exc:
        raise UsageError(f"--config: {exc}") from None
    out = args.out or f"runs/{args.method}-{args.seed}"
    trainer = Trainer(cfg, out, resume=args.resume)
    try:
        last = trainer.train()
    finally:
        trainer.close()
    print(f"trained {cfg.method} seed {cfg.seed}: {last.get('env_steps', 0)} env steps, "
          f"last iteration reward {last.get('reward', float('nan')):.3f}, "
          f"tracking error {last.get('tracking_error', float('nan')):.3f} m/s; policy in {out}/policy")
    return 0


def cmd_eval(args) -> int:
    from hopftrack.evaluate.protocol import evaluate, markdown_table, parse_speeds
    from hopftrack.files import atomic_write_text
    from hopftrack.learn.policy import load_policy

    speeds = parse_speeds(args.speeds)
    if not args.seconds > 0:
        raise UsageError(f"--seconds {args.seconds}: must be > 0")
    policy = load_policy(args.policy)
    result = evaluate(policy, speeds, args.seconds)
    table = markdown_table(result)
    print(f"policy {policy.source} ({policy.config.method}), {args.seconds:g} s per target")
    print(table, end="")
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=1))
    if args.markdown:
        atomic_write_text(args.markdown, table)
    return 0


def cmd_ablate(args) -> int:
    from hopftrack.experiments.ablation import collect, run_ablation
    from hopftrack.experiments.report import write_report
    from hopftrack.learn.config import TrainConfig

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    base = TrainConfig(steps=args.steps).validate().to_dict()
    for k in ("method", "seed"):
        base.pop(k)
    base |= _config_overrides(args.config)
    TrainConfig.from_dict(base).validate()
    status = run_ablation(args.out, methods, args.seeds, base, eval_seconds=args.eval_seconds,
                          address=args.address, cpus_per_trial=args.cpus_per_trial)
    if status["skipped"]:
        print(f"skipped finished trials: {', '.join(status['skipped'])}")
    agg = collect(args.out, methods, args.seeds)
    command = " ".join(["hopftrack", *sys.argv[1:]]) if sys.argv[1:2] == ["ablate"] else "hopftrack ablate"
    table = write_report(agg, args.report_dir or args.out, args.seeds, args.steps, command, args.results)
    print(table, end="")
    print(f"wrote {args.report_dir or args.out}/summary.json, per_speed.png, learning_curves.png"
          + (f" and {args.results}" if args.results else ""))
    return 0


def cmd_demo(args) -> int:
    from hopftrack.evaluate.video import check_video_path, select_gl_backend

    from hopftrack.evaluate import demo as _demo  # imports no mujoco yet: the GL backend comes first

    _demo.check_seconds(args.seconds_per_step, args.eval_seconds)
    _demo.check_out(args.out)
    if args.video:
        check_video_path(args.video)
        select_gl_backend()  # before anything imports mujoco
    profile = _demo.parse_profile(args.profile)
    _demo.run_demo(args.policy, args.out, profile, args.seconds_per_step, args.eval_seconds, args.video)
    return 0


def cmd_play(args) -> int:
    from hopftrack.evaluate.play import play

    return play(args.policy, speed=args.speed)


def cmd_export(args) -> int:
    from hopftrack.evaluate.onnx_export import TOLERANCE, check_onnx_path, export_onnx, verify
    from hopftrack.learn.policy import load_policy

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


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hopftrack", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    tg = sub.add_parser("tg", help="run the Hopf TG alone (no policy) on the robot and measure its speed")
    tg.add_argument("--amplitude", type=float, required=True, help="A_h' (rad), physical thigh amplitude")
    tg.add_argument("--period", type=float, required=True, help="T' (s), gait period")
    tg.add_argument("--beta", type=float, default=0.5, help="duty factor (stance fraction), in (0, 1)")
    tg.add_argument("--gait", default="trot", help="trot, pace, bound or walk")
    tg.add_argument("--knee-amplitude", type=float, default=0.4, help="A_k (rad): knee flexion in swing")
    tg.add_argument("--seconds", type=float, default=10.0)
    tg.add_argument("--json", action="store_true", help="print one JSON object")
    _robot_args(tg)
    tg.set_defaults(func=cmd_tg)

    tr = sub.add_parser("train", help="train a PMTG policy with PPO")
    tr.add_argument("--method", default="full", help="original, shaping, symmetry or full")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--steps", type=int, default=800_000, help="environment steps (paper: 800 x 1000)")
    tr.add_argument("--num-envs", type=int, default=64)
    tr.add_argument("--save-every", type=int, default=20, help="iterations between checkpoints")
    tr.add_argument("--snapshot-every", type=int, default=0,
                    help="also keep the policy every N iterations in OUT/snapshots (for bench/eval_curve.py)")
    tr.add_argument("--out", default=None, help="run folder (default runs/METHOD-SEED)")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    tr.add_argument("--config", default=None,
                    help='JSON object of other TrainConfig fields, e.g. \'{"c_gain": 1, "init_std": 0.2}\'')
    tr.add_argument("--paper-reward", action="store_true",
                    help="the paper's literal velocity kernel C = 1/(2|v_R|) and yaw-rate command 0")
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("eval", help="evaluate a policy with the paper's protocol")
    ev.add_argument("--policy", default=None, help="policy folder, run folder or checkpoint.pt (default: shipped)")
    ev.add_argument("--speeds", default="0.2,0.4,0.6,0.8,1.0,1.2", help="comma-separated target speeds (m/s)")
    ev.add_argument("--seconds", type=float, default=50.0, help="seconds per target (paper: 50)")
    ev.add_argument("--json", default=None, help="write the results as JSON here")
    ev.add_argument("--markdown", default=None, help="write the table as Markdown here")
    ev.set_defaults(func=cmd_eval)

    ab = sub.add_parser("ablate", help="train and evaluate the four methods x seeds on Ray")
    ab.add_argument("--seeds", type=int, default=3)
    ab.add_argument("--steps", type=int, default=800_000, help="environment steps per trial")
    ab.add_argument("--methods", default="original,shaping,symmetry,full")
    ab.add_argument("--out", default="runs/ablation")
    ab.add_argument("--eval-seconds", type=float, default=50.0)
    ab.add_argument("--address", default=None, help="join an existing Ray cluster (e.g. auto)")
    ab.add_argument("--cpus-per-trial", type=int, default=2)
    ab.add_argument("--config", default=None, help="JSON object of TrainConfig overrides for every trial")
    ab.add_argument("--results", default=None, help="also write the report into this Markdown file")
    ab.add_argument("--report-dir", default=None,
                    help="folder for summary.json and the plots (default: --out); e.g. a folder you commit")
    ab.set_defaults(func=cmd_ablate)
    de = sub.add_parser("demo", help="a policy following a speed profile, the evaluation protocol, plots (and a video)")
    de.add_argument("--policy", default=None, help="policy folder, run folder or checkpoint.pt (default: shipped)")
    de.add_argument("--out", default="out/demo", help="folder for the plots, eval.json and eval.md")
    de.add_argument("--profile", default="0.2,0.6,1.2,0.4", help="comma-separated target speeds (m/s), in turn")
    de.add_argument("--seconds-per-step", type=float, default=5.0, help="seconds each profile speed is held")
    de.add_argument("--eval-seconds", type=float, default=50.0, help="seconds per target in the evaluation (paper: 50)")
    de.add_argument("--video", default=None, help="also render the profile run to this MP4 (offscreen, 640x360, 30 fps)")
    de.set_defaults(func=cmd_demo)

    pl = sub.add_parser("play", help="the policy in MuJoCo's interactive viewer; arrow keys set the speed")
    pl.add_argument("--policy", default=None, help="policy folder, run folder or checkpoint.pt (default: shipped)")
    pl.add_argument("--speed", type=float, default=0.6, help="initial target speed (m/s)")
    pl.set_defaults(func=cmd_play)

    ex = sub.add_parser("export", help="export the actor to ONNX and check it against PyTorch")
    ex.add_argument("--policy", default=None, help="policy folder, run folder or checkpoint.pt (default: shipped)")
    ex.add_argument("--onnx", required=True, help="output file (.onnx)")
    ex.set_defaults(func=cmd_export)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except UsageError as exc:
        sys.stderr.write(f"hopftrack {args.command}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("hopftrack: interrupted\n")
        return 130


if __name__ == "__main__":
    sys.exit(main())
