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
    """The paper's mirror loss on each PPO mini-batch.

    rsl_rl's extension runs the actor on the original *and* the mirrored observations, but the
    PPO loss has just run it on the original ones (``PPO.update`` calls the actor with
    ``stochastic_output=True`` right before the symmetry loss; the mean it computed, with its
    graph, is ``actor.output_mean``). With ``reuse_ppo_forward`` (default) we take that mean and
    run the actor on the mirrored half only: the same loss and gradients with one actor forward
    and backward of the mini-batch less (the floats differ by rounding: summation order). Both
    halves in *one* forward would need the PPO loss to see a batch of 2b samples, i.e. a rewrite
    of ``PPO.update``. ``reuse_ppo_forward = False`` is rsl_rl's way (kept for the benchmark)."""

    reuse_ppo_forward: bool = True

    def compute_loss(self, actor, batch, original_batch_size: int) -> torch.Tensor:
        """The paper's loss on the first ``original_batch_size`` samples and their mirrors.

        The mirrored copy of row i is row ``start + i``: ``start`` is the batch's size before this
        call augments it (no data augmentation), or ``original_batch_size`` when rsl_rl's
        ``augment_batch`` already appended the mirrored samples."""
        b = original_batch_size
        start = b
        maps = self.env.env.mirror
        ppo_mean = getattr(actor, "output_mean", None) if self.reuse_ppo_forward else None
        if (ppo_mean is not None and not self.use_data_augmentation
                and ppo_mean.shape[0] == batch.observations.batch_size[0]):
            # the PPO loss's forward of this mini-batch gave pi(s) (with its graph): run psi_o(s) only
            mirrored = actor(batch.observations[:b].detach().apply(maps.mirror_observation))
            loss = symmetry_loss(ppo_mean[:b], mirrored, maps.mirror_action)
            return loss if self.use_mirror_loss else loss.detach()
        if not self.use_data_augmentation:
            start = batch.observations.batch_size[0]
            batch.observations, _ = self.data_augmentation_func(env=self.env, obs=batch.observations, actions=None)
        mean_actions = actor(batch.observations.detach().clone())
        mirror = self.env.env.mirror.mirror_action
        loss = symmetry_loss(mean_actions[:b], mean_actions[start:start + b], mirror)
        return loss if self.use_mirror_loss else loss.detach()


