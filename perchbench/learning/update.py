"""The learning step: ``epochs`` passes over the rollout buffer in ``minibatches`` column blocks, each
an Adam step of the actor and one of the critic.

For each block (time-major, all steps of a set of vehicles):

* ``vtrace-hinge``: V-trace targets for the critic and the paper's advantage recursion for the actor,
  both from the current pi and the stored mu (:mod:`perchbench.learning.vtrace`), the actor's loss the
  hinge loss with margin ``margin``;
* ``ppo``: GAE advantages and value targets computed once per update with the critic before it
  (:func:`gae_targets`), the actor's loss PPO's clipped surrogate (:mod:`perchbench.learning.ppo`).

Advantages are normalised per block (mean 0, SD 1) so one margin fits every stage of training; the
critic's loss is half the squared error to its targets; gradient norms are clipped at ``max_grad_norm``.
The column order of every pass is drawn from torch's global generator.
"""

from __future__ import annotations

import numpy as np
import torch

from perchbench.learning.networks import Actor, Critic
from perchbench.learning.ppo import clipped_surrogate_loss, gae
from perchbench.learning.train_config import TrainConfig
from perchbench.learning.vtrace import hinge_loss, paper_advantages, vtrace_targets


def update(actor: Actor, critic: Critic, opt_actor: torch.optim.Optimizer, opt_critic: torch.optim.Optimizer,
           buffer: list[dict], cfg: TrainConfig) -> tuple[float, float]:
    """One learning step on the segments of ``buffer``; returns the mean actor and critic losses."""
    ppo = cfg.algorithm == "ppo"
    fixed = [gae_targets(critic, seg, cfg) for seg in buffer] if ppo else [None] * len(buffer)
    a_losses, c_losses = [], []
    for _ in range(cfg.epochs):
        for seg, seg_targets in zip(buffer, fixed):
            n = seg["obs"].shape[1]
            perm = torch.randperm(n)
            for cols in perm.chunk(cfg.minibatches):
                actor_loss, critic_loss = _block_losses(actor, critic, seg, cols, seg_targets, cfg)
                _gradient_step(opt_actor, actor_loss, actor, cfg.max_grad_norm)
                _gradient_step(opt_critic, critic_loss, critic, cfg.max_grad_norm)
                a_losses.append(float(actor_loss.detach()))
                c_losses.append(float(critic_loss.detach()))
    return float(np.mean(a_losses)), float(np.mean(c_losses))


@torch.no_grad()
def gae_targets(critic: Critic, seg: dict, cfg: TrainConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """PPO's advantages and value targets of a whole segment, with the critic before the update."""
    t_len, n = seg["rew"].shape
    values = critic(seg["obs"].reshape(t_len * n, -1)).reshape(t_len, n)
    return gae(seg["rew"], values, critic(seg["last_obs"]), seg["done"], cfg.gamma, cfg.trace_decay)


def _block_losses(actor: Actor, critic: Critic, seg: dict, cols: torch.Tensor,
                  seg_targets: tuple[torch.Tensor, torch.Tensor] | None,
                  cfg: TrainConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """(actor loss, critic loss) on the columns ``cols`` of ``seg``; ``seg_targets`` are the segment's
    GAE (advantages, targets) for PPO, None for V-trace (computed here from the block)."""
    obs = seg["obs"][:, cols]
    t_len, b = obs.shape[0], obs.shape[1]
    flat = obs.reshape(t_len * b, -1)
    values = critic(flat).reshape(t_len, b)
    logpi = actor.log_prob(flat, seg["z"][:, cols].reshape(t_len * b, -1)).reshape(t_len, b)
    log_ratio = logpi - seg["logmu"][:, cols]
    if seg_targets is not None:
        adv, targets = seg_targets[0][:, cols], seg_targets[1][:, cols]
    else:
        adv, targets = _vtrace_block_targets(critic, seg, cols, values, log_ratio, cfg)
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    actor_loss = (clipped_surrogate_loss(adv, log_ratio, cfg.ppo_clip) if cfg.algorithm == "ppo"
                  else hinge_loss(adv, log_ratio, cfg.margin))
    critic_loss = 0.5 * ((targets - values) ** 2).mean()
    return actor_loss, critic_loss


def _vtrace_block_targets(critic: Critic, seg: dict, cols: torch.Tensor, values: torch.Tensor,
                          log_ratio: torch.Tensor, cfg: TrainConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """(the paper's advantages, the V-trace value targets) of a block, with the critic's values and the
    log ratios log pi - log mu held fixed."""
    with torch.no_grad():
        bootstrap = critic(seg["last_obs"][cols])
    log_rhos = log_ratio.detach()
    rew, done = seg["rew"][:, cols], seg["done"][:, cols]
    v_det = values.detach()
    targets = vtrace_targets(rew, v_det, bootstrap, done, log_rhos, cfg.gamma, cfg.rho_bar, cfg.c_bar)
    adv = paper_advantages(rew, v_det, bootstrap, done, log_rhos, cfg.gamma, cfg.c_bar, cfg.trace_decay)
    return adv, targets


def _gradient_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, net: torch.nn.Module,
                   max_grad_norm: float) -> None:
    optimizer.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(net.parameters(), max_grad_norm)
    optimizer.step()
