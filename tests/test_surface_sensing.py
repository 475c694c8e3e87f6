"""Sensing the surface: the scenario's ``surface_*`` fields against the noise and delay they name, the
plans aiming where the vehicle was told the perch point is, determinism, records that do not move for
scenarios that see the surface exactly, and the refusals."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from perchbench.cli import main
from perchbench.problem.launches import load_launch_set
from perchbench.problem.scenario import Scenario, load_scenario
from perchbench.problem.surface import load_surface
from perchbench.problem.surface_motion import SurfaceMotion
from perchbench.problem.surface_sensing import SurfaceSensor, launch_estimate
from perchbench.problem.surface_track import SurfaceTrack


def _track(surface, n: int, seed: int = 0) -> SurfaceTrack:
    target = load_launch_set("paper").on_surface(surface).target
    return SurfaceTrack.of_launches(surface, target.point_m, range(n), seed)


def test_a_scenario_that_sees_the_surface_exactly_keeps_its_record():
    for name in ("nominal", "mismatch", "severe", "wind", "noise", "latency"):
        s = load_scenario(name)
        assert not s.senses_surface_with_error
        assert not any(k.startswith("surface_") for k in s.to_dict())  # the suites' hashes do not move
    p = load_scenario("perception")
    assert p.senses_surface_with_error and p.to_dict()["surface_delay_s"] == 0.03
    assert Scenario(**{k: v if k != "wind_mps" else tuple(v) for k, v in p.to_dict().items()}) == p


def test_the_estimate_errors_have_the_scenario_s_deviations_and_correlation_time():
    wall = load_surface("wall")
    sc = Scenario("s", surface_position_noise_m=0.02, surface_velocity_noise_mps=0.1, surface_attitude_noise_rad=0.05,
                  surface_noise_time_constant_s=0.05)
    sensor = SurfaceSensor(_track(wall, 200), sc, range(200), 7, 400, 0.01)
    d, w, tilt = [], [], []
    for tick in range(0, 400, 10):  # 0.1 s apart: two correlation times
        seen = sensor.at(tick)
        d.append(seen.displacement_m)
        w.append(seen.velocity_mps)
        tilt.append(np.arccos(np.clip(seen.normal @ wall.normal, -1.0, 1.0)))
    d, w, tilt = np.concatenate(d), np.concatenate(w), np.concatenate(tilt)
    assert np.allclose(d.std(axis=0), 0.02, rtol=0.06) and np.abs(d.mean(axis=0)).max() < 0.002
    assert np.allclose(w.std(axis=0), 0.1, rtol=0.06)
    # the normal tilts by the two rotation-noise components across it: E[angle^2] = 2 sigma^2
    assert math.isclose(np.mean(tilt ** 2), 2 * 0.05 ** 2, rel_tol=0.08)
    # one correlation time apart the errors correlate by 1/e
    e = sensor.noise[:, :, 0:3] / 0.02
    lag = 5
    rho = np.mean(e[:, lag:] * e[:, :-lag]) / np.mean(e * e)
    assert abs(rho - math.exp(-1.0)) < 0.03
    white = SurfaceSensor(_track(wall, 50), sc.with_values(surface_noise_time_constant_s=0.0), range(50), 7, 100, 0.01)
    assert abs(np.mean(white.noise[:, 1:] * white.noise[:, :-1])) < 0.05 * np.mean(white.noise ** 2)


def test_a_late_measurement_is_the_surface_then_predicted_to_now():
    floor = load_surface("floor")
    heave = SurfaceMotion("oscillating", heave_m=0.2, heave_hz=0.5, rock_deg=5.0, rock_hz=0.5)
    moving = floor.__class__(**{**floor.__dict__, "motion": heave})
    track = _track(moving, 3)
    delay = 0.05
    sensor = SurfaceSensor(track, Scenario("late", surface_delay_s=delay), range(3), 0, 200, 0.01)
    for tick in (0, 37, 150):
        t = tick * 0.01
        then = track.at(t - delay)
        seen = sensor.at(tick)
        assert np.allclose(seen.displacement_m, then.displacement_m + delay * then.velocity_mps, atol=1e-15)
        assert np.allclose(seen.frame, then.frame, atol=1e-15)  # the orientation as it was
        assert not np.allclose(seen.displacement_m, track.at(t).displacement_m, atol=1e-4)  # an oscillation is missed
    slide = floor.__class__(**{**floor.__dict__, "motion": SurfaceMotion("constant_velocity", velocity_mps=(1.0, 2.0, 0.0))})
    track = _track(slide, 2)
    sensor = SurfaceSensor(track, Scenario("late", surface_delay_s=0.2), range(2), 0, 50, 0.01)
    for tick in (0, 49):  # a constant velocity is predicted exactly
        assert np.allclose(sensor.at(tick).point_m, track.at(tick * 0.01).point_m, atol=1e-12)


def test_the_plan_of_a_launch_aims_at_its_first_measurement_and_the_flight_lands_there(tmp_path):
    """A wall estimated with a 3 cm position error that holds over the flight (correlation time 1000 s;
    nothing else): each plan ends at the perch point as estimated at launch, and each contact lands off
    the true point by that error along the wall's horizontal axis u (along v it also moves with where
    the estimated plane lies: the vehicle crosses the true plane before or after the plan's end)."""
    import perchbench
    from planners.minsnap import MinSnapPlanner
    from perchbench.problem.vehicle import load_vehicle
    from perchbench.work_units import plan_launches

    noisy = tmp_path / "seen.toml"
    noisy.write_text('[scenario]\nname = "seen"\nsurface_position_noise_m = 0.03\nsurface_noise_time_constant_s = 1000.0\n')
    scenario = load_scenario(str(noisy))
    wall = load_surface("wall")
    launch_set = load_launch_set("paper").on_surface(wall)
    target, launches = launch_set.target, launch_set.generate(8, 5)
    told = launch_estimate(SurfaceTrack.of_launches(wall, target.point_m, range(8), 5), scenario, range(8), 5)
    vehicle = load_vehicle("default")
    planner = MinSnapPlanner(vehicle, target)
    planner.setup()
    plans = plan_launches(planner, launches, vehicle, 0.05, target=target, seed=5, scenario=scenario)
    ends = np.stack([r.trajectory.sample(np.array([r.trajectory.duration])).position_m[0] for r in plans])
    assert np.allclose(ends, told.point_m, atol=1e-6) and np.abs(told.point_m - target.point_m).max() > 0.02

    rows = perchbench.run(planners=["minsnap"], trackers=["se3"], scenarios=[str(noisy)], n=8, seed=5)
    rows = rows.sort_values("launch")
    told_u = (told.point_m - target.point_m) @ wall.tangent_u
    assert np.allclose(rows.contact_u_cm / 100, told_u[rows.launch], atol=0.004)
    # the launch estimate is tick 0 of the flight's sensor, whatever the sensor's horizon
    sensor = SurfaceSensor(SurfaceTrack.of_launches(wall, target.point_m, range(8), 5), scenario, range(8), 5, 300, 0.01)
    assert np.array_equal(sensor.at(0).point_m, told.point_m)


