"""Plain configuration of the locomotion environment."""

from __future__ import annotations

import dataclasses

from hopftrack.env.rewards import C_FROM, RewardWeights
from hopftrack.env.termination import FallCriteria
from hopftrack.errors import UsageError
from hopftrack.tg import SCALINGS, TGConfig

REWARD_MODES = ("shaping", "original")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    num_envs: int = 64
    reward_mode: str = "shaping"  # "shaping" (paper's R_vel) or "original" (no shaping)
    weights: RewardWeights = RewardWeights()
    c_from: str = "robot"  # C = 1/(2|v_R|) ("robot", paper) or 1/(2|v_T|) ("target")
    c_gain: float = 1.0  # multiplies C (1 = paper)
    heading_gain: float = 0.0  # yaw-rate command -k (yaw - yaw0) that holds the heading (0 = paper)
    scaling: str = "go1"  # TG parameter scaling preset: "go1" (ours) or "paper"
    tg: TGConfig = TGConfig(rk4_substeps=2)
    residual_scale: float = 0.1  # rad per unit of residual action
    episode_length: int = 1000  # control steps (10 s)
    speed_range: tuple[float, float] = (0.2, 1.2)  # target speed v_T (m/s)
    command_resample_steps: int = 0  # > 0: draw a new v_T every this many steps mid-episode
    init_joint_noise: float = 0.02  # rad, uniform, on the nominal pose at reset
    fall: FallCriteria = FallCriteria()
    max_qvel: float = 200.0  # |qvel| above this (or NaN) = a broken simulation: reset that env
    nthread: int | None = None  # physics threads (default: min(2, cpu count))

    def validate(self) -> "EnvConfig":
        if self.num_envs < 1:
            raise UsageError(f"num_envs={self.num_envs}: need at least 1 environment")
        if self.reward_mode not in REWARD_MODES:
            raise UsageError(f"reward_mode {self.reward_mode!r}: choose one of {', '.join(REWARD_MODES)}")
        if self.c_from not in C_FROM:
            raise UsageError(f"c_from {self.c_from!r}: choose one of {', '.join(C_FROM)}")
        if not self.c_gain > 0:
            raise UsageError(f"c_gain {self.c_gain}: must be > 0")
        if self.scaling not in SCALINGS:
            raise UsageError(f"scaling {self.scaling!r}: choose one of {', '.join(SCALINGS)}")
        lo, hi = self.speed_range
        if not 0.0 < lo <= hi:
            raise UsageError(f"speed_range {self.speed_range}: need 0 < low <= high (m/s)")
        if self.episode_length < 1 or self.residual_scale < 0 or self.command_resample_steps < 0:
            raise UsageError("episode_length must be >= 1, residual_scale and command_resample_steps >= 0")
        self.tg.validate()
        return self
