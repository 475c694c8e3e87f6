"""Gymnasium wrappers of the perching environment: ``perchbench/Perch-v0`` and a vector env.

Importing this module registers the id, so either of::

    import perchbench.learning.gym_env  # noqa: F401
    env = gymnasium.make("perchbench/Perch-v0")
    env = gymnasium.make("perchbench.learning.gym_env:perchbench/Perch-v0")   # imports the module itself
    envs = gymnasium.make_vec("perchbench/Perch-v0", num_envs=1024, vectorization_mode="vector_entry_point")

works. It is exactly the training task of :mod:`perchbench.learning.env`: observation (18,) float32, the
same reward and episode ends. The action is the squashed value ``u = tanh(z)`` in ``[-1, 1]^4`` (what
Stable-Baselines3 and most agents expect): motor thrust ``T_i = T_min + (u_i + 1) / 2 (T_max - T_min)``.
``terminated`` at contact, floor, leaving the box or spinning up; ``truncated`` at the time limit.
``info`` carries ``outcome`` (one of ``OUTCOMES``) and ``is_success`` (a contact meeting the success
criteria). The vector env resets finished vehicles in the same step (``AutoresetMode.SAME_STEP``); the
last observation of a finished episode is in ``info["final_obs"]``.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from perchbench.learning.env import ACT_SIZE, OBS_SIZE, OUTCOMES, EnvConfig, PerchEnv
from perchbench.problem.vehicle import load_vehicle

ENV_ID = "perchbench/Perch-v0"
TIMEOUT = OUTCOMES.index("timeout")


def _z_from_u(action) -> torch.Tensor:
    u = np.clip(np.asarray(action, dtype=np.float64), -1 + 1e-6, 1 - 1e-6)
    return torch.as_tensor(np.arctanh(u), dtype=torch.float32).reshape(-1, ACT_SIZE)


class PerchGymEnv(gymnasium.Env):
    """One vehicle (``perchbench/Perch-v0``)."""

    metadata = {"render_modes": []}

    def __init__(self, vehicle: str = "default", config: dict | None = None):
        self.vehicle = load_vehicle(vehicle)
        self.config = EnvConfig.from_dict(config)
        self.observation_space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (ACT_SIZE,), np.float32)
        self._env = PerchEnv(self.vehicle, 1, self.config, seed=0)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.generator.manual_seed(int(seed))
        obs = self._env.reset()
        return obs[0].numpy().astype(np.float32), {}

    def step(self, action):
        x, t = self._env.state, self._env.t
        x_new, r, outcome, success = self._env.transition(x, _z_from_u(action), t)
        self._env.state, self._env.t = x_new, t + self.config.dt_s
        oc = int(outcome[0])
        obs = self._env.observe()[0].numpy().astype(np.float32)
        info = {"outcome": OUTCOMES[oc], "is_success": bool(success[0])}
        return obs, float(r[0]), oc > 0 and oc != TIMEOUT, oc == TIMEOUT, info


class PerchVectorEnv(VectorEnv):
    """``num_envs`` vehicles in one batched torch environment (same-step autoreset)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 16, vehicle: str = "default", config: dict | None = None):
        self.num_envs = int(num_envs)
        self.vehicle = load_vehicle(vehicle)
        self.config = EnvConfig.from_dict(config)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (ACT_SIZE,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.num_envs, OBS_SIZE), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.num_envs, ACT_SIZE), np.float32)
        self._env = PerchEnv(self.vehicle, self.num_envs, self.config, seed=0)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._env.generator.manual_seed(int(seed if np.isscalar(seed) else seed[0]))
        return self._env.reset().numpy().astype(np.float32), {}

    def step(self, actions):
        obs, r, done, info = self._env.step(_z_from_u(actions))
        oc = info["outcome"].numpy()
        terminated = (oc > 0) & (oc != TIMEOUT)
        truncated = oc == TIMEOUT
        out_info = {"outcome": oc, "is_success": info["success"].numpy(),
                    "final_obs": info["final_obs"].numpy().astype(np.float32)}
        return obs.numpy().astype(np.float32), r.numpy().astype(np.float64), terminated, truncated, out_info


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="perchbench.learning.gym_env:PerchGymEnv",
                       vector_entry_point="perchbench.learning.gym_env:PerchVectorEnv",
                       max_episode_steps=None)
