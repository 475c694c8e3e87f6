"""Moving perch surfaces: the motion models against analytic motion, the contact with a moving plane, a
Galilean shift (the same flights relative to the surface), the recorded platform's bad files, and a
static motion flying the static code path."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from perchbench.cli import main
from perchbench.problem.launches import load_launch_set
from perchbench.problem.surface import load_surface
from perchbench.problem.surface_motion import SurfaceMotion, predict
from perchbench.problem.surface_track import SurfaceTrack


def _surface_file(folder: Path, motion: str, incline: float = 90.0, name: str = "mover") -> Path:
    path = folder / f"{name}.toml"
    path.write_text(f'name = "{name}"\n[surface]\nincline_deg = {incline}\nheading_deg = 180.0\n[motion]\n{motion}\n')
    return path


# ------------------------------------------------------------------------------ the models
def test_constant_velocity_and_its_prediction_are_the_analytic_motion():
    wall = load_surface("wall")
    m = SurfaceMotion("constant_velocity", velocity_mps=(0.5, -1.0, 2.0))
    t = np.array([0.0, 0.25, 1.7])
    d, w, q = m.state(t, wall.tangent_u, wall.normal)
    assert np.allclose(d, t[:, None] * [0.5, -1.0, 2.0], atol=1e-15) and np.allclose(w, [0.5, -1.0, 2.0])
    assert np.array_equal(q, np.broadcast_to(np.eye(3), (3, 3, 3)))
    pd_, pw, pq = predict(d[1], w[1], q[1], 0.25, t)  # a constant velocity is predicted exactly
    assert np.allclose(pd_, d, atol=1e-15) and np.allclose(pw, w) and np.allclose(pq, q)


def test_oscillation_heaves_sways_and_rocks_the_normal_by_the_amplitudes():
    floor = load_surface("floor")
    m = SurfaceMotion("oscillating", heave_m=0.2, heave_hz=0.5, sway_m=0.1, sway_hz=1.0, rock_deg=5.0, rock_hz=0.25)
    t = np.linspace(0.0, 4.0, 81)
    d, w, q = m.state(t, floor.tangent_u, floor.normal)
    assert np.allclose(d[:, 2], 0.2 * np.sin(math.pi * t), atol=1e-15)
    assert np.allclose(d[:, :2], 0.1 * np.sin(2 * math.pi * t)[:, None] * floor.tangent_u[:2], atol=1e-15)
    h = 1e-6  # the velocity is the displacement's derivative
    dp, _, _ = m.state(t + h, floor.tangent_u, floor.normal)
    dm, _, _ = m.state(t - h, floor.tangent_u, floor.normal)
    assert np.allclose((dp - dm) / (2 * h), w, atol=1e-7)
    tilt = np.degrees(np.arccos(np.clip((q @ floor.normal) @ floor.normal, -1, 1)))
    assert np.allclose(tilt, np.abs(5.0 * np.sin(0.5 * math.pi * t)), atol=1e-6)
    assert np.allclose(np.einsum("kij,kil->kjl", q, q), np.eye(3), atol=1e-14)  # rotations
    assert np.allclose(q @ floor.tangent_u, floor.tangent_u)  # about u
    _, wp, _ = m.state(t + h, floor.tangent_u, floor.normal)  # the acceleration is the velocity's derivative
    _, wm, _ = m.state(t - h, floor.tangent_u, floor.normal)
    assert np.allclose((wp - wm) / (2 * h), m.acceleration(t, floor.tangent_u), atol=1e-6)
    assert not SurfaceMotion("constant_velocity", velocity_mps=(1.0, 2.0, 0.0)).acceleration(t, floor.tangent_u).any()


def test_a_recording_is_interpolated_and_holds_at_rest_outside_its_samples(tmp_path):
    (tmp_path / "deck.csv").write_text("t,x,y,z,nx,ny,nz\n0,0,0,0,-1,0,0\n1,0,1,0,-1,0,1\n2,0,1,0.5,-1,0,1\n")
    s = load_surface(_surface_file(tmp_path, 'kind = "trajectory"\nfile = "deck.csv"'))
    d, w, q = s.motion.state([0.5, 1.5, 3.0], s.tangent_u, s.normal)
    assert np.allclose(d, [[0, 0.5, 0], [0, 1, 0.25], [0, 1, 0.5]]) and np.allclose(w, [[0, 1, 0], [0, 0, 0.5], [0, 0, 0]])
    n_mid = np.array([-1.0, 0.0, 0.0]) + np.array([-1.0, 0.0, 1.0]) / math.sqrt(2)  # the unit normals interpolated
    assert np.allclose(q[0] @ s.normal, n_mid / np.linalg.norm(n_mid), atol=1e-12)  # and normalised
    assert np.allclose(q[2] @ s.normal, np.array([-1, 0, 1]) / math.sqrt(2), atol=1e-12)


def test_a_random_direction_is_drawn_per_launch_at_the_speed_and_never_moves_with_the_batch():
    m = SurfaceMotion("constant_velocity", speed_mps=2.0, direction="random")
    a, b = m.resolve(7, 3), m.resolve(7, 4)
    assert math.isclose(np.linalg.norm(a.velocity_mps), 2.0) and a.velocity_mps != b.velocity_mps
    assert a.velocity_mps[2] == 0.0  # horizontal
    angles = [math.atan2(*m.resolve(7, i).velocity_mps[1::-1]) for i in range(400)]
    assert np.histogram(angles, bins=4, range=(-math.pi, math.pi))[0].min() > 70  # round the circle
    assert a == m.resolve(7, 3) and a != m.resolve(8, 3)
    track = SurfaceTrack.of_launches(dataclasses.replace(load_surface("wall"), motion=m), np.zeros(3), [4, 3], 7)
    assert np.allclose(track.at(1.0).velocity_mps, [b.velocity_mps, a.velocity_mps])


# ------------------------------------------------------------------------------ contact
def test_a_wall_that_comes_to_a_vehicle_at_rest_touches_it_at_distance_over_speed(tmp_path):
    from perchbench.metrics import SuccessCriteria, flight_metrics
    from perchbench.problem.launches import Target
    from perchbench.simulation import FlightResult, interpolate_moving_crossing

    surface = load_surface(_surface_file(tmp_path, 'kind = "constant_velocity"\nvelocity_mps = [-1.0, 0.0, 0.0]'))
    track = SurfaceTrack(surface, np.zeros(3), [surface.motion])
    x = np.zeros(22)
    x[0:3], x[6:15] = [-0.5, 0.1, 0.2], np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float).reshape(9)  # thrust axis -x
    t, dt = 0.4996, 0.001
    d0, d1 = track.at(t).distance_m(x[None, 0:3])[0], track.at(t + dt).distance_m(x[None, 0:3])[0]
    assert d0 > 0 >= d1
    c, pose = interpolate_moving_crossing(x, x, t, dt, d0, d1, track, 0)
    assert math.isclose(c.time_s, 0.5, abs_tol=1e-12) and np.allclose(c.position_m, [-0.5, 0.1, 0.2], atol=1e-12)
    res = FlightResult("contact", c.time_s, c.position_m, c.velocity_mps, c.rotation, c.body_rate_radps, 0.0, surface=pose)
    row = flight_metrics(res, Target(np.zeros(3), -2.0, surface), SuccessCriteria())
    # relative to the surface: 1 m/s into it, the point 0.1 / 0.2 m along u / v from the moved perch point
    assert math.isclose(row["rel_normal_speed_mps"], 1.0) and row["normal_speed_mps"] == 0.0
    assert math.isclose(row["surface_speed_mps"], 1.0) and row["reason"] == "missed"  # 22 cm off the point
    assert math.isclose(row["contact_u_cm"], 10.0, abs_tol=1e-9) and math.isclose(row["contact_v_cm"], 20.0, abs_tol=1e-9)


# ------------------------------------------------------------------------------ Galilean shift
@pytest.mark.parametrize("planner", ["minsnap", "collocation", "rl"])
@pytest.mark.parametrize("tracker", ["pd-geometric", "se3", "indi"])
def test_a_surface_sliding_at_constant_velocity_with_launches_shifted_flies_the_same_relative_flights(planner, tracker, tmp_path):
    """No wind and the ground out of reach: the world moving with the surface is inertial, so launching
    with the surface's velocity added gives the same flight relative to the surface."""
    import perchbench

    w = np.array([0.3, 0.8, 0.0])  # towards the launch side too: the normal is -x
    mover = _surface_file(tmp_path, 'kind = "constant_velocity"\nvelocity_mps = [0.3, 0.8, 0.0]')
    launch = load_launch_set("paper").generate(3, 5)[1]
    shifted = dataclasses.replace(launch, velocity_mps=launch.velocity_mps + w)
    a = perchbench.fly(planner, tracker, launch=launch, surface="wall")
    b = perchbench.fly(planner, tracker, launch=shifted, surface=str(mover))
    assert len(a.log) == len(b.log) and a.metrics["reason"] == b.metrics["reason"] == "perched"
    p_a = a.log[["x", "y", "z"]].to_numpy()
    p_b = b.log[["x", "y", "z"]].to_numpy() - b.log["t"].to_numpy()[:, None] * w
    assert np.abs(p_a - p_b).max() < 1e-9
    for column in ("time_to_contact_s", "contact_u_cm", "contact_v_cm", "attitude_error_deg"):
        assert math.isclose(a.metrics[column], b.metrics[column], abs_tol=1e-7), column
    assert math.isclose(a.metrics["normal_speed_mps"], b.metrics["rel_normal_speed_mps"], abs_tol=1e-9)
    assert math.isclose(b.metrics["surface_speed_mps"], float(np.linalg.norm(w)))


