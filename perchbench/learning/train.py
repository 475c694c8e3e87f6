"""The training loop of the paper's actor-critic (``perchbench train``).

One iteration:

1. **Collect** (:mod:`perchbench.learning.rollout_buffer`): ``n_envs`` vehicles fly ``rollout_len``
   steps of the behaviour policy mu (the actor as it is now, sampling); each step stores
   (s_t, z_t, log mu(z_t|s_t), r_t, done_t) and the segment keeps the observation after its last step
   for the bootstrap. The segment goes into a buffer that keeps the last ``buffer_segments`` segments
   (older ones came from older policies: V-trace corrects for that).
2. **Learn** (:mod:`perchbench.learning.update`): ``epochs`` passes over the buffer in ``minibatches``
   column blocks. For each block: V-trace targets for the critic (squared loss) and the paper's
   advantage recursion for the actor (hinge loss with margin ``margin``), both with the current pi and
   the stored mu (:mod:`perchbench.learning.vtrace`). Advantages are normalised per block (mean 0,
   SD 1) so one margin fits every stage of training. Adam, gradient norms clipped at ``max_grad_norm``.
   With ``algorithm = "ppo"`` (the baseline, :mod:`perchbench.learning.ppo`) the block's actor loss is
   PPO's clipped surrogate (``ppo_clip``) on GAE advantages (``trace_decay`` as lambda) computed once per
   iteration before the update, and the critic regresses on ``A + V``; everything else is the same.
3. Every ``eval_every`` iterations (:mod:`perchbench.learning.evaluation`): the deterministic policy
   (mean action) on ``eval_n`` held-out launches of the ``paper`` set (seed ``eval_seed``) in the same
   environment; success rate and mean return.

Outputs in ``--out`` (:mod:`perchbench.learning.train_files`): ``config.toml`` (the resolved config),
``log.csv`` (one row per iteration), ``learning_curve.png``, ``checkpoint.pt`` (every
``checkpoint_every`` iterations, at the end and on Ctrl-C), ``policy.npz`` (the final actor) and
``policy_best.npz`` (the best evaluated one). ``--resume DIR`` restores everything (networks,
optimisers, the environment and its random generators, the buffer and the log), so a resumed run
continues exactly where it stopped. The settings: :mod:`perchbench.learning.train_config`.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict
from pathlib import Path

import torch

from perchbench.errors import UserInputError
from perchbench.learning.env import EnvConfig, PerchEnv, action_from_thrust
from perchbench.learning.evaluation import eval_gravity, eval_plants, eval_states, evaluate
from perchbench.learning.networks import Actor, Critic
from perchbench.learning.rollout_buffer import collect_segment, episode_summary, keep_recent
from perchbench.learning.train_config import ALGORITHMS, DEFAULT_CONFIG, TrainConfig, dump_config, load_config
from perchbench.learning.train_files import (LOG_COLUMNS, evaluated_rows, plot_learning_curve, read_checkpoint,
                                             read_initial_networks, save_actor, write_checkpoint, write_log_csv)
from perchbench.learning.update import update
from perchbench.results import check_output_folder
from perchbench.problem.vehicle import load_vehicle

__all__ = ["Trainer", "main", "TrainConfig", "load_config", "dump_config", "ALGORITHMS", "DEFAULT_CONFIG",
           "LOG_COLUMNS", "eval_states", "eval_plants", "evaluate", "plot_learning_curve"]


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
        self._build_networks()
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
        self._eval_gravity = eval_gravity(env_cfg, self.vehicle, train_cfg.eval_n)

    def _build_networks(self) -> None:
        """The actor (its mean action starting at hover thrust) and the critic, from torch's seeded
        generator or from ``init_from``; ``log_std`` frozen unless ``learn_log_std``."""
        cfg = self.cfg
        hover_z = action_from_thrust(self.vehicle.hover_thrust_n / 4, self.vehicle.thrust_min_n, self.vehicle.thrust_max_n)
        self.actor = Actor(hover_z, cfg.init_log_std, obs_size=self.env_cfg.obs_size)
        self.critic = Critic(obs_size=self.env_cfg.obs_size)
        if cfg.init_from:
            self._init_from(Path(cfg.init_from))
        if not cfg.learn_log_std:
            self.actor.log_std.requires_grad_(False)

    def _init_from(self, path: Path) -> None:
        """Start from the networks of another run's ``checkpoint.pt`` (a fine-tuning stage); the actor's
        ``log_std`` is reset to ``init_log_std``."""
        ck = read_initial_networks(path)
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
            "env_plant": self.env.plant, "env_prev_applied": self.env.prev_applied, "env_gravity": self.env.gravity,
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
        if "env_gravity" in ck:
            self.env.gravity = ck["env_gravity"]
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
        return write_checkpoint(self.state_dict(), self.out / "checkpoint.pt")

    @classmethod
    def resume(cls, folder: Path, progress: bool = True, command: str = "") -> "Trainer":
        ck = read_checkpoint(folder)
        trainer = cls(EnvConfig(**ck["env_cfg"]), TrainConfig(**ck["train_cfg"]), ck["seed"], folder,
                      command or ck.get("command", ""), progress)
        trainer.load_state_dict(ck)
        return trainer

    # ------------------------------------------------------------ one iteration
    def collect(self) -> tuple[dict, dict]:
        """One segment of the behaviour policy (and the episodes that ended in it); the environment goes
        on from where it stopped."""
        cfg = self.cfg
        seg, stats, self.obs = collect_segment(self.actor, self.env, self.obs, self.sample_gen,
                                               cfg.rollout_len, cfg.n_envs)
        self.env_steps += cfg.rollout_len * cfg.n_envs
        return seg, stats

    def learn(self) -> tuple[float, float]:
        """One learning step on the buffer; returns the mean actor and critic losses."""
        return update(self.actor, self.critic, self.opt_actor, self.opt_critic, self.buffer, self.cfg)

    def iterate(self) -> dict:
        """Collect, learn, evaluate when due; returns the iteration's log row (also appended to ``log``)."""
        t0 = time.perf_counter()
        seg, stats = self.collect()
        self.buffer = keep_recent(self.buffer, seg, self.cfg.buffer_segments)
        a_loss, c_loss = self.learn()
        self.iteration += 1
        row = {"iteration": self.iteration, "env_steps": self.env_steps, **episode_summary(stats),
               "eval_success": float("nan"), "eval_return": float("nan"), "eval_contact_error_cm": float("nan"),
               "eval_success_by_incline": "", "actor_loss": a_loss, "critic_loss": c_loss, "std": float(self.actor.std().detach().mean())}
        if self.iteration % self.cfg.eval_every == 0:
            row.update(self._evaluate_held_out())
        elapsed = time.perf_counter() - t0
        self.wall_s += elapsed
        row["wall_s"] = self.wall_s
        row["steps_per_s"] = self.cfg.rollout_len * self.cfg.n_envs / elapsed
        self.log.append(row)
        return row

    def _evaluate_held_out(self) -> dict:
        """The evaluation columns of the log row; a new best success rate is exported as
        ``policy_best.npz``."""
        ev = evaluate(self.actor, self.vehicle, self.env_cfg, self._eval_states, plant=self._eval_plant,
                      gravity=self._eval_gravity)
        if ev["success"] > self.best_eval and self.out is not None:
            self.best_eval = ev["success"]
            self.export(self.out / "policy_best.npz", {"eval": ev})
        by_incline = " ".join(f"{a:g}:{r:.3f}" for a, r in ev.get("success_by_incline", {}).items())
        return {"eval_success": ev["success"], "eval_return": ev["return"],
                "eval_contact_error_cm": ev["contact_error_cm"], "eval_success_by_incline": by_incline}

    # ------------------------------------------------------------ outputs
    def metadata(self, extra: dict | None = None) -> dict:
        last_eval = evaluated_rows(self.log)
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
        return save_actor(path, self.actor, self.metadata(extra))

    def write_log(self) -> None:
        if self.out is None:
            return
        write_log_csv(self.log, self.out / "log.csv")
        plot_learning_curve(self.log, self.out / "learning_curve.png")

    def run(self, total_steps: int) -> int:
        """Train until ``total_steps`` vehicle-steps; returns the CLI exit status."""
        from tqdm import tqdm
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "config.toml").write_text(dump_config(self.env_cfg, self.cfg))
        n_iters = int(math.ceil(total_steps / (self.cfg.rollout_len * self.cfg.n_envs)))
        bar = tqdm(total=n_iters, initial=min(self.iteration, n_iters), desc="train", unit="it",
                   disable=not self.progress, file=sys.stderr)
        try:
            self._iterate_until(n_iters, bar)
        except KeyboardInterrupt:
            bar.close()
            self._save_outputs()
            sys.stderr.write(f"perchbench: interrupted; checkpoint saved in {self.out} (continue with --resume)\n")
            return 130
        bar.close()
        self._save_outputs()
        return 0

    def _iterate_until(self, n_iters: int, bar) -> None:
        """Iterate up to iteration ``n_iters``, showing progress on ``bar``; checkpoint and log every
        ``checkpoint_every`` iterations."""
        last_eval = None
        while self.iteration < n_iters:
            row = self.iterate()
            if not math.isnan(row["eval_success"]):
                last_eval = row["eval_success"]
            bar.update(1)
            bar.set_postfix_str(_progress_text(row, last_eval))
            if self.iteration % self.cfg.checkpoint_every == 0:
                self.save_checkpoint()
                self.write_log()

    def _save_outputs(self) -> None:
        """Checkpoint, log, learning curve and ``policy.npz`` (the actor as it is now)."""
        self.save_checkpoint()
        self.write_log()
        if self.out is not None:
            self.export(self.out / "policy.npz")


