"""rsl_rl's PPO with the paper's mirror-symmetry loss.

rsl_rl's symmetry extension implements ``mse(pi(psi_o(s)), psi_a(pi(s)))`` averaged over
elements; the paper's loss is ``L_sym = sum_i |pi(s_i) - psi_a(pi(psi_o(s_i)))|``: an L1 norm per
sample, summed over the samples of the (mini-)batch, added as ``L = L_PPO + alpha L_sym``
with alpha = 0.001. We keep everything else of rsl_rl's PPO (clipped surrogate, GAE, clipped
value loss, adaptive-KL learning rate) and swap in that loss. Because it is a sum, its weight
grows with the mini-batch size (documented in docs/training.md).
"""

from __future__ import annotations

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.extensions import Symmetry


def symmetry_loss(actions: torch.Tensor, mirrored_obs_actions: torch.Tensor, mirror_action) -> torch.Tensor:
    """``L_sym = sum_i |pi(s_i) - psi_a(pi(psi_o(s_i)))|`` (L1 per sample, summed over samples)."""
    return (actions - mirror_action(mirrored_obs_actions)).abs().sum()


class PaperSymmetry(Symmetry):
    def compute_loss(self, actor, batch, original_batch_size: int) -> torch.Tensor:
        """The paper's loss on the first ``original_batch_size`` samples and their mirrors.

        The mirrored copy of row i is row ``start + i``: ``start`` is the batch's size before this
        call augments it (no data augmentation), or ``original_batch_size`` when rsl_rl's
        ``augment_batch`` already appended the mirrored samples."""
        b = original_batch_size
        start = b
        if not self.use_data_augmentation:
            start = batch.observations.batch_size[0]
            batch.observations, _ = self.data_augmentation_func(env=self.env, obs=batch.observations, actions=None)
        mean_actions = actor(batch.observations.detach().clone())
        mirror = self.env.env.mirror.mirror_action
        loss = symmetry_loss(mean_actions[:b], mean_actions[start:start + b], mirror)
        return loss if self.use_mirror_loss else loss.detach()


class PMTGPPO(PPO):
    """PPO whose symmetry extension computes the paper's L1-sum mirror loss, and whose update
    also reports the mean KL divergence it adapted the learning rate to (``losses["kl"]``)."""

    def __init__(self, *args, symmetry_cfg: dict | None = None, **kwargs):
        super().__init__(*args, symmetry_cfg=symmetry_cfg, **kwargs)
        if symmetry_cfg:
            self.symmetry = PaperSymmetry(**symmetry_cfg)

    def update(self) -> dict:
        kls: list[float] = []
        kl_divergence = self.actor.get_kl_divergence

        def recorded(old, new):
            kl = kl_divergence(old, new)
            kls.append(float(kl.mean()))
            return kl

        self.actor.get_kl_divergence = recorded  # rsl_rl computes KL once per mini-batch
        try:
            losses = super().update()
        finally:
            del self.actor.get_kl_divergence
        if kls:
            losses["kl"] = sum(kls) / len(kls)
        return losses