# ------------------------------------------------------------------------------ runs
def test_a_surface_that_does_not_move_flies_the_static_code_path(tmp_path):
    import perchbench

    still = _surface_file(tmp_path, 'kind = "constant_velocity"\nvelocity_mps = [0.0, 0.0, 0.0]', name="still")
    kw = dict(planners=["minsnap", "rl"], trackers=["se3"], scenarios=["nominal", "mismatch"], n=4, seed=2)
    a = perchbench.run(surface="wall", **kw).drop(columns=["surface", "plan_time_ms", "plan_cpu_ms"])
    b = perchbench.run(surface=str(still), **kw).drop(columns=["surface", "plan_time_ms", "plan_cpu_ms"])
    pd.testing.assert_frame_equal(a, b)
    assert (b.surface_speed_mps == 0).all() and (b.rel_normal_speed_mps == b.normal_speed_mps).all()


def test_moving_runs_with_replanning_are_identical_across_workers_and_batches(tmp_path):
    mover = _surface_file(tmp_path, 'kind = "constant_velocity"\nspeed_mps = 1.0\ndirection = "random"')
    common = ["compare", "--planners", "minsnap", "--trackers", "se3", "--scenarios", "nominal", "--n", "6",
              "--seed", "4", "--surface", str(mover), "--replan", "10", "--set", "replan.stop_distance_m=0.3"]
    assert main(common + ["--workers", "1", "--out", str(tmp_path / "a")]) == 0
    assert main(common + ["--workers", "2", "--batch-size", "2", "--out", str(tmp_path / "b")]) == 0
    a, b = (pd.read_csv(tmp_path / f / "results.csv").drop(columns=["plan_time_ms", "plan_cpu_ms", "replan_ms_median",
                                                                    "replan_ms_max", "replan_overruns"])
            .sort_values("launch").reset_index(drop=True) for f in ("a", "b"))
    pd.testing.assert_frame_equal(a, b)
    assert a.replans.sum() > 0 and a.success.all()
    assert (a.surface_speed_mps - 1.0).abs().max() < 1e-12


