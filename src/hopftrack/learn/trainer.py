"""PPO training of the PMTG policy: rsl_rl's PPO algorithm, our loop (read it top to bottom).

We drive ``rsl_rl.algorithms.PPO`` (act / process_env_step / compute_returns / update) from our
own loop instead of ``OnPolicyRunner.learn`` because we need what the runner does not do:
atomic, weights-only checkpoints that also hold the RNG and environment state (so that a resumed
run reproduces an uninterrupted one bit for bit), a progress bar with the tracking error, and
TensorBoard logs of every reward term and TG parameter.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import time

import numpy as np
import torch

from hopftrack.env.config import EnvConfig
from hopftrack.env.locomotion import LocomotionEnv
from hopftrack.errors import UsageError
from hopftrack.files import atomic_write_text, writable_dir
from hopftrack.learn.checkpoint import load_checkpoint, save_checkpoint, save_policy
from hopftrack.learn.config import TrainConfig
from hopftrack.learn.vecenv import RslRlVecEnv, mirror_augmentation

CHECKPOINT = "checkpoint.pt"


def make_env(cfg: TrainConfig, seed: int | None = None, num_envs: int | None = None) -> LocomotionEnv:
    env_cfg = EnvConfig(
        num_envs=num_envs or cfg.num_envs,
        reward_mode="shaping" if cfg.shaping else "original",
        scaling=cfg.scaling,
        residual_scale=cfg.residual_scale,
        c_from=cfg.c_from,
        c_gain=cfg.c_gain,
        heading_gain=cfg.heading_gain,
        command_resample_steps=cfg.command_resample_steps,
        nthread=cfg.nthread,
    )
    return LocomotionEnv(env_cfg, seed=cfg.seed if seed is None else seed)


def rsl_rl_config(cfg: TrainConfig) -> dict:
    """The train_cfg dict rsl_rl's PPO.construct_algorithm expects."""
    mlp = {"class_name": "MLPModel", "hidden_dims": list(cfg.hidden_dims), "activation": "elu",
           "obs_normalization": True}
    alg = {
        "class_name": "hopftrack.learn.ppo:PMTGPPO",
        "learning_rate": cfg.learning_rate, "schedule": "adaptive", "desired_kl": cfg.desired_kl,
        "gamma": cfg.gamma, "lam": cfg.lam, "clip_param": cfg.clip_param,
        "num_learning_epochs": cfg.num_learning_epochs, "num_mini_batches": cfg.num_mini_batches,
        "entropy_coef": cfg.entropy_coef, "value_loss_coef": cfg.value_loss_coef,
        "max_grad_norm": cfg.max_grad_norm, "use_clipped_value_loss": True,
        "symmetry_cfg": None,
    }
    if cfg.symmetry:
        alg["symmetry_cfg"] = {"use_data_augmentation": False, "use_mirror_loss": True,
                               "mirror_loss_coeff": cfg.symmetry_alpha,
                               "data_augmentation_func": mirror_augmentation}
    return {
        "num_steps_per_env": cfg.num_steps_per_env,
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "multi_gpu": None,
        "actor": mlp | {"distribution_cfg": {"class_name": "GaussianDistribution",
                                             "init_std": cfg.init_std, "std_type": "scalar"}},
        "critic": dict(mlp),
        "algorithm": alg,
    }


def build_algorithm(cfg: TrainConfig, venv: RslRlVecEnv):
    from rsl_rl.algorithms import PPO
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints the model summaries
        return PPO.construct_algorithm(venv.get_observations(), venv, copy.deepcopy(rsl_rl_config(cfg)), "cpu")


class EpisodeStats:
    """Per-iteration means of what the env reports, for the progress bar and TensorBoard."""

    KEYS = {"tracking_error": "track/tracking_error", "v_robot": "track/v_robot",
            "v_ref": "tg/v_ref", "amplitude": "tg/amplitude", "period": "tg/period"}

    def __init__(self):
        self.sums: dict[str, float] = {}
        self.n = 0
        self.falls = 0
        self.episodes = 0
        self.nan_resets = 0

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
        return out


