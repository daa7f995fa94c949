"""Training configuration: the paper's PPO hyperparameters as defaults, and the four methods."""

from __future__ import annotations

import dataclasses
import json

from hopftrack.errors import UsageError

#: method -> (shaping reward, mirror-symmetry loss)
METHODS = {
    "original": (False, False),
    "shaping": (True, False),
    "symmetry": (False, True),
    "full": (True, True),
}


#: TrainConfig overrides that give the paper's reward exactly.
PAPER_REWARD = {"c_from": "robot", "c_gain": 1.0, "heading_gain": 0.0}


@dataclasses.dataclass
class TrainConfig:
    method: str = "full"
    seed: int = 0
    steps: int = 800_000  # environment steps (paper: 800 episodes x 1000 steps)
    num_envs: int = 64
    num_steps_per_env: int = 32  # rollout length per iteration
    # PPO (paper: lr 5e-4 with adaptive KL, gamma 0.996, lambda 0.95, clip 0.2)
    learning_rate: float = 5e-4
    desired_kl: float = 0.01
    gamma: float = 0.996
    lam: float = 0.95
    clip_param: float = 0.2
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    entropy_coef: float = 0.0
    value_loss_coef: float = 1.0
    max_grad_norm: float = 1.0
    init_std: float = 0.5
    hidden_dims: tuple[int, ...] = (128, 128)
    symmetry_alpha: float = 0.001  # alpha of L = L_PPO + alpha L_sym
    # environment
    residual_scale: float = 0.1
    # Velocity kernel and yaw command (docs/training.md). Ours by default; PAPER_REWARD restores
    # the paper's literal C = 1/(2|v_R|) and yaw-rate command 0 (which learns to run at top speed).
    c_from: str = "target"  # C of R_vel from the target's speed (ours) or the robot's ("robot", paper)
    c_gain: float = 4.0  # multiplies C of R_vel (1 = paper)
    heading_gain: float = 1.0  # heading-hold yaw-rate command gain (0 = paper's command 0)
    scaling: str = "go1"
    command_resample_steps: int = 0
    nthread: int | None = None
    # bookkeeping
    save_every: int = 20  # iterations between checkpoints
    snapshot_every: int = 0  # > 0: also keep the policy every this many iterations (snapshots/)
    log_every: int = 1  # iterations between TensorBoard writes

    @property
    def shaping(self) -> bool:
        return METHODS[self.method][0]

    @property
    def symmetry(self) -> bool:
        return METHODS[self.method][1]

    @property
    def samples_per_iteration(self) -> int:
        return self.num_envs * self.num_steps_per_env

    @property
    def iterations(self) -> int:
        return max(1, -(-self.steps // self.samples_per_iteration))

    def validate(self) -> "TrainConfig":
        if self.method not in METHODS:
            raise UsageError(f"unknown method {self.method!r}; choose one of {', '.join(METHODS)}")
        if self.steps <= 0:
            raise UsageError(f"--steps {self.steps}: the step budget must be a positive number of env steps")
        if self.num_envs < 1 or self.num_steps_per_env < 1:
            raise UsageError("num_envs and num_steps_per_env must be >= 1")
        if self.samples_per_iteration % self.num_mini_batches:
            raise UsageError("num_envs * num_steps_per_env must be divisible by num_mini_batches")
        if not (0 < self.learning_rate < 1) or not (0 < self.gamma <= 1) or not (0 <= self.lam <= 1):
            raise UsageError("learning_rate must lie in (0, 1), gamma in (0, 1], lambda in [0, 1]")
        from hopftrack.env.rewards import C_FROM
        from hopftrack.tg import SCALINGS

        if self.c_from not in C_FROM or not self.c_gain > 0 or self.heading_gain < 0:
            raise UsageError(f"c_from must be one of {', '.join(C_FROM)}, c_gain > 0, heading_gain >= 0")
        if self.scaling not in SCALINGS or self.residual_scale < 0:
            raise UsageError(f"scaling must be one of {', '.join(SCALINGS)} and residual_scale >= 0")
        if self.symmetry_alpha < 0 or self.init_std <= 0 or self.save_every < 1 or self.snapshot_every < 0:
            raise UsageError("symmetry_alpha must be >= 0, init_std > 0, save_every >= 1, snapshot_every >= 0")
        return self

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden_dims"] = list(self.hidden_dims)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise UsageError(f"unknown config keys {sorted(unknown)}")
        d = dict(d)
        if "hidden_dims" in d:
            d["hidden_dims"] = tuple(d["hidden_dims"])
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)
