"""Experience for the learning step: segments of the behaviour policy's rollouts, and the buffer of the
most recent ones.

A segment is ``rollout_len`` steps of ``n_envs`` vehicles flown by the behaviour policy mu (the actor
as it is while collecting, sampling). It is a dict of time-major tensors (shape ``(T, N, ...)``):
``obs`` (s_t), ``z`` (the sampled action), ``logmu`` (log mu(z_t | s_t)), ``rew`` (r_t) and ``done``
(1.0 where the episode ended at step t), plus ``last_obs`` (N, ...), the observation after the last
step, for the bootstrap. Plain dicts keep checkpoints readable without this module.
"""

from __future__ import annotations

import torch

from perchbench.learning.env import PerchEnv
from perchbench.learning.networks import Actor


@torch.no_grad()
def collect_segment(actor: Actor, env: PerchEnv, obs: torch.Tensor, generator: torch.Generator,
                    rollout_len: int, n_envs: int) -> tuple[dict, dict, torch.Tensor]:
    """Fly ``rollout_len`` steps from the observations ``obs`` with actions sampled from ``actor`` (with
    ``generator``); returns (the segment, the episodes that ended in it, the observation to go on from).

    The episode statistics are ``returns`` and ``successes`` (1.0 / 0.0), one entry per ended episode."""
    obs_seq = torch.empty(rollout_len, n_envs, obs.shape[1])
    zs = torch.empty(rollout_len, n_envs, 4)
    logmu = torch.empty(rollout_len, n_envs)
    rew = torch.empty(rollout_len, n_envs)
    done = torch.empty(rollout_len, n_envs)
    returns, successes = [], []
    o = obs
    for t in range(rollout_len):
        z, lp = actor.sample(o, generator)
        obs_seq[t], zs[t], logmu[t] = o, z, lp
        o, r, d, info = env.step(z)
        rew[t], done[t] = r, d.float()
        if info["episode_return"].numel():
            returns.append(info["episode_return"])
            successes.append(info["episode_success"].float())
    seg = {"obs": obs_seq, "z": zs, "logmu": logmu, "rew": rew, "done": done, "last_obs": o.clone()}
    stats = {"returns": torch.cat(returns) if returns else torch.zeros(0),
             "successes": torch.cat(successes) if successes else torch.zeros(0)}
    return seg, stats, o


def keep_recent(buffer: list[dict], segment: dict, capacity: int) -> list[dict]:
    """``buffer`` with ``segment`` appended, cut to its last ``capacity`` segments (older ones came from
    older policies)."""
    return (buffer + [segment])[-capacity:]


def episode_summary(stats: dict) -> dict:
    """The log columns of the episodes that ended in a segment (NaN when none ended)."""
    returns, successes = stats["returns"], stats["successes"]
    return {"train_return": float(returns.mean()) if returns.numel() else float("nan"),
            "train_success": float(successes.mean()) if successes.numel() else float("nan"),
            "train_episodes": int(returns.numel())}