class PMTGPPO(PPO):
    """PPO whose symmetry extension computes the paper's L1-sum mirror loss, whose adaptive-KL
    schedule keeps the learning rate in ``[learning_rate_min, learning_rate_max]`` (rsl_rl
    hard-codes [1e-5, 1e-2] in ``PPO.update``), and whose update also reports the mean KL
    divergence it adapted the learning rate to (``losses["kl"]``).

    rsl_rl computes the KL once per mini-batch through ``actor.get_kl_divergence`` and adapts
    the rate right after; for the update we wrap that call: the wrapper records the KL, applies
    rsl_rl's rule (lr / 1.5 when KL > 2 desired, x 1.5 when 0 < KL < desired / 2) within our
    bounds, and hands rsl_rl a KL equal to the desired one, so that its own rule changes nothing.
    With rsl_rl's bounds (the defaults) rsl_rl adapts the rate itself; our rule with those
    bounds gives the same rates, float for float (tests/test_sweep.py)."""

    #: the bounds rsl_rl's PPO.update hard-codes (None: always use our rule; tests)
    RSL_RL_BOUNDS: tuple[float, float] | None = (1e-5, 1e-2)

    def __init__(self, *args, symmetry_cfg: dict | None = None, learning_rate_min: float = 1e-5,
                 learning_rate_max: float = 1e-2, **kwargs):
        super().__init__(*args, symmetry_cfg=symmetry_cfg, **kwargs)
        if not 0.0 < learning_rate_min <= learning_rate_max:
            raise ValueError(f"need 0 < learning_rate_min ({learning_rate_min}) <= learning_rate_max "
                             f"({learning_rate_max})")
        self.learning_rate_min = learning_rate_min
        self.learning_rate_max = learning_rate_max
        if symmetry_cfg:
            self.symmetry = PaperSymmetry(**symmetry_cfg)
        self.anchor = None  # set_anchor

    def set_anchor(self, reference: torch.nn.Module, new_inputs, weight: float, actions: int | None = None) -> None:
        """Hold the actor to ``reference`` (a frozen actor: the fine-tuning's source) with
        :meth:`anchor_loss` at ``weight``; ``new_inputs``: the observation columns the source did
        not have, set to 0 for the comparison; ``actions``: how many of the first actions the
        source had (the others, a TG parameter it did not set, are free; None: all). Needs the
        mirror loss (the anchor joins its term)."""
        if self.symmetry is None or not self.symmetry.use_mirror_loss or self.symmetry.mirror_loss_coeff <= 0:
            raise ValueError("the anchor loss needs the mirror loss on (method symmetry or full, symmetry_alpha > 0)")
        for param in reference.parameters():
            param.requires_grad_(False)
        self.anchor = (reference.eval(), torch.as_tensor(list(new_inputs), dtype=torch.long), float(weight), actions)

    def anchor_loss(self, actor, observations) -> torch.Tensor:
        """``L_anchor = mean_i sum_j |pi(s_i^0)_j - pi_0(s_i)_j|``: the actor's mean action on the
        observation with its new inputs at 0 (``s^0``: no steering command), against the source
        actor's ``pi_0`` (which does not read them), L1 per sample as the paper's mirror loss,
        averaged over the mini-batch. Added to the PPO loss with ``ppo.anchor_weight``: where the
        command is 0 the fine-tuned policy stays the policy it started from."""
        reference, columns, _, actions = self.anchor
        obs = observations.detach().clone()
        obs["policy"][:, columns] = 0.0
        with torch.no_grad():
            target = reference(obs)[..., :actions]
        return (actor(obs)[..., :actions] - target).abs().sum(-1).mean()

    def decouple_behavior(self, max_weight: float = 1.0) -> dict[str, float]:
        """Decoupled PPO (Hilton et al. 2022, "Batch size-invariance for policy optimization"):
        the rollout in storage was collected by a behaviour policy ``pi_b`` older than the
        actor now (``ppo.overlap``). The update's proximal policy becomes the actor now,
        ``pi_prox``: its log-probabilities and distribution replace the stored ones, so that the
        clipped ratio ``pi / pi_prox`` and the adaptive schedule's KL start from it, and each
        advantage is weighed by the importance weight ``min(max_weight, pi_prox(a|s) / pi_b(a|s))``
        (truncated as V-trace's rho-bar, Espeholt et al. 2018):

            L = E_b[ w min(r A, clip(r, 1 - eps, 1 + eps) A) ],   r = pi / pi_prox,   w = min(w_max, pi_prox / pi_b)

        The value targets stay those of the behaviour data. Returns the weights' mean and the
        share of them truncated."""
        st = self.storage
        shape = st.actions_log_prob.shape  # (steps, envs, 1)
        with torch.inference_mode():
            mean = self.actor(st.observations.flatten(0, 1))  # deterministic output: the mean
            self.actor.distribution.update(mean)
            log_prob = self.actor.get_output_log_prob(st.actions.flatten(0, 1)).view(shape)
            ratio = torch.exp(log_prob - st.actions_log_prob)
            weight = ratio.clamp(max=max_weight)
            st.actions_log_prob.copy_(log_prob)
            for stored, new in zip(st.distribution_params, self.actor.output_distribution_params):
                stored.copy_(new.expand(mean.shape).reshape(stored.shape))
            st.advantages = st.advantages * weight
        return {"behavior_weight": float(weight.mean()), "behavior_truncated": float((ratio > max_weight).float().mean())}

    def adapt_learning_rate(self, kl_mean: torch.Tensor) -> None:
        """rsl_rl's adaptive-KL rule (``PPO.update``) within our bounds."""
        if kl_mean > self.desired_kl * 2.0:
            self.learning_rate = max(self.learning_rate_min, self.learning_rate / 1.5)
        elif kl_mean < self.desired_kl / 2.0 and kl_mean > 0.0:
            self.learning_rate = min(self.learning_rate_max, self.learning_rate * 1.5)

    def update(self) -> dict:
        kls: list[float] = []
        kl_divergence = self.actor.get_kl_divergence
        ours = (self.desired_kl is not None and self.schedule == "adaptive" and not self.is_multi_gpu
                and (self.learning_rate_min, self.learning_rate_max) != self.RSL_RL_BOUNDS)

        def recorded(old, new):
            kl = kl_divergence(old, new)
            kl_mean = torch.mean(kl)
            kls.append(float(kl_mean))
            if not ours:
                return kl
            self.adapt_learning_rate(kl_mean)
            return torch.full_like(kl, self.desired_kl)  # rsl_rl's rule then changes nothing

        anchors: list[float] = []
        if self.anchor is not None:  # rsl_rl adds mirror_loss_coeff * the symmetry term: the anchor joins it
            sym = self.symmetry
            scale = self.anchor[2] / sym.mirror_loss_coeff

            def with_anchor(actor, batch, original_batch_size):
                loss = PaperSymmetry.compute_loss(sym, actor, batch, original_batch_size)
                anchor = self.anchor_loss(actor, batch.observations[:original_batch_size])
                anchors.append(float(anchor.detach()))
                return loss + scale * anchor

            sym.compute_loss = with_anchor
        self.actor.get_kl_divergence = recorded  # rsl_rl computes KL once per mini-batch
        try:
            losses = super().update()
        finally:
            del self.actor.get_kl_divergence
            if self.anchor is not None:
                del self.symmetry.compute_loss
        if kls:
            losses["kl"] = sum(kls) / len(kls)
        if anchors:
            losses["anchor"] = sum(anchors) / len(anchors)
            losses["symmetry"] -= scale * losses["anchor"]  # the mirror term alone, as without the anchor
        return losses