def test_sensed_runs_with_replanning_are_identical_across_workers_and_batches(tmp_path):
    common = ["compare", "--planners", "minsnap,rl", "--trackers", "se3,pd-geometric", "--scenarios",
              "nominal,perception", "--n", "6", "--seed", "4", "--surface", "moving-1mps", "--replan", "10",
              "--set", "replan.stop_distance_m=0.3"]
    assert main(common + ["--workers", "1", "--out", str(tmp_path / "a")]) == 0
    assert main(common + ["--workers", "2", "--batch-size", "2", "--out", str(tmp_path / "b")]) == 0
    a, b = (pd.read_csv(tmp_path / f / "results.csv").drop(columns=["plan_time_ms", "plan_cpu_ms", "replan_ms_median",
                                                                    "replan_ms_max", "replan_overruns"])
            .sort_values(["planner", "tracker", "scenario", "launch"]).reset_index(drop=True) for f in ("a", "b"))
    pd.testing.assert_frame_equal(a, b)
    seen, exact = a[a.scenario == "perception"], a[a.scenario == "nominal"]
    assert seen.replans.sum() > 0
    assert not np.allclose(seen.contact_error_cm.to_numpy(), exact.contact_error_cm.to_numpy())


@pytest.mark.parametrize("extra, needle", [
    (["--planners", "rl", "--trackers", "policy"], "measures the surface with error"),
    (["--planners", "minsnap", "--trackers", "se3", "--retime", "toppra"], "--retime none"),
])
def test_what_cannot_fly_a_sensed_surface_is_refused_in_one_line(extra, needle, tmp_path, capsys):
    args = ["compare", "--n", "1", "--scenarios", "nominal,perception", "--out", str(tmp_path / "o")]
    assert main(args + extra) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_a_bad_sensing_field_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[scenario]\nname = "bad"\nsurface_delay_s = -0.1\n')
    assert main(["run", "--planner", "minsnap", "--n", "1", "--scenario", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "surface_delay_s" in err and len(err.splitlines()) == 1
