"""The batched perching environment in torch: thousands of vehicles stepped at once.

**Physics.** The equations, the state layout ``(N, 22)`` (``perchbench.dynamics.STATE_LAYOUT``), the
allocation matrix (``Vehicle.allocation_matrix``) and the integrators (Euler, RK4, each followed by the
projection of R onto SO(3) by the polar decomposition) are those of :mod:`perchbench.dynamics`;
``tests/test_learning_env.py`` checks that :func:`step_torch` and ``perchbench.dynamics.step`` give the same
next state to 1e-10 in float64. The polar factor is computed by Newton-Schulz iterations
``X <- X (3 I - X^T X) / 2`` (a fixed ``POLAR_ITERATIONS``), which converge quadratically to the same
orthogonal polar factor that ``project_to_so3`` gets by SVD, for the near-orthogonal matrices one
integration step produces; batched SVD in torch on the CPU costs ~9 ms per 4096 matrices, the iteration
~0.2 ms.

**Observation** (18 numbers, :func:`observation`): position relative to the perch point (m, / 1),
velocity (m/s, / 2), R row-major (9), body rates (rad/s, / 10).

**Action.** The actor outputs a Gaussian over ``z`` (4,); the motor thrusts are
``T_i = T_min + (tanh(z_i) + 1) / 2 (T_max - T_min)`` (a squashed Gaussian mapped into the motor limits).
Log-likelihoods are taken over ``z``; the tanh Jacobian cancels in every ratio pi/mu.

**Reward** per step (the paper's, Section III), with ``d_x = max(0, -x)`` the distance to the wall::

    r = -dt [w1 e^(-d_x) |R_e| + w2 |x_e| + w3 |a|]

``|R_e|`` is the angle between b_z and -x (the perched thrust axis, rad), ``|x_e|`` the distance to the
perch point (m) and ``|a|`` the norm of the motor thrusts relative to hover, divided by the motor
range (the paper penalises the action output; measured from hover so that hovering is not penalised).
The rate is multiplied by dt so the sum over an episode does not depend on the control rate.

Shaping (an addition): potential-based progress ``+k_progress (|x_e(s)| - gamma_shaping |x_e(s')|)``
towards the perch point (Ng et al. 1999). With ``gamma_shaping = gamma`` a potential difference leaves the
optimal policy unchanged, but it also pays ``k (1 - gamma) |x_e|`` per step for hovering far away; the
default ``gamma_shaping = 1`` pays only for progress. The potential is not zeroed at terminal states,
so the distance left at a crash is penalised as well.
The paper's running cost rewards approaching only through the discounted sum; the potential gives every
step a direct signal, which is what lets training succeed in minutes on two CPU cores.

Terminal terms (additions to the paper, each for a reason):

* ``contact`` (x crosses 0; the state is interpolated to the wall like ``perchbench.contact``):
  ``+contact_bonus`` minus penalties on the contact error (``k_e min(e / 0.1, 3)``), the
  thrust-axis error (``k_att att / 0.35``, not saturated so that it pulls from any attitude), the
  deviation of the normal speed from
  ``target_normal_speed_mps`` (``k_vn min(|v_n - v*|, 2)``), the tangential speed and the body rates.
  Without it the reward has no notion of perching (the paper's running cost alone is minimised by any
  fast crossing); the saturations keep every contact better than a crash, so the gradient always points
  to the wall.
* ``crash`` (floor ``z <= floor_z``, leaving the box, body rate above ``max_body_rate_radps``,
  ``max_time_s`` elapsed): ``-crash_penalty``. Otherwise ending an episode early by crashing would save
  running cost.

Smoothness (additions, off by default; each makes the rollout a plan a lagged, imperfect vehicle can
follow): ``-w_action_rate |u_k - u_(k-1)| / span`` per step, the change of the applied motor thrusts
since the last step (= dt times the thrust rate, so the weight does not depend on the control rate to
first order), against bang-bang commands a tracker cannot reproduce; ``-dt w_body_rate |Omega'| / 10``
(rad/s, scaled like the observation) against pitch-ups faster than a lagged attitude loop follows.

**Domain randomisation** (``domain_randomization = true``): every episode flies its own plant, drawn
uniformly and seeded from the env's generator after the launch: mass scale, inertia scale, motor time
constant, actuation delay (at most one control period: the plant receives the previous command for
the first d seconds of the step, the new one after) and thrust scale (thrust = scale x command), each
from its ``*_range`` ``[low, high]``. The policy observes only the state, never the sampled
parameters; the motors start at that plant's hover thrust. Only the numba backend flies randomised
plants; ``tests/test_domain_randomization.py`` checks it against ``perchbench.dynamics.step`` on the
sampled vehicles to 1e-10.

Episodes start from the launch distribution (wider than the ``paper`` set by default, so evaluation is
not at the edge of what was trained) with the motors at hover thrust, and end at contact or crash;
finished vehicles are reset at once (:meth:`PerchEnv.step` returns the observation of the new episode).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from perchbench.config import merge_config
from perchbench.errors import UserInputError
from perchbench.learning import env_kernel
from perchbench.vehicle import Vehicle

OBS_SIZE = 18
ACT_SIZE = 4
POS_SCALE_M = 1.0
VEL_SCALE_MPS = 2.0
RATE_SCALE_RADPS = 10.0
POLAR_ITERATIONS = {torch.float64: 3, torch.float32: 1}
"""Newton-Schulz iterations per dtype: from the ~1e-5 departure from orthogonality of one step, one
iteration reaches float32 rounding and three reach float64 rounding."""

OUTCOMES = ("running", "contact", "floor", "box", "spin", "timeout")

RANGE_LIMITS = {"mass_scale_range": lambda v: v > 0, "inertia_scale_range": lambda v: v > 0,
                "motor_time_constant_range_s": lambda v: v >= 0, "actuation_delay_range_s": lambda v: v >= 0,
                "thrust_scale_range": lambda v: v > 0}
RANGE_RULES = {"mass_scale_range": "low > 0", "inertia_scale_range": "low > 0",
               "motor_time_constant_range_s": "low >= 0", "actuation_delay_range_s": "low >= 0",
               "thrust_scale_range": "low > 0"}
MOTOR_LAG_MIN_STEPS = 0.5
"""Sampled motor time constants below this many control periods fly as ideal motors (see sample_plant)."""

PLANT_RANGES = ("mass_scale_range", "inertia_scale_range", "motor_time_constant_range_s",
                "actuation_delay_range_s", "thrust_scale_range")
"""EnvConfig ranges in the column order of the plant array (``perchbench.kernels.PLANT_COLUMNS``)."""


@dataclass
class EnvConfig:
    """Environment parameters (SI); the ``[env]`` table of a training config."""

    dt_s: float = 0.01
    integrator: str = "rk4"
    max_time_s: float = 3.0
    perch_point: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    floor_z: float = -1.5
    # launch distribution, relative to the perch point (wider than the paper set)
    position_min: list = field(default_factory=lambda: [-1.7, -0.65, -0.65])
    position_max: list = field(default_factory=lambda: [-0.35, 0.65, 0.65])
    velocity_min: list = field(default_factory=lambda: [-0.65, -0.65, -0.65])
    velocity_max: list = field(default_factory=lambda: [0.65, 0.65, 0.65])
    tilt_max_deg: float = 7.0
    # box: leaving it ends the episode as a crash
    box_x_min: float = -3.0
    box_yz_max: float = 1.6
    max_body_rate_radps: float = 30.0
    # the paper's running cost
    w1: float = 2.0
    w2: float = 1.0
    w3: float = 0.1
    # terminal terms (see the module docstring)
    contact_bonus: float = 10.0
    k_e: float = 4.0
    k_att: float = 2.0
    k_vn: float = 2.0
    k_vt: float = 1.0
    k_rate: float = 0.5
    target_normal_speed_mps: float = 1.0
    crash_penalty: float = 20.0
    k_progress: float = 5.0
    gamma_shaping: float = 1.0
    # smoothness (see the module docstring)
    w_action_rate: float = 0.0
    w_body_rate: float = 0.0
    # action limits (planners.rl.limit_commands on the nominal model; 0 = none)
    action_thrust_margin: float = 0.0
    action_body_rate_max_radps: float = 0.0
    action_angular_acceleration_max_radps2: float = 0.0
    # domain randomisation: each episode's plant drawn uniformly from these ranges [low, high]
    domain_randomization: bool = False
    mass_scale_range: list = field(default_factory=lambda: [1.0, 1.0])
    inertia_scale_range: list = field(default_factory=lambda: [1.0, 1.0])
    motor_time_constant_range_s: list = field(default_factory=lambda: [0.0, 0.0])
    actuation_delay_range_s: list = field(default_factory=lambda: [0.0, 0.0])
    thrust_scale_range: list = field(default_factory=lambda: [1.0, 1.0])

    @classmethod
    def from_dict(cls, data: dict | None, where: str = "[env]") -> "EnvConfig":
        """Defaults updated by ``data``; unknown keys, wrong types and bad ranges name the key."""
        cfg = cls(**merge_config(asdict(cls()), data, where))
        for key, low_ok in RANGE_LIMITS.items():
            lo, hi = (float(v) for v in getattr(cfg, key))
            if not (low_ok(lo) and lo <= hi):
                raise UserInputError(f"{where}: {key} must be [low, high] with {RANGE_RULES[key]} and low <= high, "
                                     f"got {getattr(cfg, key)}")
        if float(cfg.actuation_delay_range_s[1]) > cfg.dt_s:
            raise UserInputError(f"{where}: actuation_delay_range_s may reach at most one control period dt_s = "
                                 f"{cfg.dt_s:g} s, got {cfg.actuation_delay_range_s}")
        for key in ("w_action_rate", "w_body_rate", "action_body_rate_max_radps", "action_angular_acceleration_max_radps2"):
            if getattr(cfg, key) < 0:
                raise UserInputError(f"{where}: {key} must be >= 0, got {getattr(cfg, key)}")
        if not 0 <= cfg.action_thrust_margin < 0.5:
            raise UserInputError(f"{where}: action_thrust_margin must be in [0, 0.5), got {cfg.action_thrust_margin}")
        return cfg

    @property
    def has_action_limits(self) -> bool:
        return (self.action_thrust_margin > 0 or self.action_body_rate_max_radps > 0
                or self.action_angular_acceleration_max_radps2 > 0)

    @property
    def shaped_for_smoothness(self) -> bool:
        return self.w_action_rate > 0 or self.w_body_rate > 0

    def to_dict(self) -> dict:
        return asdict(self)


# ----------------------------------------------------------------------------------------- physics
class TorchModel:
    """The vehicle's constants as tensors of one dtype (the model of :mod:`perchbench.dynamics`)."""

    def __init__(self, vehicle: Vehicle, dtype=torch.float32, device="cpu"):
        self.vehicle = vehicle
        self.dtype = dtype
        kw = dict(dtype=dtype, device=device)
        self.mass = float(vehicle.mass_kg)
        self.inertia = torch.tensor(vehicle.inertia_kgm2, **kw)
        self.inertia_inv = torch.tensor(np.linalg.inv(vehicle.inertia_kgm2), **kw)
        self.allocation = torch.tensor(vehicle.allocation_matrix, **kw)
        self.gravity = torch.tensor(vehicle.gravity_vector, **kw)
        self.tau_m = float(vehicle.motor_time_constant_s)
        self.thrust_min = float(vehicle.thrust_min_n)
        self.thrust_max = float(vehicle.thrust_max_n)


