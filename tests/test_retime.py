"""``--retime toppra``: a plan the vehicle can fly is left as it is; on a weaker vehicle the retimed plan
keeps the thrust bound (exactly at the knots, within a measured overshoot between them), is longer,
traces the same path and starts with the launch velocity; the bang-bang closed form on a straight line;
stops and reversals; clean failures; the harness and the command line."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from perchbench.cli import RETIME_METHODS as CLI_METHODS
from perchbench.cli import main
from perchbench.errors import PlanFailed, UserInputError
from perchbench.problem.launches import Launch, load_launch_set
from perchbench.results import read_results
from perchbench.retime import RETIME_METHODS, RetimeConfig, retime_toppra
from perchbench.rotations import rotation_angle
from perchbench.trajectory import PiecewisePolynomialTrajectory, SampledTrajectory
from perchbench.problem.vehicle import load_vehicle
from perchbench.planners.minsnap import MinSnapPlanner

G = 9.81
BANG_BANG_OVERSHOOT = 0.03
"""Bound on the thrust between knots of the unsmoothed (bang-bang) retimed plan, relative to the bound:
the degree-7 Hermite interpolant rounds each jump of the acceleration and overshoots it (measured 2.2 %
on the minsnap plans here); with the default smoothing it stays within SMOOTHED_OVERSHOOT."""
SMOOTHED_OVERSHOOT = 1e-3


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("default")


@pytest.fixture(scope="module")
def weak(vehicle):
    """The default vehicle with 4 N motors: 4 x 4 x 0.9 = 14.4 N, below what the plans need."""
    return dataclasses.replace(vehicle, name="weak", thrust_max_n=4.0)


@pytest.fixture(scope="module")
def config():
    return RetimeConfig.from_overrides()


@pytest.fixture(scope="module")
def launch_set():
    return load_launch_set("paper")


@pytest.fixture(scope="module")
def plans(vehicle, launch_set):
    planner = MinSnapPlanner(vehicle, launch_set.target)
    launches = launch_set.generate(6, seed=4)
    # and one launched away from the wall: the path turns back
    away = Launch(99, np.array([-0.8, 0.1, 0.0]), np.array([-0.5, 0.0, 0.05]), np.eye(3), np.zeros(3))
    return [(la, planner.plan(la)) for la in [*launches, away]]


def _thrust(vehicle, samples) -> np.ndarray:
    return vehicle.mass_kg * np.linalg.norm(samples.acceleration_mps2 - vehicle.gravity_vector, axis=1)


def _dense(traj, n=6000):
    return traj.sample(np.linspace(0.0, traj.duration, n))


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each point (K, 3) to the polyline (M, 3)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    out = np.empty(len(points))
    for i, p in enumerate(points):
        w = np.clip(np.sum((p - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-30), 0.0, 1.0)
        out[i] = np.min(np.linalg.norm(a + w[:, None] * ab - p, axis=1))
    return out


# ------------------------------------------------------------------------- (a) flyable: unchanged
def test_a_plan_the_vehicle_can_fly_is_unchanged(vehicle, config, plans):
    for la, traj in plans:
        rt = retime_toppra(traj, vehicle, config)
        assert abs(rt.duration / traj.duration - 1) < 0.01
        t = np.linspace(0.0, min(rt.duration, traj.duration), 800)
        assert np.max(np.linalg.norm(rt.sample(t).position_m - traj.sample(t).position_m, axis=1)) < 1e-3
        assert np.allclose(rt.sample(0.0).velocity_mps, la.velocity_mps, atol=1e-9)


def test_unchanged_plan_keeps_its_own_references(vehicle, config):
    """A plan with attitude references (like rl's rollout) that needs no retiming keeps them."""
    traj = _reference_plan()
    rt = retime_toppra(traj, vehicle, config)
    t = np.linspace(0.0, traj.duration, 300)
    a, b = traj.sample(t), rt.sample(t)
    assert abs(rt.duration - traj.duration) < 1e-9
    assert np.max(np.degrees(rotation_angle(a.attitude, b.attitude))) < 0.05
    assert np.max(np.abs(a.body_rate_radps - b.body_rate_radps)) < 0.05
    dropped = retime_toppra(traj, vehicle, RetimeConfig.from_overrides({"plan_references": "drop"}))
    assert dropped.sample(0.1).attitude is None and dropped.sample(0.1).body_rate_radps is None
    assert np.allclose(dropped.sample(t).yaw_rad, a.yaw_rad, atol=1e-9)


def _reference_plan() -> SampledTrajectory:
    """A gentle climbing turn with the flatness attitude (heading 0), rates and thrust as references."""
    from perchbench.flatness import flat_state
    t = np.linspace(0.0, 1.0, 101)
    w = 2.0
    p = np.stack([0.5 * np.sin(w * t), 0.5 * (1 - np.cos(w * t)), 0.2 * t], axis=1)
    v = np.stack([0.5 * w * np.cos(w * t), 0.5 * w * np.sin(w * t), 0.2 + 0 * t], axis=1)
    a = np.stack([-0.5 * w * w * np.sin(w * t), 0.5 * w * w * np.cos(w * t), 0 * t], axis=1)
    j = np.stack([-0.5 * w ** 3 * np.cos(w * t), -0.5 * w ** 3 * np.sin(w * t), 0 * t], axis=1)
    base = SampledTrajectory(t, p, v, a, j, yaw_rad=np.zeros_like(t))
    fs = flat_state(load_vehicle("default"), base.sample(t))
    return SampledTrajectory(t, p, v, a, j, yaw_rad=np.zeros_like(t), attitude=fs.attitude,
                             body_rate_radps=fs.body_rate_radps, thrust_n=fs.thrust_n)


# ------------------------------------------------------------------------- (b) weaker vehicle
@pytest.mark.parametrize("smoothing, overshoot", [(0.0, BANG_BANG_OVERSHOOT), (0.05, SMOOTHED_OVERSHOOT)])
def test_weaker_vehicle_keeps_the_bound_and_the_path(weak, plans, smoothing, overshoot):
    config = RetimeConfig.from_overrides({"smoothing_s": smoothing})
    bound = config.thrust_fraction * 4 * weak.thrust_max_n
    longer = 0
    worst_between = 0.0
    for la, traj in plans:
        rt = retime_toppra(traj, weak, config)
        knots = rt.sample(rt.knot_t_s)
        assert np.max(_thrust(weak, knots)) <= bound * (1 + 1e-6)
        dense = _dense(rt)
        worst_between = max(worst_between, float(np.max(_thrust(weak, dense))) / bound - 1)
        # never faster than the plan: the path speed at the same path point, and no shorter
        assert rt.duration >= traj.duration * (1 - 1e-9)
        longer += rt.duration > traj.duration * 1.001
        # the same path: every retimed position within 1 mm of the plan's polyline
        line = _dense(traj, 4000).position_m
        assert np.max(_distance_to_polyline(dense.position_m[::10], line)) < 1e-3
        assert np.allclose(rt.sample(0.0).velocity_mps, la.velocity_mps, atol=1e-9)
        assert np.allclose(rt.sample(0.0).position_m, la.position_m, atol=1e-9)
        assert np.allclose(rt.sample(rt.duration).position_m, traj.sample(traj.duration).position_m, atol=1e-9)
        assert np.linalg.norm(rt.sample(rt.duration).velocity_mps) <= np.linalg.norm(
            traj.sample(traj.duration).velocity_mps) * (1 + 1e-6)
    assert longer >= len(plans) - 1  # they needed more than 14.4 N: retimed
    assert worst_between < overshoot, worst_between


# ------------------------------------------------------------------------- (c) closed form
@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (0.6, 0.0, 0.8), (0.0, 0.0, -1.0)])
def test_straight_line_is_bang_bang(direction, vehicle):
    """Rest to rest over D on a straight line (direction e) under |m (a - g_vec)| <= F: accelerate at the
    largest a_+ along e over d1, brake at the largest a_- over d2 (a_+ d1 = a_- d2, d1 + d2 = D), so
    T = v_peak / a_+ + v_peak / a_- with v_peak = sqrt(2 a_+ d1). The plan is the same bang-bang at
    60 m/s^2, far beyond the vehicle, so the speed bound never binds."""
    e = np.asarray(direction) / np.linalg.norm(direction)
    dist, acc = 2.0, 60.0  # the plan: bang-bang at 60 m/s^2, far beyond the vehicle
    t_half = math.sqrt(dist / acc)
    coeffs = np.zeros((2, 3, 3))
    coeffs[0, :, 2] = 0.5 * acc * e
    coeffs[1, :, 0] = 0.5 * dist * e
    coeffs[1, :, 1] = acc * t_half * e
    coeffs[1, :, 2] = -0.5 * acc * e
    plan = PiecewisePolynomialTrajectory(np.array([0.0, t_half, 2 * t_half]), coeffs)
    cfg = RetimeConfig.from_overrides({"grid_step_s": 0.0005, "polygon_sides": 128, "smoothing_s": 0.0})
    rt = retime_toppra(plan, vehicle, cfg)
    f_over_m = cfg.thrust_fraction * 4 * vehicle.thrust_max_n / vehicle.mass_kg
    # largest |a| along +-e with |a e - g_vec| <= F/m: a^2 + 2 a (e . g_up) g + g^2 = (F/m)^2, g_up = +z
    ez = e[2]

    def a_max(sign):
        b = sign * ez * G  # a^2 + 2 b a + g^2 - (F/m)^2 = 0
        return -b + math.sqrt(b * b - G * G + f_over_m ** 2)

    a_plus, a_minus = a_max(+1), a_max(-1)
    # accelerate over d1 at a_plus, brake over d2 at a_minus: a_plus d1 = a_minus d2, d1 + d2 = D
    d1 = dist * a_minus / (a_plus + a_minus)
    v_peak = math.sqrt(2 * a_plus * d1)
    expected = v_peak / a_plus + v_peak / a_minus
    assert rt.duration == pytest.approx(expected, rel=0.01)
    assert np.max(_thrust(vehicle, rt.sample(rt.knot_t_s))) <= cfg.thrust_fraction * 4 * vehicle.thrust_max_n * (1 + 1e-6)
    smoothed = retime_toppra(plan, vehicle, RetimeConfig.from_overrides({"grid_step_s": 0.0005}))
    # the plan's own acceleration jumps at the switch: averaging there would leave the bound, so the
    # default smoothing falls back to the optimum
    assert smoothed.duration == pytest.approx(expected, rel=0.01)


