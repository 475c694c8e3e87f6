"""Reinforcement learning for perching (issue 3): the paper's actor-critic with a V-trace critic and a
hinge-loss actor (Section II-C), trained in a batched torch copy of :mod:`perchbench.dynamics`.

One concept per module:

* :mod:`perchbench.learning.env`: the batched torch environment (observation, action, reward, episode ends);
* :mod:`perchbench.learning.gym_env`: Gymnasium ``perchbench/Perch-v0`` and a vector env;
* :mod:`perchbench.learning.networks`: actor and critic MLPs;
* :mod:`perchbench.learning.vtrace`: V-trace targets, the paper's advantage recursion, the hinge loss;
* :mod:`perchbench.learning.ppo`: GAE and PPO's clipped surrogate (the baseline, ``algorithm = "ppo"``);
* :mod:`perchbench.learning.train`: the training loop (``perchbench train``);
* :mod:`perchbench.learning.policy_file`: the shipped ``.npz`` policy with its metadata (no torch);
* :mod:`perchbench.learning.numpy_policy`: the actor's forward pass in numpy (no torch).

Everything but ``policy_file`` and ``numpy_policy`` needs the optional ``train`` extra (torch,
gymnasium). How it works and the measured figures: ``docs/rl.md``.
"""