class Trainer:
    def __init__(self, cfg: TrainConfig, out_dir: str, resume: bool = False, quiet: bool = False):
        self.cfg = cfg.validate()
        self.out_dir = out_dir
        self.quiet = quiet
        ckpt_path = os.path.join(out_dir, CHECKPOINT)
        if os.path.exists(ckpt_path) and not resume:
            raise UsageError(f"{out_dir!r} already holds a run; pass --resume to continue it or choose another --out")
        writable_dir(out_dir, "--out")
        ckpt = None
        if resume:
            if not os.path.exists(ckpt_path):
                raise UsageError(f"--resume: no checkpoint in {out_dir!r} (expected {CHECKPOINT})")
            ckpt = load_checkpoint(ckpt_path)
            saved = TrainConfig.from_dict(json.loads(ckpt["config"]))
            if saved.method != cfg.method or saved.seed != cfg.seed:
                raise UsageError(f"--resume: {out_dir!r} holds method={saved.method} seed={saved.seed}, "
                                 f"not method={cfg.method} seed={cfg.seed}")
            self.cfg = cfg = dataclasses.replace(saved, steps=cfg.steps)
        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed)
        if cfg.nthread is not None:  # several trials on one machine: no oversubscription
            torch.set_num_threads(cfg.nthread)
        self.env = make_env(cfg)
        self.venv = RslRlVecEnv(self.env)
        self.alg = build_algorithm(cfg, self.venv)
        self.iteration = 0
        self.history: list[dict] = []
        if ckpt is not None:
            self._restore(ckpt)
        else:  # spread episode ends over time (as rsl_rl's init_at_random_ep_len)
            self.env.episode_length[:] = self.env.rng.integers(0, self.env.cfg.episode_length, self.env.num_envs)
        atomic_write_text(os.path.join(out_dir, "config.json"), cfg.to_json())

    # ------------------------------------------------------------------ checkpoint
    def _env_state(self) -> dict:
        e = self.env
        t = lambda a: torch.as_tensor(np.array(a))  # noqa: E731
        return {
            "physics_state": t(e.physics.state), "sensordata": t(e.physics.sensordata),
            "tg": t(e.tg.get_state()), "episode_length": t(e.episode_length),
            "target_speed": t(e.target_speed), "yaw0": t(e.yaw0), "amplitude": t(e.amplitude),
            "period": t(e.period), "actions": t(e.actions), "prev_actions": t(e.prev_actions),
            "prev_prev_actions": t(e.prev_prev_actions),
            "rng": json.dumps(e.rng.bit_generator.state),
        }

    def _set_env_state(self, s: dict) -> None:
        e = self.env
        e.physics.state[:] = s["physics_state"].numpy()
        e.physics.sensordata[:] = s["sensordata"].numpy()
        e.tg.set_state(s["tg"].numpy())
        for k in ("episode_length", "target_speed", "yaw0", "amplitude", "period", "actions",
                  "prev_actions", "prev_prev_actions"):
            getattr(e, k)[:] = s[k].numpy()
        e.rng.bit_generator.state = json.loads(s["rng"])
        self.venv._obs = e.observation()

    def save(self) -> None:
        save_checkpoint(os.path.join(self.out_dir, CHECKPOINT), {
            "config": self.cfg.to_json(),
            "iteration": self.iteration,
            "actor": self.alg.actor.state_dict(),
            "critic": self.alg.critic.state_dict(),
            "optimizer": self.alg.optimizer.state_dict(),
            "learning_rate": float(self.alg.learning_rate),
            "torch_rng": torch.get_rng_state(),
            "env": self._env_state(),
            "history": json.dumps(self.history),
        })
        save_policy(os.path.join(self.out_dir, "policy"), self.alg.actor.state_dict(), self.policy_config())
        atomic_write_text(os.path.join(self.out_dir, "history.json"), json.dumps(self.history, indent=0))

    def _restore(self, ck: dict) -> None:
        try:
            self.alg.actor.load_state_dict(ck["actor"])
            self.alg.critic.load_state_dict(ck["critic"])
            self.alg.optimizer.load_state_dict(ck["optimizer"])
        except (RuntimeError, KeyError, ValueError) as exc:
            raise UsageError(f"checkpoint does not fit this configuration ({str(exc).splitlines()[0][:120]})") from None
        self.alg.learning_rate = ck["learning_rate"]
        for g in self.alg.optimizer.param_groups:
            g["lr"] = ck["learning_rate"]
        torch.set_rng_state(ck["torch_rng"])
        self._set_env_state(ck["env"])
        self.iteration = int(ck["iteration"])
        self.history = json.loads(ck["history"])

    def policy_config(self) -> dict:
        return {"train": self.cfg.to_dict(), "obs_dim": self.env.obs_dim, "action_dim": self.env.action_dim,
                "iteration": self.iteration, "env_steps": self.iteration * self.cfg.samples_per_iteration}

    # ------------------------------------------------------------------ the loop
    def _log(self, writer, step: int, means: dict, losses: dict, row: dict) -> None:
        for k, v in means.items():
            writer.add_scalar(k, v, step)
        for k, v in losses.items():
            writer.add_scalar(f"loss/{k}", v, step)
        writer.add_scalar("train/learning_rate", self.alg.learning_rate, step)
        writer.add_scalar("train/action_std", float(self.alg.get_policy().output_std.detach().mean()), step)
        for k in ("samples_per_s", "collect_s", "update_s"):
            writer.add_scalar(f"perf/{k}", row[k], step)

    def train(self) -> dict:
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        cfg, alg, venv = self.cfg, self.alg, self.venv
        writer = SummaryWriter(os.path.join(self.out_dir, "tb"), purge_step=self.iteration)
        total = cfg.iterations
        bar = tqdm(total=total * cfg.samples_per_iteration, initial=self.iteration * cfg.samples_per_iteration,
                   unit="step", unit_scale=True, disable=self.quiet, dynamic_ncols=True,
                   desc=f"{cfg.method} s{cfg.seed}")
        obs = venv.get_observations()
        alg.train_mode()
        while self.iteration < total:
            t0 = time.perf_counter()
            stats = EpisodeStats()
            with torch.inference_mode():
                for _ in range(cfg.num_steps_per_env):
                    actions = alg.act(obs)
                    obs, rewards, dones, extras = venv.step(actions)
                    alg.process_env_step(obs, rewards, dones, extras)
                    stats.add(rewards.numpy(), extras["info"])
                alg.compute_returns(obs)
            t1 = time.perf_counter()
            losses = alg.update()
            t2 = time.perf_counter()
            self.iteration += 1
            m = stats.means()
            n = cfg.samples_per_iteration
            row = {"iteration": self.iteration, "env_steps": self.iteration * n,
                   "reward": m["reward/total"], "tracking_error": m["track/tracking_error"],
                   "falls": m["episode/falls"], "collect_s": t1 - t0, "update_s": t2 - t1,
                   "samples_per_s": n / (t2 - t0)}
            self.history.append(row)
            step = self.iteration * n
            if self.iteration % cfg.log_every == 0:
                self._log(writer, step, m, losses, row)
            bar.update(n)
            bar.set_postfix(R=f"{m['reward/total']:.3f}", err=f"{m['track/tracking_error']:.3f}",
                            falls=m["episode/falls"], lr=f"{alg.learning_rate:.1e}",
                            sps=f"{row['samples_per_s']:.0f}")
            if self.iteration % cfg.save_every == 0 or self.iteration == total:
                self.save()
            if cfg.snapshot_every and (self.iteration % cfg.snapshot_every == 0 or self.iteration == total):
                save_policy(os.path.join(self.out_dir, "snapshots", f"{self.iteration * n:09d}"),
                            self.alg.actor.state_dict(), self.policy_config())
        bar.close()
        writer.close()
        return self.history[-1] if self.history else {}

    def close(self) -> None:
        self.env.close()
