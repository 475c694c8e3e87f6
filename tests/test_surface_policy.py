"""The surface-conditioned policy: its environment against the world's physics turned into a surface's
frame, its launches and held-out evaluation, its policy file, and the ``rl`` planner and ``policy``
tracker flying it (plans re-simulated in the world, a problem turned about z, the refusals)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from perchbench.errors import UserInputError
from perchbench.learning.env import EnvConfig, PerchEnv
from perchbench.learning.evaluation import eval_gravity, eval_inclines, eval_states
from perchbench.learning.policy_file import load_policy
from perchbench.model import State, step
from perchbench.problem.launches import load_launch_set
from perchbench.problem.surface import Surface, load_surface
from perchbench.problem.vehicle import load_vehicle
from perchbench.rotations import project_to_so3

torch.set_num_threads(1)
VEHICLE = load_vehicle("default")
CONDITIONED = {"incline_range_deg": [0.0, 180.0], "floor_z": -2.5}


def _frame_states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rot = project_to_so3(np.eye(3) + 0.3 * rng.normal(size=(n, 3, 3)))
    return np.concatenate([rng.normal(size=(n, 3)) * 0.3 - [1, 0, 0], rng.normal(size=(n, 3)) * 0.3,
                           rot.reshape(n, 9), rng.normal(size=(n, 3)), rng.uniform(0.5, 1.5, (n, 4)) * 0.4], axis=1)


def test_a_step_in_a_surface_frame_is_the_world_step_turned_into_it():
    """The env's step of a state in the frame of a surface at incline i, with gravity -g R_S^T e_z, equals
    perchbench.model.step in the world of the state turned back, turned into the frame again (1e-10)."""
    env = PerchEnv(VEHICLE, 12, EnvConfig.from_dict(CONDITIONED), seed=0, dtype=torch.float64)
    inclines = np.linspace(0.0, 180.0, 12)
    x = _frame_states(12, 1)
    gravity = env.surface_gravity(inclines)
    z = torch.tensor(np.random.default_rng(2).normal(size=(12, 4)))
    x_new = env.transition_full(torch.tensor(x), z, torch.zeros(12), gravity=gravity)[0].numpy()
    command = VEHICLE.thrust_min_n + 0.5 * (np.tanh(z.numpy()) + 1) * (VEHICLE.thrust_max_n - VEHICLE.thrust_min_n)
    for i, incline in enumerate(inclines):
        surface = Surface(incline_deg=float(incline))
        np.testing.assert_allclose(gravity[i], surface.frame.T @ VEHICLE.gravity_vector, atol=1e-14)
        world = surface.from_frame(x[i:i + 1], np.zeros(3))
        ref = surface.to_frame(step(VEHICLE, State(world), command[i:i + 1], 0.01, "rk4").array, np.zeros(3))[0]
        assert np.max(np.abs(ref - x_new[i])) < 1e-10, incline


def test_the_observation_ends_with_world_up_in_the_frame_and_the_floor_follows_it():
    env = PerchEnv(VEHICLE, 256, EnvConfig.from_dict(CONDITIONED), seed=4)
    obs = env.reset().double().numpy()
    assert obs.shape == (256, 21)
    up = obs[:, 18:]
    np.testing.assert_allclose(up, -env.gravity.numpy() / np.linalg.norm(VEHICLE.gravity_vector), atol=1e-7)
    inclines = np.degrees(np.arccos(np.clip(-up[:, 0], -1, 1)))
    assert inclines.min() < 10 and inclines.max() > 170  # drawn over the whole range
    # the launch attitude is the world's near-hover one: its thrust axis within tilt_max of up
    thrust_axis = env.state.numpy()[:, 6:15].reshape(-1, 3, 3)[:, :, 2]
    assert np.degrees(np.arccos(np.clip((thrust_axis * up).sum(1), -1, 1))).max() <= 7.0 + 1e-6
    # free fall in a floor's frame (up = -x) is a fall towards +x, onto the surface: a contact, not the floor
    x = np.zeros((1, 22))
    x[0, 0] = -0.2
    x[0, 6:15] = np.eye(3).reshape(9)
    floor = env.surface_gravity([0.0])
    zero = torch.full((1, 4), -20.0, dtype=torch.float64)
    code = None
    for _ in range(40):
        x_t, _, code, _ = env.transition(torch.tensor(x), zero, torch.zeros(1), gravity=floor)
        x = x_t.numpy()
        if int(code[0]):
            break
    assert int(code[0]) == 1  # contact


def test_a_wall_env_draws_and_steps_as_before_surfaces():
    """Without an incline range the env's launches take eight draws each, its gravity is the model's and
    its observation 18 numbers (the wall policies' environment is unchanged)."""
    env = PerchEnv(VEHICLE, 8, EnvConfig(), seed=0)
    assert env.reset().shape == (8, 18) and env._launch_uniforms(3).shape == (3, 8)
    np.testing.assert_array_equal(env.gravity.numpy(), np.tile(VEHICLE.gravity_vector, (8, 1)))


def test_held_out_launches_of_a_conditioned_env_are_the_paper_set_on_each_incline():
    cfg = EnvConfig.from_dict(CONDITIONED)
    np.testing.assert_array_equal(eval_inclines(cfg), [0, 30, 60, 90, 120, 150, 180])
    states = eval_states(cfg, VEHICLE, 14, 1000).numpy()
    gravity = eval_gravity(cfg, VEHICLE, 14)
    for j, incline in enumerate(eval_inclines(cfg)):
        surface = Surface("s", incline_deg=float(incline), floor_below_perch_m=2.5)
        world = load_launch_set("paper").on_surface(surface).generate(14, 1000)
        for i in (j, j + 7):
            back = surface.from_frame(states[i:i + 1], np.zeros(3))[0]
            np.testing.assert_allclose(back[0:3], world[i].position_m, atol=1e-12)
            np.testing.assert_allclose(back[6:15], world[i].rotation.reshape(9), atol=1e-12)
            np.testing.assert_allclose(gravity[i], surface.frame.T @ VEHICLE.gravity_vector, atol=1e-14)


def test_bad_incline_ranges_are_one_line_errors():
    for bad in ([10.0], [100.0, 20.0], [0.0, 200.0]):
        with pytest.raises(UserInputError, match=r"incline_range_deg must be \[\] \(the wall\) or \[low, high\]"):
            EnvConfig.from_dict({"incline_range_deg": bad})


def test_a_short_conditioned_training_writes_a_policy_the_planner_flies(tmp_path):
    """Two iterations of train_surfaces.toml (a small batch): the policy file holds 21 inputs and the
    training range; the log names the held-out success per incline; the rl planner loads it as its
    surface policy and refuses an incline outside the range in one line."""
    from perchbench.learning.train import Trainer
    from perchbench.learning.train_config import load_config
    from perchbench.planners.rl import RLPlanner

    env_cfg, train_cfg, _ = load_config("perchbench/learning/train_surfaces.toml")
    env_cfg.incline_range_deg = [30.0, 120.0]
    train_cfg.n_envs, train_cfg.rollout_len, train_cfg.eval_n, train_cfg.eval_every = 64, 8, 14, 1
    train_cfg.threads = 1
    trainer = Trainer(env_cfg, train_cfg, seed=0, out=tmp_path, progress=False)
    rows = [trainer.iterate() for _ in range(2)]
    assert rows[-1]["eval_success_by_incline"].split()[0].startswith("30:")
    path = trainer.export(tmp_path / "p.npz", {})
    policy = load_policy(path)
    assert policy.weights[0][0].shape[1] == 21 and policy.incline_range_deg == (30.0, 120.0)
    assert json.loads(str(np.load(path)["metadata"]))["obs_size"] == 21
    target = load_launch_set("paper").on_surface(load_surface("incline-60")).target
    RLPlanner(VEHICLE, target, {"surface_policy": str(path)}).setup()
    with pytest.raises(UserInputError, match=r"^planner 'rl': surface_policy '.*' was trained for inclines 30 to 120 "
                                             r"deg; surface 'floor' has incline 0 deg$"):
        RLPlanner(VEHICLE, load_launch_set("paper").on_surface(load_surface("floor")).target,
                  {"surface_policy": str(path)})


def test_a_wall_policy_off_the_wall_is_refused_in_one_line():
    from perchbench.planners.rl import RLPlanner

    target = load_launch_set("paper").on_surface(load_surface("incline-30")).target
    with pytest.raises(UserInputError, match=r"^planner 'rl': surface_policy 'randomized' was trained on the wall "
                                             r"\(incline 90 deg\) only; surface 'incline-30' has incline 30 deg"):
        RLPlanner(VEHICLE, target, {"surface_policy": "randomized"})


@pytest.mark.parametrize("surface", ["floor", "incline-60", "overhang-120"])
def test_the_shipped_surface_policy_plans_are_flights_of_the_world_model(surface):
    """Plans of the rl planner off the wall (rolled out in the surface's frame, turned back): their
    knots are the world model's flight under the same motor commands with world gravity (1e-9 m), and
    they end on the surface, the thrust axis's pitch within the planner's criterion of the normal."""
    from perchbench.planners.rl import RLPlanner
    from perchbench.planning import PlanFailed

    ls = load_launch_set("paper").on_surface(load_surface(surface))
    planner = RLPlanner(VEHICLE, ls.target, {"fallback_policy": "none"})
    planner.setup()
    planned = 0
    perch = np.asarray(ls.target.point_m, dtype=float)
    for launch in ls.generate(6, 11):
        x0 = launch.state(VEHICLE)
        outcome, _, rollout = planner._rollout_one(planner._in_frame(x0), perch)
        if rollout is None:
            continue
        states = load_surface(surface).from_frame(rollout.states, perch)
        np.testing.assert_allclose(states[0], x0, atol=1e-12)
        x = states[0:1]
        for k in range(rollout.k_cross):
            x = step(VEHICLE, State(x), rollout.commands[k][None], planner._compiled.dt, "rk4").array
            assert np.max(np.abs(x[0, 0:6] - states[k + 1, 0:6])) < 1e-9
        try:
            plan = planner.plan(launch)
        except PlanFailed:
            continue
        planned += 1
        end = plan.sample(np.array([plan.duration]))
        assert abs(ls.target.distance_m(end.position_m[0])) < 1e-9
        b = plan.knot_attitude[-1][:, 2]  # the planner's pitch criterion, read in the surface's frame
        pitch = np.degrees(np.arctan2(b @ ls.target.normal, b @ ls.target.surface.tangent_v))
        assert abs(pitch - 90.0) <= 10.0
    assert planned >= 3  # of 6 (the policy plans 94-100 % of held-out launches on these surfaces)
