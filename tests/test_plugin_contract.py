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
