"""Domain randomisation and the smoothness terms of the training environment: the randomised plant against
the core physics (perchbench.model) on vehicles built from the sampled parameters, the sampling's seeds
and ranges, and the reward terms."""

import numpy as np
import pytest
import torch

from perchbench.model import State, step
from perchbench.errors import UserInputError
from perchbench.learning.env import PLANT_RANGES, EnvConfig, PerchEnv
from perchbench.learning.train import eval_plants
from perchbench.rotations import project_to_so3
from perchbench.problem.vehicle import load_vehicle

torch.set_num_threads(1)

RANGES = {"domain_randomization": True, "mass_scale_range": [0.9, 1.25], "inertia_scale_range": [0.8, 1.4],
          "motor_time_constant_range_s": [0.0, 0.04], "actuation_delay_range_s": [0.0, 0.01],
          "thrust_scale_range": [0.9, 1.1]}


def _states(n, seed, hover):
    rng = np.random.default_rng(seed)
    rot = project_to_so3(np.eye(3) + 0.3 * rng.normal(size=(n, 3, 3)))
    x = np.concatenate([rng.normal(size=(n, 3)) * 0.3 - [1, 0, 0], rng.normal(size=(n, 3)) * 0.3, rot.reshape(n, 9),
                        rng.normal(size=(n, 3)), rng.uniform(0.5, 1.5, (n, 4)) * hover], axis=1)
    return x, rng


def test_randomised_transition_matches_core_dynamics_on_the_sampled_vehicles():
    """Each vehicle's step equals perchbench.model.step on Vehicle.scaled(mass, inertia, motor lag) with
    thrust_scale * command, the previous thrust held for the delay and the new one after (two RK4 steps), to
    1e-10 in float64; the thrust it reports as applied is thrust_scale * command."""
    vehicle = load_vehicle("default")
    cfg = EnvConfig.from_dict(RANGES)
    env = PerchEnv(vehicle, 64, cfg, seed=3, dtype=torch.float64)
    plant = env.sample_plant(64)
    x, rng = _states(64, 1, vehicle.hover_thrust_n / 4)
    z = torch.tensor(rng.normal(size=(64, 4)))
    prev = torch.tensor(rng.uniform(1.0, 5.0, (64, 4)))
    x_new, _, _, _, applied = env.transition_full(torch.tensor(x), z, torch.zeros(64), plant, prev)
    command = vehicle.thrust_min_n + 0.5 * (np.tanh(z.numpy()) + 1) * (vehicle.thrust_max_n - vehicle.thrust_min_n)
    p = plant.numpy()
    np.testing.assert_allclose(applied.numpy(), p[:, 4:5] * command, rtol=1e-14)
    for i in range(64):
        veh = vehicle.scaled(mass_scale=p[i, 0], inertia_scale=p[i, 1], motor_time_constant_s=p[i, 2])
        xi = State(x[i:i + 1].copy())
        if p[i, 3] > 0:
            xi = step(veh, xi, prev.numpy()[i:i + 1], p[i, 3], "rk4")
        ref = step(veh, xi, p[i, 4] * command[i:i + 1], cfg.dt_s - p[i, 3], "rk4").array[0]
        assert np.max(np.abs(ref - x_new.numpy()[i])) < 1e-10, i


@pytest.mark.slow
def test_plants_are_seeded_and_honour_the_ranges():
    """Statistical test on 20 000 draws: every column stays in its range and is uniform there (mean and SD
    of a uniform variable within 4 standard errors); the same seed gives the same plants, another seed others;
    the nominal environment draws none (its random stream is the one without randomisation)."""
    vehicle = load_vehicle("default")
    cfg = EnvConfig.from_dict(RANGES)
    n = 20000
    a = PerchEnv(vehicle, n, cfg, seed=11).reset() is not None
    env_a, env_b, env_c = (PerchEnv(vehicle, n, cfg, seed=s) for s in (11, 11, 12))
    for e in (env_a, env_b, env_c):
        e.reset()
    assert a and torch.equal(env_a.plant, env_b.plant) and not torch.equal(env_a.plant, env_c.plant)
    p = env_a.plant.numpy()
    # motor lags below dt / 2 fly as ideal motors: that share of the draws is 0, the rest uniform above
    lag = p[:, 2]
    share = (0.5 * cfg.dt_s - RANGES["motor_time_constant_range_s"][0]) / np.diff(RANGES["motor_time_constant_range_s"])[0]
    assert abs(np.mean(lag == 0) - share) < 4 * np.sqrt(share * (1 - share) / n)
    assert lag[lag > 0].min() >= 0.5 * cfg.dt_s
    for col, key in enumerate(PLANT_RANGES):
        lo, hi = RANGES[key]
        values = p[:, col]
        if key == "motor_time_constant_range_s":  # the lags that stay lags: uniform on [dt / 2, high]
            values, lo = values[values > 0], 0.5 * cfg.dt_s
        assert values.min() >= lo and values.max() <= hi
        mean_se = (hi - lo) / np.sqrt(12 * values.size)
        assert abs(values.mean() - (lo + hi) / 2) < 4 * mean_se
        assert abs(values.std() - (hi - lo) / np.sqrt(12)) < 0.02 * (hi - lo)
    # motors start at each plant's hover thrust, which is also what it received before launch
    np.testing.assert_allclose(env_a.state[:, 18].double().numpy(), p[:, 0] * vehicle.hover_thrust_n / 4, rtol=1e-6)
    np.testing.assert_allclose(env_a.prev_applied[:, 0].numpy(), p[:, 0] * vehicle.hover_thrust_n / 4)
    # finished episodes draw a new plant
    before = env_a.plant.clone()
    env_a.state[:5, 2] = -10.0  # below the floor: these episodes end in the next step
    env_a.step(torch.zeros(n, 4))
    assert not torch.equal(env_a.plant[:5], before[:5]) and torch.equal(env_a.plant[5:], before[5:])
    nominal = PerchEnv(vehicle, 8, EnvConfig(), seed=11)
    nominal.reset()
    assert torch.equal(nominal.plant, nominal.nominal_plant(8))
    again = PerchEnv(vehicle, 8, EnvConfig(), seed=11)
    assert torch.equal(again.reset(), nominal.observe())
    # held-out plants: fixed by the evaluation seed, none without randomisation
    assert torch.equal(eval_plants(cfg, vehicle, 50, 1000), eval_plants(cfg, vehicle, 50, 1000))
    assert eval_plants(EnvConfig(), vehicle, 50, 1000) is None


