"""The files of a training run: ``log.csv`` (one row per iteration), ``learning_curve.png``,
``checkpoint.pt`` (the whole training state, replaced atomically) and the actor as a policy file
(:func:`perchbench.learning.policy_file.save_policy`)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import torch

from perchbench.errors import UserInputError
from perchbench.learning.networks import Actor
from perchbench.learning.policy_file import save_policy

LOG_COLUMNS = ("iteration", "env_steps", "wall_s", "steps_per_s", "train_return", "train_success",
               "train_episodes", "eval_success", "eval_return", "eval_contact_error_cm", "actor_loss",
               "critic_loss", "std", "eval_success_by_incline")
"""The columns of ``log.csv``, in order (``eval_success_by_incline``: ``"incline:rate ..."`` for a
surface-conditioned policy, else empty)."""


def evaluated_rows(log: list[dict]) -> list[dict]:
    """The rows of ``log`` from iterations that ended with an evaluation."""
    return [r for r in log if not math.isnan(r["eval_success"])]


def write_log_csv(log: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=LOG_COLUMNS)
        w.writeheader()
        for row in log:
            w.writerow({k: row.get(k) for k in LOG_COLUMNS})


def plot_learning_curve(log: list[dict], path: Path) -> None:
    """Training return / success and evaluation success against vehicle-steps."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if not log:
        return
    steps = np.array([r["env_steps"] for r in log]) / 1e6
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].plot(steps, [r["train_return"] for r in log], lw=0.8, label="training episodes")
    ev = [(s, r["eval_return"]) for s, r in zip(steps, log) if not math.isnan(r["eval_return"])]
    if ev:
        ax[0].plot(*zip(*ev), "o-", ms=2, label="held-out (deterministic)")
    ax[0].set_xlabel("vehicle-steps (millions)")
    ax[0].set_ylabel("mean episode return")
    ax[0].legend()
    ax[1].plot(steps, [100 * r["train_success"] for r in log], lw=0.8, label="training episodes")
    ev = [(s, 100 * r["eval_success"]) for s, r in zip(steps, log) if not math.isnan(r["eval_success"])]
    if ev:
        ax[1].plot(*zip(*ev), "o-", ms=2, label="held-out paper launches")
    ax[1].set_xlabel("vehicle-steps (millions)")
    ax[1].set_ylabel("perched (%)")
    ax[1].set_ylim(-2, 102)
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_checkpoint(state: dict, path: Path) -> Path:
    """Save ``state`` to ``path`` through a temporary file, so ``path`` always holds a whole checkpoint."""
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)
    return path


def read_checkpoint(folder: Path) -> dict:
    """The state in ``folder/checkpoint.pt``; a missing or unreadable file is a :class:`UserInputError`
    naming ``--resume``."""
    path = Path(folder) / "checkpoint.pt"
    if not path.is_file():
        raise UserInputError(f"--resume {folder}: no checkpoint.pt in that folder")
    try:
        return torch.load(path, weights_only=False)
    except Exception as err:  # noqa: BLE001
        raise UserInputError(f"--resume {folder}: checkpoint.pt is unreadable ({type(err).__name__}: {err})") from None


def read_initial_networks(path: Path) -> dict:
    """The checkpoint at ``path`` (a file, or a run folder holding ``checkpoint.pt``) that ``init_from``
    names; its ``actor`` and ``critic`` start a fine-tuning stage."""
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise UserInputError(f"[train] init_from: {path} not found")
    return torch.load(path, weights_only=False)


def save_actor(path: Path, actor: Actor, metadata: dict) -> Path:
    """The actor's layers and ``log_std`` (float64) as a policy file with ``metadata``."""
    linears = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    weights = [(m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for m in linears]
    return save_policy(path, weights, actor.log_std.detach().double().numpy(), metadata)
