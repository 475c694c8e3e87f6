"""The actor's deterministic forward pass in numpy (no torch import), for planning and the policy tracker.

It uses the task's observation (:func:`perchbench.problem.task.observation`) and the tanh-squashed action mapped
into the motor limits and :mod:`perchbench.learning.networks` (three linear layers with ReLU between them);
``tests/test_learning_env.py`` checks numpy against torch to 1e-6.
"""

from __future__ import annotations

import numpy as np

from perchbench.problem.task import observation, thrust_from_action


class NumpyPolicy:
    """Deterministic actor: ``mean z = W3 relu(W2 relu(W1 obs + b1) + b2) + b3``.

    Args:
        weights: list of (W, b) with W of shape (out, in), as ``torch.nn.Linear`` stores them.
    """

    def __init__(self, weights: list[tuple[np.ndarray, np.ndarray]]):
        self.weights = [(np.ascontiguousarray(w, dtype=float).T.copy(), np.asarray(b, dtype=float))
                        for w, b in weights]

    def mean_action(self, obs: np.ndarray) -> np.ndarray:
        """Pre-squash action z (N, 4) for observations (N, obs_size)."""
        h = np.asarray(obs, dtype=float)
        last = len(self.weights) - 1
        for i, (wt, b) in enumerate(self.weights):
            h = h @ wt + b
            if i < last:
                h = np.maximum(h, 0.0)
        return h

    @property
    def obs_size(self) -> int:
        """The observation size the first layer takes (18, or 21 for a surface-conditioned policy)."""
        return int(self.weights[0][0].shape[0])

    def thrust(self, state: np.ndarray, perch_point: np.ndarray, thrust_min: float, thrust_max: float,
               condition: np.ndarray | None = None) -> np.ndarray:
        """Motor thrusts (N, 4) the policy commands in the flat states (N, 22); a surface-conditioned policy
        also observes ``condition`` (3,): world up in the frame of those states."""
        obs = observation(state, perch_point)
        if self.obs_size > obs.shape[1]:
            obs = np.concatenate([obs, np.broadcast_to(np.asarray(condition, dtype=float), (len(obs), 3))], axis=1)
        return thrust_from_action(self.mean_action(obs), thrust_min, thrust_max)
