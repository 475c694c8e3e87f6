"""Robustness sweeps: parameter parsing, the grid of scenarios, and an end-to-end sweep report."""

from __future__ import annotations

import csv
import json

import pytest

from perchbench.cli import main
from perchbench.errors import UserInputError
from perchbench.problem.scenario import load_scenario
from perchbench.sweep import SWEEP_PARAMS, parse_param, setting_overrides, sweep_scenarios


def test_parse_param_values():
    p = parse_param("mass_scale=1.0:1.3:4")
    assert p.name == "mass_scale" and p.values == pytest.approx((1.0, 1.1, 1.2, 1.3))
    assert parse_param("actuation_delay_s=0.01:0.5:1").values == (0.01,)


@pytest.mark.parametrize("text, needle", [
    ("mass", "NAME=START:STOP:COUNT"),
    ("weight=1:2:3", "unknown parameter 'weight'"),
    ("minsnap.=1:2:3", "unknown parameter 'minsnap.'"),
    ("mass_scale=1:2", "START:STOP:COUNT"),
    ("mass_scale=a:2:3", "must be numbers"),
    ("mass_scale=1:2:0", r"COUNT must be in \[1, 1000\]"),
    ("mass_scale=1:2:1001", r"COUNT must be in \[1, 1000\]"),
    ("mass_scale=0:1:3", r"must be a number in \(0, 100\]"),
    ("actuation_delay_s=-0.1:0.1:3", r"must be a number in \[0, 1\]"),
])
def test_parse_param_errors(text, needle):
    with pytest.raises(UserInputError, match=needle):
        parse_param(text)


def test_grid_of_scenarios():
    base = load_scenario("wind")
    scenarios, points = sweep_scenarios(base, [parse_param("mass_scale=1:1.2:2"), parse_param("wind_y_mps=0:2:3")])
    assert len(scenarios) == 6 and len({s.name for s in scenarios}) == 6
    last = scenarios[-1]
    assert last.mass_scale == pytest.approx(1.2) and last.wind_mps == (0.0, 2.0, 0.0)
    assert last.drag_coefficient_nspm == base.drag_coefficient_nspm  # the base scenario's other fields
    assert points[-1] == {"scenario": last.name, "values": {"mass_scale": 1.2, "wind_y_mps": 2.0}}
    assert set(SWEEP_PARAMS) >= {"mass_scale", "inertia_scale", "motor_time_constant_s", "actuation_delay_s",
                                 "thrust_scale", "position_noise_m", "gust_sd_mps"}


def test_sweep_end_to_end(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", "--param", "thrust_scale=0.9:1.1:2", "--planners", "minsnap", "--trackers", "se3",
                 "--n", "3", "--out", str(out), "--quiet", "--workers", "1"]) == 0
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["scenario"] for r in rows} == {"thrust_scale=0.9", "thrust_scale=1.1"} and len(rows) == 6
    with (out / "sweep.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert [float(r["thrust_scale"]) for r in table] == [0.9, 1.1]
    assert all(int(r["n"]) == 3 for r in table)
    assert (out / "sweep-thrust_scale.png").is_file()
    md = (out / "sweep.md").read_text()
    assert "thrust_scale" in md and "sweep-thrust_scale.png" in md
    assert "sweep.md" in (out / "summary.md").read_text()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["sweep"]["params"][0]["name"] == "thrust_scale"
    assert cfg["scenarios"]["thrust_scale=0.9"]["thrust_scale"] == 0.9
    # the report rebuilds the sweep outputs too
    (out / "sweep.md").unlink()
    assert main(["report", str(out)]) == 0 and (out / "sweep.md").is_file()


def test_sweep_needs_a_param(capsys):
    assert main(["sweep", "--planners", "minsnap", "--quiet"]) == 2
    assert "--param" in capsys.readouterr().err


def test_setting_params_mix_with_plant_params():
    base = load_scenario("mismatch")
    params = [parse_param("collocation.weight_time=0.05:0.2:2"), parse_param("pd-geometric.design.attitude_zeta=0.8:0.8:1"),
              parse_param("mass_scale=1:1.2:2")]
    scenarios, points = sweep_scenarios(base, params)
    assert len(scenarios) == 4
    first = points[0]["values"]
    assert first == {"collocation.weight_time": 0.05, "pd-geometric.design.attitude_zeta": 0.8, "mass_scale": 1.0}
    assert setting_overrides(first) == {"collocation": {"weight_time": 0.05}, "pd-geometric": {"design": {"attitude_zeta": 0.8}}}
    # the plant is the base scenario's except for the plant parameters
    assert scenarios[1].mass_scale == pytest.approx(1.2) and scenarios[1].motor_time_constant_s == base.motor_time_constant_s
    assert scenarios[0].name == "collocation.weight_time=0.05;pd-geometric.design.attitude_zeta=0.8;mass_scale=1"


def test_sweep_over_a_planner_setting(tmp_path):
    """Each point plans with its own setting (longer plans at a lower body-rate cap); the other planner of
    the run keeps its settings; the setting is recorded and a resume recomputes nothing else."""
    out = tmp_path / "sweep"
    args = ["sweep", "--param", "minsnap.body_rate_max_radps=4:8:2", "--planners", "minsnap,rl", "--trackers", "se3",
            "--n", "2", "--out", str(out), "--quiet", "--workers", "1"]
    assert main(args) == 0
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8
    duration = {(r["planner"], r["scenario"], r["launch"]): float(r["plan_duration_s"]) for r in rows}
    for launch in ("0", "1"):
        slow = duration[("minsnap", "minsnap.body_rate_max_radps=4", launch)]
        fast = duration[("minsnap", "minsnap.body_rate_max_radps=8", launch)]
        assert slow > fast * 1.2
        assert duration[("rl", "minsnap.body_rate_max_radps=4", launch)] == duration[("rl", "minsnap.body_rate_max_radps=8", launch)]
    with (out / "sweep.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert sorted({float(r["minsnap.body_rate_max_radps"]) for r in table}) == [4.0, 8.0]
    assert all(r["time_to_contact_mean_s"] != "" for r in table)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["spec"]["point_overrides"]["minsnap.body_rate_max_radps=4"] == {"minsnap": {"body_rate_max_radps": 4.0}}
    before = (out / "results.csv").read_text()
    assert main(["sweep", "--resume", str(out), "--quiet", "--workers", "1"]) == 0
    assert (out / "results.csv").read_text() == before


@pytest.mark.parametrize("param, needle", [
    ("collocation.weight_time=0.1:0.2:2", "'collocation' is not a planner or tracker of this run"),
    ("minsnap.no_such_key=1:2:2", "unknown parameter 'no_such_key'"),
    ("minsnap.body_rate_max_radps=-1:2:2", "body_rate_max_radps"),
])
def test_setting_sweep_errors(param, needle, capsys, tmp_path):
    assert main(["sweep", "--param", param, "--planners", "minsnap", "--trackers", "se3", "--n", "1",
                 "--out", str(tmp_path / "x"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
