"""PPO training of the PMTG policy: rsl_rl's PPO algorithm, our loop (read it top to bottom).

We drive ``rsl_rl.algorithms.PPO`` (act / process_env_step / compute_returns / update) from our
own loop instead of ``OnPolicyRunner.learn`` because we need what the runner does not do:
atomic, weights-only checkpoints that also hold the RNG and environment state (so that a resumed
run reproduces an uninterrupted one bit for bit), a progress bar with the tracking error, and
TensorBoard logs of every reward term and TG parameter (beside what rsl_rl's logger writes, under
its tag names, over iterations). ``run_info.json`` records each start (``hopftrack.runinfo``).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import threading
import time

import numpy as np
import torch

from hopftrack.config import get_path, leaf_fields
from hopftrack.control.layout import layout_slices
from hopftrack.env.locomotion import make_env
from hopftrack.env.observation import action_dim, obs_dim, obs_layout
from hopftrack.env.physics import default_threads
from hopftrack.errors import UsageError
from hopftrack.files import atomic_write_text
from hopftrack.learn.checkpoint import (
    load_run_checkpoint, policy_metadata, previous_generation, save_checkpoint, save_policy,
)
from hopftrack.learn.config import TrainConfig, changed_fields, from_saved
from hopftrack.learn.network import (OBS_GROUPS, actor_spec, build_actor, grow_inputs, grow_outputs, mlp_spec,
                                     rescale_residuals)
from hopftrack.learn.policy import Policy, load_policy
from hopftrack.learn.ppo import PMTGPPO
from hopftrack.outdir import abandon, check_owned, take
from hopftrack.runinfo import record_start
from hopftrack.learn.vecenv import RslRlVecEnv, mirror_augmentation
from hopftrack.learn.writers import check_logger, make_writer

CHECKPOINT = "checkpoint.pt"


def rsl_rl_config(cfg: TrainConfig) -> dict:
    """The train_cfg dict rsl_rl's PPO.construct_algorithm expects (classes passed as classes)."""
    p = cfg.ppo
    alg = {
        "class_name": PMTGPPO,
        "learning_rate": p.learning_rate, "schedule": p.schedule, "desired_kl": p.desired_kl,
        "learning_rate_min": p.learning_rate_min, "learning_rate_max": p.learning_rate_max,
        "gamma": p.gamma, "lam": p.lam, "clip_param": p.clip_param,
        "num_learning_epochs": p.num_learning_epochs, "num_mini_batches": p.num_mini_batches,
        "entropy_coef": p.entropy_coef, "value_loss_coef": p.value_loss_coef,
        "max_grad_norm": p.max_grad_norm, "use_clipped_value_loss": True,
        "symmetry_cfg": None,
    }
    if cfg.symmetry:
        alg["symmetry_cfg"] = {"use_data_augmentation": False, "use_mirror_loss": True,
                               "mirror_loss_coeff": p.symmetry_alpha,
                               "data_augmentation_func": mirror_augmentation}
    return {
        "num_steps_per_env": p.num_steps_per_env,
        "obs_groups": dict(OBS_GROUPS),
        "multi_gpu": None,
        "actor": actor_spec(cfg.policy),
        "critic": mlp_spec(cfg.policy),
        "algorithm": alg,
    }


def build_algorithm(cfg: TrainConfig, venv: RslRlVecEnv):
    from rsl_rl.algorithms import PPO

    with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints the model summaries
        alg = PPO.construct_algorithm(venv.get_observations(), venv, rsl_rl_config(cfg), "cpu")
    fast_optimizer(alg.optimizer)
    return alg


