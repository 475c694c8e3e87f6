"""The settings of a training run: :class:`TrainConfig` (the ``[train]`` table) and the TOML file that
holds it with the environment's ``[env]`` table (:func:`load_config`, :func:`dump_config`)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from perchbench.config import merge_config
from perchbench.errors import UserInputError
from perchbench.learning.env import EnvConfig
from perchbench.tomlio import get_table, load_toml

DEFAULT_CONFIG = Path(__file__).with_name("train.toml")
ALGORITHMS = {"vtrace-hinge": "actor-critic: V-trace critic, hinge-loss actor (perching paper, Sec. II-C)",
              "ppo": "PPO baseline: clipped surrogate on GAE advantages (Schulman et al. 2017)"}


@dataclass
class TrainConfig:
    """The ``[train]`` table of a training config."""

    vehicle: str = "default"
    algorithm: str = "vtrace-hinge"
    n_envs: int = 1024
    rollout_len: int = 32
    buffer_segments: int = 2
    epochs: int = 2
    minibatches: int = 4
    gamma: float = 0.99
    rho_bar: float = 1.0
    c_bar: float = 1.0
    trace_decay: float = 0.95
    margin: float = 0.1
    ppo_clip: float = 0.2
    lr_actor: float = 3e-4
    lr_critic: float = 1e-3
    max_grad_norm: float = 1.0
    init_log_std: float = -1.5
    learn_log_std: bool = True
    init_from: str = ""
    total_steps: int = 100_000_000
    checkpoint_every: int = 20
    eval_every: int = 10
    eval_n: int = 256
    eval_seed: int = 1000
    threads: int = 1

    @classmethod
    def from_dict(cls, data: dict | None, where: str = "[train]") -> "TrainConfig":
        """Defaults updated by ``data``; unknown keys and wrong types name the key."""
        cfg = cls(**merge_config(asdict(cls()), data, where))
        if cfg.algorithm not in ALGORITHMS:
            raise UserInputError(f"{where}: algorithm '{cfg.algorithm}' is not one of {', '.join(ALGORITHMS)}")
        if cfg.algorithm == "ppo" and cfg.buffer_segments != 1:
            raise UserInputError(f"{where}: algorithm 'ppo' is on-policy and needs buffer_segments = 1, "
                                 f"got {cfg.buffer_segments}")
        return cfg


def load_config(path: str | Path | None) -> tuple[EnvConfig, TrainConfig, dict]:
    """(env config, train config, raw dict) from a TOML with ``[env]`` and ``[train]`` tables."""
    path = Path(path) if path else DEFAULT_CONFIG
    data = load_toml(path)
    unknown = sorted(set(data) - {"env", "train"})
    if unknown:
        raise UserInputError(f"training config {path}: unknown table(s) {', '.join(unknown)}; allowed: env, train")
    where = f"training config {path}"
    return (EnvConfig.from_dict(get_table(data, "env", where, required=False), f"{path} [env]"),
            TrainConfig.from_dict(get_table(data, "train", where, required=False), f"{path} [train]"), data)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def dump_config(env_cfg: EnvConfig, train_cfg: TrainConfig) -> str:
    """The TOML text of both tables (what ``config.toml`` of a run holds; :func:`load_config` reads it)."""
    lines = ["[env]"] + [f"{k} = {_toml_value(v)}" for k, v in asdict(env_cfg).items()]
    lines += ["", "[train]"] + [f"{k} = {_toml_value(v)}" for k, v in asdict(train_cfg).items()]
    return "\n".join(lines) + "\n"
