"""The torch perching environment, networks, policy files, checkpoints and a short training run."""

import json
import math
import warnings

import numpy as np
import pytest
import torch

from perchbench.model import State, step
from perchbench.errors import UserInputError
from perchbench.learning import env as tenv
from perchbench.problem import task
from perchbench.learning import numpy_policy as npol
from perchbench.learning.env import EnvConfig, PerchEnv
from perchbench.learning.networks import Actor
from perchbench.learning.policy_file import check_vehicle, load_policy, save_policy
from perchbench.learning.train import TrainConfig, Trainer, eval_states, evaluate
from perchbench.rotations import project_to_so3
from perchbench.problem.vehicle import load_vehicle

torch.set_num_threads(1)


def _random_states(n, seed):
    rng = np.random.default_rng(seed)
    rot = project_to_so3(rng.normal(size=(n, 3, 3)))
    return np.concatenate([rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rot.reshape(n, 9),
                           3 * rng.normal(size=(n, 3)), rng.uniform(0, 6.5, (n, 4))], axis=1), rng


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("motor_lag", [0.0, 0.03])
def test_compiled_transition_follows_the_model_and_the_task_rules(integrator, motor_lag):
    """The compiled transition on states that reach every outcome: next states are perchbench.model.step's
    (to 1e-10; a non-finite step keeps its state), outcomes those of perchbench.problem.task.classify_step (plus the
    time limit) and success that of perchbench.problem.task.judge_contact with the SuccessCriteria defaults, on the
    state interpolated to the wall."""
    from perchbench.metrics import SuccessCriteria

    vehicle = load_vehicle("default").scaled(motor_time_constant_s=motor_lag)
    cfg = EnvConfig(integrator=integrator)
    env = PerchEnv(vehicle, 1, cfg, dtype=torch.float64)
    x, rng = _random_states(4000, 5)
    x[:, 0] = rng.uniform(-0.02, 0.01, 4000)            # near the wall: contacts (and a few starting past it)
    x[:1000, 0] = rng.uniform(-1.5, -0.3, 1000)
    x[1000:1300, 2] = cfg.floor_z + rng.uniform(-0.01, 0.01, 300)   # floor
    x[1300:1500, 1] = rng.choice([-1, 1], 200) * (cfg.box_yz_max + rng.uniform(-0.01, 0.01, 200))  # box
    x[1500:1700, 15:18] *= 12                           # spin
    x[1700:1750, 3] = np.nan                            # non-finite: diverged, state kept
    good = slice(1750, 2000)                            # about to perch: successes
    x[good, 0:3] = np.c_[np.full(250, -0.005), rng.normal(0, 0.02, (250, 2))]
    x[good, 3:6] = np.c_[np.full(250, 1.0), rng.normal(0, 0.1, (250, 2))]
    x[good, 6:15] = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]).reshape(9)
    x[good, 15:18] = rng.normal(0, 0.5, (250, 3))
    t = rng.uniform(0, cfg.max_time_s, 4000)
    z = torch.tensor(rng.normal(size=(4000, 4)))
    x_new, reward, outcome, success = (a.numpy() for a in env.transition(torch.tensor(x), z, torch.tensor(t)))
    u = task.thrust_from_action(z.numpy(), vehicle.thrust_min_n, vehicle.thrust_max_n)
    core = step(vehicle, State(x.copy()), u, cfg.dt_s, integrator).array
    fin = np.all(np.isfinite(core), axis=1)
    assert np.max(np.abs(x_new[fin] - core[fin])) < 1e-10
    assert np.array_equal(x_new[~fin], x[~fin], equal_nan=True)
    bounds = task.Bounds(cfg.floor_z, cfg.box_x_min, cfg.box_yz_max, cfg.max_body_rate_radps)
    crit = SuccessCriteria()
    perch = np.zeros(3)
    for i in range(4000):
        crossed = bool(task.crosses_wall(x[i, 0], core[i, 0], 0.0))
        code = task.classify_step(core[i], perch, bounds, crossed)
        if code == 0 and t[i] + cfg.dt_s >= cfg.max_time_s - 1e-9:
            code = task.Outcome.TIMEOUT
        assert outcome[i] == code, i
        ok = False
        if crossed:
            xc = np.empty(22)
            task.interpolate_state(x[i], core[i], task.crossing_fraction(x[i, 0], core[i, 0], 0.0), xc)
            ok = task.judge_contact(np.hypot(xc[1], xc[2]), task.pitch_deg_of(xc[8], xc[14]), xc[3],
                                    crit.contact_error_max_cm / 100, crit.pitch_error_max_deg,
                                    crit.normal_speed_max_mps) == task.Verdict.PERCHED
        assert success[i] == ok, i
    counts = np.bincount(outcome, minlength=6)
    assert np.all(counts[:6] > 0), counts  # running, contact, floor, diverged, spin, timeout all reached
    assert success.any() and np.all(np.isfinite(reward[fin]))