def test_smoothness_terms_of_the_reward():
    """w_action_rate charges |du| / span against the thrust applied last step, w_body_rate dt |Omega'| / 10."""
    vehicle = load_vehicle("default")
    x, rng = _states(32, 5, vehicle.hover_thrust_n / 4)
    z = torch.tensor(rng.normal(size=(32, 4)))
    prev = torch.tensor(rng.uniform(1.0, 5.0, (32, 4)))
    rewards = {}
    for name, extra in (("plain", {}), ("smooth", {"w_action_rate": 0.3, "w_body_rate": 2.0})):
        env = PerchEnv(vehicle, 32, EnvConfig.from_dict(extra), dtype=torch.float64)
        rewards[name, "numba"] = env.transition_full(torch.tensor(x), z, torch.zeros(32), None, prev)
    x_new, _, _, _, applied = rewards["plain", "numba"]
    span = vehicle.thrust_max_n - vehicle.thrust_min_n
    expected = (0.3 * np.linalg.norm((applied.numpy() - prev.numpy()) / span, axis=1)
                + 0.01 * 2.0 * np.linalg.norm(x_new.numpy()[:, 15:18], axis=1) / 10)
    np.testing.assert_allclose(rewards["plain", "numba"][1].numpy() - rewards["smooth", "numba"][1].numpy(), expected,
                               atol=1e-12)