# ------------------------------------------------------------------------- (d) stops, reversals
def _line_plan(p0, v0, acc, duration) -> PiecewisePolynomialTrajectory:
    """p(t) = p0 + v0 t + acc t^2 / 2 (one quadratic segment)."""
    coeffs = np.stack([p0, v0, 0.5 * np.asarray(acc)], axis=-1)[None]
    return PiecewisePolynomialTrajectory(np.array([0.0, duration]), coeffs)


def test_reversing_path(vehicle, config):
    """Launched at 1 m/s away from the wall, braking at 30 m/s^2 and coming back: the velocity passes
    through zero (a cusp of the path). Retimed for the default vehicle (at most ~21 m/s^2 along x)."""
    plan = _line_plan(np.array([-1.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0]), np.array([30.0, 0.0, 0.0]), 0.4)
    weak_launch = retime_toppra(plan, vehicle, RetimeConfig.from_overrides({"zero_speed_mps": 2.0}))
    assert weak_launch.duration > plan.duration
    dense = _dense(weak_launch)
    assert np.max(np.abs(dense.position_m[:, 1:])) < 1e-9  # on the line
    assert dense.position_m[:, 0].min() >= -1.0 - 1.0 / 30.0 / 2 - 1e-6  # not past the turning point
    assert np.max(_thrust(vehicle, weak_launch.sample(weak_launch.knot_t_s))) <= 0.9 * 26 * (1 + 1e-6)
    # kept at 1 m/s at launch, it cannot brake at 30 m/s^2: a clean failure with the reason
    with pytest.raises(PlanFailed, match="retime: the launch speed"):
        retime_toppra(plan, vehicle, config)


