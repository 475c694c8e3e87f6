"""Reinforcement learning for perching: the paper's actor-critic with a V-trace critic and a
hinge-loss actor (Section II-C), trained in a batched environment on the model of :mod:`perchbench.model`.

One concept per module:

* :mod:`perchbench.learning.env`: the batched environment (observation, action, reward, episode ends,
  domain randomisation) around the compiled transition;
* :mod:`perchbench.learning.env_kernel`: the transition's named parameters and compiled kernel;
* :mod:`perchbench.learning.gym_env`: Gymnasium ``perchbench/Perch-v0`` and a vector env;
* :mod:`perchbench.learning.networks`: actor and critic MLPs;
* :mod:`perchbench.learning.vtrace`: V-trace targets, the paper's advantage recursion, the hinge loss;
* :mod:`perchbench.learning.ppo`: GAE and PPO's clipped surrogate (the baseline, ``algorithm = "ppo"``);
* :mod:`perchbench.learning.train_config`: the training configuration (``train.toml``);
* :mod:`perchbench.learning.rollout_buffer`: collecting rollout segments;
* :mod:`perchbench.learning.update`: the learning update (advantages, losses, gradient steps);
* :mod:`perchbench.learning.evaluation`: held-out evaluation launches and plants;
* :mod:`perchbench.learning.train_files`: the log, learning curve and checkpoint files;
* :mod:`perchbench.learning.train`: the training loop (``perchbench train``);
* :mod:`perchbench.learning.policy_file`: the shipped ``.npz`` policy with its metadata (no torch);
* :mod:`perchbench.learning.numpy_policy`: the actor's forward pass in numpy (no torch).

Everything but ``policy_file`` and ``numpy_policy`` needs the optional ``train`` extra (torch,
gymnasium). How it works and the measured figures: ``docs/rl.md``.
"""