def test_success_bonus_is_paid_exactly_on_contacts_that_meet_the_criteria():
    """success_bonus adds itself to the reward of the steps whose contact the task rules judge a success and
    to no other step; states just before the wall, pitched from 0 to 90 degrees, give both kinds."""
    vehicle = load_vehicle("default")
    n = 40
    pitch = np.radians(np.linspace(0.0, 90.0, n))
    rot = np.zeros((n, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = (np.cos(pitch), -np.sin(pitch), 1.0,
                                                                            np.sin(pitch), np.cos(pitch))  # b_z -> -x
    x = np.zeros((n, 22))
    x[:, 0], x[:, 3] = -0.004, 1.0                     # 4 mm before the wall at 1 m/s: crosses in this step
    x[:, 6:15] = rot.reshape(n, 9)
    x[:, 18:22] = vehicle.hover_thrust_n / 4
    z = torch.zeros(n, 4, dtype=torch.float64)
    out = {}
    for bonus in (0.0, 7.5):
        env = PerchEnv(vehicle, n, EnvConfig.from_dict({"success_bonus": bonus}), dtype=torch.float64)
        out[bonus] = env.transition_full(torch.tensor(x), z, torch.zeros(n, dtype=torch.float64))
    success = out[0.0][3].numpy().astype(bool)
    assert 0 < success.sum() < n                      # some contacts pitched too little, some perched
    np.testing.assert_array_equal(out[7.5][3].numpy(), out[0.0][3].numpy())
    np.testing.assert_allclose(out[7.5][1].numpy() - out[0.0][1].numpy(), 7.5 * success, atol=1e-12)


@pytest.mark.parametrize("key, value, needle", [
    ("mass_scale_range", [0.0, 1.2], "mass_scale_range must be"),
    ("inertia_scale_range", [1.3, 1.1], "low <= high"),
    ("actuation_delay_range_s", [0.0, 0.02], "at most one control period"),
    ("w_action_rate", -1.0, "w_action_rate must be >= 0"),
    ("success_bonus", -1.0, "success_bonus must be >= 0"),
])
def test_bad_ranges_are_one_line_errors(key, value, needle):
    with pytest.raises(UserInputError, match=needle):
        EnvConfig.from_dict({key: value})


def _tiny(**kw):
    from perchbench.learning.train import TrainConfig
    base = dict(n_envs=64, rollout_len=8, buffer_segments=2, epochs=1, minibatches=2, eval_every=2, eval_n=16,
                checkpoint_every=1000)
    base.update(kw)
    return TrainConfig(**base)


WALL_COLUMNS = ("wall_s", "steps_per_s")


@pytest.mark.slow
def test_a_short_randomised_training_run_repeats_bit_for_bit(tmp_path):
    """The same config, seed and thread count give the same log (apart from wall-time columns) and the same
    networks; a checkpoint taken half-way resumes to the same run (the plants and the thrust held are part of
    the checkpoint)."""
    from perchbench.learning.train import Trainer

    env_cfg = EnvConfig.from_dict({**RANGES, "w_action_rate": 0.01, "w_body_rate": 0.5})
    runs = []
    for _ in range(2):
        trainer = Trainer(env_cfg, _tiny(), seed=9, out=None, progress=False)
        for _ in range(4):
            trainer.iterate()
        runs.append(trainer)
    a, b = runs
    strip = lambda log: [{k: None if v != v else v for k, v in row.items() if k not in WALL_COLUMNS}  # noqa: E731
                         for row in log]  # NaN (no episode ended, no evaluation) compares equal as None
    assert strip(a.log) == strip(b.log)
    assert not np.isnan(a.log[1]["eval_success"])  # the held-out evaluation ran (on randomised plants)
    for p, q in zip(a.actor.parameters(), b.actor.parameters()):
        assert torch.equal(p, q)
    half = Trainer(env_cfg, _tiny(), seed=9, out=tmp_path, progress=False)
    for _ in range(2):
        half.iterate()
    half.save_checkpoint()
    resumed = Trainer.resume(tmp_path, progress=False)
    for _ in range(2):
        resumed.iterate()
    assert strip(resumed.log) == strip(a.log)
    assert torch.equal(resumed.env.plant, a.env.plant) and torch.equal(resumed.env.prev_applied, a.env.prev_applied)
    other = Trainer(env_cfg, _tiny(), seed=10, out=None, progress=False)
    other.iterate()
    assert strip(other.log)[0] != strip(a.log)[0]


def test_action_limits_hold_the_command_before_the_plant():
    """With action limits the plant receives perchbench.planners.rl.limit_commands of the policy's thrusts (on the nominal
    model, the control period ahead), the same function the rl planner and the policy tracker apply; the rl
    planner takes a trained policy's limits as its own floor."""
    from perchbench.command_limits import PlanningLimits, limit_commands, tighter, trained_limits

    vehicle = load_vehicle("default")
    cfg = EnvConfig.from_dict({"action_thrust_margin": 0.1, "action_body_rate_max_radps": 8.0,
                               "action_angular_acceleration_max_radps2": 60.0})
    env = PerchEnv(vehicle, 48, cfg, dtype=torch.float64)
    x, rng = _states(48, 8, vehicle.hover_thrust_n / 4)
    x[:, 15:18] *= 4.0
    z = torch.tensor(rng.normal(scale=2.0, size=(48, 4)))
    x_new, _, _, _, applied = env.transition_full(torch.tensor(x), z, torch.zeros(48))
    command = vehicle.thrust_min_n + 0.5 * (np.tanh(z.numpy()) + 1) * (vehicle.thrust_max_n - vehicle.thrust_min_n)
    limits = trained_limits(cfg.to_dict())
    assert limits == PlanningLimits(0.1, 8.0, 60.0)
    held = limit_commands(vehicle, x, command, cfg.dt_s, limits)
    assert not np.allclose(held, command)
    np.testing.assert_allclose(applied.numpy(), held, atol=1e-12)
    ref = step(vehicle, State(x.copy()), held, cfg.dt_s, "rk4").array
    assert np.max(np.abs(ref - x_new.numpy())) < 1e-10
    assert tighter(PlanningLimits(0.0, 20.0, np.inf), limits) == limits


def test_the_robust_training_config_covers_the_mismatch_preset():
    """train_robust.toml loads, randomises, and its ranges contain every plant factor of `mismatch`."""
    from pathlib import Path

    import perchbench.learning.train as train_module
    from perchbench.learning.train import load_config
    from perchbench.problem.scenario import load_scenario

    env_cfg, _, _ = load_config(Path(train_module.__file__).with_name("train_robust.toml"))
    assert env_cfg.domain_randomization and env_cfg.has_action_limits
    mismatch = load_scenario("mismatch")
    for key, value in (("mass_scale_range", mismatch.mass_scale), ("inertia_scale_range", mismatch.inertia_scale),
                       ("motor_time_constant_range_s", mismatch.motor_time_constant_s),
                       ("actuation_delay_range_s", mismatch.actuation_delay_s),
                       ("thrust_scale_range", mismatch.thrust_scale)):
        lo, hi = getattr(env_cfg, key)
        assert lo <= value <= hi, key