RANDOM_PLANTS = {"domain_randomization": True, "mass_scale_range": [0.9, 1.25], "inertia_scale_range": [0.8, 1.4],
                 "motor_time_constant_range_s": [0.0, 0.04], "actuation_delay_range_s": [0.0, 0.01],
                 "thrust_scale_range": [0.9, 1.1]}


def test_transition_of_a_vehicle_does_not_depend_on_its_batch():
    """The compiled transition shares work rows among the vehicles of a chunk: each of 77 vehicles on
    randomised plants (delays, inertia and mass scales, lags) gets bit for bit the step it gets alone."""
    vehicle = load_vehicle("default")
    env = PerchEnv(vehicle, 77, EnvConfig.from_dict(RANDOM_PLANTS), seed=2, dtype=torch.float64)
    plant = env.sample_plant(77)
    assert (plant[:, 3] > 0).any() and (plant[:, 1] != 1.0).all()
    x, rng = _random_states(77, 8)
    x, z, t = torch.tensor(x), torch.tensor(rng.normal(size=(77, 4))), torch.tensor(rng.uniform(0, 1, 77))
    prev = torch.tensor(rng.uniform(1.0, 5.0, (77, 4)))
    together = env.transition_full(x, z, t, plant, prev)
    for i in range(77):
        alone = env.transition_full(x[i:i + 1], z[i:i + 1], t[i:i + 1], plant[i:i + 1], prev[i:i + 1])
        for a, b in zip(together, alone):
            assert torch.equal(a[i:i + 1], b), i


def test_step_restarts_ended_episodes_as_start_episodes_draws_them():
    """``step`` restarts the vehicles whose episode ended in place; replaying it with the public pieces
    (``transition_full``, then ``start_episodes`` for the ended rows, from the same generator) gives the
    same states, plants, held thrusts, times, returns and observations, bit for bit."""
    vehicle = load_vehicle("default")
    cfg = EnvConfig.from_dict({**RANDOM_PLANTS, "max_time_s": 0.3})
    env, replay = PerchEnv(vehicle, 96, cfg, seed=4), PerchEnv(vehicle, 96, cfg, seed=4)
    env.reset(), replay.reset()
    x, plant, prev, t, ret = (a.clone() for a in (replay.state, replay.plant, replay.prev_applied, replay.t,
                                                  replay.ep_return))
    rng, restarted = np.random.default_rng(0), 0
    for _ in range(60):
        z = torch.tensor(rng.normal(size=(96, 4)), dtype=torch.float32)
        obs, reward, done, info = env.step(z)
        x_new, r, outcome, success, applied = replay.transition_full(x, z.double(), t, plant, prev)
        ended = outcome > 0
        assert torch.equal(done, ended) and torch.equal(reward, r.float())
        ret, t, prev = ret + r.double(), t + cfg.dt_s, applied
        assert torch.equal(info["episode_return"], ret[ended].float())
        k = int(ended.sum())
        if k:
            x_new[ended], plant[ended], prev[ended] = replay.start_episodes(k)
            t[ended], ret[ended] = 0.0, 0.0
            restarted += k
        x = x_new
        for a, b in ((env.state, x), (env.plant, plant), (env.prev_applied, prev), (env.t, t), (env.ep_return, ret)):
            assert torch.equal(a, b)
        assert torch.equal(obs, torch.from_numpy(task.observation(x.numpy(), np.asarray(cfg.perch_point, dtype=float))).float())
    assert restarted > 96


def test_env_runs_on_the_cpu():
    with pytest.raises(UserInputError, match="runs on the CPU"):
        PerchEnv(load_vehicle("default"), 2, device="meta")