def derivative_torch(model: TorchModel, x: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
    """``perchbench.dynamics.derivative`` in torch: d/dt of ``x`` (N, 22) under ``command`` (N, 4)."""
    thrust_motor = x[:, 18:22] if model.tau_m > 0 else command
    w = thrust_motor @ model.allocation.T
    torque, collective = w[:, :3], w[:, 3]
    r = x[:, 6:15].reshape(-1, 3, 3)
    omega = x[:, 15:18]
    acc = r[:, :, 2] * (collective / model.mass)[:, None] + model.gravity
    wx, wy, wz = omega[:, 0:1], omega[:, 1:2], omega[:, 2:3]
    r0, r1, r2 = r[:, :, 0], r[:, :, 1], r[:, :, 2]
    r_dot = torch.stack([r1 * wz - r2 * wy, -r0 * wz + r2 * wx, r0 * wy - r1 * wx], dim=2)
    j_omega = omega @ model.inertia.T
    omega_dot = (torque - torch.linalg.cross(omega, j_omega, dim=1)) @ model.inertia_inv.T
    if model.tau_m > 0:
        motor_dot = (command - x[:, 18:22]) / model.tau_m
    else:
        motor_dot = torch.zeros_like(command)
    return torch.cat([x[:, 3:6], acc, r_dot.reshape(-1, 9), omega_dot, motor_dot], dim=1)


def polar_so3(m: torch.Tensor, iterations: int | None = None) -> torch.Tensor:
    """Orthogonal polar factor of near-orthogonal 3x3 matrices (N, 3, 3) by Newton-Schulz iterations
    ``X <- X (3 I - X^T X) / 2``, written out elementwise (batched 3x3 matmuls are slow on the CPU)."""
    if iterations is None:
        iterations = POLAR_ITERATIONS.get(m.dtype, 3)
    cols = [m[:, :, 0], m[:, :, 1], m[:, :, 2]]  # columns, (N, 3) each
    for _ in range(iterations):
        g = {(i, j): (cols[i] * cols[j]).sum(1, keepdim=True) for i in range(3) for j in range(i, 3)}
        corr = lambda i, j: (1.5 if i == j else 0.0) - 0.5 * g[(min(i, j), max(i, j))]  # noqa: E731
        cols = [cols[0] * corr(0, j) + cols[1] * corr(1, j) + cols[2] * corr(2, j) for j in range(3)]
    m = torch.stack(cols, dim=2)
    return m


def step_torch(model: TorchModel, x: torch.Tensor, command: torch.Tensor, dt_s: float,
               integrator: str = "rk4") -> torch.Tensor:
    """``perchbench.dynamics.step`` in torch on the flat state (N, 22); returns the next state."""
    f = lambda y: derivative_torch(model, y, command)  # noqa: E731
    if integrator == "euler":
        x_new = x + dt_s * f(x)
    elif integrator == "rk4":
        k1 = f(x)
        k2 = f(x + 0.5 * dt_s * k1)
        k3 = f(x + 0.5 * dt_s * k2)
        k4 = f(x + dt_s * k3)
        x_new = x + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    else:
        raise UserInputError(f"unknown integrator '{integrator}'; allowed: euler, rk4")
    rot = polar_so3(x_new[:, 6:15].reshape(-1, 3, 3)).reshape(-1, 9)
    motors = command if model.tau_m <= 0 else x_new[:, 18:22]
    return torch.cat([x_new[:, 0:6], rot, x_new[:, 15:18], motors], dim=1)


# ------------------------------------------------------------------------------ observation, action
def observation(x: torch.Tensor, perch_point: torch.Tensor) -> torch.Tensor:
    """Scaled observation (N, 18) of states (N, 22); see the module docstring."""
    return torch.cat([(x[:, 0:3] - perch_point) / POS_SCALE_M, x[:, 3:6] / VEL_SCALE_MPS, x[:, 6:15],
                      x[:, 15:18] / RATE_SCALE_RADPS], dim=1)


def thrust_from_action(z: torch.Tensor, thrust_min: float, thrust_max: float) -> torch.Tensor:
    """Motor thrusts (N) from the pre-squash action ``z``: ``T_min + (tanh z + 1)/2 (T_max - T_min)``."""
    return thrust_min + 0.5 * (torch.tanh(z) + 1.0) * (thrust_max - thrust_min)


def action_from_thrust(thrust_n: float, thrust_min: float, thrust_max: float) -> float:
    """The pre-squash action that gives ``thrust_n`` per motor (inverse of :func:`thrust_from_action`)."""
    u = 2.0 * (thrust_n - thrust_min) / (thrust_max - thrust_min) - 1.0
    return math.atanh(max(-0.999, min(0.999, u)))


# ---------------------------------------------------------------------------------------- the env
class PerchEnv:
    """N vehicles perching at once, reset automatically at the end of their episodes.

    ``reset()`` -> observation (N, 18); ``step(z)`` with pre-squash actions (N, 4) -> (observation,
    reward, done, info) where ``done`` marks transitions that ended an episode (the returned observation
    is then the first of the next episode) and ``info`` holds ``outcome`` (N,) codes into ``OUTCOMES``,
    ``success`` (N,) bools (contact meeting ``perchbench.metrics.SuccessCriteria`` defaults) and the
    episode returns of the finished vehicles.
    """

    def __init__(self, vehicle: Vehicle, n: int, config: EnvConfig | None = None, seed: int = 0,
                 dtype=torch.float32, device="cpu", backend: str = "auto"):
        if backend not in ("auto", "numba", "torch"):
            raise UserInputError(f"unknown environment backend '{backend}'; allowed: auto, numba, torch")
        if backend == "auto":
            backend = "numba" if (env_kernel.AVAILABLE and str(device) == "cpu") else "torch"
        if backend == "numba" and not env_kernel.AVAILABLE:
            raise UserInputError("environment backend 'numba' needs numba (pip install numba)")
        self.backend = backend
        self.vehicle = vehicle
        self.n = int(n)
        self.config = config or EnvConfig()
        self.model = TorchModel(vehicle, dtype, device)
        self.dtype = dtype
        self.device = device
        self.generator = torch.Generator(device=device).manual_seed(int(seed))
        kw = dict(dtype=dtype, device=device)
        c = self.config
        self.perch_point = torch.tensor(c.perch_point, **kw)
        self.pos_lo = torch.tensor(c.position_min, **kw)
        self.pos_hi = torch.tensor(c.position_max, **kw)
        self.vel_lo = torch.tensor(c.velocity_min, **kw)
        self.vel_hi = torch.tensor(c.velocity_max, **kw)
        self.hover_motor = vehicle.hover_thrust_n / 4
        self.state = torch.zeros(self.n, 22, **kw)
        self.t = torch.zeros(self.n, **kw)
        self.ep_return = torch.zeros(self.n, **kw)
        if (self.config.domain_randomization or self.config.has_action_limits) and backend != "numba":
            raise UserInputError("domain_randomization and action limits need the numba environment backend "
                                 "(numba on the CPU)")
        self.plant = self.nominal_plant(self.n)
        self.prev_applied = self.plant_hover(self.plant)
        self._kernel_params = env_kernel.pack_params(vehicle, self.config, self.hover_motor)
        self._kernel_model = tuple(np.ascontiguousarray(a, dtype=float) for a in (
            vehicle.inertia_kgm2, vehicle.inverse_inertia_kgm2, vehicle.allocation_matrix, vehicle.gravity_vector,
            vehicle.inverse_allocation_matrix))
        self._kernel_perch = np.asarray(self.config.perch_point, dtype=float)
        self._kernel_work: tuple | None = None

    # -------------------------------------------------------------------- plants
    def nominal_plant(self, k: int) -> torch.Tensor:
        """(k, 5) plant rows of the nominal vehicle (``perchbench.kernels.PLANT_COLUMNS``), float64."""
        row = torch.tensor([1.0, 1.0, float(self.vehicle.motor_time_constant_s), 0.0, 1.0], dtype=torch.float64)
        return row.repeat(k, 1)

    def sample_plant(self, k: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(k, 5) plants drawn uniformly from the config's ranges (each episode's, with domain
        randomisation), float64, from ``generator`` (default the env's). A motor time constant below
        ``dt_s / 2`` is flown as ideal motors (0): an RK4 step of the lag is unstable for
        ``dt / tau > 2.79``, and below ``dt / 2`` the motors settle within the step anyway."""
        c = self.config
        lo = torch.tensor([float(getattr(c, key)[0]) for key in PLANT_RANGES], dtype=torch.float64)
        hi = torch.tensor([float(getattr(c, key)[1]) for key in PLANT_RANGES], dtype=torch.float64)
        u = torch.rand(k, 5, generator=generator or self.generator, dtype=torch.float64)
        plant = lo + (hi - lo) * u
        plant[:, 2] = torch.where(plant[:, 2] < MOTOR_LAG_MIN_STEPS * c.dt_s, 0.0, plant[:, 2])
        return plant

    def plant_hover(self, plant: torch.Tensor) -> torch.Tensor:
        """(k, 4) motor thrusts that hold each plant in hover (what it had before its launch), float64."""
        return (self.hover_motor * plant[:, 0:1]).repeat(1, 4).to(torch.float64)

    def start_episodes(self, k: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``k`` new episodes: (launch states (k, 22), plants (k, 5), thrust held before launch (k, 4)).
        The launch is drawn first, then (with domain randomisation) the plant; motors start at the plant's
        hover thrust."""
        x = self.sample_launch(k)
        plant = self.sample_plant(k) if self.config.domain_randomization else self.nominal_plant(k)
        hover = self.plant_hover(plant)
        x[:, 18:22] = hover.to(x.dtype)
        return x, plant, hover

    # -------------------------------------------------------------------- launches
    def sample_launch(self, k: int) -> torch.Tensor:
        """``k`` launch states (k, 22) from the training launch distribution."""
        g, kw = self.generator, dict(dtype=self.dtype, device=self.device)
        u = lambda *s: torch.rand(*s, generator=g, **kw)  # noqa: E731
        pos = self.pos_lo + (self.pos_hi - self.pos_lo) * u(k, 3) + self.perch_point
        vel = self.vel_lo + (self.vel_hi - self.vel_lo) * u(k, 3)
        tilt = torch.deg2rad(torch.tensor(self.config.tilt_max_deg, **kw)) * u(k)
        az = 2 * math.pi * u(k)
        axis = torch.stack([torch.cos(az), torch.sin(az), torch.zeros_like(az)], dim=1)
        rot = axis_angle_torch(axis, tilt)
        x = torch.zeros(k, 22, **kw)
        x[:, 0:3], x[:, 3:6], x[:, 6:15] = pos, vel, rot.reshape(k, 9)
        x[:, 18:22] = self.hover_motor
        return x

    def reset(self, state: torch.Tensor | None = None) -> torch.Tensor:
        """Start all N episodes (from ``state`` (N, 22) if given, on the nominal plant, else from the launch
        distribution, with domain randomisation on sampled plants)."""
        if state is None:
            self.state, self.plant, self.prev_applied = self.start_episodes(self.n)
        else:
            self.state = state.to(self.dtype).clone()
            self.plant = self.nominal_plant(self.n)
            self.prev_applied = self.plant_hover(self.plant)
        self.t = torch.zeros(self.n, dtype=self.dtype, device=self.device)
        self.ep_return = torch.zeros_like(self.t)
        return observation(self.state, self.perch_point)

    def observe(self) -> torch.Tensor:
        return observation(self.state, self.perch_point)

    # -------------------------------------------------------------------- dynamics + reward
    def transition(self, x: torch.Tensor, z: torch.Tensor, t: torch.Tensor, plant: torch.Tensor | None = None,
                   prev_applied: torch.Tensor | None = None):
        """One step without resets: (next state, reward, outcome code, success) for states ``x``; see
        :meth:`transition_full` (``plant`` default nominal; ``prev_applied`` default the thrust this step
        applies, i.e. no delayed command and no action-rate penalty)."""
        return self.transition_full(x, z, t, plant, prev_applied)[:4]

    def transition_full(self, x: torch.Tensor, z: torch.Tensor, t: torch.Tensor, plant: torch.Tensor | None = None,
                        prev_applied: torch.Tensor | None = None):
        """One step without resets on the plants ``plant`` (N, 5) that received ``prev_applied`` (N, 4)
        last step: (next state, reward, outcome code, success, thrust applied (N, 4) float64).

        Runs :func:`perchbench.learning.env_kernel.transition_kernel` (``backend = "numba"``, the default
        on the CPU) or :meth:`transition_torch` (nominal plants only); the two agree to 1e-10 in float64 (a
        test)."""
        n = x.shape[0]
        if plant is None:
            plant = self.nominal_plant(n)
        if self.backend == "numba":
            return self.transition_compiled(x, z, t, plant, prev_applied)
        return self.transition_torch(x, z, t, plant, prev_applied)

    def transition_compiled(self, x: torch.Tensor, z: torch.Tensor, t: torch.Tensor, plant: torch.Tensor,
                            prev_applied: torch.Tensor | None):
        """:meth:`transition_torch` by the compiled kernel (float64 inside, results in the env's dtype)."""
        f64 = torch.float64
        xs = x.detach().to(f64).contiguous().numpy()
        zs = z.detach().to(f64).contiguous().numpy()
        ts = t.detach().to(f64).contiguous().numpy()
        n = xs.shape[0]
        plant_np = np.ascontiguousarray(plant.detach().to(f64).numpy())
        if prev_applied is None:  # NaN: the kernel holds this step's thrust (no delay effect, no rate penalty)
            prev_np = np.full((n, 4), np.nan)
        else:
            prev_np = np.ascontiguousarray(prev_applied.detach().to(f64).numpy())
        if self._kernel_work is None or self._kernel_work[0].shape[0] != n:
            self._kernel_work = (np.empty((n, 4)), np.empty((n, 5, 22)), np.empty((n, 4, 4)), np.empty((n, 22)))
        x_new = np.empty_like(xs)
        reward = np.empty(n)
        outcome = np.empty(n, dtype=np.int64)
        success = np.empty(n, dtype=np.bool_)
        applied = np.empty((n, 4))
        env_kernel.transition_kernel(xs, zs, ts, self._kernel_perch, self._kernel_params, *self._kernel_model,
                                     plant_np, prev_np, x_new, reward, outcome, success, *self._kernel_work, applied)
        return (torch.from_numpy(x_new).to(x.dtype), torch.from_numpy(reward).to(x.dtype), torch.from_numpy(outcome),
                torch.from_numpy(success), torch.from_numpy(applied))

    def transition_torch(self, x: torch.Tensor, z: torch.Tensor, t: torch.Tensor, plant: torch.Tensor | None = None,
                         prev_applied: torch.Tensor | None = None):
        """One step without resets in torch ops (any device), nominal plants only; see :meth:`transition_full`."""
        c, m = self.config, self.model
        if plant is not None and not torch.equal(plant.to(torch.float64), self.nominal_plant(x.shape[0])):
            raise UserInputError("the torch environment backend flies the nominal plant only; "
                                 "domain randomisation needs the numba backend")
        thrust = thrust_from_action(z, m.thrust_min, m.thrust_max)
        x_new = step_torch(m, x, thrust, c.dt_s, c.integrator)
        rel = x[:, 0:3] - self.perch_point
        d_x = torch.clamp(-rel[:, 0], min=0.0)
        att = attitude_error(x)
        a_norm = torch.linalg.vector_norm((thrust - self.hover_motor) / (m.thrust_max - m.thrust_min), dim=1)
        reward = -c.dt_s * (c.w1 * torch.exp(-d_x) * att + c.w2 * torch.linalg.vector_norm(rel, dim=1)
                            + c.w3 * a_norm)
        prev = thrust if prev_applied is None else prev_applied.to(thrust.dtype)
        reward = reward - c.w_action_rate * torch.linalg.vector_norm((thrust - prev) / (m.thrust_max - m.thrust_min), dim=1)
        reward = reward - c.dt_s * c.w_body_rate * torch.linalg.vector_norm(x_new[:, 15:18], dim=1) / 10.0

        dist_new = torch.linalg.vector_norm(x_new[:, 0:3] - self.perch_point, dim=1)
        reward = reward + c.k_progress * (torch.linalg.vector_norm(rel, dim=1) - c.gamma_shaping * dist_new)
        wall = self.perch_point[0]
        crossed = (x[:, 0] < wall) & (x_new[:, 0] >= wall)
        # contact state interpolated linearly to the wall (as perchbench.contact)
        s = ((wall - x[:, 0]) / (x_new[:, 0] - x[:, 0]).clamp(min=1e-9)).clamp(0, 1)[:, None]
        xc = x + s * (x_new - x)
        err = torch.linalg.vector_norm(xc[:, 1:3] - self.perch_point[1:3], dim=1)
        att_c = attitude_error(xc)
        vn = xc[:, 3]
        vt = torch.linalg.vector_norm(xc[:, 4:6], dim=1)
        rate = torch.linalg.vector_norm(xc[:, 15:18], dim=1)
        contact_r = (c.contact_bonus - c.k_e * torch.clamp(err / 0.1, max=3.0) - c.k_att * att_c / 0.35
                     - c.k_vn * torch.clamp((vn - c.target_normal_speed_mps).abs(), max=2.0)
                     - c.k_vt * torch.clamp(vt, max=2.0) - c.k_rate * torch.clamp(rate / 10.0, max=2.0))
        pitch = torch.rad2deg(torch.atan2(-xc[:, 8], xc[:, 14]))  # b_z = column 2: (R02, R12, R22)
        success = crossed & (err <= 0.05) & ((pitch - 90.0).abs() <= 10.0) & (vn <= 2.0)

        finite = torch.isfinite(x_new).all(dim=1)
        floor = ~crossed & (x_new[:, 2] <= c.floor_z)
        box = ~crossed & ((x_new[:, 0] < c.box_x_min) | (x_new[:, 1:3] - self.perch_point[1:3]).abs().gt(c.box_yz_max).any(dim=1)
                          | ~finite)
        spin = ~crossed & (torch.linalg.vector_norm(x_new[:, 15:18], dim=1) > c.max_body_rate_radps)
        timeout = ~crossed & (t + c.dt_s >= c.max_time_s - 1e-9)
        outcome = torch.zeros(x.shape[0], dtype=torch.long, device=x.device)
        for code, mask in ((5, timeout), (4, spin), (3, box), (2, floor), (1, crossed)):
            outcome = torch.where(mask, torch.full_like(outcome, code), outcome)
        crash = (outcome >= 2)
        reward = reward + torch.where(crossed, contact_r, torch.zeros_like(reward))
        reward = reward - c.crash_penalty * crash.to(reward.dtype)
        x_new = torch.where(finite[:, None], x_new, x)
        return x_new, reward, outcome, success, thrust.detach().to(torch.float64)

    def step(self, z: torch.Tensor):
        """Advance every vehicle by one control step with pre-squash actions ``z`` (N, 4)."""
        x_new, reward, outcome, success, applied = self.transition_full(self.state, z, self.t, self.plant,
                                                                        self.prev_applied)
        self.prev_applied = applied
        done = outcome > 0
        self.ep_return = self.ep_return + reward
        final_obs = observation(x_new, self.perch_point)
        info = {"outcome": outcome, "success": success, "episode_return": self.ep_return[done].clone(),
                "final_obs": final_obs,
                "episode_outcome": outcome[done].clone(), "episode_success": success[done].clone()}
        self.t = self.t + self.config.dt_s
        n_done = int(done.sum())
        obs = final_obs.clone()  # the new states' observation, a copy so that info's does not alias it
        if n_done:
            x_new = x_new.clone()
            x_new[done], self.plant[done], self.prev_applied[done] = (
                a.to(b.dtype) for a, b in zip(self.start_episodes(n_done), (x_new, self.plant, self.prev_applied)))
            self.t = torch.where(done, torch.zeros_like(self.t), self.t)
            self.ep_return = torch.where(done, torch.zeros_like(self.ep_return), self.ep_return)
            obs[done] = observation(x_new[done], self.perch_point)  # finished vehicles start again
        self.state = x_new
        return obs, reward, done, info


def attitude_error(x: torch.Tensor) -> torch.Tensor:
    """Angle (rad) between b_z (column 2 of R) and -x, for states (N, 22)."""
    bzx = x[:, 8]  # R[0, 2]
    bz_norm = torch.linalg.vector_norm(torch.stack([x[:, 8], x[:, 11], x[:, 14]], dim=1), dim=1)
    return torch.acos(torch.clamp(-bzx / bz_norm, -1.0 + 1e-7, 1.0 - 1e-7))


def axis_angle_torch(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula (as ``perchbench.rotations.axis_angle``) for (k, 3) unit axes and (k,) angles."""
    k = torch.zeros(axis.shape[0], 3, 3, dtype=axis.dtype, device=axis.device)
    k[:, 0, 1], k[:, 0, 2] = -axis[:, 2], axis[:, 1]
    k[:, 1, 0], k[:, 1, 2] = axis[:, 2], -axis[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -axis[:, 1], axis[:, 0]
    eye = torch.eye(3, dtype=axis.dtype, device=axis.device)
    a = angle[:, None, None]
    return eye + torch.sin(a) * k + (1 - torch.cos(a)) * (k @ k)
