"""nmpc: nonlinear model-predictive tracking of the plan, on the model of ``perchbench/model``.

At each control tick the tracker solves, for each flight, the optimal control problem over a horizon of
``N = horizon_steps`` intervals of ``h = horizon_s / N``::

    min   sum_{j=1..N} |r_x(x_j, t + j h)|^2  +  sum_{j=0..N-1} |r_u(u_j, t + j h)|^2
    s.t.  x_0 = x_hat,   x_{j+1} = F(x_j, u_j, d),   T_min <= u_j <= T_max

with the state ``x = [p, v, q, Omega]`` (plus the four motor thrusts ``T`` where the model has a motor
lag), the motor-thrust commands ``u`` as inputs, and ``F`` the classic Runge-Kutta step (``rk4_substeps``
per interval) of :func:`perchbench.model.casadi_backend.quaternion_rhs`, the same equations the plant
integrates (:mod:`perchbench.model.equations`), plus the estimated acceleration disturbance ``d`` (below). The residuals are scaled by tolerances, so the cost is
unitless and carries over between vehicles::

    r_x = [(p - p_r) / s_p, (v - v_r) / s_v, 2 vec(q_r^* (x) q) / s_q, (Omega - Omega_r) / s_Omega, (T - u_r) / s_u T_h]
    r_u = (u - u_r) / (s_u T_h)          (T_h: the hover thrust of one motor)

The reference ``x_r``, ``u_r`` is the plan's, from the reference table every tracker reads
(:class:`perchbench.reference.ReferenceTable`: position, velocity, attitude, body rates, and the motor
thrusts of the collective thrust and the torque ``J dOmega_r + Omega_r x J Omega_r``). Stage III is
the staged trackers' (:mod:`perchbench.staged_tracking`: the distance to the surface below ``epsilon_m``
within ``switch_window_s`` of the plan's end): from then on, and on every node past the plan's end, the
attitude reference is the perch attitude ``R_P = Q R_r(T)``, the plan's end attitude turned by the
smallest rotation ``Q`` that takes its thrust axis onto the surface's current normal, with zero body
rates, weighted by ``perch_attitude_weight`` times the attitude weight: a terminal attitude on the
perch. ``R_P`` keeps the plan's heading at its end rather than the staged trackers' heading rule: a
policy's rollout may turn its heading by up to 180 deg while it flips, and a perch attitude of another
heading would ask for that turn about the normal in the last tenth of a second (with it, 8 of 100
held-out rl launches ended on the floor). Past the plan's end the nodes also keep the end thrust (the
plan's own extension there, at its end velocity with no acceleration, would have the hover's attitude)
and do not weigh the position and velocity: the plan ends at the contact, and what follows it is the
perch attitude alone.

**Disturbance estimate (offset-free tracking).** The prediction model carries a constant world-frame
acceleration ``d`` (``dv/dt = R e3 T / m + g + d``), estimated each tick from the velocity the model
missed: the last measured state carried one tick by the model under the command in effect gives
``v_model``, and ``d <- d + (1 - exp(-dt / tau_d)) (v - v_model) / dt`` (``tau_d =
disturbance_time_constant_s``; 0: no estimate). The reference thrust is shifted to match (offset-free
MPC's target): ``T_r - m d . R_r e3``, the thrust along the plan's axis that makes up for ``d``, so a
heavier plant moves the thrusts instead of leaving a height error that the cost balances against the
thrust residual. The reference attitude is not tilted into ``d``: a tilted reference held a crosswind's
drift better (seed 1, wind: tracking RMS 0.35 against 0.41 cm) but kept the vehicle tilted at contact
(`severe`, assumed lag: 10 of 10 minsnap flights ``bad_attitude``, 12-18 deg). On a moving surface the
plan is flown in a frame that accelerates with the surface (:class:`perchbench.moving_frame.PlanFrames`);
the model takes that acceleration ``a_s`` as known, ``d = d_hat - a_s``, and estimates the rest.

**An assumed motor lag.** ``model_motor_time_constant_s`` gives the model a first-order motor lag where
the vehicle's own is shorter; the motor states are then the commands in effect filtered by that lag
(the tracker's own estimate, no measurement). With ideal motors in the model, a plant with a 30 ms lag
and a 10 ms delay (``mismatch``) makes its predictions run ahead until the vehicle oscillates into the
floor; with the lag assumed it tracks there, at a cost in nominal precision (``docs/trackers.md``).

**Solver.** A real-time iteration (Diehl, Bock and Schloeder 2005): one Gauss-Newton SQP step a tick
(``iterations``), linearising the dynamics and the residuals at the previous solution shifted by one
tick (interpolated between its nodes), the quadratic program solved by OSQP (sparse ADMM;
``qp_solver = "qrqp"``: casadi's active-set solver), both from the casadi wheel. HPIPM (also in the
wheel, a Riccati recursion on the stage structure the variables are ordered in) reaches the same
optimum but reports most solves of the perch manoeuvre as unconverged at its iteration cap.
The first tick of a flight starts from the reference.

**Latency.** A solve takes time, simulated as the replanning latency is (``latency``): ``"period"``
(default) applies the command one tick after the measurement it was solved from, ``"0"`` at once, a
time in seconds that many ticks later (rounded up), ``"measured"`` after the solve's own wall time
(rounded up to ticks; not deterministic). The state the problem starts from, ``x_hat``, is the
measurement carried over that latency by the model under the commands in effect meanwhile. Each solve
is timed; one slower than the tick period counts as an overrun: columns ``mpc_ms_median``,
``mpc_ms_max``, ``mpc_overruns``.

Deviations from Sun et al. (T-RO 2022): the quaternion error is the vector part of ``q_r^* q`` (theirs the
quaternion difference), and the solve is one RTI step a tick rather than acados' SQP-RTI with a
condensed QP; neither changes the optimum the iteration converges to.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from perchbench.config import POSITIVE, Range, setting
from perchbench.errors import UserInputError
from perchbench.model import State, numpy_backend
from perchbench.replanning import LATENCY_MODES, MAX_LATENCY_S, _seconds
from perchbench.rotations import tilt_to_thrust_axis, to_quaternion
from perchbench.staged_tracking import StagedReferenceTracker, StagedTrackerSettings
from perchbench.tracking import TrackerSettings

QP_SOLVERS = ("osqp", "qrqp")


def _latency_s(text: str) -> float | None:
    """A latency written as seconds, or None for a mode (``period``, ``measured``)."""
    if text in LATENCY_MODES:
        return None
    value = _seconds(text)
    if value is None or not 0.0 <= value <= MAX_LATENCY_S:
        raise UserInputError(f"nmpc: 'latency' must be period, measured or a time in seconds in [0, "
                             f"{MAX_LATENCY_S:g}], got {text!r:.40}")
    return value


@dataclass(frozen=True)
class NMPCSettings(StagedTrackerSettings):
    """The settings of ``nmpc`` (defaults and units in ``nmpc.toml``)."""

    horizon_steps: int = setting(Range(1, 200))
    horizon_s: float = setting(POSITIVE)
    rk4_substeps: int = setting(Range(1, 20))
    iterations: int = setting(Range(1, 50))
    qp_solver: str = setting(choices=QP_SOLVERS)
    latency: str = setting()
    position_tolerance_m: float = setting(POSITIVE)
    velocity_tolerance_mps: float = setting(POSITIVE)
    attitude_tolerance_rad: float = setting(POSITIVE)
    body_rate_tolerance_radps: float = setting(POSITIVE)
    thrust_tolerance: float = setting(POSITIVE)
    perch_attitude_weight: float = setting(POSITIVE)
    model_motor_time_constant_s: float = setting(Range(0.0, 1.0))
    disturbance_time_constant_s: float = setting(Range(0.0, 10.0))

    def __post_init__(self) -> None:
        _latency_s(self.latency)


class NMPCTracker(StagedReferenceTracker):
    """Nonlinear MPC on the plan (module docstring; parameters in ``nmpc.toml``)."""

    name = "nmpc"
    config_file = Path(__file__).with_name("nmpc.toml")
    config_schema: ClassVar[type[TrackerSettings] | None] = NMPCSettings
    in_default_runs = False  # a QP per flight and tick: flown where named (--trackers nmpc)

    def __init__(self, vehicle, target, config=None):
        super().__init__(vehicle, target, config)
        c = self.config
        self.steps = int(c["horizon_steps"])
        self.h = float(c["horizon_s"]) / self.steps
        self.fixed_latency_s = _latency_s(str(c["latency"]))
        # the prediction model: the vehicle, its motor lag at least model_motor_time_constant_s
        tau = max(vehicle.motor_time_constant_s, float(c["model_motor_time_constant_s"]))
        self.model_vehicle = vehicle.scaled(motor_time_constant_s=tau)
        self.estimates_motors = tau > vehicle.motor_time_constant_s  # motor thrusts estimated, not measured
        self.disturbance_tau_s = float(c["disturbance_time_constant_s"])
        self._problem = None

    # ------------------------------------------------------------------ the problem, built once
    def _build(self):
        """The casadi functions: the QP data at a linearisation point, the tick model, the QP solver."""
        import casadi as ca

        from perchbench.model import casadi_backend

        veh, c, n = self.model_vehicle, self.config, self.steps
        nx, nu = casadi_backend.state_size(veh), 4
        rhs = casadi_backend.quaternion_rhs(veh)
        x, u, dt = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("dt")
        d = ca.SX.sym("d", 3)  # the estimated acceleration disturbance (world, m/s^2)

        def f(y, u0):
            return rhs(y, u0) + ca.vertcat(ca.SX.zeros(3), d, ca.SX.zeros(nx - 6))

        def rk4(x0, u0, span, substeps):
            y, step = x0, span / substeps
            for _ in range(substeps):
                k1 = f(y, u0)
                k2 = f(y + step / 2 * k1, u0)
                k3 = f(y + step / 2 * k2, u0)
                k4 = f(y + step * k3, u0)
                y = y + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            return y

        interval = ca.Function("F", [x, u, d], [rk4(x, u, self.h, int(c["rk4_substeps"]))])
        tick = ca.Function("tick", [x, u, dt, d], [rk4(x, u, dt, int(c["rk4_substeps"]))])

        hover = veh.hover_thrust_n / 4
        s_u = float(c["thrust_tolerance"]) * hover
        scale = [float(c["position_tolerance_m"])] * 3 + [float(c["velocity_tolerance_mps"])] * 3 \
            + [float(c["attitude_tolerance_rad"])] * 3 + [float(c["body_rate_tolerance_radps"])] * 3 + [s_u] * (nx - 13)
        x0 = ca.SX.sym("x0", nx)
        xs = [x0] + [ca.SX.sym(f"x{j}", nx) for j in range(1, n + 1)]
        us = [ca.SX.sym(f"u{j}", nu) for j in range(n)]
        x_ref = ca.SX.sym("xr", nx, n + 1)
        u_ref = ca.SX.sym("ur", nu, n)
        att = ca.SX.sym("att", n + 1)  # the attitude weight per node (stage III raises it)
        track = ca.SX.sym("track", n + 1)  # the position and velocity weight per node (0 past the plan's end)
        residuals, defects = [], []
        for j in range(n):
            residuals.append((us[j] - u_ref[:, j]) / s_u)
            defects.append(xs[j + 1] - interval(xs[j], us[j], d))
        for j in range(1, n + 1):
            xj, xr = xs[j], x_ref[:, j]
            inverse = np.array([1.0 / s for s in scale])
            residuals.append(ca.vertcat((xj[0:6] - xr[0:6]) * inverse[0:6] * ca.sqrt(track[j]),
                                        2 * _quaternion_error(xj[6:10], xr[6:10]) * inverse[6:9] * ca.sqrt(att[j]),
                                        (xj[10:] - xr[10:]) * inverse[9:]))
        # the variables stage by stage (HPIPM's structure): u_0, x_1, u_1, ..., x_N
        z = ca.vertcat(us[0], *[ca.vertcat(xs[j], us[j]) for j in range(1, n)], xs[n])
        r, g = ca.vertcat(*residuals), ca.vertcat(*defects)
        jr, jg = ca.jacobian(r, z), ca.jacobian(g, z)
        p = ca.vertcat(x0, ca.vec(x_ref), ca.vec(u_ref), att, track, d)
        qp_data = ca.Function("qp_data", [z, p], [ca.sparsify(ca.mtimes(jr.T, jr)), ca.mtimes(jr.T, r),
                                                  ca.sparsify(jg), g])
        options = {"error_on_fail": False}
        if c["qp_solver"] == "osqp":
            options["osqp"] = {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "polish": False}
        else:
            options.update({"print_iter": False, "print_header": False, "print_info": False})
        solver = ca.conic("nmpc_qp", str(c["qp_solver"]), {"h": qp_data.sparsity_out(0), "a": qp_data.sparsity_out(2)},
                          options)
        u_index = np.concatenate([np.arange(nu)] + [nu + (j - 1) * (nx + nu) + nx + np.arange(nu) for j in range(1, n)])
        x_index = np.concatenate([nu + (j - 1) * (nx + nu) + np.arange(nx) for j in range(1, n + 1)])
        return {"nx": nx, "nu": nu, "qp_data": qp_data, "solver": solver, "tick": tick,
                "u_index": u_index, "x_index": x_index, "nz": int(z.shape[0])}

    # ------------------------------------------------------------------ per batch
    def _reset_state(self, n: int) -> None:
        if self._problem is None:
            self._problem = self._build()
        pb = self._problem
        self._z = [None] * n                  # each flight's last solution (stage-ordered)
        self._pending: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(n)]  # (ready tick, command)
        self._in_effect = np.zeros((n, 4))
        self._motors = np.zeros((n, 4))       # the motor thrusts the model assumes (estimates_motors)
        self._disturbance = np.zeros((n, 3))  # the acceleration disturbance estimate (m/s^2, world)
        self._measured: list[np.ndarray | None] = [None] * n  # each flight's last measured model state
        self._started = np.zeros(n, dtype=bool)
        self._times_ms: list[list[float]] = [[] for _ in range(n)]
        self._overruns = np.zeros(n, dtype=int)
        self._active = np.ones(n, dtype=bool)
        self._lo = np.full(pb["nz"], -np.inf)
        self._hi = np.full(pb["nz"], np.inf)

    def observe_active(self, active: np.ndarray) -> None:
        self._active = np.asarray(active, dtype=bool)

    def flight_columns(self, i: int) -> dict:
        times = np.asarray(self._times_ms[i], dtype=float)
        return {"mpc_ms_median": float(np.median(times)) if len(times) else None,
                "mpc_ms_max": float(times.max()) if len(times) else None,
                "mpc_overruns": int(self._overruns[i])}

    # ------------------------------------------------------------------ the references of a horizon
    def _references(self, i: int, t_s: float, q_now: np.ndarray, perch: bool):
        """Flight ``i``'s state (nx, N + 1) and input (4, N) references from ``t_s`` on, and the node weights
        (2 (N + 1),): the attitude's, then the position's and velocity's."""
        tab, n, nx = self.table, self.steps, self._problem["nx"]
        times = t_s + self.h * np.arange(n + 1)
        k = np.clip(np.rint(times / tab.dt_s).astype(int), 0, len(tab.t_s) - 1)
        # past the plan's end the plan runs on at its end velocity with no acceleration, whose attitude
        # would be the hover's: there the nodes hold the perch (attitude R_P, no rates, the end thrusts)
        end = min(int(np.floor(tab.duration_s[i] / tab.dt_s + 1e-9)), len(tab.t_s) - 1)
        past = times > tab.duration_s[i]
        k_ref = np.where(past, end, k)
        thrust = tab.thrust_n[i, k_ref]
        rot = tab.attitude[i, k_ref]
        # the thrust along the plan's axis that makes up for the disturbance (the offset-free target)
        thrust = thrust - self.vehicle.mass_kg * (rot[:, :, 2] @ self._model_disturbance(i))
        omega = np.where(past[:, None], 0.0, tab.body_rate_radps[i, k_ref])
        torque = numpy_backend.body_torque(self.vehicle.inertia_kgm2, omega,
                                           np.where(past[:, None], 0.0, tab.body_accel_radps2[i, k_ref]))
        motors = numpy_backend.motor_commands(self.vehicle.inverse_allocation_matrix,
                                              np.concatenate([torque, thrust[:, None]], axis=-1))
        motors = np.clip(motors, self.vehicle.thrust_min_n, self.vehicle.thrust_max_n)
        perching = past | perch
        if np.any(perching):  # the plan's end attitude turned to put its thrust axis on the normal
            perch_attitude = tilt_to_thrust_axis(tab.end_attitude[i], self._normal_of(i))
            rot = np.where(perching[:, None, None], perch_attitude, rot)
            omega = np.where(perching[:, None], 0.0, omega)
        weight = np.concatenate([np.where(perching, float(self.config["perch_attitude_weight"]), 1.0),
                                 np.where(past, 0.0, 1.0)])
        q = to_quaternion(rot)
        q = np.where((q @ q_now < 0)[:, None], -q, q)  # the reference's sign nearest the vehicle's
        x_ref = np.concatenate([tab.position_m[i, k], tab.velocity_mps[i, k], q, omega]
                               + ([motors] if nx > 13 else []), axis=1).T
        return x_ref, motors[:-1].T, weight

    def _normal_of(self, i: int) -> np.ndarray:
        normal = self.surface_normal()
        return normal if normal.ndim == 1 else normal[i]

    # ------------------------------------------------------------------ the tick
    def command(self, t_s: float, state: State) -> np.ndarray:
        pb = self._problem
        tick_s = 1.0 / self.rate_hz
        tick = int(round(t_s / tick_s))
        perch = self._update_stage(state.position_m, t_s)
        quaternions = to_quaternion(state.rotation)
        out = self._in_effect.copy()
        for i in np.flatnonzero(self._active):
            if not self._started[i]:  # the first tick: the plan's own thrusts until a solve takes over
                self._in_effect[i] = self._references(i, t_s, quaternions[i], bool(perch[i]))[1][:, 0]
                self._motors[i] = self._in_effect[i]
                self._started[i] = True
            elif self.estimates_motors:  # the assumed lag over the last tick, under the command in effect
                self._motors[i] += self._motor_gain(tick_s) * (self._in_effect[i] - self._motors[i])
            motors = self._motors[i] if self.estimates_motors else state.array[i, 18:22]
            x_hat = np.concatenate([state.position_m[i], state.velocity_mps[i], quaternions[i], state.body_rate_radps[i]]
                                   + ([motors] if pb["nx"] > 13 else []))
            self._observe_disturbance(i, x_hat, tick_s)
            delay = 1 if self.fixed_latency_s is None else int(math.ceil(self.fixed_latency_s / tick_s - 1e-9))
            x_hat = self._carried(i, x_hat, tick, delay, tick_s)
            t0 = time.perf_counter()
            u0 = self._solve(i, x_hat, t_s + delay * tick_s, quaternions[i], bool(perch[i]), tick_s)
            elapsed = time.perf_counter() - t0
            self._times_ms[i].append(1e3 * elapsed)
            self._overruns[i] += elapsed > tick_s
            if self.config["latency"] == "measured":
                delay = max(1, int(math.ceil(elapsed / tick_s - 1e-9)))
            self._pending[i].append((tick + delay, u0))
            self._in_effect[i] = self._take(i, tick)
            out[i] = self._in_effect[i]
        return out

    def _observe_disturbance(self, i: int, x_hat: np.ndarray, tick_s: float) -> None:
        """Move the disturbance estimate by the velocity the model missed over the last tick.

        ``d <- d + (1 - exp(-dt / tau_d)) (v - v_model) / dt``, with ``v_model`` the last measured state
        carried one tick by the model (with ``d``) under the command in effect: a first-order filter,
        of time constant ``tau_d``, of the acceleration the model lacks."""
        last, self._measured[i] = self._measured[i], x_hat
        if self.disturbance_tau_s <= 0 or last is None:
            return
        predicted = np.asarray(self._problem["tick"](last, self._in_effect[i], tick_s, self._model_disturbance(i))).ravel()
        gain = 1.0 - math.exp(-tick_s / self.disturbance_tau_s)
        self._disturbance[i] += gain * (x_hat[3:6] - predicted[3:6]) / tick_s

    def _model_disturbance(self, i: int) -> np.ndarray:
        """Flight ``i``'s ``d`` in the model: the estimate, less the acceleration of the frame the plan is
        flown in (a moving surface's, :meth:`surface_acceleration_mps2`), known rather than estimated."""
        frame = self.surface_acceleration_mps2()
        return self._disturbance[i] - (frame[i] if np.ndim(frame) == 2 else frame)

    def _motor_gain(self, span_s: float) -> float:
        """How far a first-order motor of the model's lag moves toward a constant command in ``span_s``."""
        return 1.0 - math.exp(-span_s / self.model_vehicle.motor_time_constant_s)

    def _take(self, i: int, tick: int) -> np.ndarray:
        """The command in effect at ``tick``: the newest one ready by then."""
        ready = [(k, u) for k, u in self._pending[i] if k <= tick]
        if ready:
            newest = max(ready, key=lambda item: item[0])
            self._pending[i] = [(k, u) for k, u in self._pending[i] if k > newest[0]]
            return newest[1]
        return self._in_effect[i]

    def _carried(self, i: int, x_hat: np.ndarray, tick: int, delay: int, tick_s: float) -> np.ndarray:
        """The measured state carried over ``delay`` ticks by the model under the commands in effect then."""
        if delay == 0:
            return x_hat
        tick_model = self._problem["tick"]
        u = self._in_effect[i]
        pending = sorted(self._pending[i], key=lambda item: item[0])
        x = x_hat
        for k in range(tick, tick + delay):
            for ready, command in pending:
                if ready <= k:
                    u = command
            x = np.asarray(tick_model(x, u, tick_s, self._model_disturbance(i))).ravel()
        return x

    def _solve(self, i: int, x_hat: np.ndarray, t_s: float, q_now: np.ndarray, perch: bool, tick_s: float) -> np.ndarray:
        pb = self._problem
        nx, nu, n = pb["nx"], pb["nu"], self.steps
        x_ref, u_ref, weight = self._references(i, t_s, q_now, perch)
        z = self._shifted(i, tick_s)
        if z is None:  # from the reference
            z = np.zeros(pb["nz"])
            z[pb["u_index"]] = u_ref.T.ravel()
            z[pb["x_index"]] = x_ref[:, 1:].T.ravel()
        params = np.concatenate([x_hat, x_ref.T.ravel(), u_ref.T.ravel(), weight, self._model_disturbance(i)])
        lo, hi = self._lo, self._hi
        for _ in range(int(self.config["iterations"])):
            h, g, a, defect = pb["qp_data"](z, params)
            lo[pb["u_index"]] = self.vehicle.thrust_min_n - z[pb["u_index"]]
            hi[pb["u_index"]] = self.vehicle.thrust_max_n - z[pb["u_index"]]
            d = -np.asarray(defect).ravel()
            sol = pb["solver"](h=h, g=g, a=a, lba=d, uba=d, lbx=lo, ubx=hi)
            if not pb["solver"].stats().get("success", False):
                break
            z = z + np.asarray(sol["x"]).ravel()
            q_nodes = z[pb["x_index"]].reshape(n, nx)[:, 6:10]  # keep the quaternions unit
            z[pb["x_index"]] = _with_unit_quaternions(z[pb["x_index"]].reshape(n, nx), q_nodes).ravel()
        self._z[i] = z
        return np.clip(z[pb["u_index"][:nu]], self.vehicle.thrust_min_n, self.vehicle.thrust_max_n)

    def _shifted(self, i: int, tick_s: float) -> np.ndarray | None:
        """The last solution moved on by one tick, interpolated between its nodes (None: none yet)."""
        z = self._z[i]
        if z is None:
            return None
        pb = self._problem
        nx, nu, n = pb["nx"], pb["nu"], self.steps
        xs = z[pb["x_index"]].reshape(n, nx)
        us = z[pb["u_index"]].reshape(n, nu)
        s = min(tick_s / self.h, 1.0)
        xs_next = np.vstack([xs[1:], xs[-1:]])
        us_next = np.vstack([us[1:], us[-1:]])
        xs_new = _with_unit_quaternions((1 - s) * xs + s * xs_next, None)
        out = z.copy()
        out[pb["x_index"]] = xs_new.ravel()
        out[pb["u_index"]] = ((1 - s) * us + s * us_next).ravel()
        return out


def _quaternion_error(q, q_ref):
    """The vector part of ``q_ref^* (x) q`` (casadi, (w, x, y, z) quaternions): half the rotation vector
    from the reference to ``q`` for small errors."""
    import casadi as ca

    w1, x1, y1, z1 = q_ref[0], -q_ref[1], -q_ref[2], -q_ref[3]
    w2, x2, y2, z2 = q[0], q[1], q[2], q[3]
    return ca.vertcat(w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                      w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                      w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


def _with_unit_quaternions(nodes: np.ndarray, q: np.ndarray | None) -> np.ndarray:
    """State nodes (K, nx) with their quaternions (entries 6:10) scaled to unit length."""
    out = nodes.copy()
    q = out[:, 6:10] if q is None else q
    out[:, 6:10] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return out
