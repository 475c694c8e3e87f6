"""The harness with third-party plug-ins: entry-point registration, failing planners as result rows,
crashes into the floor as result rows, nothing lost."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest

from perchbench.cli import main
from run_helpers import install_plugin
from perchbench.registry import planner_class, planner_names

PLUGIN_MODULE = '''
import numpy as np
from perchbench.planners.template import QuinticPlanner
from perchbench.planning import PlanFailed
from perchbench.trajectory import PiecewisePolynomialTrajectory


class OddFails(QuinticPlanner):
    """Plans like the template, but refuses odd launches (a solver failure)."""
    def plan(self, launch):
        if launch.index % 2:
            raise PlanFailed("solver status: Infeasible_Problem_Detected")
        return super().plan(launch)


class Crashes(QuinticPlanner):
    """A broken plug-in: raises an unexpected exception on launch 1."""
    def plan(self, launch):
        if launch.index == 1:
            return 1 / 0
        return super().plan(launch)


class Dives(QuinticPlanner):
    """Plans a straight 3 m descent in 2 s (below the floor): the flight must end on the floor."""
    def plan(self, launch):
        p0 = launch.position_m
        c = np.zeros((1, 3, 4))
        c[0, :, 0] = p0
        c[0, 2, 2] = -2.25  # z(t) = z0 - 2.25 t^2 + 0.75 t^3: 3 m down in 2 s, at most 4.5 m/s^2
        c[0, 2, 3] = 0.75
        return PiecewisePolynomialTrajectory(np.array([0.0, 2.0]), c)
'''


@pytest.fixture()
def third_party(tmp_path, monkeypatch):
    """A fake installed distribution that registers planners with one line each, as a user would."""
    install_plugin(tmp_path, monkeypatch, "thirdparty_planners", PLUGIN_MODULE, {
        "quintic": "perchbench.planners.template:QuinticPlanner", "oddfails": "thirdparty_planners:OddFails",
        "crashes": "thirdparty_planners:Crashes", "dives": "thirdparty_planners:Dives"})
    yield tmp_path
    sys.modules.pop("thirdparty_planners", None)


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_third_party_planner_is_registered_and_runs(third_party, tmp_path):
    assert {"quintic", "oddfails", "minsnap"} <= set(planner_names())
    assert planner_class("quintic").__name__ == "QuinticPlanner"
    out = tmp_path / "q"
    assert main(["run", "--planner", "quintic", "--n", "4", "--out", str(out), "--quiet"]) == 0
    rows = _rows(out / "results.csv")
    assert len(rows) == 4 and all(r["planner"] == "quintic" for r in rows)
    # the fixed-duration quintic is a real planner: it reaches the wall
    assert all(r["time_to_contact_s"] != "" for r in rows)


def test_plan_failures_are_rows_and_the_run_goes_on(third_party, tmp_path):
    out = tmp_path / "f"
    assert main(["compare", "--planners", "oddfails,crashes", "--trackers", "pd-geometric", "--n", "4",
                 "--out", str(out), "--quiet"]) == 0
    rows = _rows(out / "results.csv")
    assert len(rows) == 8
    odd = {int(r["launch"]): r for r in rows if r["planner"] == "oddfails"}
    for i in (1, 3):
        assert odd[i]["reason"] == "plan_failed" and odd[i]["success"] == "False"
        assert "Infeasible_Problem_Detected" in odd[i]["detail"]
        assert odd[i]["contact_y_cm"] == "" and odd[i]["pitch_deg"] == ""
        assert odd[i]["x0"] != ""
    assert odd[0]["reason"] != "plan_failed" and odd[2]["reason"] != "plan_failed"
    crash = {int(r["launch"]): r for r in rows if r["planner"] == "crashes"}
    assert crash[1]["reason"] == "plan_failed" and "ZeroDivisionError" in crash[1]["detail"]
    assert crash[0]["reason"] != "plan_failed"


def test_floor_crash_is_a_row(third_party, tmp_path):
    out = tmp_path / "d"
    assert main(["run", "--planner", "dives", "--n", "2", "--out", str(out), "--quiet"]) == 0
    rows = _rows(out / "results.csv")
    assert [r["reason"] for r in rows] == ["floor", "floor"]
    assert all(r["time_to_contact_s"] == "" for r in rows)