class EpisodeStats:
    """Per-iteration means of what the env reports, for the progress bar and TensorBoard."""

    KEYS = {"tracking_error": "track/tracking_error", "v_robot": "track/v_robot",
            "v_ref": "tg/v_ref", "amplitude": "tg/amplitude", "period": "tg/period", "knee_lift": "tg/knee_lift"}

    def __init__(self):
        self.sums: dict[str, float] = {}
        self.n = 0
        self.falls = 0
        self.episodes = 0
        self.nan_resets = 0
        self.returns: list[float] = []
        self.lengths: list[int] = []

    def finished(self, returns: np.ndarray, lengths: np.ndarray) -> None:
        """Episodes that ended this step: their undiscounted return and length."""
        self.returns.extend(returns.tolist())
        self.lengths.extend(lengths.tolist())

    def _add(self, key: str, value) -> None:
        self.sums[key] = self.sums.get(key, 0.0) + float(np.mean(value))

    def add(self, reward: np.ndarray, info: dict) -> None:
        self.n += 1
        for k, v in info["reward_terms"].items():
            self._add(f"reward/{k}", v)
        self._add("reward/total", reward)
        for k, tag in self.KEYS.items():
            self._add(tag, info[k])
        self.falls += int(np.sum(info["fell"]))
        self.episodes += int(np.sum(info["fell"]) + np.sum(info["time_outs"]))
        self.nan_resets += info["nan_resets"]

    def means(self) -> dict[str, float]:
        out = {k: v / max(self.n, 1) for k, v in self.sums.items()}
        out["episode/falls"] = self.falls
        out["episode/ended"] = self.episodes
        out["episode/nan_resets"] = self.nan_resets
        if self.returns:  # the tags rsl_rl (and legged_gym) users look for first
            out["Train/mean_reward"] = float(np.mean(self.returns))
            out["Train/mean_episode_length"] = float(np.mean(self.lengths))
        return out


#: Fields a resumed run may change (everything else is the run's own and kept).
RESUMABLE = ("steps", "runner.", "env.physics.nthread")


def torch_threads_for(cfg: TrainConfig) -> tuple[int, int]:
    """(rollout collection, PPO update) torch intra-op threads of a run: ``runner.torch_threads``
    for both when set; null (auto): 1 while collecting (MuJoCo's threads step the envs then;
    torch's would only contend with them), and in the update the env's physics threads (the
    run's CPU share), but at most cpu count - 1. Measured on 2 cores (bench/train_throughput.py,
    docs/training.md): while another process holds a core, 2 torch threads in either phase made
    training 12-30x slower (each of the update's thousands of parallel regions waits for a time
    slice) and 1 / 1 did not care, so on 2 cores auto is 1 and 1."""
    n = cfg.runner.torch_threads
    if n is not None:
        return n, n
    return 1, max(1, min(cfg.env.physics.nthread or default_threads(), (os.cpu_count() or 1) - 1))


def fast_optimizer(optimizer: torch.optim.Optimizer) -> None:
    """Adam's multi-tensor (foreach) step on CPU: the same floats (checked bit for bit), ~2x
    faster for our small networks; also after a checkpoint's param_groups replaced ours."""
    for g in optimizer.param_groups:
        if "foreach" in g:
            g["foreach"] = True