def test_numpy_forward_matches_torch():
    """The numpy actor (planning, the policy tracker) against the torch actor in float64."""
    torch.manual_seed(3)
    actor = Actor(hover_action=-0.3)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    x, _ = _random_states(500, 4)
    perch = np.array([0.0, 0.1, -0.2])
    obs = task.observation(x, perch)
    np.testing.assert_array_equal(obs[:, 0:3], x[:, 0:3] - perch)  # the scales: 1 m, 2 m/s, 10 rad/s
    np.testing.assert_array_equal(obs[:, 3:6] * 2.0, x[:, 3:6])
    np.testing.assert_array_equal(obs[:, 6:15], x[:, 6:15])
    np.testing.assert_allclose(obs[:, 15:18] * 10.0, x[:, 15:18], rtol=1e-15)
    linears = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    net = npol.NumpyPolicy([(m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for m in linears])
    with torch.no_grad():  # float64 on both sides: the comparison is of the maths, not of float32 rounding
        z_t = actor.double()(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(net.mean_action(obs), z_t, atol=1e-6)
    np.testing.assert_allclose(net.thrust(x, perch, 0.0, 6.5), task.thrust_from_action(z_t, 0.0, 6.5), atol=1e-6)


def test_actor_forward_is_its_network_to_float32_round_off():
    """Without autograd the actor runs its layers on transposed activations, fused with the ReLU: the same
    means as its ``nn.Sequential`` on the rows to float32 round-off (``torch.testing.assert_close``'s
    float32 tolerances) at every batch size tried, bit for bit only where the BLAS kernels of the two
    products happen to round alike, which depends on the CPU; with autograd the network itself (the
    same gradients, bit for bit)."""
    torch.manual_seed(5)
    actor = Actor(hover_action=-0.3)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    for n in (1, 7, 256, 1000, 1024, 4096, 16384):
        obs = torch.randn(n, tenv.OBS_SIZE)
        with torch.no_grad():
            torch.testing.assert_close(actor(obs), actor.net(obs), msg=lambda m: f"n = {n}: {m}")
        with torch.inference_mode():
            torch.testing.assert_close(actor(obs), actor.net(obs), msg=lambda m: f"n = {n}: {m}")
    obs = torch.randn(512, tenv.OBS_SIZE)
    actor(obs).square().sum().backward()
    grads = [p.grad.clone() for p in actor.net.parameters()]
    actor.zero_grad()
    actor.net(obs).square().sum().backward()
    assert all(torch.equal(a, p.grad) for a, p in zip(grads, actor.net.parameters()))


def test_action_mapping_inside_motor_limits_and_hover():
    z = np.repeat(np.linspace(-20, 20, 101)[:, None], 4, axis=1)
    t = task.thrust_from_action(z, 0.5, 6.5)
    assert t.min() >= 0.5 and t.max() <= 6.5
    hover = tenv.action_from_thrust(2.4525, 0.0, 6.5)
    assert abs(task.thrust_from_action(hover, 0.0, 6.5) - 2.4525) < 1e-9


def test_env_episode_ends_and_reset():
    vehicle = load_vehicle("default")
    env = PerchEnv(vehicle, 64, EnvConfig(max_time_s=0.5), seed=0)
    env.reset()
    z = torch.full((64, 4), tenv.action_from_thrust(0.0, 0.0, 6.5))  # motors off: everyone falls
    ended = torch.zeros(64, dtype=torch.bool)
    for _ in range(60):
        _, r, done, info = env.step(z)
        ended |= done
        assert torch.all(torch.isfinite(r))
    assert ended.all()  # floor or the 0.5 s time limit
    # a vehicle flying at the wall at the perch point ends with a contact
    x = env.sample_launch(1)
    x[0, 0:3] = torch.tensor([-0.005, 0.0, 0.0])
    x[0, 3:6] = torch.tensor([1.0, 0.0, 0.0])
    x_new, r, outcome, success = env.transition(x, torch.zeros(1, 4), torch.zeros(1))
    assert tenv.OUTCOMES[int(outcome[0])] == "contact" and not bool(success[0])  # level: bad attitude


def _tiny_cfg(**kw):
    base = dict(n_envs=64, rollout_len=8, buffer_segments=2, epochs=1, minibatches=2, eval_every=2, eval_n=16,
                checkpoint_every=1000)
    base.update(kw)
    return TrainConfig(**base)


@pytest.mark.slow
def test_checkpoint_round_trip_resumes_exactly(tmp_path):
    env_cfg = EnvConfig()
    straight = Trainer(env_cfg, _tiny_cfg(), seed=5, out=None, progress=False)
    for _ in range(4):
        straight.iterate()
    first = Trainer(env_cfg, _tiny_cfg(), seed=5, out=tmp_path, progress=False)
    for _ in range(2):
        first.iterate()
    first.save_checkpoint()
    resumed = Trainer.resume(tmp_path, progress=False)
    assert resumed.iteration == 2
    for _ in range(2):
        resumed.iterate()
    for a, b in zip(straight.actor.parameters(), resumed.actor.parameters()):
        assert torch.equal(a, b)
    for a, b in zip(straight.critic.parameters(), resumed.critic.parameters()):
        assert torch.equal(a, b)
    assert torch.equal(straight.env.state, resumed.env.state)


@pytest.mark.slow
def test_ppo_baseline_learns_and_resumes_exactly(tmp_path):
    """algorithm = "ppo" (the baseline): the same loop, the clipped surrogate on GAE advantages; an
    update moves the actor, and a checkpoint resumes it exactly like the paper's algorithm."""
    env_cfg = EnvConfig()
    ppo = dict(algorithm="ppo", buffer_segments=1, epochs=2)
    straight = Trainer(env_cfg, _tiny_cfg(**ppo), seed=3, out=None, progress=False)
    before = [p.detach().clone() for p in straight.actor.parameters()]
    for _ in range(3):
        row = straight.iterate()
    assert math.isfinite(row["actor_loss"]) and math.isfinite(row["critic_loss"])
    assert any(not torch.equal(a, b) for a, b in zip(before, straight.actor.parameters()))
    first = Trainer(env_cfg, _tiny_cfg(**ppo), seed=3, out=tmp_path, progress=False)
    first.iterate()
    first.save_checkpoint()
    resumed = Trainer.resume(tmp_path, progress=False)
    assert resumed.cfg.algorithm == "ppo"
    for _ in range(2):
        resumed.iterate()
    for a, b in zip(straight.actor.parameters(), resumed.actor.parameters()):
        assert torch.equal(a, b)
    assert "PPO" in resumed.metadata()["algorithm"]


def test_training_config_rejects_unknown_algorithms_and_off_policy_ppo():
    with pytest.raises(UserInputError, match="algorithm 'a2c' is not one of"):
        TrainConfig.from_dict({"algorithm": "a2c"})
    with pytest.raises(UserInputError, match="needs buffer_segments = 1"):
        TrainConfig.from_dict({"algorithm": "ppo", "buffer_segments": 2})
    from perchbench.learning.train import load_config
    from pathlib import Path
    import perchbench.learning.train as train_module
    _, cfg, _ = load_config(Path(train_module.__file__).with_name("train_ppo.toml"))
    assert cfg.algorithm == "ppo" and cfg.n_envs == 1024 and cfg.total_steps == TrainConfig.from_dict(
        load_config(None)[2]["train"]).total_steps


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(UserInputError, match="no checkpoint.pt"):
        Trainer.resume(tmp_path)


def test_policy_file_round_trip_and_errors(tmp_path):
    trainer = Trainer(EnvConfig(), _tiny_cfg(), seed=0, out=None, progress=False)
    path = trainer.export(tmp_path / "p.npz")
    pol = load_policy(path)
    assert pol.metadata["vehicle"]["name"] == "default" and pol.env["dt_s"] == 0.01
    assert pol.metadata["seed"] == 0 and "train_config" in pol.metadata
    obs = np.zeros((3, 18))
    with torch.no_grad():
        z_t = trainer.actor(torch.zeros(3, 18)).double().numpy()
    np.testing.assert_allclose(pol.numpy_policy().mean_action(obs), z_t, atol=1e-5)  # float32 training net

    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(b"this is not a zip file")
    with pytest.raises(UserInputError, match="corrupt.npz"):
        load_policy(bad)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:200])
    with pytest.raises(UserInputError, match="truncated.npz"):
        load_policy(truncated)
    with pytest.raises(UserInputError, match="not found"):
        load_policy(tmp_path / "missing.npz")
    # mismatched: wrong input size, wrong output size, wrong format marker
    meta = {"env": pol.env, "vehicle": pol.metadata["vehicle"]}
    w = [(np.zeros((32, 17)), np.zeros(32)), (np.zeros((4, 32)), np.zeros(4))]
    save_policy(tmp_path / "in.npz", w, np.zeros(4), meta)  # its metadata says 17 inputs
    with pytest.raises(UserInputError, match=r"observation/action sizes 17/4 do not match this perchbench \(18/4\)"):
        load_policy(tmp_path / "in.npz")
    arrays = dict(np.load(tmp_path / "in.npz"))
    arrays["metadata"] = np.array(json.dumps({**json.loads(str(arrays["metadata"])), "obs_size": 18}))
    np.savez(tmp_path / "in.npz", **arrays)  # metadata of 18 inputs over a layer of 17
    with pytest.raises(UserInputError, match="layer 0"):
        load_policy(tmp_path / "in.npz")
    w = [(np.zeros((32, 18)), np.zeros(32)), (np.zeros((3, 32)), np.zeros(3))]
    save_policy(tmp_path / "out.npz", w, np.zeros(4), meta)
    with pytest.raises(UserInputError, match="4 motor actions"):
        load_policy(tmp_path / "out.npz")
    # metadata that lacks what the rollout needs: the control period, the integrator, a valid vehicle
    w = [(np.zeros((32, 18)), np.zeros(32)), (np.zeros((4, 32)), np.zeros(4))]
    for env, vehicle, needle in (({k: v for k, v in pol.env.items() if k != "dt_s"}, meta["vehicle"], "env.dt_s"),
                                 ({**pol.env, "integrator": "leapfrog"}, meta["vehicle"], "env.integrator"),
                                 (pol.env, {k: v for k, v in meta["vehicle"].items() if k != "mass_kg"}, "mass_kg"),
                                 (pol.env, {}, "metadata vehicle: missing field")):
        save_policy(tmp_path / "meta.npz", w, np.zeros(4), {"env": env, "vehicle": vehicle})
        with pytest.raises(UserInputError, match=needle):
            load_policy(tmp_path / "meta.npz")
    arrays = dict(np.load(path))
    arrays["metadata"] = np.array(json.dumps({"format": "something-else"}))
    np.savez(tmp_path / "fmt.npz", **arrays)
    with pytest.raises(UserInputError, match="format"):
        load_policy(tmp_path / "fmt.npz")


