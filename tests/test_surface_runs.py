"""End-to-end runs on surfaces: the wall's rows digit for digit against the code before surfaces, a
problem turned about world z, a run on a floor, sweeps over the incline, the CLI's list and animate,
and the test vehicles on a wall and an incline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from perchbench.cli import main
from perchbench.problem.launches import Launch, load_launch_set
from perchbench.problem.surface import Surface, load_surface, surface_presets
from perchbench.problem.vehicle import load_vehicle

DATA = Path(__file__).parent / "data"
VEHICLE = load_vehicle("default")


def test_the_wall_gives_the_rows_of_the_code_before_surfaces(tmp_path):
    """Rows of ``compare --planners minsnap,collocation,rl --trackers pd-geometric,se3 --n 4 --seed 3`` made
    by perchbench before surfaces existed (collocation's thrust floor was 4.0 N, now 4 / 9.81 of the weight).

    Text columns (outcome, reason, ...) are equal; numbers to 1e-7 relative: on the versions the rows
    were made with they were equal to the digit, but solver and array libraries move the last digits
    between releases (OSQP 1.1 and numpy 2.4 move five of minsnap's by up to 1e-8 relative)."""
    out = tmp_path / "wall"
    assert main(["compare", "--planners", "minsnap,collocation,rl", "--trackers", "pd-geometric,se3", "--n", "4",
                 "--seed", "3", "--workers", "1", "--out", str(out), "--quiet", "--surface", "wall"]) == 0
    golden = pd.read_csv(DATA / "wall_rows_seed3.csv", dtype=str, keep_default_na=False)
    now = pd.read_csv(out / "results.csv", dtype=str, keep_default_na=False)
    key = ["planner", "tracker", "scenario", "launch"]
    now = now.sort_values(key).reset_index(drop=True)[list(golden.columns)]
    golden = golden.sort_values(key).reset_index(drop=True)
    numeric = [c for c in golden.columns if pd.to_numeric(golden[c], errors="coerce").notna().all() and c != "launch"]
    pd.testing.assert_frame_equal(now.drop(columns=numeric), golden.drop(columns=numeric))
    for column in numeric:
        np.testing.assert_allclose(now[column].astype(float), golden[column].astype(float), rtol=1e-7, atol=1e-12,
                                   err_msg=column)


def _turned(launch: Launch, r: np.ndarray) -> Launch:
    return Launch(launch.index, r @ launch.position_m, r @ launch.velocity_mps, r @ launch.rotation,
                  launch.body_rate_radps.copy())


TURNED_CASES = [(planner, surface, tracker) for planner, surface in (("minsnap", "incline-60"), ("minsnap", "overhang-150"),
                                                                    ("collocation", "incline-60"),
                                                                    ("rl", "incline-60"), ("rl", "wall"))
                for tracker in ("pd-geometric", "se3") + (("policy",) if planner == "rl" else ())]
"""Every planner with pd-geometric and se3, and rl with the policy tracker (which flies with rl only)."""


@pytest.mark.parametrize("planner,surface,tracker", TURNED_CASES)
def test_a_surface_and_its_launches_turned_about_z_fly_the_same_flights_turned(planner, surface, tracker):
    """A surface at heading 180 and at heading 180 + 37 deg, each launch turned by 37 deg about world z.

    minsnap's plans are the same plans turned (closed form, feasibility and bound all turn with the
    heading): 1e-9 m; so are rl's (its rollouts fly in the surface's frame, the same for both headings;
    the wall turned is flown by the wall policy). IPOPT's iterates are not equivariant (its
    gradient-based scaling is per variable and per row, so a turned problem is scaled differently): its
    plans agree to the solver's tolerance (constraint violation 1e-5, the optimum to ~0.5 %), and the
    flights to 0.2 mm. The ``policy`` tracker (rl only) flies the policy in the surface's frame."""
    tolerance_m = 2e-4 if planner == "collocation" else 1e-9
    from perchbench.problem.surface import rotation_z
    from perchbench.registry import planner_class, tracker_class
    from perchbench.simulation import fly
    from perchbench.problem.scenario import load_scenario

    base_surface = load_surface(surface)
    base = load_launch_set("paper").on_surface(base_surface)
    turned = load_launch_set("paper").on_surface(Surface(f"{surface}-turned", base_surface.incline_deg, 217.0,
                                                         floor_below_perch_m=base_surface.floor_below_perch_m))
    r = rotation_z(37.0)
    launches = base.generate(3, 4)
    flights = []
    for ls, las in ((base, launches), (turned, [_turned(la, r) for la in launches])):
        p = planner_class(planner)(VEHICLE, ls.target)
        plans = [p.plan(la) for la in las]
        t = tracker_class(tracker)(VEHICLE, ls.target)
        sc = load_scenario("nominal")
        flights.append(fly(t, sc.plant_vehicle(VEHICLE), sc, ls.target, plans, las, record=range(len(las))))
    for a, b in zip(*flights):
        assert a.outcome == b.outcome == "contact"
        assert np.allclose(r @ a.position_m, b.position_m, atol=tolerance_m)
        if planner != "collocation":
            assert np.allclose(a.log.state[:, 0:3] @ r.T, b.log.state[:, 0:3], atol=tolerance_m)


def test_a_run_on_a_floor_perches_and_records_its_surface(tmp_path):
    out = tmp_path / "floor"
    assert main(["run", "--planner", "minsnap", "--tracker", "se3", "--surface", "floor", "--n", "3", "--seed", "1",
                 "--out", str(out), "--quiet"]) == 0
    import json
    import perchbench
    df = perchbench.load(out)
    assert (df["surface"] == "floor").all() and (df["incline_deg"] == 0.0).all() and df["success"].all()
    config = json.loads((out / "config.json").read_text())
    assert config["surface"]["incline_deg"] == 0.0 and config["spec"]["surface"] == "floor"
    assert main(["compare", "--resume", str(out), "--surface", "wall"]) == 2  # not the run's surface


def test_a_sweep_over_the_incline_perches_on_each_surface_and_resumes(tmp_path):
    out = tmp_path / "sweep"
    assert main(["sweep", "--planners", "minsnap", "--trackers", "se3", "--param", "surface.incline_deg=0:90:2",
                 "--n", "2", "--seed", "4", "--workers", "1", "--out", str(out), "--quiet"]) == 0
    import perchbench
    df = perchbench.load(out)
    assert sorted(df["incline_deg"].unique()) == [0.0, 90.0] and df["success"].all()
    for incline, g in df.groupby("incline_deg"):
        target = load_launch_set("paper").on_surface(Surface("s", float(incline))).target
        launches = load_launch_set("paper").on_surface(target.surface).generate(2, 4)
        assert np.allclose(g.sort_values("launch")[["x0", "y0", "z0"]].to_numpy(),
                           [la.position_m for la in launches])
    wall = df[df["incline_deg"] == 90.0].sort_values("launch")
    plain = perchbench.run(["minsnap"], ["se3"], n=2, seed=4).sort_values("launch")
    assert np.array_equal(wall["contact_y_cm"].to_numpy(), plain["contact_y_cm"].to_numpy())
    before = (out / "results.csv").read_bytes()
    assert main(["sweep", "--resume", str(out), "--quiet"]) == 0
    assert (out / "results.csv").read_bytes() == before
    assert "surface incline" in (out / "sweep.md").read_text()


@pytest.mark.parametrize("param, needle", [("surface.tilt=0:1:2", "not a surface field"),
                                           ("surface.incline_deg=90:200:2", "incline_deg must be in [0, 180]")])
def test_a_bad_surface_sweep_is_one_line_exit_2(param, needle, capsys, tmp_path):
    code = main(["sweep", "--planners", "minsnap", "--param", param, "--n", "1", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "o").exists()


def test_list_names_the_surfaces_and_animate_draws_the_run_s_surface(capsys, tmp_path):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in surface_presets())
    run = tmp_path / "floor"
    assert main(["run", "--planner", "minsnap", "--tracker", "se3", "--surface", "floor", "--n", "1", "--out", str(run),
                 "--quiet"]) == 0
    assert main(["animate", str(run), "--out", str(tmp_path / "a.gif")]) == 0
    assert (tmp_path / "a.gif").stat().st_size > 0


VEHICLES = ["crazyflie", str(Path(__file__).parent.parent / "benchmarks" / "vehicles" / "light_lag.toml"),
            str(Path(__file__).parent.parent / "benchmarks" / "vehicles" / "heavy_thrust_floor.toml")]


@pytest.mark.parametrize("vehicle", VEHICLES, ids=["crazyflie", "light_lag", "heavy_thrust_floor"])
@pytest.mark.parametrize("surface", ["wall", "incline-60"])
def test_the_optimisation_planners_perch_every_test_vehicle_with_their_defaults(vehicle, surface, tmp_path):
    """Defaults in units that scale with the vehicle: a 27 g, a 250 g lagging and a 2.5 kg vehicle whose
    motors cannot idle all plan and perch with se3."""
    out = tmp_path / "run"
    assert main(["compare", "--planners", "minsnap,collocation", "--trackers", "se3", "--vehicle", vehicle,
                 "--surface", surface, "--n", "3", "--seed", "2", "--workers", "1", "--out", str(out), "--quiet"]) == 0
    import perchbench
    df = perchbench.load(out)
    assert df["success"].all(), df[["planner", "reason", "detail"]].to_string()
