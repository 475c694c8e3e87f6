"""Robustness sweeps: parameter parsing, the grid of scenarios, and an end-to-end sweep report."""

from __future__ import annotations

import csv
import json

import pytest

from perchbench.cli import main
from perchbench.errors import UserInputError
from perchbench.scenario import load_scenario
from perchbench.sweep import SWEEP_PARAMS, parse_param, sweep_scenarios


def test_parse_param_values():
    p = parse_param("mass_scale=1.0:1.3:4")
    assert p.name == "mass_scale" and p.values == pytest.approx((1.0, 1.1, 1.2, 1.3))
    assert parse_param("actuation_delay_s=0.01:0.5:1").values == (0.01,)


@pytest.mark.parametrize("text, needle", [
    ("mass", "NAME=START:STOP:COUNT"),
    ("weight=1:2:3", "unknown parameter 'weight'"),
    ("mass_scale=1:2", "START:STOP:COUNT"),
    ("mass_scale=a:2:3", "must be numbers"),
    ("mass_scale=1:2:0", "COUNT must be >= 1"),
    ("mass_scale=0:1:3", "must be > 0"),
    ("actuation_delay_s=-0.1:0.1:3", "must be >= 0"),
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