def _progress_text(row: dict, last_eval: float | None) -> str:
    return (f"{row['steps_per_s'] / 1e3:.0f}k steps/s  return {row['train_return']:.2f}  "
            f"success {row['train_success'] * 100:.0f}%  eval "
            f"{'-' if last_eval is None else f'{last_eval * 100:.0f}%'}")


def main(config: str | None, seed: int, steps: int | None, out: Path | None, resume: Path | None,
         command: str = "", progress: bool = True) -> int:
    """Entry point of ``perchbench train``."""
    if resume is not None:
        trainer = Trainer.resume(resume, progress, command)
        total = steps if steps is not None else trainer.cfg.total_steps
        print(f"resuming {resume} at iteration {trainer.iteration} ({trainer.env_steps} vehicle-steps)")
    else:
        env_cfg, train_cfg, _ = load_config(config)
        trainer = Trainer(env_cfg, train_cfg, seed, _new_run_folder(out), command, progress)
        total = steps if steps is not None else train_cfg.total_steps
    status = trainer.run(total)
    if status == 0:
        last = evaluated_rows(trainer.log)
        msg = f"; held-out success {last[-1]['eval_success'] * 100:.1f} %" if last else ""
        print(f"trained {trainer.env_steps} vehicle-steps in {trainer.wall_s:.0f} s{msg}; outputs in {trainer.out}")
    return status


def _new_run_folder(out: Path | None) -> Path:
    """``out`` (default ``runs/<UTC time stamp>-train``), checked before any work: a usable folder that
    holds no training run yet."""
    if out is None:
        from datetime import datetime, timezone
        out = Path("runs") / f"{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')}-train"
    check_output_folder(out, force=True)  # a file, a name too long, no permission: before any work
    if (out / "checkpoint.pt").exists():
        raise UserInputError(f"{out} already holds a training run; continue it with --resume {out} or choose another --out")
    return out