@pytest.mark.parametrize("rows, needle", [
    ("t,x,y,z,nx,ny,nz\n0,0,0,0,-1,0,0\n", "at least 2 rows"),
    ("t,x,y,z,nx,ny,nz\n0,0,0,0,-1,0,0\n1,0,0,0,-1,0,0\n0.5,0,0,0,-1,0,0\n", "increase strictly"),
    ("t,x,y,z,nx,ny,nz\n0,0,0,0,-1,0,0\n1,nan,0,0,-1,0,0\n", "finite"),
    ("t,x,y,z,nx,ny,nz\n0,0,0,0,0,0,0\n1,0,0,0,-1,0,0\n", "zero normal"),
    ("t,x,y,z\n0,0,0,0\n1,0,0,0\n", "header"),
])
def test_a_bad_recording_is_one_line_exit_2_and_creates_nothing(rows, needle, tmp_path, capsys):
    (tmp_path / "deck.csv").write_text(rows)
    bad = _surface_file(tmp_path, 'kind = "trajectory"\nfile = "deck.csv"')
    out = tmp_path / "out"
    assert main(["run", "--planner", "minsnap", "--n", "1", "--surface", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("extra, needle", [
    (["--trackers", "policy"], "static surfaces only"),
    (["--retime", "toppra"], "--retime none"),
])
def test_what_cannot_fly_a_moving_surface_is_refused_in_one_line(extra, needle, tmp_path, capsys):
    args = ["compare", "--planners", "rl", "--n", "1", "--surface", "moving-1mps", "--out", str(tmp_path / "o")]
    if "--trackers" not in extra:
        args += ["--trackers", "se3"]
    assert main(args + extra) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_animate_draws_a_moving_surface_where_it_is_at_each_frame(tmp_path, monkeypatch):
    from perchbench.problem import surface_track

    out = tmp_path / "run"
    assert main(["compare", "--planners", "minsnap", "--trackers", "se3", "--n", "1", "--surface", "moving-3mps",
                 "--out", str(out)]) == 0
    points = []

    original = surface_track.SurfaceTrack.one

    def spy(self, i, t_s):
        pose = original(self, i, t_s)
        points.append(pose.point_m[0].copy())
        return pose

    monkeypatch.setattr(surface_track.SurfaceTrack, "one", spy)
    assert main(["animate", str(out), "--launch", "0"]) == 0
    assert (out / "animation-minsnap-se3-nominal-0.gif").exists()
    ys = np.array(points)[:, 1]
    assert ys.max() - ys.min() > 3.0 and np.allclose(np.array(points)[:, [0, 2]], 0.0)  # 3 m/s along +y


def test_a_moving_run_killed_half_way_resumes_to_the_rows_of_one_uninterrupted_run(tmp_path):
    import sys

    from run_helpers import kill_after_lines

    mover = _surface_file(tmp_path, 'kind = "oscillating"\nheave_m = 0.1\nheave_hz = 0.5\nrock_deg = 3.0\nrock_hz = 0.5',
                          incline=60.0)
    args = ["compare", "--planners", "minsnap", "--trackers", "se3", "--n", "8", "--seed", "6", "--surface", str(mover),
            "--replan", "10", "--settings", str(Path(__file__).parents[1] / "benchmarks" / "settings" / "replan_moving.toml"),
            "--quiet", "--batch-size", "2"]
    assert main(args + ["--workers", "1", "--out", str(tmp_path / "whole")]) == 0
    out = tmp_path / "cut"
    kill_after_lines([sys.executable, "-m", "perchbench.cli", *args, "--workers", "1", "--out", str(out)],
                     out / "results.csv", 3, timeout_s=120)
    assert 0 < len(pd.read_csv(out / "results.csv")) < 8, "the run must have been killed half way"
    assert main(["compare", "--resume", str(out), "--quiet", "--workers", "2"]) == 0
    timing = ["plan_time_ms", "plan_cpu_ms", "replan_ms_median", "replan_ms_max", "replan_overruns"]
    a, b = (pd.read_csv(f / "results.csv").drop(columns=timing).sort_values("launch").reset_index(drop=True)
            for f in (tmp_path / "whole", out))
    pd.testing.assert_frame_equal(a, b)


def test_a_plan_made_in_the_same_frame_comes_back_as_the_planner_made_it():
    """On a constant-velocity surface every replan's frame is the launch's: the planner is handed its own
    plan (collocation finds its warm start there); in another frame the plan is carried over, exactly."""
    from perchbench.moving_frame import MovingFrameTrajectory, PlanningFrame
    from perchbench.trajectory import ShiftedTrajectory, SampledTrajectory

    t = np.linspace(0.0, 1.0, 11)
    own = SampledTrajectory(t, np.c_[t, t ** 2, 0 * t], np.c_[1 + 0 * t, 2 * t, 0 * t], np.c_[0 * t, 2 + 0 * t, 0 * t],
                            np.zeros((11, 3)))
    w = np.array([0.5, -1.0, 0.0])
    launch_frame = PlanningFrame.of_measurement(np.zeros(3), w, 0.0)
    t0 = 0.3
    flown = ShiftedTrajectory(MovingFrameTrajectory(own, launch_frame.displacement_m(t0), w), t0)
    same = PlanningFrame.of_measurement(w * 0.7, w, 0.7)  # measured later, on the same line
    back = same.from_world(flown)
    assert isinstance(back, ShiftedTrajectory) and back.plan is own and back.start_s == t0
    other = PlanningFrame.of_measurement(w * 0.7 + [0.0, 0.0, 0.1], w, 0.7)
    carried = other.from_world(flown)
    times = np.array([0.4, 0.9, 1.2])
    assert np.allclose(carried.sample(times).position_m,
                       flown.sample(times).position_m - other.offset_m - times[:, None] * w, atol=1e-15)
    assert np.allclose(back.sample(times).position_m, carried.sample(times).position_m + [0.0, 0.0, 0.1], atol=1e-12)


# ------------------------------------------------------------------------------ tracked relative to the surface
def test_the_carried_state_keeps_the_vehicle_s_place_relative_to_the_surface_seen():
    """The tracker is handed the vehicle and the surface both moved by delta = d_s - D(t): the vehicle's
    offset from the perch point and its distance to the plane are those of the world; a replan handed
    to the tracker in the launch frame is the planner's plan relative to the surface."""
    from perchbench.model.state import State
    from perchbench.moving_frame import MovingFrameTrajectory, PlanFrames, surface_relative
    from perchbench.problem.surface_track import SurfacePoses
    from perchbench.trajectory import SampledTrajectory, ShiftedTrajectory

    t = np.linspace(0.0, 1.0, 11)
    own = SampledTrajectory(t, np.c_[t, t ** 2, 0 * t], np.c_[1 + 0 * t, 2 * t, 0 * t], np.c_[0 * t, 2 + 0 * t, 0 * t],
                            np.zeros((11, 3)))
    w = np.array([0.0, 0.6, 0.0])
    frames = PlanFrames([MovingFrameTrajectory(own, [0.0, 0.1, 0.0], w)])
    wall = load_surface("wall")
    tilt = np.array([[[1.0, 0.0, 0.0], [0.0, math.cos(0.05), -math.sin(0.05)], [0.0, math.sin(0.05), math.cos(0.05)]]])
    point = np.array([0.0, 0.0, 1.0])
    d_s, w_s = np.array([[0.02, -0.13, 0.04]]), np.array([[0.1, -0.4, 0.2]])
    seen = SurfacePoses(point + d_s, tilt @ wall.frame, d_s, w_s)
    x = np.zeros((1, 22))
    x[0, 0:3], x[0, 3:6], x[0, 6:15] = [-0.7, 0.3, 1.2], [0.9, 0.1, -0.2], np.eye(3).ravel()
    carried, poses = frames.carry(State(x), seen, 0.8)
    assert np.allclose(carried.position_m - poses.point_m, x[:, 0:3] - seen.point_m, atol=1e-15)
    assert np.allclose(carried.velocity_mps - poses.velocity_mps, x[:, 3:6] - w_s, atol=1e-15)
    assert np.allclose(poses.distance_m(carried.position_m), seen.distance_m(x[:, 0:3]), atol=1e-15)
    assert np.allclose(poses.displacement_m, [0.0, 0.1 + 0.6 * 0.8, 0.0]) and np.array_equal(poses.frame, seen.frame)
    replan = ShiftedTrajectory(MovingFrameTrajectory(own, [0.3, -0.2, 0.05], [0.0, -0.5, 0.0]), 0.4)
    tracked = frames.in_frame(0, replan)
    times = np.array([0.5, 0.9, 1.3])
    assert np.allclose(tracked.sample(times).position_m - [0.0, 0.1, 0.0] - times[:, None] * w,
                       surface_relative(replan).sample(times).position_m, atol=1e-15)


def test_an_oscillating_surface_is_perched_by_tracking_relative_to_it_planned_once_and_replanned(tmp_path):
    """heave-deck and a swaying wall depart from the constant-velocity prediction of a launch by tens of
    centimetres: tracked in the prediction (``relative_to_surface = false``) no launch perches; tracked
    relative to the surface every one does, planned once and replanned at 10 Hz (a replan continues the
    plan in effect relative to the surface, with no jump of the reference)."""
    import perchbench

    sway = _surface_file(tmp_path, 'kind = "oscillating"\nsway_m = 0.2\nsway_hz = 0.5\nrock_deg = 5.0\nrock_hz = 0.5',
                         name="sway")
    kw = dict(planners=["minsnap"], trackers=["se3"], n=5, seed=2)
    for surface in ("heave-deck", str(sway)):
        assert not perchbench.run(surface=surface, simulation={"relative_to_surface": False}, **kw).success.any()
        assert perchbench.run(surface=surface, **kw).success.all()
        replanned = perchbench.run(surface=surface, replan={"hz": 10, "stop_distance_m": 0.2, "stop_time_s": 0.2}, **kw)
        assert replanned.success.all() and replanned.replans.sum() >= 5


def test_the_trackers_feed_the_surface_s_acceleration_forward(tmp_path):
    """A wall swaying 0.1 m at 1 Hz (up to 3.9 m/s^2 in its plane): the frame the plans are flown in
    accelerates with it. The poses handed to the trackers carry that acceleration, which the staged
    trackers add to the plan's; without it (``surface_feedforward = false``) their feedback alone
    follows the wall, lags it, and some contacts miss."""
    import perchbench
    from perchbench.model.state import State
    from perchbench.moving_frame import MovingFrameTrajectory, PlanFrames
    from perchbench.trajectory import SampledTrajectory

    wall = load_surface("wall")
    t = np.linspace(0.0, 1.0, 11)
    plan = MovingFrameTrajectory(SampledTrajectory(t, np.zeros((11, 3)), np.zeros((11, 3)), np.zeros((11, 3)),
                                                   np.zeros((11, 3))), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    track = SurfaceTrack(wall, [0.0, 0.0, 1.0], [SurfaceMotion("oscillating", sway_m=0.1, sway_hz=1.0)])
    seen = track.at(0.3)
    x = State(np.tile(np.r_[np.zeros(6), np.eye(3).ravel(), np.zeros(7)], (1, 1)))
    for feedforward, expected in ((True, seen.acceleration_mps2), (False, None)):
        _, poses = PlanFrames([plan], feedforward).carry(x, seen, 0.3)
        assert (poses.acceleration_mps2 is None) if expected is None else np.array_equal(poses.acceleration_mps2, expected)
    assert np.allclose(seen.acceleration_mps2, -0.1 * (2 * math.pi) ** 2 * math.sin(0.6 * math.pi) * wall.tangent_u)

    sway = _surface_file(tmp_path, 'kind = "oscillating"\nsway_m = 0.1\nsway_hz = 1.0', name="sway")
    kw = dict(planners=["minsnap"], trackers=["se3", "pd-geometric"], n=5, seed=2, surface=str(sway))
    fed = perchbench.run(**kw)
    alone = perchbench.run(simulation={"surface_feedforward": False}, **kw)
    assert fed.success.all() and not alone.success.all()
    assert fed.contact_error_cm.max() < 0.7 * alone.contact_error_cm.max()


def test_a_sweep_of_the_surface_speed_flies_each_speed_and_a_static_surface_refuses_it(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", "--surface", "moving-1mps", "--planners", "minsnap", "--trackers", "se3", "--n", "2",
                 "--seed", "3", "--param", "surface.speed_mps=0:2:3", "--out", str(out)]) == 0
    df = pd.read_csv(out / "results.csv")
    speeds = df.groupby("scenario").surface_speed_mps.max().to_dict()
    assert speeds == pytest.approx({"surface.speed_mps=0": 0.0, "surface.speed_mps=1": 1.0, "surface.speed_mps=2": 2.0},
                                   abs=1e-12)
    assert (out / "sweep-surface.speed_mps.png").exists() and df.success.all()
    capsys.readouterr()
    assert main(["sweep", "--planners", "minsnap", "--n", "1", "--param", "surface.speed_mps=0:1:2",
                 "--out", str(tmp_path / "static")]) == 2
    err = capsys.readouterr().err.strip()
    assert "constant_velocity" in err and len(err.splitlines()) == 1 and not (tmp_path / "static").exists()
