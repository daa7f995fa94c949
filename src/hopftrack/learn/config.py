"""Training configuration: the root of the configuration tree.

``TrainConfig`` = ``method``, ``seed``, ``steps`` + ``env`` (:class:`~hopftrack.env.config.EnvConfig`,
the environment the policy is trained in and carries with it) + ``ppo`` (the paper's PPO
hyperparameters as defaults) + ``policy`` (the network) + ``runner`` (checkpoints, logging).
The method sets ``env.reward.shaping`` and the mirror loss; a policy's ``config.json`` holds the
whole tree, so evaluation rebuilds exactly the training env. Old (flat, v1) configs load through
:func:`from_saved`.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from hopftrack.config import ConfigError, Section, deep_merge, get_path, leaf_fields, set_path
from hopftrack.env.config import SPEED_RANGE, EnvConfig

#: method -> (shaping reward, mirror-symmetry loss)
METHODS = {
    "original": (False, False),
    "shaping": (True, False),
    "symmetry": (False, True),
    "full": (True, True),
}


class PPOConfig(Section):
    """PPO (rsl_rl): the paper's lr 5e-4 with an adaptive-KL schedule, gamma 0.996, lambda 0.95;
    rollout, epochs, desired KL and the lr floor from the sweep (docs/sweep.md)."""

    num_steps_per_env: int = Field(25, ge=1, le=100_000)
    """rollout length per iteration (control steps per env; 64 x 25 divides 800k)"""
    learning_rate: float = Field(5e-4, gt=0.0, lt=1.0)
    """initial learning rate (adapted by the KL schedule)"""
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    """learning-rate schedule: adaptive (to desired_kl) or fixed"""
    desired_kl: float = Field(0.09, gt=0.0, le=10.0)
    """target KL divergence of the adaptive schedule (rsl_rl's usual 0.01 holds the rate at its floor: docs/sweep.md)"""
    learning_rate_min: float = Field(4e-5, gt=0.0, lt=1.0)
    """floor of the adaptive schedule's learning rate (rsl_rl's is 1e-5)"""
    learning_rate_max: float = Field(1e-2, gt=0.0, lt=1.0)
    """ceiling of the adaptive schedule's learning rate (rsl_rl's 1e-2)"""
    gamma: float = Field(0.996, gt=0.0, le=1.0)
    """discount factor"""
    lam: float = Field(0.95, ge=0.0, le=1.0)
    """GAE lambda"""
    clip_param: float = Field(0.2, gt=0.0, le=10.0)
    """PPO ratio clip"""
    num_learning_epochs: int = Field(8, ge=1, le=1000)
    """epochs over each rollout"""
    num_mini_batches: int = Field(4, ge=1, le=100_000)
    """mini-batches per epoch (must divide num_envs x num_steps_per_env)"""
    entropy_coef: float = Field(0.0, ge=0.0, le=10.0)
    """entropy bonus coefficient"""
    value_loss_coef: float = Field(1.0, ge=0.0, le=100.0)
    """value loss coefficient"""
    max_grad_norm: float = Field(1.0, gt=0.0, le=1e6)
    """gradient-norm clip"""
    symmetry_alpha: float = Field(0.001, ge=0.0, le=100.0)
    """alpha of L = L_PPO + alpha L_sym (methods symmetry and full)"""
    critic_warmup_iterations: int = Field(0, ge=0, le=10 ** 6)
    """iterations at a run's start in which only the critic learns (the actor's weights held):
    a fine-tuning run whose critic starts fresh (--init-from a policy) then does not steer the
    actor by a random value function; 0: none"""
    anchor_weight: float = Field(0.0, ge=0.0, le=100.0)
    """weight of the anchor loss added to the PPO loss (``PMTGPPO.anchor_loss``): the actor with the
    inputs it gained over ``init_from``'s actor (the steering commands) set to 0 is held to that
    actor, so a policy fine-tuned to steer walks straight as its source did; needs init_from and
    the mirror loss (method symmetry or full, symmetry_alpha > 0); 0: off"""
    overlap: bool = False
    """collect the next rollout while the PPO update runs (two threads, one per core), with the
    policy from before that update: each update then learns from a rollout one iteration old
    (its stored log-probabilities are those of the policy that acted); a checkpoint waits for
    the pipeline to drain (docs/training.md)"""
    overlap_correction: bool = True
    """with ppo.overlap: the update's proximal policy is the policy now, each advantage weighed
    by min(1, pi_now / pi_acted) (decoupled PPO; PMTGPPO.decouple_behavior); false: the one-
    iteration-old log-probabilities as they are (measured: docs/training.md)"""

    @model_validator(mode="after")
    def _lr_bounds_ordered(self):
        if self.learning_rate_min > self.learning_rate_max:
            raise ValueError(f"ppo.learning_rate_min={self.learning_rate_min:g} must not exceed "
                             f"ppo.learning_rate_max={self.learning_rate_max:g}")
        return self


class PolicyNetConfig(Section):
    """Actor and critic MLPs (rsl_rl MLPModel, ELU, observation normalisation)."""

    hidden_dims: tuple[int, ...] = Field((128, 128), min_length=1, max_length=16)
    """hidden layer widths"""
    init_std: float = Field(0.46, gt=0.0, le=10.0)
    """initial action standard deviation"""

    @field_validator("hidden_dims")
    @classmethod
    def _positive_widths(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if any(not 1 <= h <= 65536 for h in v):
            raise ValueError("every width must be in 1..65536")
        return v


class RunnerConfig(Section):
    """Checkpoints, snapshots, logging and threads of a training run."""

    save_every: int = Field(20, ge=1, le=10 ** 9)
    """iterations between checkpoints"""
    snapshot_every: int = Field(0, ge=0, le=10 ** 9)
    """> 0: also keep the policy every this many iterations (OUT/snapshots)"""
    log_every: int = Field(1, ge=1, le=10 ** 9)
    """iterations between TensorBoard writes"""
    torch_threads: int | None = Field(None, ge=1, le=256)
    """torch intra-op threads (null: auto, 1 while collecting rollouts and env.physics.nthread, at most cpu count - 1, in the PPO update)"""
    eval_every: int = Field(0, ge=0, le=10 ** 9)
    """> 0: run the protocol (runner.eval_speeds x runner.eval_seconds, deterministic policy) every this many iterations and at the end, into history.json and TensorBoard (eval/*): learning curves"""
    eval_speeds: tuple[float, ...] = Field((0.2, 0.6, 1.0), min_length=1, max_length=16)
    """target speeds (m/s) of the periodic evaluation"""
    eval_seconds: float = Field(10.0, ge=0.01, le=600.0)
    """seconds per target of the periodic evaluation"""

    @field_validator("eval_speeds")
    @classmethod
    def _speeds_in_range(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        lo, hi = SPEED_RANGE
        bad = [x for x in v if not lo <= x <= hi]
        if bad:
            raise ValueError(f"target speed {bad[0]:g} is outside {lo:g}-{hi:g} m/s")
        return v


class TrainConfig(Section):
    """One training run: method, seed, budget, and the whole tree it trains with."""

    method: Literal["original", "shaping", "symmetry", "full"] = "full"
    """original, shaping (shaping reward), symmetry (mirror loss) or full (both)"""
    seed: int = Field(0, ge=0, le=2 ** 31 - 1)
    """seed of torch, NumPy and the env"""
    steps: int = Field(800_000, ge=1, le=10 ** 12)
    """environment steps (paper: 800 episodes x 1000 steps)"""
    init_from: str | None = None
    """fine-tuning: a run folder (its checkpoint's actor and critic) or a policy (name or
    folder: its actor; the critic starts fresh) whose weights start this run (null: random)"""
    env: EnvConfig = EnvConfig()
    ppo: PPOConfig = PPOConfig()
    policy: PolicyNetConfig = PolicyNetConfig()
    runner: RunnerConfig = RunnerConfig()

    @model_validator(mode="before")
    @classmethod
    def _shaping_from_method(cls, data: Any) -> Any:
        """The method sets ``env.reward.shaping``; an explicit, contradicting value is refused."""
        method = data.get("method", "full") if isinstance(data, dict) else None
        if not isinstance(method, str) or method not in METHODS:
            return data  # field validation reports the bad method
        shaping = METHODS[data.get("method", "full")][0]
        env = data.get("env", {})
        if isinstance(env, EnvConfig):
            given = env.reward.shaping if "shaping" in env.reward.model_fields_set else None
            if given is None or given == shaping:
                return data | {"env": env.replace(**{"reward.shaping": shaping})}
        elif isinstance(env, dict):
            reward = env.get("reward", {})
            given = reward.get("shaping") if isinstance(reward, dict) else None
            if given is None or given == shaping:
                return data | {"env": deep_merge(env, {"reward": {"shaping": shaping}})}
        else:
            return data
        raise ValueError(f"env.reward.shaping={given} contradicts method={data.get('method', 'full')!r}, "
                         "which sets it; drop env.reward.shaping or choose the method")

    @model_validator(mode="after")
    def _batches_divide(self):
        n = self.samples_per_iteration
        if n % self.ppo.num_mini_batches:
            raise ValueError(f"ppo.num_mini_batches={self.ppo.num_mini_batches} must divide env.num_envs x "
                             f"ppo.num_steps_per_env = {n}")
        return self

    @model_validator(mode="after")
    def _anchor_has_source(self):
        if self.ppo.anchor_weight > 0 and (self.init_from is None or not self.symmetry or self.ppo.symmetry_alpha <= 0):
            raise ValueError("ppo.anchor_weight > 0 holds the actor to init_from's actor beside the mirror loss: "
                             "give --init-from and method symmetry or full (symmetry_alpha > 0), or set it to 0")
        return self

    @model_validator(mode="after")
    def _eval_speeds_commanded(self):
        lo, hi = self.env.command.speed_range
        bad = [v for v in self.runner.eval_speeds if not lo - 1e-9 <= v <= hi + 1e-9]
        if self.runner.eval_every and bad:
            raise ValueError(f"runner.eval_speeds holds {bad[0]:g} m/s, outside env.command.speed_range "
                             f"{lo:g}-{hi:g} m/s that the policy is trained for; give speeds inside it")
        return self

    @property
    def shaping(self) -> bool:
        return METHODS[self.method][0]

    @property
    def symmetry(self) -> bool:
        return METHODS[self.method][1]

    @property
    def samples_per_iteration(self) -> int:
        return self.env.num_envs * self.ppo.num_steps_per_env

    @property
    def iterations(self) -> int:
        return max(1, -(-self.steps // self.samples_per_iteration))


#: Where each field of the flat v1 TrainConfig went in the tree (v1 configs are the policies and
#: checkpoints saved before the tree; their env was EnvConfig's defaults, which the tree keeps,
#: plus these fields).
V1_PATHS = {
    "method": "method", "seed": "seed", "steps": "steps", "num_envs": "env.num_envs",
    "num_steps_per_env": "ppo.num_steps_per_env", "learning_rate": "ppo.learning_rate",
    "desired_kl": "ppo.desired_kl", "gamma": "ppo.gamma", "lam": "ppo.lam", "clip_param": "ppo.clip_param",
    "num_learning_epochs": "ppo.num_learning_epochs", "num_mini_batches": "ppo.num_mini_batches",
    "entropy_coef": "ppo.entropy_coef", "value_loss_coef": "ppo.value_loss_coef",
    "max_grad_norm": "ppo.max_grad_norm", "init_std": "policy.init_std", "hidden_dims": "policy.hidden_dims",
    "symmetry_alpha": "ppo.symmetry_alpha", "residual_scale": "env.action.residual_scale",
    "c_from": "env.reward.c_from", "c_gain": "env.reward.c_gain", "heading_gain": "env.reward.heading_gain",
    "scaling": "env.tg.scaling", "command_resample_steps": "env.command.resample_steps",
    "nthread": "env.physics.nthread", "save_every": "runner.save_every",
    "snapshot_every": "runner.snapshot_every", "log_every": "runner.log_every",
}


def from_v1(flat: dict) -> dict:
    """A flat v1 TrainConfig dict -> a tree dict (unknown v1 keys are refused by validation)."""
    tree: dict = {}
    for k, v in flat.items():
        set_path(tree, V1_PATHS.get(k, k), v)
    if flat.get("nthread") is not None:
        set_path(tree, "runner.torch_threads", flat["nthread"])
    return tree


#: Fields added (or whose default changed) after a config could be saved: a saved tree that lacks
#: one gets the value that reproduces how it was trained, not today's default.
LEGACY_VALUES = {
    "env.tg.scaling": "go1",
    "env.tg.oscillator": "amplitude",
    "env.tg.knee_lift_ramp": 0.0,
    "env.command.speed_range": [0.2, 1.2],
    "env.command.zero_probability": 0.0,
    "ppo.learning_rate_min": 1e-5,
}


def _with_legacy_values(tree: dict) -> dict:
    tree = deep_merge({}, tree)
    for path, value in LEGACY_VALUES.items():
        node = tree
        for k in path.split(".")[:-1]:
            node = node.get(k, {}) if isinstance(node, dict) else None
        # a section stored as something else than an object is left for validation to refuse
        if isinstance(node, dict) and path.rsplit(".", 1)[-1] not in node:
            set_path(tree, path, value)
    return tree


def from_saved(data: Any, what: str) -> TrainConfig:
    """The TrainConfig stored in a policy or checkpoint (tree, or flat v1), or one clear line."""
    if not isinstance(data, dict):
        raise ConfigError(f"{what}: the stored config is not a JSON object")
    tree = data if "env" in data or "ppo" in data else from_v1(data)
    tree = _with_legacy_values(tree)
    try:
        return TrainConfig.build(tree)
    except ConfigError as exc:
        raise ConfigError(f"{what}: {exc}") from None


def changed_fields(old: TrainConfig, new: TrainConfig) -> list[tuple[str, object, object]]:
    """(path, old value, new value) of every leaf that differs."""
    return [(p, get_path(old, p), get_path(new, p)) for p, _ in leaf_fields(TrainConfig)
            if get_path(old, p) != get_path(new, p)]