def test_reversing_path_the_vehicle_can_fly(vehicle, config):
    plan = _line_plan(np.array([-1.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.2]), np.array([5.0, 0.0, 0.0]), 0.6)
    rt = retime_toppra(plan, vehicle, config)
    assert rt.duration == pytest.approx(plan.duration, rel=1e-3)
    t = np.linspace(0, plan.duration, 200)
    assert np.max(np.abs(rt.sample(t).position_m - plan.sample(t).position_m)) < 1e-4


def test_zero_speed_start(vehicle, config):
    """From rest, along a straight rise far too fast for the vehicle: starts at rest with the largest
    feasible path acceleration."""
    plan = _line_plan(np.zeros(3), np.zeros(3), np.array([0.0, 40.0, 30.0]), 0.3)
    rt = retime_toppra(plan, vehicle, config)
    assert rt.duration > plan.duration
    assert np.allclose(rt.sample(0.0).velocity_mps, 0.0)
    assert np.max(_thrust(vehicle, rt.sample(rt.knot_t_s))) <= 0.9 * 26 * (1 + 1e-6)


def test_no_parameterisation_fails_cleanly(vehicle, plans):
    traj = plans[0][1]
    with pytest.raises(PlanFailed, match=r"retime: thrust bound .* does not exceed the weight"):
        retime_toppra(traj, vehicle, RetimeConfig.from_overrides({"thrust_fraction": 0.09}))
    # a bound 5 % above the weight, the plan's last 0.5 s at its own timing: not flyable
    with pytest.raises(PlanFailed, match=r"retime: the plan's last 0.5 s cannot be flown at its own timing"):
        retime_toppra(traj, vehicle, RetimeConfig.from_overrides({"thrust_fraction": 1.05 * G / 26,
                                                                  "keep_terminal_s": 0.5}))