def test_policy_on_another_vehicle_warns(tmp_path):
    trainer = Trainer(EnvConfig(), _tiny_cfg(), seed=0, out=None, progress=False)
    pol = load_policy(trainer.export(tmp_path / "p.npz"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_vehicle(pol, load_vehicle("default"))
    with pytest.warns(UserWarning, match="crazyflie"):
        assert not check_vehicle(pol, load_vehicle("crazyflie"))


def test_gymnasium_env_and_vector_env():
    gymnasium = pytest.importorskip("gymnasium")
    env = gymnasium.make("perchbench.learning.gym_env:perchbench/Perch-v0")
    obs, _ = env.reset(seed=1)
    assert obs.shape == (18,) and obs.dtype == np.float32
    for _ in range(400):
        obs, r, terminated, truncated, info = env.step(np.full(4, -1.0, dtype=np.float32))  # motors off
        if terminated or truncated:
            break
    assert terminated and info["outcome"] == "floor"
    vec = gymnasium.make_vec("perchbench/Perch-v0", num_envs=8, vectorization_mode="vector_entry_point")
    obs, _ = vec.reset(seed=0)
    obs, r, terminated, truncated, info = vec.step(np.zeros((8, 4), dtype=np.float32))
    assert obs.shape == (8, 18) and r.shape == (8,) and terminated.shape == (8,)


@pytest.mark.slow
def test_short_training_run_raises_the_return():
    """~1 min (2 shared cores): 150 iterations of the committed config (5 M vehicle-steps, seed 0) raise
    the deterministic return on 128 held-out launches by at least MARGIN over the untrained policy, at
    the best of the evaluations every 10 iterations from iteration 60 (the trainer keeps its best policy
    the same way). The first ~50 iterations dip below the start while the critic learns the crash
    penalty, and a run this short is not yet stable: the return rises to its best and can fall back, so
    a single late evaluation would test the luck of the seed rather than the learning."""
    MARGIN = 5.0
    cfg = TrainConfig(eval_every=10_000, checkpoint_every=10_000)
    trainer = Trainer(EnvConfig(), cfg, seed=0, out=None, progress=False)
    states = eval_states(trainer.env_cfg, trainer.vehicle, 128, 777)
    before = evaluate(trainer.actor, trainer.vehicle, trainer.env_cfg, states)["return"]
    returns = []
    for i in range(1, ITERATIONS + 1):
        trainer.iterate()
        if i >= 60 and i % 10 == 0:
            returns.append(evaluate(trainer.actor, trainer.vehicle, trainer.env_cfg, states)["return"])
    assert max(returns) > before + MARGIN, (before, returns)


ITERATIONS = 150
