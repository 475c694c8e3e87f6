"""docs/plugins.md states the task's numbers (the success rule, how a flight ends, the feasibility
margin, the plant's and trackers' rates): they are the code's defaults."""

from __future__ import annotations

from pathlib import Path

from perchbench.feasibility import FEASIBILITY_MARGIN
from perchbench.metrics import SuccessCriteria
from perchbench.simulation import SimulationConfig
from perchbench.tracking import Tracker

PAGE = (Path(__file__).resolve().parent.parent / "docs" / "plugins.md").read_text()
TASK = PAGE[PAGE.index("## The task"):PAGE.index("## A planner")]


def _g(x: float) -> str:
    return f"{x:g}"


def test_the_success_rule_is_the_criteria_defaults():
    c = SuccessCriteria()
    assert f"within {_g(c.contact_error_max_cm)} cm of the perch point" in TASK
    assert f"within {_g(c.pitch_error_max_deg)}° of the" in TASK and f"within {_g(c.pitch_error_max_deg)}° of 90" in TASK
    assert f"at most {_g(c.normal_speed_max_mps)} m/s into the surface" in TASK


def test_how_a_flight_ends_is_the_simulation_defaults():
    s = SimulationConfig()
    assert f"every {_g(1e3 * s.plant_dt_s)} ms" in TASK and s.integrator.upper() in TASK
    assert f"farther than {_g(s.diverge_distance_m)} m from the perch point" in TASK
    assert f"above {_g(s.diverge_body_rate_radps)} rad/s" in TASK
    assert f"{_g(s.timeout_after_plan_s)} s past the end of the plan (at most {_g(s.max_time_s)} s" in TASK


def test_the_feasibility_margin_and_the_rates():
    from perchbench.trackers.se3 import SE3Tracker
    from perchbench.problem.launches import load_launch_set
    from perchbench.problem.vehicle import load_vehicle

    import inspect

    from perchbench.feasibility import check_feasibility

    dt = inspect.signature(check_feasibility).parameters["dt_s"].default
    assert f"sampled every {_g(1e3 * dt)} ms" in TASK
    assert f"`FEASIBILITY_MARGIN` = {_g(FEASIBILITY_MARGIN)}" in TASK
    assert f"less {_g(100 * FEASIBILITY_MARGIN)} % of the span" in TASK and f"under {_g(100 * (1 - FEASIBILITY_MARGIN))} %" in TASK
    rate = SE3Tracker(load_vehicle("default"), load_launch_set("paper").target).rate_hz
    assert f"({_g(rate)} Hz for the built-ins)" in TASK and issubclass(SE3Tracker, Tracker)


OUTSIDE_PLANNER = '''
"""A planner written from docs/plugins.md alone: the launch state to the perch in one Hermite segment."""
import numpy as np

from perchbench.planning import PlanFailed, Planner
from perchbench.trajectory import SampledTrajectory


class StraightIn(Planner):
    name = "straight-in"

    def plan(self, launch):
        target = self.target
        distance = float(target.distance_m(launch.position_m))
        if distance <= 0:
            raise PlanFailed("launch behind the surface")
        speed = 1.0  # m/s into the surface at contact
        duration = 1.0 + 1.5 * distance
        g = np.array([0.0, 0.0, -self.vehicle.gravity_mps2])
        t = np.array([0.0, duration])
        position = np.stack([launch.position_m, target.point_m])
        velocity = np.stack([launch.velocity_mps, -speed * target.normal])
        acceleration = np.stack([launch.acceleration_mps2(self.vehicle), 2.0 * target.normal + g])
        yaw = np.radians(target.surface.yaw_deg)
        return SampledTrajectory(t, position, velocity, acceleration, jerk_mps3=np.zeros((2, 3)),
                                 yaw_rad=np.full(2, yaw))
'''


def test_a_planner_from_outside_the_repository_needs_only_what_the_page_names(tmp_path, monkeypatch):
    """The planner above imports nothing docs/plugins.md does not name (module and name both on the
    page), registers through an entry point as the page says, and flies: a row per launch in results.csv,
    some perched."""
    import ast
    import csv
    import sys

    from perchbench.cli import main
    from run_helpers import install_plugin

    for node in ast.walk(ast.parse(OUTSIDE_PLANNER)):
        if isinstance(node, ast.ImportFrom) and node.module.startswith("perchbench"):
            assert node.module in PAGE, node.module
            for alias in node.names:
                assert f"`{alias.name}`" in PAGE or f" {alias.name}" in PAGE, alias.name
    install_plugin(tmp_path, monkeypatch, "straight_in", OUTSIDE_PLANNER, {"straight-in": "straight_in:StraightIn"})
    try:
        out = tmp_path / "run"
        assert main(["run", "--planner", "straight-in", "--tracker", "se3", "--n", "6", "--quiet", "--out", str(out)]) == 0
        with (out / "results.csv").open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == 6 and all(r["planner"] == "straight-in" for r in rows)
        assert {r["reason"] for r in rows} <= {"perched", "missed", "bad_attitude", "too_fast", "floor", "diverged", "spin",
                                              "timeout", "plan_failed"}
        assert any(r["success"] == "True" for r in rows)
    finally:
        sys.modules.pop("straight_in", None)
