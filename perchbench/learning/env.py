"""The batched perching environment in torch: thousands of vehicles stepped at once.

**Physics.** Every vehicle steps through the model of :mod:`perchbench.model` (the equations of
:mod:`perchbench.model.equations`, RK4 or Euler, R projected onto SO(3)), compiled with the reward and
the episode ends into one parallel loop over the batch (:mod:`perchbench.learning.env_kernel`); the
task's rules (observation, outcomes, success, box) are those of :mod:`perchbench.problem.task`.

**Observation** (18 numbers, :func:`perchbench.problem.task.observation`): position
relative to the perch point (m, / 1), velocity (m/s, / 2), R row-major (9), body rates (rad/s, / 10);
3 more on surfaces (below).

**Action.** The actor outputs a Gaussian over ``z`` (4,); the motor thrusts are
``T_i = T_min + (tanh(z_i) + 1) / 2 (T_max - T_min)`` (:func:`perchbench.problem.task.thrust_from_action`) (a squashed Gaussian mapped into the motor limits).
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

* ``contact`` (x crosses 0; the state is interpolated to the wall like ``perchbench.problem.contact``):
  ``+contact_bonus`` minus penalties on the contact error (``k_e min(e / 0.1, 3)``), the
  thrust-axis error (``k_att att / 0.35``, not saturated so that it pulls from any attitude), the
  deviation of the normal speed from
  ``target_normal_speed_mps`` (``k_vn min(|v_n - v*|, 2)``), the tangential speed and the body rates,
  plus ``success_bonus`` (0 by default) when the contact meets the success criteria of
  ``perchbench.problem.task.judge_contact``: the graded terms pull towards a good contact, the bonus makes the
  criteria themselves worth reaching (a contact 9 degrees short of upright otherwise earns almost
  as much as a perfect one).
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
parameters; the motors start at that plant's hover thrust. ``tests/test_domain_randomization.py``
checks the randomised step against ``perchbench.model.step`` on the sampled vehicles to 1e-10.

**Surfaces** (``incline_range_deg = [low, high]``): each episode draws its surface's incline i uniformly
from the range (a ninth uniform draw of its launch) and flies in that surface's frame
(:mod:`perchbench.problem.surface`): there every surface is the wall above, faced from x < 0, and only
gravity turns, ``g_S = -g R_S^T e_z = -g (-cos i, 0, sin i)`` (the heading drops out: gravity is
vertical). The policy observes world up in that frame, ``-g_S / g``, after the 18 numbers above
(:data:`perchbench.problem.task.CONDITION_SIZE`); the launch's near-hover attitude is the world's turned
into the frame, ``Ry(90 - i)^T R_tilt``; the floor is the plane ``up . p = floor_z`` (the world's ground
``floor_z`` below the perch point). Reward, contact and success are the wall's, read in the frame: the
thrust axis against the normal, the in-plane error along u and v, the normal speed. Without a range the
env is the wall's, draw for draw.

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
from perchbench.kernels import TransitionOutputs, TransitionWork, launch_states, restart_episodes
from perchbench.learning import env_kernel
from perchbench.problem.task import CONDITION_SIZE, OBS_SIZE, TRAINING_BOUNDS, Outcome  # noqa: F401 (OBS_SIZE: the networks read it here)
from perchbench.problem.task import observation as task_observation
from perchbench.problem.vehicle import Vehicle

ACT_SIZE = 4
OUTCOMES = tuple(outcome.label for outcome in Outcome)
"""Outcome names by code (:class:`perchbench.problem.task.Outcome`)."""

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
    floor_z: float = TRAINING_BOUNDS.floor_z_m
    # launch distribution, relative to the perch point (wider than the paper set)
    position_min: list = field(default_factory=lambda: [-1.7, -0.65, -0.65])
    position_max: list = field(default_factory=lambda: [-0.35, 0.65, 0.65])
    velocity_min: list = field(default_factory=lambda: [-0.65, -0.65, -0.65])
    velocity_max: list = field(default_factory=lambda: [0.65, 0.65, 0.65])
    tilt_max_deg: float = 7.0
    # box: leaving it ends the episode as a crash
    box_x_min: float = TRAINING_BOUNDS.x_min_m
    box_yz_max: float = TRAINING_BOUNDS.yz_half_width_m
    max_body_rate_radps: float = TRAINING_BOUNDS.body_rate_max_radps
    # the paper's running cost
    w1: float = 2.0
    w2: float = 1.0
    w3: float = 0.1
    # terminal terms (see the module docstring)
    contact_bonus: float = 10.0
    success_bonus: float = 0.0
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
    # action limits (perchbench.command_limits.limit_commands on the nominal model; 0 = none)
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
    # surfaces: [low, high] (deg) makes a surface-conditioned env (see the module docstring); []: the wall
    incline_range_deg: list = field(default_factory=list)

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
        for key in ("success_bonus", "w_action_rate", "w_body_rate", "action_body_rate_max_radps", "action_angular_acceleration_max_radps2"):
            if getattr(cfg, key) < 0:
                raise UserInputError(f"{where}: {key} must be >= 0, got {getattr(cfg, key)}")
        if not 0 <= cfg.action_thrust_margin < 0.5:
            raise UserInputError(f"{where}: action_thrust_margin must be in [0, 0.5), got {cfg.action_thrust_margin}")
        inclines = list(cfg.incline_range_deg)
        if inclines and not (len(inclines) == 2 and 0.0 <= float(inclines[0]) <= float(inclines[1]) <= 180.0):
            raise UserInputError(f"{where}: incline_range_deg must be [] (the wall) or [low, high] with "
                                 f"0 <= low <= high <= 180 (deg), got {cfg.incline_range_deg}")
        return cfg

    @property
    def surface_conditioned(self) -> bool:
        """True for an env over a range of inclines, whose policy observes world up in the surface frame."""
        return len(self.incline_range_deg) == 2

    @property
    def obs_size(self) -> int:
        """The policy's observation size: 18, plus :data:`CONDITION_SIZE` when surface-conditioned."""
        return OBS_SIZE + (CONDITION_SIZE if self.surface_conditioned else 0)

    @property
    def has_action_limits(self) -> bool:
        return (self.action_thrust_margin > 0 or self.action_body_rate_max_radps > 0
                or self.action_angular_acceleration_max_radps2 > 0)

    @property
    def shaped_for_smoothness(self) -> bool:
        return self.w_action_rate > 0 or self.w_body_rate > 0

    def to_dict(self) -> dict:
        return asdict(self)