def test_config_errors():
    with pytest.raises(UserInputError, match="retime: unknown parameter 'bogus'; allowed: "):
        RetimeConfig.from_overrides({"bogus": 1})
    with pytest.raises(UserInputError, match="thrust_fraction"):
        RetimeConfig.from_overrides({"thrust_fraction": 1.5})
    assert CLI_METHODS == RETIME_METHODS


# ------------------------------------------------------------------------- (e) harness and CLI
@pytest.fixture(scope="module")
def rl_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("retime") / "rl"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["run", "--planner", "rl", "--vehicle", "crazyflie", "--retime", "toppra", "--n", "3",
                     "--out", str(out), "--quiet", "--workers", "1"]) == 0
    return out


def test_rl_run_writes_retime_times(rl_run):
    rows = read_results(rl_run / "results.csv")
    assert len(rows) == 3
    assert all(r["retime_ms"] and float(r["retime_ms"]) > 0 for r in rows)
    assert all(float(r["plan_time_ms"]) > 0 for r in rows)
    flown = [r for r in rows if r["reason"] != "plan_failed"]
    assert all(r["plan_duration_s"] for r in flown)
    assert all(r["detail"].startswith("retime: ") for r in rows if r["reason"] == "plan_failed")
    cfg = json.loads((rl_run / "config.json").read_text())
    assert cfg["spec"]["retime"] == "toppra" and cfg["retime"]["method"] == "toppra"
    assert cfg["retime"]["config"]["thrust_fraction"] == 0.9
    assert "retimed: `toppra`" in (rl_run / "summary.md").read_text()


def test_without_retime_the_column_is_empty(tmp_path):
    out = tmp_path / "plain"
    assert main(["run", "--planner", "minsnap", "--n", "1", "--out", str(out), "--quiet", "--workers", "1"]) == 0
    rows = read_results(out / "results.csv")
    assert rows[0]["retime_ms"] == ""
    assert json.loads((out / "config.json").read_text())["spec"]["retime"] == "none"


def test_bad_retime_is_a_one_line_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--planner", "minsnap", "--retime", "foo"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--retime" in err and "toppra" in err
    from perchbench.harness import Harness, RunSpec
    with pytest.raises(UserInputError, match="unknown retime method 'foo'; allowed: none, toppra"):
        Harness(RunSpec(planners=["minsnap"], retime="foo"))


def test_retime_scope_needs_retime(tmp_path, capsys):
    args = ["run", "--planner", "minsnap", "--n", "1", "--out", str(tmp_path / "x"), "--quiet"]
    assert main(args + ["--set", "retime.thrust_fraction=0.9"]) == 2
    assert "--set / --settings scope 'retime' is not in this run" in capsys.readouterr().err
    assert main(args + ["--retime", "toppra", "--set", "retime.bogus=1"]) == 2
    assert "retime: unknown parameter 'bogus'" in capsys.readouterr().err


def test_resume_checks_retime(tmp_path, capsys):
    out = tmp_path / "run"
    base = ["compare", "--planners", "minsnap", "--trackers", "pd-geometric", "--n", "2", "--quiet", "--workers", "1"]
    assert main(base + ["--retime", "toppra", "--out", str(out)]) == 0
    assert main(["compare", "--resume", str(out), "--retime", "none", "--quiet"]) == 2
    assert "retime is 'toppra' in that run, not 'none'" in capsys.readouterr().err
    assert main(["compare", "--resume", str(out), "--retime", "toppra", "--quiet", "--workers", "1"]) == 0
    # a run from before --retime existed (no key in config.json, no column in results.csv) is a 'none' run
    cfg = json.loads((out / "config.json").read_text())
    del cfg["spec"]["retime"], cfg["retime"]
    (out / "config.json").write_text(json.dumps(cfg))
    with (out / "results.csv").open(newline="") as fh:
        old = list(csv.reader(fh))
    i = old[0].index("retime_ms")
    with (out / "results.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows([row[:i] + row[i + 1:] for row in old[:2]])
    assert main(["compare", "--resume", str(out), "--retime", "toppra", "--quiet"]) == 2
    capsys.readouterr()
    assert main(["compare", "--resume", str(out), "--retime", "none", "--quiet", "--workers", "1"]) == 0
    rows = read_results(out / "results.csv")
    assert len(rows) == 2 and rows[0]["retime_ms"] == "" and rows[1]["retime_ms"] == ""
