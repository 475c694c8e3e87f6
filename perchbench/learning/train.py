"""The training loop of the paper's actor-critic (``perchbench train``).

One iteration:

1. **Collect**: ``n_envs`` vehicles fly ``rollout_len`` steps of the behaviour policy mu (the actor as it
   is now, sampling); each step stores (s_t, z_t, log mu(z_t|s_t), r_t, done_t) and the segment keeps
   the observation after its last step for the bootstrap. The segment goes into a buffer that keeps the
   last ``buffer_segments`` segments (older ones came from older policies: V-trace corrects for that).
2. **Learn**: ``epochs`` passes over the buffer in ``minibatches`` column blocks. For each block:
   V-trace targets for the critic (squared loss) and the paper's advantage recursion for the actor
   (hinge loss with margin ``margin``), both with the current pi and the stored mu
   (:mod:`perchbench.learning.vtrace`). Advantages are normalised per block (mean 0, SD 1) so one margin
   fits every stage of training. Adam, gradient norms clipped at ``max_grad_norm``.
   With ``algorithm = "ppo"`` (the baseline, :mod:`perchbench.learning.ppo`) the block's actor loss is
   PPO's clipped surrogate (``ppo_clip``) on GAE advantages (``trace_decay`` as lambda) computed once per
   iteration before the update, and the critic regresses on ``A + V``; everything else is the same.
3. Every ``eval_every`` iterations: the deterministic policy (mean action) on ``eval_n`` held-out
   launches of the ``paper`` set (seed ``eval_seed``) in the same environment; success rate and mean return.

Outputs in ``--out``: ``config.toml`` (the resolved config), ``log.csv`` (one row per iteration),
``learning_curve.png``, ``checkpoint.pt`` (every ``checkpoint_every`` iterations, at the end and on
Ctrl-C), ``policy.npz`` (the final actor) and ``policy_best.npz`` (the best evaluated one).
``--resume DIR`` restores everything (networks, optimisers, the environment and its random generators,
the buffer and the log), so a resumed run continues exactly where it stopped.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from perchbench.config import merge_config
from perchbench.errors import UserInputError
from perchbench.launches import load_launch_set
from perchbench.learning.env import EnvConfig, PerchEnv, action_from_thrust, OUTCOMES
from perchbench.learning.networks import Actor, Critic
from perchbench.learning.policy_file import save_policy
from perchbench.learning.ppo import clipped_surrogate_loss, gae
from perchbench.learning.vtrace import hinge_loss, paper_advantages, vtrace_targets
from perchbench.results import check_output_folder
from perchbench.tomlio import get_table, load_toml
from perchbench.vehicle import load_vehicle

DEFAULT_CONFIG = Path(__file__).with_name("train.toml")
ALGORITHMS = {"vtrace-hinge": "actor-critic: V-trace critic, hinge-loss actor (perching paper, Sec. II-C)",
              "ppo": "PPO baseline: clipped surrogate on GAE advantages (Schulman et al. 2017)"}
LOG_COLUMNS = ("iteration", "env_steps", "wall_s", "steps_per_s", "train_return", "train_success",
               "train_episodes", "eval_success", "eval_return", "eval_contact_error_cm", "actor_loss",
               "critic_loss", "std")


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
    lines = ["[env]"] + [f"{k} = {_toml_value(v)}" for k, v in asdict(env_cfg).items()]
    lines += ["", "[train]"] + [f"{k} = {_toml_value(v)}" for k, v in asdict(train_cfg).items()]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------ evaluation
def eval_states(env_cfg: EnvConfig, vehicle, n: int, seed: int) -> torch.Tensor:
    """Held-out launches: the ``paper`` set drawn with ``seed`` (float64 states (n, 22), hover motors)."""
    launches = load_launch_set("paper").generate(n, seed)
    x = np.zeros((n, 22))
    for i, la in enumerate(launches):
        x[i, 0:3], x[i, 3:6] = la.position_m, la.velocity_mps
        x[i, 6:15], x[i, 15:18] = la.rotation.reshape(9), la.body_rate_radps
    x[:, 18:22] = vehicle.hover_thrust_n / 4
    return torch.tensor(x)


def eval_plants(env_cfg: EnvConfig, vehicle, n: int, seed: int) -> torch.Tensor | None:
    """The plants of the held-out launches with domain randomisation (drawn from the training ranges
    with their own seed), else None (the nominal plant)."""
    if not env_cfg.domain_randomization:
        return None
    env = PerchEnv(vehicle, 1, env_cfg)
    return env.sample_plant(n, torch.Generator().manual_seed(int(seed) + 7919))


@torch.no_grad()
def evaluate(actor: Actor, vehicle, env_cfg: EnvConfig, states: torch.Tensor, dtype=torch.float32,
             plant: torch.Tensor | None = None) -> dict:
    """Fly the deterministic policy from ``states`` (on ``plant``, default nominal) until every episode
    ended; summary numbers."""
    env = PerchEnv(vehicle, states.shape[0], env_cfg, dtype=dtype)
    x = states.to(dtype).clone()
    n = x.shape[0]
    plant = env.nominal_plant(n) if plant is None else plant
    prev = env.plant_hover(plant)
    x[:, 18:22] = prev.to(dtype)
    t = torch.zeros(n, dtype=dtype)
    active = torch.ones(n, dtype=torch.bool)
    ret = torch.zeros(n, dtype=dtype)
    success = torch.zeros(n, dtype=torch.bool)
    outcome = torch.zeros(n, dtype=torch.long)
    contact_err = torch.full((n,), float("nan"), dtype=dtype)
    from perchbench.learning.env import observation
    max_steps = int(math.ceil(env_cfg.max_time_s / env_cfg.dt_s)) + 1
    for _ in range(max_steps):
        z = actor(observation(x, env.perch_point).float()).to(dtype)
        x_new, r, oc, ok, prev = env.transition_full(x, z, t, plant, prev)
        ret = ret + torch.where(active, r, torch.zeros_like(r))
        ended = active & (oc > 0)
        success |= ended & ok
        outcome = torch.where(ended, oc, outcome)
        crossed = ended & (oc == 1)
        if crossed.any():
            s = ((0.0 - x[:, 0]) / (x_new[:, 0] - x[:, 0]).clamp(min=1e-9)).clamp(0, 1)
            yz = x[:, 1:3] + s[:, None] * (x_new[:, 1:3] - x[:, 1:3])
            err = torch.linalg.vector_norm(yz - env.perch_point[1:3], dim=1) * 100
            contact_err = torch.where(crossed, err, contact_err)
        active &= ~ended
        x = torch.where(active[:, None], x_new, x)
        t = t + env_cfg.dt_s
        if not active.any():
            break
    counts = {OUTCOMES[k]: int((outcome == k).sum()) for k in range(len(OUTCOMES))}
    return {"success": float(success.float().mean()), "return": float(ret.mean()),
            "contact_error_cm": float(torch.nanmean(contact_err)) if torch.isfinite(contact_err).any() else float("nan"),
            "outcomes": counts}


# --------------------------------------------------------------------------------------- trainer
class Trainer:
    """State of one training run (see the module docstring)."""

    def __init__(self, env_cfg: EnvConfig, train_cfg: TrainConfig, seed: int = 0, out: Path | None = None,
                 command: str = "", progress: bool = True):
        self.env_cfg, self.cfg, self.seed = env_cfg, train_cfg, int(seed)
        self.out = Path(out) if out else None
        self.command = command
        self.progress = progress
        torch.set_num_threads(max(1, train_cfg.threads))
        self.vehicle = load_vehicle(train_cfg.vehicle)
        torch.manual_seed(self.seed)
        hover_z = action_from_thrust(self.vehicle.hover_thrust_n / 4, self.vehicle.thrust_min_n, self.vehicle.thrust_max_n)
        self.actor = Actor(hover_z, train_cfg.init_log_std)
        self.critic = Critic()
        if train_cfg.init_from:
            self._init_from(Path(train_cfg.init_from))
        if not train_cfg.learn_log_std:
            self.actor.log_std.requires_grad_(False)
        self.opt_actor = torch.optim.Adam([p for p in self.actor.parameters() if p.requires_grad], lr=train_cfg.lr_actor)
        self.opt_critic = torch.optim.Adam(self.critic.parameters(), lr=train_cfg.lr_critic)
        self.env = PerchEnv(self.vehicle, train_cfg.n_envs, env_cfg, seed=self.seed)
        self.sample_gen = torch.Generator().manual_seed(self.seed + 1)
        self.obs = self.env.reset()
        self.buffer: list[dict] = []
        self.iteration = 0
        self.env_steps = 0
        self.wall_s = 0.0
        self.log: list[dict] = []
        self.best_eval = -1.0
        self._eval_states = eval_states(env_cfg, self.vehicle, train_cfg.eval_n, train_cfg.eval_seed)
        self._eval_plant = eval_plants(env_cfg, self.vehicle, train_cfg.eval_n, train_cfg.eval_seed)

    def _init_from(self, path: Path) -> None:
        """Start from the networks of another run's ``checkpoint.pt`` (a fine-tuning stage); the actor's
        ``log_std`` is reset to ``init_log_std``."""
        if path.is_dir():
            path = path / "checkpoint.pt"
        if not path.is_file():
            raise UserInputError(f"[train] init_from: {path} not found")
        ck = torch.load(path, weights_only=False)
        self.actor.load_state_dict(ck["actor"])
        self.critic.load_state_dict(ck["critic"])
        with torch.no_grad():
            self.actor.log_std.fill_(self.cfg.init_log_std)

    # ------------------------------------------------------------ checkpoint
    def state_dict(self) -> dict:
        return {
            "version": 1, "env_cfg": asdict(self.env_cfg), "train_cfg": asdict(self.cfg), "seed": self.seed,
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "opt_actor": self.opt_actor.state_dict(), "opt_critic": self.opt_critic.state_dict(),
            "env_state": self.env.state, "env_t": self.env.t, "env_return": self.env.ep_return,
            "env_plant": self.env.plant, "env_prev_applied": self.env.prev_applied,
            "env_gen": self.env.generator.get_state(), "sample_gen": self.sample_gen.get_state(),
            "torch_rng": torch.get_rng_state(), "obs": self.obs, "buffer": self.buffer,
            "iteration": self.iteration, "env_steps": self.env_steps, "wall_s": self.wall_s, "log": self.log,
            "best_eval": self.best_eval, "command": self.command,
        }

    def load_state_dict(self, ck: dict) -> None:
        self.actor.load_state_dict(ck["actor"])
        self.critic.load_state_dict(ck["critic"])
        self.actor.log_std.requires_grad_(self.cfg.learn_log_std)
        self.opt_actor.load_state_dict(ck["opt_actor"])
        self.opt_critic.load_state_dict(ck["opt_critic"])
        self.env.state, self.env.t, self.env.ep_return = ck["env_state"], ck["env_t"], ck["env_return"]
        if "env_plant" in ck:
            self.env.plant, self.env.prev_applied = ck["env_plant"], ck["env_prev_applied"]
        self.env.generator.set_state(ck["env_gen"])
        self.sample_gen.set_state(ck["sample_gen"])
        torch.set_rng_state(ck["torch_rng"])
        self.obs = ck["obs"]
        self.buffer = ck["buffer"]
        self.iteration, self.env_steps, self.wall_s = ck["iteration"], ck["env_steps"], ck["wall_s"]
        self.log = ck["log"]
        self.best_eval = ck["best_eval"]

    def save_checkpoint(self) -> Path | None:
        if self.out is None:
            return None
        path = self.out / "checkpoint.pt"
        tmp = path.with_suffix(".tmp")
        torch.save(self.state_dict(), tmp)
        tmp.replace(path)
        return path

    @classmethod
    def resume(cls, folder: Path, progress: bool = True, command: str = "") -> "Trainer":
        path = Path(folder) / "checkpoint.pt"
        if not path.is_file():
            raise UserInputError(f"--resume {folder}: no checkpoint.pt in that folder")
        try:
            ck = torch.load(path, weights_only=False)
        except Exception as err:  # noqa: BLE001
            raise UserInputError(f"--resume {folder}: checkpoint.pt is unreadable ({type(err).__name__}: {err})") from None
        trainer = cls(EnvConfig(**ck["env_cfg"]), TrainConfig(**ck["train_cfg"]), ck["seed"], folder,
                      command or ck.get("command", ""), progress)
        trainer.load_state_dict(ck)
        return trainer

    # ------------------------------------------------------------ one iteration
    @torch.no_grad()
    def collect(self) -> tuple[dict, dict]:
        cfg = self.cfg
        t_len, n = cfg.rollout_len, cfg.n_envs
        obs = torch.empty(t_len, n, self.obs.shape[1])
        zs = torch.empty(t_len, n, 4)
        logmu = torch.empty(t_len, n)
        rew = torch.empty(t_len, n)
        done = torch.empty(t_len, n)
        returns, successes = [], []
        o = self.obs
        for t in range(t_len):
            z, lp = self.actor.sample(o, self.sample_gen)
            obs[t], zs[t], logmu[t] = o, z, lp
            o, r, d, info = self.env.step(z)
            rew[t], done[t] = r, d.float()
            if info["episode_return"].numel():
                returns.append(info["episode_return"])
                successes.append(info["episode_success"].float())
        self.obs = o
        self.env_steps += t_len * n
        seg = {"obs": obs, "z": zs, "logmu": logmu, "rew": rew, "done": done, "last_obs": o.clone()}
        stats = {"returns": torch.cat(returns) if returns else torch.zeros(0),
                 "successes": torch.cat(successes) if successes else torch.zeros(0)}
        return seg, stats

    @torch.no_grad()
    def _gae(self, seg: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """PPO's advantages and value targets of a whole segment, with the critic before the update."""
        t_len, n = seg["rew"].shape
        values = self.critic(seg["obs"].reshape(t_len * n, -1)).reshape(t_len, n)
        return gae(seg["rew"], values, self.critic(seg["last_obs"]), seg["done"], self.cfg.gamma, self.cfg.trace_decay)

    def learn(self) -> tuple[float, float]:
        cfg = self.cfg
        ppo = cfg.algorithm == "ppo"
        fixed = [self._gae(seg) for seg in self.buffer] if ppo else [None] * len(self.buffer)
        a_losses, c_losses = [], []
        for _ in range(cfg.epochs):
            for seg, adv_targets in zip(self.buffer, fixed):
                n = seg["obs"].shape[1]
                perm = torch.randperm(n)
                for cols in perm.chunk(cfg.minibatches):
                    obs = seg["obs"][:, cols]
                    t_len, b = obs.shape[0], obs.shape[1]
                    flat = obs.reshape(t_len * b, -1)
                    values = self.critic(flat).reshape(t_len, b)
                    logpi = self.actor.log_prob(flat, seg["z"][:, cols].reshape(t_len * b, -1)).reshape(t_len, b)
                    log_ratio = logpi - seg["logmu"][:, cols]
                    if ppo:
                        adv, targets = adv_targets[0][:, cols], adv_targets[1][:, cols]
                    else:
                        with torch.no_grad():
                            bootstrap = self.critic(seg["last_obs"][cols])
                        log_rhos = log_ratio.detach()
                        rew, done = seg["rew"][:, cols], seg["done"][:, cols]
                        v_det = values.detach()
                        targets = vtrace_targets(rew, v_det, bootstrap, done, log_rhos, cfg.gamma, cfg.rho_bar,
                                                 cfg.c_bar)
                        adv = paper_advantages(rew, v_det, bootstrap, done, log_rhos, cfg.gamma, cfg.c_bar,
                                               cfg.trace_decay)
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                    actor_loss = (clipped_surrogate_loss(adv, log_ratio, cfg.ppo_clip) if ppo
                                  else hinge_loss(adv, log_ratio, cfg.margin))
                    critic_loss = 0.5 * ((targets - values) ** 2).mean()
                    self.opt_actor.zero_grad()
                    actor_loss.backward()
                    torch.nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.max_grad_norm)
                    self.opt_actor.step()
                    self.opt_critic.zero_grad()
                    critic_loss.backward()
                    torch.nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.max_grad_norm)
                    self.opt_critic.step()
                    a_losses.append(float(actor_loss.detach()))
                    c_losses.append(float(critic_loss.detach()))
        return float(np.mean(a_losses)), float(np.mean(c_losses))

    def iterate(self) -> dict:
        t0 = time.perf_counter()
        seg, stats = self.collect()
        self.buffer.append(seg)
        self.buffer = self.buffer[-self.cfg.buffer_segments:]
        a_loss, c_loss = self.learn()
        self.iteration += 1
        row = {"iteration": self.iteration, "env_steps": self.env_steps,
               "train_return": float(stats["returns"].mean()) if stats["returns"].numel() else float("nan"),
               "train_success": float(stats["successes"].mean()) if stats["successes"].numel() else float("nan"),
               "train_episodes": int(stats["returns"].numel()), "eval_success": float("nan"),
               "eval_return": float("nan"), "eval_contact_error_cm": float("nan"),
               "actor_loss": a_loss, "critic_loss": c_loss, "std": float(self.actor.std().detach().mean())}
        if self.iteration % self.cfg.eval_every == 0:
            ev = evaluate(self.actor, self.vehicle, self.env_cfg, self._eval_states, plant=self._eval_plant)
            row.update(eval_success=ev["success"], eval_return=ev["return"], eval_contact_error_cm=ev["contact_error_cm"])
            if ev["success"] > self.best_eval and self.out is not None:
                self.best_eval = ev["success"]
                self.export(self.out / "policy_best.npz", {"eval": ev})
        elapsed = time.perf_counter() - t0
        self.wall_s += elapsed
        row["wall_s"] = self.wall_s
        row["steps_per_s"] = self.cfg.rollout_len * self.cfg.n_envs / elapsed
        self.log.append(row)
        return row

    # ------------------------------------------------------------ outputs
    def metadata(self, extra: dict | None = None) -> dict:
        last_eval = [r for r in self.log if not math.isnan(r["eval_success"])]
        summary = {"iterations": self.iteration, "env_steps": self.env_steps, "wall_s": round(self.wall_s, 1),
                   "last_eval_success": last_eval[-1]["eval_success"] if last_eval else None,
                   "last_eval_return": last_eval[-1]["eval_return"] if last_eval else None,
                   "best_eval_success": max((r["eval_success"] for r in last_eval), default=None)}
        meta = {"env": asdict(self.env_cfg), "train_config": asdict(self.cfg), "seed": self.seed,
                "command": self.command, "vehicle": self.vehicle.to_dict(), "log_summary": summary,
                "algorithm": ALGORITHMS[self.cfg.algorithm],
                "torch": torch.__version__}
        meta.update(extra or {})
        return meta

    def export(self, path: Path, extra: dict | None = None) -> Path:
        linears = [m for m in self.actor.net if isinstance(m, torch.nn.Linear)]
        weights = [(m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for m in linears]
        return save_policy(path, weights, self.actor.log_std.detach().double().numpy(), self.metadata(extra))

    def write_log(self) -> None:
        if self.out is None:
            return
        with open(self.out / "log.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=LOG_COLUMNS)
            w.writeheader()
            for row in self.log:
                w.writerow({k: row.get(k) for k in LOG_COLUMNS})
        plot_learning_curve(self.log, self.out / "learning_curve.png")

    def run(self, total_steps: int) -> int:
        """Train until ``total_steps`` vehicle-steps; returns the CLI exit status."""
        from tqdm import tqdm
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "config.toml").write_text(dump_config(self.env_cfg, self.cfg))
        per_iter = self.cfg.rollout_len * self.cfg.n_envs
        n_iters = int(math.ceil(total_steps / per_iter))
        bar = tqdm(total=n_iters, initial=min(self.iteration, n_iters), desc="train", unit="it",
                   disable=not self.progress, file=sys.stderr)
        last_eval = None
        try:
            while self.iteration < n_iters:
                row = self.iterate()
                if not math.isnan(row["eval_success"]):
                    last_eval = row["eval_success"]
                bar.update(1)
                bar.set_postfix_str(f"{row['steps_per_s'] / 1e3:.0f}k steps/s  return {row['train_return']:.2f}  "
                                    f"success {row['train_success'] * 100:.0f}%  eval "
                                    f"{'-' if last_eval is None else f'{last_eval * 100:.0f}%'}")
                if self.iteration % self.cfg.checkpoint_every == 0:
                    self.save_checkpoint()
                    self.write_log()
        except KeyboardInterrupt:
            bar.close()
            self.save_checkpoint()
            self.write_log()
            if self.out is not None:
                self.export(self.out / "policy.npz")
            sys.stderr.write(f"perchbench: interrupted; checkpoint saved in {self.out} (continue with --resume)\n")
            return 130
        bar.close()
        self.save_checkpoint()
        self.write_log()
        if self.out is not None:
            self.export(self.out / "policy.npz")
        return 0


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


def main(config: str | None, seed: int, steps: int | None, out: Path | None, resume: Path | None,
         command: str = "", progress: bool = True) -> int:
    """Entry point of ``perchbench train``."""
    if resume is not None:
        trainer = Trainer.resume(resume, progress, command)
        total = steps if steps is not None else trainer.cfg.total_steps
        print(f"resuming {resume} at iteration {trainer.iteration} ({trainer.env_steps} vehicle-steps)")
    else:
        env_cfg, train_cfg, _ = load_config(config)
        if out is None:
            from datetime import datetime, timezone
            out = Path("runs") / f"{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')}-train"
        check_output_folder(out, force=True)  # a file, a name too long, no permission: before any work
        if (out / "checkpoint.pt").exists():
            raise UserInputError(f"{out} already holds a training run; continue it with --resume {out} or choose another --out")
        trainer = Trainer(env_cfg, train_cfg, seed, out, command, progress)
        total = steps if steps is not None else train_cfg.total_steps
    status = trainer.run(total)
    if status == 0:
        last = [r for r in trainer.log if not math.isnan(r["eval_success"])]
        msg = f"; held-out success {last[-1]['eval_success'] * 100:.1f} %" if last else ""
        print(f"trained {trainer.env_steps} vehicle-steps in {trainer.wall_s:.0f} s{msg}; outputs in {trainer.out}")
    return status
