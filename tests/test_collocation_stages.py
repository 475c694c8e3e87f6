"""The collocation NLP in stage order (``solver = "fatrop"``): the same NLP as the block-ordered one (its
cost and constraints at IPOPT's solution, mapped over), the map between the two layouts, and FATROP's
plans against IPOPT's on launches and replans."""

from __future__ import annotations

import numpy as np
import pytest

from perchbench.errors import UserInputError
from perchbench.problem.launches import load_launch_set
from perchbench.problem.surface import load_surface
from perchbench.problem.vehicle import load_vehicle
from perchbench.planners.collocation import CollocationPlanner


def _planners(surface: str = "wall", vehicle: str = "default", **settings):
    launch_set = load_launch_set("paper").on_surface(load_surface(surface))
    out = []
    for solver in ("ipopt", "fatrop"):
        p = CollocationPlanner(load_vehicle(vehicle), launch_set.target, {"solver": solver, **settings})
        p.setup()
        out.append(p)
    return launch_set, out


@pytest.mark.parametrize("surface, vehicle, settings", [
    ("wall", "default", {}),
    ("incline-60", "default", {}),  # a tilted normal: the surface as constraint rows, not bounds
    ("wall", "default", {"hermite_simpson_form": "compressed", "angular_acceleration_max_radps2": 400.0}),
    ("floor", "default", {"model_motor_time_constant_s": 0.03, "intervals": 12}),  # motor states (nx = 17)
    ("wall", "crazyflie", {"terminal_yaw": "free", "heading_constraint": False}),
])
def test_the_stage_form_is_the_same_nlp(surface, vehicle, settings):
    """IPOPT's solution of the block-ordered NLP, mapped into the stage order: the stage form's cost is
    the block form's to 1e-9 and its constraints hold as well as the block form's do (the chain and the
    launch rows included); mapped back it is the same vector."""
    launch_set, (ipopt, fatrop) = _planners(surface, vehicle, **settings)
    grid, staged = fatrop.grid, fatrop.grid.staged
    f_block = ipopt.grid.solver.get_function("nlp_f")  # (w, p) -> f, as the solvers evaluate them
    f_staged = grid.fatrop_solver.get_function("nlp_f")
    g_staged = grid.fatrop_solver.get_function("nlp_g")
    for launch in launch_set.generate(2, seed=3):
        w = ipopt.plan(launch).warm_start["x"]
        x0 = ipopt.launch_state(launch)
        psi0 = ipopt.launch_heading(launch)
        p = np.concatenate([x0, ipopt.target.point_m, [ipopt.target.floor_z_m], [-np.sin(psi0), np.cos(psi0)]])
        w_staged = staged.from_grid(w, x0)
        np.testing.assert_allclose(staged.to_grid(w_staged), w, rtol=0, atol=1e-15)
        assert float(f_staged(w_staged, p)) == pytest.approx(float(f_block(w, p)), rel=1e-9)
        g = np.asarray(g_staged(w_staged, p), float).ravel()
        violation = max(np.max(np.maximum(staged.lbg - g, 0.0)), np.max(np.maximum(g - staged.ubg, 0.0)))
        assert violation <= ipopt.last_solution.max_violation + 1e-12  # no row the block form does not hold
        assert len(staged.structure["nx"]) == grid.n + 1 and staged.structure["nu"][-1] == 0


def test_fatrop_plans_as_ipopt_does():
    """Six launches: FATROP's plans meet every constraint of the block-ordered NLP to the solution
    tolerance and cost at most 0.5 % more than IPOPT's (both stop at a tolerance of 1e-3: either may be
    the lower), with no fallback to IPOPT."""
    launch_set, (ipopt, fatrop) = _planners()
    for launch in launch_set.generate(6, seed=21):
        ipopt.plan(launch)
        fatrop.plan(launch)
        a, b = ipopt.last_solution, fatrop.last_solution
        assert b.status == "Solve_Succeeded" and "FATROP" not in b.guess
        assert b.max_violation <= fatrop.config["solution_tolerance"]
        assert b.cost <= a.cost * 1.005  # (not the duration: the cost is flat in T, it moves 5 %)


def test_a_fatrop_failure_falls_back_to_ipopt_and_replans_solve():
    """FATROP stopped after 2 iterations: IPOPT solves from the same guess (the guess says why); a warm
    replan (FATROP, the replans' cap) from the reference state halfway solves and keeps the arrival."""
    from perchbench.replanning import reference_state
    from perchbench.trajectory import ShiftedTrajectory

    launch_set = load_launch_set("paper")
    vehicle = load_vehicle("default")
    capped = CollocationPlanner(vehicle, launch_set.target, {"solver": "fatrop", "fatrop_max_iter": 2})
    launch = launch_set.generate(1, seed=4)[0]
    capped.plan(launch)
    assert "FATROP: Maximum_Iterations_Exceeded" in capped.last_solution.guess
    assert capped.last_solution.status == "Solve_Succeeded"
    planner = CollocationPlanner(vehicle, launch_set.target, {"solver": "fatrop", "replan_intervals": 0,
                                                              "replan_ipopt_max_iter": 10})
    plan = ShiftedTrajectory(planner.plan(launch), 0.0)
    t0 = round(plan.duration / 2, 2)
    replan = planner.replan(reference_state(vehicle, plan, t0), t0, plan)
    assert replan.duration == pytest.approx(plan.duration - t0, abs=1e-6)
    assert planner.last_solution.max_violation <= planner.config["replan_solution_tolerance"]


def test_fatrop_needs_hermite_simpson():
    launch_set = load_launch_set("paper")
    with pytest.raises(UserInputError, match=r"solver = 'fatrop' needs method = 'hermite-simpson'"):
        CollocationPlanner(load_vehicle("default"), launch_set.target, {"solver": "fatrop", "method": "legendre"})