class Trainer:
    def __init__(self, cfg: TrainConfig, out_dir: str, resume: bool = False, quiet: bool = False, evaluate=None,
                 force: bool = False, logger: str = "tensorboard"):
        """A new run of ``cfg`` in ``out_dir``, or (``resume``) the run there continued: its own
        settings are kept, and ``cfg`` may differ from them only in ``steps`` and ``runner.*``.
        ``evaluate(policy, speeds=..., seconds=...) -> result`` runs the periodic evaluation
        (``runner.eval_every``): the evaluation protocol (``hopftrack.evaluate.protocol.evaluate``),
        handed in by the caller since evaluation sits downstream of learning. ``logger``: the log's
        writer (``hopftrack.learn.writers``: tensorboard, or wandb beside it)."""
        self.logger = check_logger(logger)
        if cfg.runner.eval_every and evaluate is None:
            raise UsageError("runner.eval_every needs the evaluation protocol: Trainer(..., evaluate=protocol.evaluate)")
        self.evaluate = evaluate
        self.cfg = cfg
        self.out_dir = out_dir
        self.quiet = quiet
        self.notes: list[str] = []
        check_owned(out_dir, "train", force)  # someone else's folder: refused, nothing touched
        ckpt_path = os.path.join(out_dir, CHECKPOINT)
        if not resume and (os.path.exists(ckpt_path) or os.path.exists(previous_generation(ckpt_path))):
            raise UsageError(f"{out_dir!r} already holds a run; pass --resume to continue it or choose another --out")
        ckpt = None
        if resume:
            ckpt, note = load_run_checkpoint(ckpt_path)
            if note:
                self.notes.append(f"resume: {note}")
            saved = from_saved(ckpt["config"], f"checkpoint in {out_dir!r}")
            bad = [c for c in changed_fields(saved, cfg) if not c[0].startswith(RESUMABLE)]
            if bad:
                p, old, new = bad[0]
                raise UsageError(f"--resume: {out_dir!r} was trained with {p}={old!r}, not {new!r}; a resumed run "
                                 f"keeps its settings (only steps, runner.* and env.physics.nthread may change)")
        self._lock = take(out_dir, "train", cfg.to_dict())  # a second writer of this folder: one line
        try:
            self._setup(cfg, ckpt)
        except BaseException:
            self._lock.release()
            raise

    def _setup(self, cfg: TrainConfig, ckpt: dict | None) -> None:
        out_dir = self.out_dir
        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed)
        self.threads = torch_threads_for(cfg)  # (collection, update); see torch_threads_for
        torch.set_num_threads(self.threads[0])
        self.env = make_env(cfg.env, seed=cfg.seed)
        self.venv = RslRlVecEnv(self.env)
        self.alg = build_algorithm(cfg, self.venv)
        self.collector = self._build_collector() if cfg.ppo.overlap else None
        self.iteration = 0
        self.history: list[dict] = []
        if ckpt is not None:
            self._restore(ckpt)
            if cfg.ppo.anchor_weight > 0:  # the source's actor, as the run's start held it
                self._set_anchor(cfg.init_from)
            # a kill between the checkpoint and the policy export leaves a stale policy/: repair it
            save_policy(os.path.join(self.out_dir, "policy"), self.alg.actor.state_dict(), self.policy_config())
        else:  # spread episode ends over time (as rsl_rl's init_at_random_ep_len)
            self.env.episode_length[:] = self.env.rng.integers(0, cfg.env.episode.length, self.env.num_envs)
            if cfg.init_from is not None:
                try:
                    self._init_weights(cfg.init_from)
                    if cfg.ppo.anchor_weight > 0:
                        self._set_anchor(cfg.init_from)
                except UsageError:
                    self.env.close()
                    abandon(self._lock, out_dir)  # nothing half-written: the folder only if this run made it
                    raise
        self._episode_return = np.zeros(self.env.num_envs)
        self._episode_steps = np.zeros(self.env.num_envs, dtype=np.int64)
        atomic_write_text(os.path.join(out_dir, "config.json"), cfg.to_json())
        record_start(out_dir, self.iteration)  # run_info.json: versions, git commit, command line, host

    # ------------------------------------------------------------------ checkpoint
    def save(self) -> None:
        t = lambda a: torch.as_tensor(np.array(a)) if isinstance(a, np.ndarray) else a  # noqa: E731
        save_checkpoint(os.path.join(self.out_dir, CHECKPOINT), {
            "config": self.cfg.to_dict(),
            "iteration": self.iteration,
            "actor": self.alg.actor.state_dict(),
            "critic": self.alg.critic.state_dict(),
            "optimizer": self.alg.optimizer.state_dict(),
            "learning_rate": float(self.alg.learning_rate),
            "torch_rng": torch.get_rng_state(),
            **({"collector_rng": self._collector_rng.get_state()} if self.collector is not None else {}),
            "env": {k: t(v) for k, v in self.env.get_state().items()},
            "history": json.dumps(self.history),
        })
        save_policy(os.path.join(self.out_dir, "policy"), self.alg.actor.state_dict(), self.policy_config())
        atomic_write_text(os.path.join(self.out_dir, "history.json"), json.dumps(self.history, indent=0))

    def _restore(self, ck: dict) -> None:
        try:
            self.alg.actor.load_state_dict(ck["actor"])
            self.alg.critic.load_state_dict(ck["critic"])
            self.alg.optimizer.load_state_dict(ck["optimizer"])
            self.env.set_state(ck["env"])
            history = json.loads(ck["history"])
            torch.set_rng_state(ck["torch_rng"])
            if self.collector is not None:
                self._collector_rng.set_state(ck["collector_rng"])
        except (RuntimeError, KeyError, ValueError, TypeError, AttributeError) as exc:
            raise UsageError(f"checkpoint in {self.out_dir!r} does not fit this configuration "
                             f"({str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__})") from None
        self.alg.learning_rate = ck["learning_rate"]
        for g in self.alg.optimizer.param_groups:
            g["lr"] = ck["learning_rate"]
        fast_optimizer(self.alg.optimizer)
        self.iteration = int(ck["iteration"])
        self.history = history

    def _source_networks(self, source: str) -> tuple[dict, dict | None, dict[str, range], int]:
        """``source``'s actor (grown to this run's observation, :func:`grow_inputs`, and action,
        :func:`grow_outputs`) and critic (a run folder's; None from a policy), the observation
        columns its actor did not read (name -> their columns), and how many actions it had."""
        ckpt_file = os.path.join(source, CHECKPOINT)
        if os.path.isdir(source) and os.path.exists(ckpt_file):
            ck, _ = load_run_checkpoint(ckpt_file)
            return ck["actor"], ck["critic"], {}, action_dim(self.cfg.env)
        try:
            policy = load_policy(source)
        except UsageError as exc:
            raise UsageError(f"init_from: {exc}") from None
        if getattr(policy, "actor", None) is None:  # ExportedPolicy (ONNX) is a Policy without torch weights
            raise UsageError(f"init_from {source!r} is an export (ONNX); pass the policy or run folder it came from")
        actor, added = policy.actor.state_dict(), {}
        actions, wanted = action_dim(policy.config.env), action_dim(self.cfg.env)
        if actions > wanted:
            raise UsageError(f"init_from {source!r}: its action has {actions} values, this run's {wanted} "
                             "(it sets a TG parameter, env.tg.lift_range, that this run does not)")
        old, new = obs_layout(policy.config.env), obs_layout(self.cfg.env)
        if old != new:
            try:
                actor = grow_inputs(actor, old, new)
            except ValueError as exc:
                raise UsageError(f"init_from {source!r}: its observation does not fit this run's ({exc})") from None
            known = {o[0]: o[1] for o in old}
            for name, sl in layout_slices(new).items():
                first = known.get(name, 0)  # a grown channel (prev_action): its new values only
                if sl.start + first < sl.stop:
                    added[name if first == 0 else f"{name}[{first}:]"] = range(sl.start + first, sl.stop)
        if actions < wanted:
            actor = grow_outputs(actor, actions, wanted, self.cfg.policy.init_std)
        old_scales = policy.config.env.action.joint_residual_scales()
        new_scales = self.cfg.env.action.joint_residual_scales()
        if not np.allclose(old_scales, new_scales):  # the same joint targets in the new units
            actor = rescale_residuals(actor, old_scales, new_scales, layout_slices(new)["prev_action"])
        return actor, None, added, actions

    def _init_weights(self, source: str) -> None:
        """Fine-tuning: the actor (and, from a run folder, the critic) of ``source`` start this run;
        its optimizer, schedule and env start fresh. The networks must have the same shapes."""
        actor, critic, added, actions = self._source_networks(source)
        if added:
            self.notes.append(f"init_from: the new observation channels start with weight 0 ({', '.join(added)})")
        if actions < action_dim(self.cfg.env):
            self.notes.append(f"init_from: the new actions (after the source's {actions}) start at mean 0, std "
                              f"{self.cfg.policy.init_std:g}")
        try:
            self.alg.actor.load_state_dict(actor)
            if critic is not None:
                self.alg.critic.load_state_dict(critic)
        except (RuntimeError, KeyError, TypeError) as exc:
            raise UsageError(f"init_from {source!r}: its networks do not fit this run's (observation "
                             f"channels or policy sizes differ: {str(exc).splitlines()[0][:100]})") from None
        self.notes.append(f"init_from: the actor{' and critic' if critic is not None else ''} of {source!r}")

    def _set_anchor(self, source: str) -> None:
        """``ppo.anchor_weight``: the update holds the actor to ``source``'s (PMTGPPO.anchor_loss)."""
        actor, _, added, actions = self._source_networks(source)
        reference = build_actor(self.cfg.policy, obs_dim(self.cfg.env), action_dim(self.cfg.env))
        try:
            reference.load_state_dict(actor)
        except (RuntimeError, KeyError, TypeError) as exc:
            raise UsageError(f"init_from {source!r}: its actor does not fit this run's ({str(exc).splitlines()[0][:100]})") from None
        self.alg.set_anchor(reference, [c for cols in added.values() for c in cols], self.cfg.ppo.anchor_weight,
                            actions)

    def policy_config(self) -> dict:
        return policy_metadata(self.cfg, self.iteration)

    def periodic_evaluation(self) -> dict:
        """The protocol on the current actor (``runner.eval_speeds`` x ``runner.eval_seconds``,
        deterministic, in the env the policy is evaluated in): the points of a learning curve.
        A copy of the actor runs, so training's modules, RNG and env are untouched."""
        t0 = time.perf_counter()
        r = self.cfg.runner
        with torch.random.fork_rng(devices=[]):  # the copy's weight init must not draw from training's RNG
            actor = build_actor(self.cfg.policy, obs_dim(self.cfg.env), action_dim(self.cfg.env))
        actor.load_state_dict(self.alg.actor.state_dict())
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            res = self.evaluate(Policy(actor, self.cfg, self.out_dir), speeds=r.eval_speeds, seconds=r.eval_seconds)
        finally:
            torch.set_num_threads(threads)
        return {"eval_tracking_error": res["tracking_error"], "eval_yaw_deviation": res["yaw_deviation"],
                "eval_falls": res["falls"], "eval_per_speed": [s["tracking_error"] for s in res["speeds"]],
                "eval_s": time.perf_counter() - t0}

    # ------------------------------------------------------------------ the loop
    def _log(self, writer, it: int, means: dict, losses: dict, row: dict) -> None:
        """TensorBoard at iteration ``it`` (rsl_rl's x axis): what rsl_rl's logger writes under
        its names (``Loss/*`` every loss of the update, ``Loss/learning_rate``, ``Policy/mean_std``,
        ``Perf/*``, ``Train/mean_reward`` and ``Train/mean_episode_length``, also over wall-clock
        seconds as ``.../time``), ours under groups of their own (reward/, track/, tg/, episode/)."""
        ours = {k: v for k, v in means.items() if not k.startswith("Train/")}
        for k, v in ours.items():
            writer.add_scalar(k, v, it)
        for k, v in losses.items():
            writer.add_scalar(f"Loss/{k}", v, it)
        writer.add_scalar("Loss/learning_rate", self.alg.learning_rate, it)
        writer.add_scalar("Policy/mean_std", float(self.alg.get_policy().output_std.detach().mean()), it)
        writer.add_scalar("Perf/total_fps", int(row["samples_per_s"]), it)
        writer.add_scalar("Perf/collection_time", row["collect_s"], it)
        writer.add_scalar("Perf/learning_time", row["update_s"], it)
        seconds = int(sum(h["collect_s"] + h["update_s"] for h in self.history))
        for k in ("Train/mean_reward", "Train/mean_episode_length"):
            if k in means:
                writer.add_scalar(k, means[k], it)
                writer.add_scalar(f"{k}/time", means[k], seconds)

    def _log_hparams(self, writer) -> None:
        """TensorBoard's HPARAMS tab: every leaf of the tree beside the run's final numbers."""
        if not self.history:
            return
        hp = {}
        for path, _ in leaf_fields(TrainConfig):
            v = get_path(self.cfg, path)
            hp[path] = v if isinstance(v, (int, float, str, bool)) else str(v)
        last = self.history[-1]
        writer.add_hparams(hp, {"hparam/tracking_error": last["tracking_error"], "hparam/reward": last["reward"]},
                           run_name=".")

    def _count_episodes(self, reward: np.ndarray, done: np.ndarray, stats: "EpisodeStats") -> None:
        self._episode_return += reward
        self._episode_steps += 1
        if done.any():
            stats.finished(self._episode_return[done], self._episode_steps[done])
            self._episode_return[done] = 0.0
            self._episode_steps[done] = 0

    def train(self) -> dict:
        from tqdm import tqdm

        cfg = self.cfg
        writer = make_writer(self.logger, os.path.join(self.out_dir, "tb"), purge_step=self.iteration, config=cfg)
        total = cfg.iterations
        bar = tqdm(total=total * cfg.samples_per_iteration, initial=self.iteration * cfg.samples_per_iteration,
                   unit="step", unit_scale=True, disable=self.quiet, dynamic_ncols=True,
                   desc=f"{cfg.method} s{cfg.seed}")
        try:
            self._loop(writer, bar, total)
        except BaseException:
            bar.leave = False  # the bar's line cleared: an error message starts a line of its own
            bar.close()
            writer.close()
            raise
        bar.close()
        self._log_hparams(writer)
        writer.close()
        return self.history[-1] if self.history else {}

    def _build_collector(self):
        """``ppo.overlap``: a second PPO object whose actor and critic (copies of the learner's,
        refreshed before every rollout) act while the learner's update runs. It samples actions
        from a generator of its own, so that the two threads never share a random stream."""
        collector = build_algorithm(self.cfg, self.venv)
        self._collector_rng = torch.Generator().manual_seed(self.cfg.seed)
        dist, gen = collector.actor.distribution, self._collector_rng

        def sample() -> torch.Tensor:
            d = dist._distribution
            return torch.normal(d.loc, d.scale.expand_as(d.loc), generator=gen)

        dist.sample = sample
        return collector

    def _collect(self, alg, obs, stats: "EpisodeStats"):
        """One rollout of ``ppo.num_steps_per_env`` steps by ``alg``'s actor into its storage,
        and its returns; the observation after it."""
        venv = self.venv
        with torch.inference_mode():
            for _ in range(self.cfg.ppo.num_steps_per_env):
                actions = alg.act(obs)
                obs, rewards, dones, extras = venv.step(actions)
                alg.process_env_step(obs, rewards, dones, extras)
                stats.add(rewards.numpy(), extras["info"])
                self._count_episodes(rewards.numpy(), dones.numpy(), stats)
            alg.compute_returns(obs)
        return obs

    def _update(self, lagged: bool = False) -> dict:
        """The PPO update of the rollout in storage; ``lagged``: it was collected by the policy
        from before the last update (``ppo.overlap``), corrected for when ``ppo.overlap_correction``."""
        alg, cfg = self.alg, self.cfg
        torch.set_num_threads(self.threads[1])
        correction = alg.decouple_behavior() if lagged and cfg.ppo.overlap_correction else {}
        warmup = self.iteration < cfg.ppo.critic_warmup_iterations  # only the critic learns
        for param in alg.actor.parameters():
            param.requires_grad_(not warmup)
        return alg.update() | correction

    def _saves_after(self, iteration: int, total: int) -> bool:
        return iteration % self.cfg.runner.save_every == 0 or iteration == total

    def _loop(self, writer, bar, total: int) -> None:
        alg = self.alg
        obs = self.venv.get_observations()
        alg.train_mode()
        pending = None  # ppo.overlap: (stats, seconds) of the rollout waiting in the collector's storage
        switch = sys.getswitchinterval()
        if self.collector is not None:
            self.collector.train_mode()
            sys.setswitchinterval(5e-4)  # below Python's 5 ms: the two threads pass the interpreter lock more often
        try:
            while self.iteration < total:
                t0 = time.perf_counter()
                torch.set_num_threads(self.threads[0])
                if self.collector is None:
                    stats = EpisodeStats()
                    obs = self._collect(alg, obs, stats)
                    t1 = time.perf_counter()
                    losses = self._update()
                    collect_s, update_s = t1 - t0, time.perf_counter() - t1
                else:
                    obs, stats, losses, collect_s, update_s, pending = self._overlapped_iteration(obs, pending, total)
                self._finish_iteration(writer, bar, total, stats, losses, collect_s, update_s,
                                       time.perf_counter() - t0)
        finally:
            sys.setswitchinterval(switch)

    def _overlapped_iteration(self, obs, pending, total: int):
        """The learner's update of the rollout in hand, in a thread, while this thread collects the
        next one with the policy from before the update (none when a checkpoint follows: the
        pipeline drains). Returns (obs, the updated rollout's stats, the update's losses, the
        collection's and the update's seconds, the next rollout's (stats, seconds) or None)."""
        alg, col = self.alg, self.collector
        col.actor.load_state_dict(alg.actor.state_dict())  # the policy the update starts from acts now
        col.critic.load_state_dict(alg.critic.state_dict())
        lagged = pending is not None  # collected while the last update ran, by the policy from before it
        if pending is None:  # nothing in hand: the run's start, after a checkpoint, a resumed run
            t = time.perf_counter()
            stats = EpisodeStats()
            obs = self._collect(col, obs, stats)
            pending = (stats, time.perf_counter() - t)
        stats, first_collect_s = pending
        alg.storage, col.storage = col.storage, alg.storage  # the learner takes the rollout
        out: dict = {}

        def update():
            t = time.perf_counter()
            try:
                out["losses"] = self._update(lagged)
            except BaseException as exc:  # re-raised in the main thread
                out["error"] = exc
            out["s"] = time.perf_counter() - t

        worker = threading.Thread(target=update, name="ppo-update")
        worker.start()
        nxt, collect_s = None, first_collect_s
        try:
            if not self._saves_after(self.iteration + 1, total):
                t = time.perf_counter()
                next_stats = EpisodeStats()
                obs = self._collect(col, obs, next_stats)
                nxt = (next_stats, collect_s := time.perf_counter() - t)
        finally:
            worker.join()
        if "error" in out:
            raise out["error"]
        return obs, stats, out["losses"], collect_s, out["s"], nxt

    def _finish_iteration(self, writer, bar, total: int, stats: "EpisodeStats", losses: dict, collect_s: float,
                          update_s: float, iteration_s: float) -> None:
        cfg, alg = self.cfg, self.alg
        self.iteration += 1
        m = stats.means()
        n = cfg.samples_per_iteration
        row = {"iteration": self.iteration, "env_steps": self.iteration * n,
               "reward": m["reward/total"], "tracking_error": m["track/tracking_error"],
               "falls": m["episode/falls"], "collect_s": collect_s, "update_s": update_s,
               "iteration_s": iteration_s, "samples_per_s": n / iteration_s, "learning_rate": float(alg.learning_rate)}
        self.history.append(row)
        if self.iteration % cfg.runner.log_every == 0:
            self._log(writer, self.iteration, m, losses, row)
        bar.update(n)
        bar.set_postfix(R=f"{m['reward/total']:.3f}", err=f"{m['track/tracking_error']:.3f}",
                        falls=m["episode/falls"], lr=f"{alg.learning_rate:.1e}",
                        sps=f"{row['samples_per_s']:.0f}")
        if cfg.runner.eval_every and (self.iteration % cfg.runner.eval_every == 0 or self.iteration == total):
            row |= self.periodic_evaluation()
            for k in ("tracking_error", "yaw_deviation", "falls"):
                writer.add_scalar(f"eval/{k}", row[f"eval_{k}"], self.iteration)
        if self._saves_after(self.iteration, total):
            self.save()
        if cfg.runner.snapshot_every and (self.iteration % cfg.runner.snapshot_every == 0 or self.iteration == total):
            save_policy(os.path.join(self.out_dir, "snapshots", f"{self.iteration * n:09d}"),
                        self.alg.actor.state_dict(), self.policy_config())

    def close(self) -> None:
        self.env.close()
        self._lock.release()