# ------------------------------------------------------------------------------ observation, action
def action_from_thrust(thrust_n: float, thrust_min: float, thrust_max: float) -> float:
    """The pre-squash action that gives ``thrust_n`` per motor (inverse of
    :func:`perchbench.problem.task.thrust_from_action`)."""
    u = 2.0 * (thrust_n - thrust_min) / (thrust_max - thrust_min) - 1.0
    return math.atanh(max(-0.999, min(0.999, u)))


# ---------------------------------------------------------------------------------------- the env
class PerchEnv:
    """N vehicles perching at once, reset automatically at the end of their episodes.

    ``reset()`` -> observation (N, 18); ``step(z)`` with pre-squash actions (N, 4) -> (observation,
    reward, done, info) where ``done`` marks transitions that ended an episode (the returned observation
    is then the first of the next episode) and ``info`` holds ``outcome`` (N,) codes into ``OUTCOMES``,
    ``success`` (N,) bools (contact meeting ``perchbench.metrics.SuccessCriteria`` defaults) and the
    episode returns of the finished vehicles. Observations and rewards come in ``dtype``; the episode
    state (``state``, ``t``, ``ep_return``, ``plant``, ``prev_applied``) is float64.
    """

    def __init__(self, vehicle: Vehicle, n: int, config: EnvConfig | None = None, seed: int = 0,
                 dtype=torch.float32, device="cpu"):
        if not env_kernel.AVAILABLE:
            raise UserInputError("the perching environment needs numba (pip install numba)")
        if str(device) != "cpu":
            raise UserInputError(f"the perching environment runs on the CPU (its compiled transition); got device {device!r}")
        self.vehicle = vehicle
        self.n = int(n)
        self.config = config or EnvConfig()
        self.thrust_min = float(vehicle.thrust_min_n)
        self._nominal_row = torch.tensor([[1.0, 1.0, float(vehicle.motor_time_constant_s), 0.0, 1.0]], dtype=torch.float64)
        self.thrust_max = float(vehicle.thrust_max_n)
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
        # the episode state, kept as float64 arrays (views through the properties below)
        self._x = np.zeros((self.n, 22))
        self._t = np.zeros(self.n)
        self._return = np.zeros(self.n)
        self._plant = self.nominal_plant(self.n).numpy()
        self._prev = self.plant_hover(torch.from_numpy(self._plant)).numpy()
        self._kernel_params = env_kernel.env_parameters(vehicle, self.config, self.hover_motor)
        self._kernel_model = vehicle.model_parameters
        self.obs_size = self.config.obs_size
        self._inclines = np.asarray(self.config.incline_range_deg, dtype=float)
        self._g = float(np.linalg.norm(vehicle.gravity_vector))
        self._gravity = self.nominal_gravity(self.n)
        self._kernel_perch = np.asarray(self.config.perch_point, dtype=float)
        self._launch_box = tuple(np.asarray(v, dtype=float) for v in (c.position_min, c.position_max, c.velocity_min,
                                                                       c.velocity_max))
        self._tilt_max_rad = math.radians(c.tilt_max_deg)
        self._kernel_work = TransitionWork.empty(self.n)

    # -------------------------------------------------------------------- the episode state
    # float64 arrays inside (the compiled transition reads and writes them in place); the properties give
    # torch views that share their memory, and setting one copies the value in

    @property
    def state(self) -> torch.Tensor:
        """(N, 22) the vehicles' flat states, float64."""
        return torch.from_numpy(self._x)

    @state.setter
    def state(self, value) -> None:
        self._x = _float64_array(value, (self.n, 22))

    @property
    def t(self) -> torch.Tensor:
        """(N,) time since each episode started (s), float64."""
        return torch.from_numpy(self._t)

    @t.setter
    def t(self, value) -> None:
        self._t = _float64_array(value, (self.n,))

    @property
    def ep_return(self) -> torch.Tensor:
        """(N,) the return of each running episode so far, float64."""
        return torch.from_numpy(self._return)

    @ep_return.setter
    def ep_return(self, value) -> None:
        self._return = _float64_array(value, (self.n,))

    @property
    def plant(self) -> torch.Tensor:
        """(N, 5) each vehicle's plant (``perchbench.kernels.PLANT_COLUMNS``), float64."""
        return torch.from_numpy(self._plant)

    @plant.setter
    def plant(self, value) -> None:
        self._plant = _float64_array(value, (self.n, 5))

    @property
    def gravity(self) -> torch.Tensor:
        """(N, 3) each vehicle's gravity in its episode's frame (m/s^2, float64): the model's, or in a
        surface-conditioned env ``-g R_S^T e_z`` of its surface."""
        return torch.from_numpy(self._gravity)

    @gravity.setter
    def gravity(self, value) -> None:
        self._gravity = _float64_array(value, (self.n, 3))

    def nominal_gravity(self, k: int) -> np.ndarray:
        """(k, 3) the model's gravity vector (the wall's frame)."""
        return np.repeat(np.asarray(self.vehicle.gravity_vector, dtype=float)[None], k, axis=0)

    def surface_gravity(self, incline_deg) -> np.ndarray:
        """(k, 3) gravity in the frames of surfaces at ``incline_deg`` (k,): ``-g (-cos i, 0, sin i)``,
        the wall's (i = 90) exactly the model's."""
        from perchbench.problem.surface import Surface

        return np.stack([-self._g * Surface(incline_deg=float(i)).up_in_frame + 0.0 if float(i) != 90.0
                         else np.asarray(self.vehicle.gravity_vector, dtype=float) for i in np.atleast_1d(incline_deg)])

    @property
    def prev_applied(self) -> torch.Tensor:
        """(N, 4) the thrust each plant received last step (N), float64."""
        return torch.from_numpy(self._prev)

    @prev_applied.setter
    def prev_applied(self, value) -> None:
        self._prev = _float64_array(value, (self.n, 4))

    # -------------------------------------------------------------------- plants
    def nominal_plant(self, k: int) -> torch.Tensor:
        """(k, 5) plant rows of the nominal vehicle (``perchbench.kernels.PLANT_COLUMNS``), float64."""
        return self._nominal_row.expand(k, 5).clone()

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
        """``k`` new episodes: (launch states (k, 22), plants (k, 5), thrust held before launch (k, 4)),
        float64. The launch is drawn first, then (with domain randomisation) the plant; motors start at
        the plant's hover thrust."""
        x, _, plant, hover = self._start_arrays(k)
        return torch.from_numpy(x), torch.from_numpy(plant), torch.from_numpy(hover)

    def _start_arrays(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`start_episodes` as arrays, with the launch observations: (x, observation, plant, hover)."""
        x, obs, gravity = self._launch_arrays(k)
        self._launch_gravity = gravity
        plant = self._episode_plants(k)
        hover = np.repeat(self.hover_motor * plant[:, 0:1], 4, axis=1)
        x[:, 18:22] = hover
        return x, obs, plant, hover

    def _episode_plants(self, k: int) -> np.ndarray:
        """The plants (k, 5) of ``k`` new episodes: sampled with domain randomisation, else nominal."""
        if self.config.domain_randomization:
            return self.sample_plant(k).numpy()
        return np.repeat(self._nominal_row.numpy(), k, axis=0)

    # -------------------------------------------------------------------- launches
    def sample_launch(self, k: int) -> torch.Tensor:
        """``k`` launch states (k, 22) from the training launch distribution (eight uniform draws each from
        the env's generator, :func:`perchbench.kernels.launch_states`)."""
        return torch.from_numpy(self._launch_arrays(k)[0])

    def _launch_arrays(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Launch states (k, 22), their observations (k, obs_size) and gravity vectors (k, 3), float64."""
        x, obs, gravity = np.empty((k, 22)), np.empty((k, self.obs_size)), np.empty((k, 3))
        launch_states(self._launch_uniforms(k), *self._launch_box, self._kernel_perch, self._tilt_max_rad,
                      float(self.hover_motor), self._inclines, self._g, x, obs, gravity)
        if not self.config.surface_conditioned:
            gravity[:] = self.nominal_gravity(k)
        return x, obs, gravity

    def _launch_uniforms(self, k: int) -> np.ndarray:
        """The uniform draws (k, 8; 9 when surface-conditioned) of ``k`` launches
        (:func:`perchbench.kernels.launch_states`), float64."""
        g, kw = self.generator, dict(dtype=self.dtype, device=self.device)
        # drawn as position (3), velocity (3), tilt, azimuth (and the incline), each in the env's dtype
        parts = [torch.rand(k, 3, generator=g, **kw), torch.rand(k, 3, generator=g, **kw),
                 torch.rand(k, 1, generator=g, **kw), torch.rand(k, 1, generator=g, **kw)]
        if self.config.surface_conditioned:
            parts.append(torch.rand(k, 1, generator=g, **kw))
        return torch.cat(parts, dim=1).to(torch.float64).numpy()

    def reset(self, state: torch.Tensor | None = None, gravity=None) -> torch.Tensor:
        """Start all N episodes (from ``state`` (N, 22) if given, on the nominal plant, with ``gravity``
        (N, 3; default the model's), else from the launch distribution, with domain randomisation on
        sampled plants)."""
        if state is None:
            self.state, self.plant, self.prev_applied = self.start_episodes(self.n)
            self._gravity = self._launch_gravity
        else:
            self.state = state
            self.plant = self.nominal_plant(self.n)
            self.prev_applied = self.plant_hover(self.plant)
            self._gravity = self.nominal_gravity(self.n) if gravity is None else _float64_array(gravity, (self.n, 3))
        self._t = np.zeros(self.n)
        self._return = np.zeros(self.n)
        return self.observe()

    def observe(self) -> torch.Tensor:
        """The observations (N, obs_size) of the current states, in the env's dtype."""
        return torch.from_numpy(self.observation_of(self._x, self._gravity)).to(self.dtype)

    def observation_of(self, x: np.ndarray, gravity: np.ndarray | None = None) -> np.ndarray:
        """Observations (N, obs_size) of states x (N, 22) in frames of ``gravity`` (N, 3), float64: the
        state's (:func:`perchbench.problem.task.observation`), then world up when surface-conditioned."""
        obs = task_observation(x, self._kernel_perch)
        if not self.config.surface_conditioned:
            return obs
        gravity = self.nominal_gravity(len(obs)) if gravity is None else np.asarray(gravity, dtype=float)
        return np.concatenate([obs, -gravity / np.linalg.norm(gravity, axis=1, keepdims=True)], axis=1)

    # -------------------------------------------------------------------- dynamics + reward
    def transition(self, x: torch.Tensor, z: torch.Tensor, t: torch.Tensor, plant: torch.Tensor | None = None,
                   prev_applied: torch.Tensor | None = None, gravity=None):
        """One step without resets: (next state, reward, outcome code, success) for states ``x``; see
        :meth:`transition_full` (``plant`` default nominal; ``prev_applied`` default the thrust this step
        applies, i.e. no delayed command and no action-rate penalty)."""
        return self.transition_full(x, z, t, plant, prev_applied, gravity)[:4]

    def transition_full(self, x: torch.Tensor, z: torch.Tensor, t: torch.Tensor, plant: torch.Tensor | None = None,
                        prev_applied: torch.Tensor | None = None, gravity=None):
        """One step without resets on the plants ``plant`` (N, 5) that received ``prev_applied`` (N, 4)
        last step, with gravity ``gravity`` (N, 3; default the model's, the wall's frame): (next state,
        reward, outcome code, success, thrust applied (N, 4) float64).

        Runs the compiled :func:`perchbench.learning.env_kernel.transition_kernel` (float64 inside, results
        in the env's dtype)."""
        n = x.shape[0]
        if plant is None:
            plant = self.nominal_plant(n)
        out = self._transition_arrays(x, z, t, plant, prev_applied, gravity)
        return tuple(torch.from_numpy(a).to(x.dtype) if i < 2 else torch.from_numpy(a) for i, a in enumerate(out[:5]))

    def _transition_arrays(self, x: torch.Tensor, z: torch.Tensor, t: torch.Tensor, plant: torch.Tensor,
                           prev_applied: torch.Tensor | None, gravity=None) -> tuple[np.ndarray, ...]:
        """The compiled transition on float64 arrays: (next states, rewards, outcomes, success, applied
        thrusts, observations of the next states)."""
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
        gravity_np = self.nominal_gravity(n) if gravity is None else _float64_array(gravity, (n, 3))
        out = TransitionOutputs.empty(n, self.obs_size)
        env_kernel.transition_kernel(xs, zs, ts, self._kernel_perch, self._kernel_params, self._kernel_model,
                                     plant_np, prev_np, gravity_np, out, TransitionWork.empty(n))
        return out

    def step(self, z: torch.Tensor):
        """Advance every vehicle by one control step with pre-squash actions ``z`` (N, 4)."""
        out = TransitionOutputs.empty(self.n, self.obs_size)
        zs = z.detach().to(torch.float64, memory_format=torch.contiguous_format).numpy()
        env_kernel.transition_kernel(self._x, zs, self._t, self._kernel_perch, self._kernel_params, self._kernel_model,
                                     self._plant, self._prev, self._gravity, out, self._kernel_work)
        dtype = self.dtype
        self._prev = out.applied
        self._return = self._return + out.reward
        self._t = self._t + self.config.dt_s
        self._x = out.state
        done = out.outcome > 0
        final_obs = torch.from_numpy(out.observation).to(dtype)
        episode_return = torch.from_numpy(self._return[done]).to(dtype)
        info = {"outcome": torch.from_numpy(out.outcome), "success": torch.from_numpy(out.success),
                "final_obs": final_obs, "episode_return": episode_return,
                "episode_outcome": torch.from_numpy(out.outcome[done]), "episode_success": torch.from_numpy(out.success[done])}
        next_obs = final_obs.clone()
        n_done = episode_return.shape[0]
        if n_done:  # finished vehicles start again: new launch, plant and held thrust, the new launch's observation
            gravity = self._gravity if self.config.surface_conditioned else np.empty_like(self._gravity)
            restart_episodes(done, self._launch_uniforms(n_done), self._episode_plants(n_done), *self._launch_box,
                             self._kernel_perch, self._tilt_max_rad, float(self.hover_motor), self._inclines, self._g,
                             self._x, next_obs.numpy(), self._plant, self._prev, self._t, self._return, gravity)
        return next_obs, torch.from_numpy(out.reward).to(dtype), torch.from_numpy(done), info


def _float64_array(value, shape: tuple) -> np.ndarray:
    """A contiguous float64 copy of a tensor or array of ``shape``."""
    if isinstance(value, torch.Tensor):
        value = value.detach().to(torch.float64).numpy()
    return np.array(np.broadcast_to(np.asarray(value, dtype=np.float64), shape), dtype=np.float64, order="C")
