"""Stability analysis (perchbench.analysis): analytic margins, the loop models against the nonlinear
plant, the gain design, and ``perchbench analyze``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest

from perchbench.analysis import LoopContext, loop_margins, tracker_loops
from perchbench.analysis.loops import AnalysisSettings
from perchbench.analysis.margins import disk_margin_from_sensitivity, response_metrics, step_metrics
from perchbench.cli import main
from perchbench.errors import UserInputError
from perchbench.problem.launches import Launch, Target
from perchbench.registry import tracker_class
from perchbench.rotations import axis_angle
from perchbench.problem.scenario import load_scenario
from perchbench.simulation import SimulationConfig, fly
from perchbench.trajectory import PiecewisePolynomialTrajectory
from perchbench.problem.vehicle import load_vehicle

OMEGA = np.logspace(-2, 4, 2000)


# ---------------------------------------------------------------- analytic margins
def test_pd_on_double_integrator_with_lag_matches_the_analytic_margins():
    """L = (k_d s + k_p) / (s^2 (tau s + 1)).

    |L(jw)| = 1  <=>  w^4 (1 + tau^2 w^2) = k_p^2 + k_d^2 w^2, a cubic in x = w^2:
    tau^2 x^3 + x^2 - k_d^2 x - k_p^2 = 0 (one positive root); the phase is
    -180 + atan(k_d w / k_p) - atan(tau w), so PM = atan(k_d w_c / k_p) - atan(tau w_c), and the phase
    never reaches -180 when k_d / k_p > tau (GM infinite).
    """
    k_p, k_d, tau = 4.0, 3.0, 0.1
    roots = np.roots([tau ** 2, 1.0, -k_d ** 2, -k_p ** 2])
    x = max(r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0)
    w_c = math.sqrt(x)
    pm = math.degrees(math.atan(k_d * w_c / k_p) - math.atan(tau * w_c))
    loop = ct.tf([k_d, k_p], [tau, 1.0, 0.0, 0.0])
    m = loop_margins(loop, OMEGA)
    assert m.gain_crossover_radps == pytest.approx(w_c, rel=0.01)
    assert m.phase_margin_deg == pytest.approx(pm, rel=0.01)
    assert math.isinf(m.gain_margin_db)
    assert m.stable


def test_gain_margin_of_a_triple_lag():
    """L = K / (s + 1)^3: phase -180 at w = sqrt(3), |L| = K / 8 there, so GM = 8 / K."""
    k = 4.0
    m = loop_margins(ct.tf([k], [1.0, 3.0, 3.0, 1.0]), OMEGA)
    assert m.phase_crossover_radps == pytest.approx(math.sqrt(3.0), rel=0.01)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(8.0 / k), rel=0.01)


def test_disk_margin_of_an_integrator_and_the_sensitivity_formula():
    """L = k/s: S - 1/2 = (s - k) / (2 (s + k)) has modulus 1/2, alpha = 2: DGM infinite, DPM 90 deg."""
    m = loop_margins(ct.tf([5.0], [1.0, 0.0]), OMEGA)
    assert m.disk_margin == pytest.approx(2.0, rel=0.01)
    assert m.disk_phase_margin_deg == pytest.approx(90.0, rel=0.01)
    # the documented fallback formula agrees with python-control on a non-trivial loop
    loop = ct.tf([30.0], [0.03, 1.0, 0.0]) * ct.tf(*ct.pade(0.011, 3))
    alpha, dgm, dpm = disk_margin_from_sensitivity(np.asarray(loop(1j * OMEGA)).reshape(-1))
    m = loop_margins(loop, OMEGA)
    assert alpha == pytest.approx(m.disk_margin, rel=1e-3)
    assert dgm == pytest.approx(m.disk_gain_margin_db, rel=1e-3)
    assert dpm == pytest.approx(m.disk_phase_margin_deg, rel=1e-3)


# ---------------------------------------------------------------- loop models
def _config(tracker: str, overrides=None) -> dict:
    return tracker_class(tracker)(load_vehicle("default"), Target.default(), overrides).config


def test_loops_follow_the_config_and_the_perch_linearisation():
    veh = load_vehicle("default")
    ctx = LoopContext(veh, load_scenario("nominal"), 500.0)
    loops = {lp.label: lp for lp in tracker_loops("pd-geometric", _config("pd-geometric"), ctx)}
    # ideal motors, no delay but the ZOH: the rate loop crosses over at about k_p
    m = loop_margins(loops["hover/rate/pitch"].open_loop, OMEGA)
    assert m.gain_crossover_radps == pytest.approx(_config("pd-geometric")["k_p"][1], rel=0.02)
    # hover: z is the thrust axis; perch: x is, and z goes through the pitch attitude loop
    assert loops["hover/position/z"].authority == "thrust"
    assert loops["perch/position/z"].authority == "attitude"
    assert loops["perch/position/x"].authority == "thrust"
    hz = loop_margins(loops["hover/position/z"].open_loop, OMEGA)
    px = loop_margins(loops["perch/position/x"].open_loop, OMEGA)
    assert px.phase_margin_deg == pytest.approx(hz.phase_margin_deg, rel=1e-6)
    # stage III: the vertical and lateral loops are open
    assert loops["perch-III/position/z"].open_loop is None
    assert loops["perch-III/position/y"].open_loop is None
    # the lag and delay of mismatch cost phase
    mis = LoopContext(veh, load_scenario("mismatch"), 500.0)
    ml = {lp.label: lp for lp in tracker_loops("pd-geometric", _config("pd-geometric"), mis)}
    assert loop_margins(ml["hover/rate/pitch"].open_loop, OMEGA).phase_margin_deg < m.phase_margin_deg - 30
    with pytest.raises(Exception):
        tracker_loops("policy", {}, ctx)


def _nonlinear_attitude_step(tracker: str, scenario: str, overrides: dict, theta0: float = 0.05):
    """Fly the tracker with its position loop off from a pitch offset ``theta0`` about hover.

    With a constant command the error dynamics are autonomous, so ``1 - theta(t)/theta0`` is the
    unit step response of ``theta_c -> theta``.
    """
    veh = load_vehicle("default")
    sc = load_scenario(scenario)
    cfg = {"k_x": [0.0] * 3, "k_v": [0.0] * 3, **overrides}
    if tracker == "pd-geometric":  # the derived default gains, flown as manual ones with the position loop off
        from perchbench.analysis.design import DESIGNED_KEYS
        default = tracker_class(tracker)(veh, Target.default()).config
        cfg = {"gains": "manual", **{k: default[k] for k in DESIGNED_KEYS}, **cfg}
    trk = tracker_class(tracker)(veh, Target.default(), cfg)
    traj = PiecewisePolynomialTrajectory(np.array([0.0, 0.1]), np.array([[[-3.0], [0.0], [0.0]]]))
    launch = Launch(0, np.array([-3.0, 0.0, 0.0]), np.zeros(3),
                    axis_angle(np.array([0.0, 1.0, 0.0]), np.array(theta0)), np.zeros(3))
    res = fly(trk, sc.plant_vehicle(veh), sc, Target.default(), [traj], [launch],
              SimulationConfig(timeout_after_plan_s=0.7), record=[0])[0]
    r = res.log.state[:, 6:15].reshape(-1, 3, 3)
    theta = np.arctan2(r[:, 0, 2], r[:, 2, 2])
    nonlinear = response_metrics(res.log.t_s, 1.0 - theta / theta0, final=1.0)
    ctx = LoopContext(veh, sc, 500.0)
    loops = {lp.label: lp for lp in tracker_loops(tracker, trk.config, ctx, points=("hover",))}
    linear = step_metrics(loops["hover/attitude/pitch"].closed_loop, 0.8)
    return nonlinear, linear


@pytest.mark.parametrize("tracker,scenario,overrides", [
    ("pd-geometric", "nominal", {}),
    # a well-damped lagged case (under mismatch the derived defaults' rate loop has PM 31 deg: its
    # overshoot, 18 % in flight against 15 % linear, depends on detail the model leaves out)
    ("pd-geometric", "mismatch", {"k_R": [9.0, 9.0, 3.0], "k_p": [29.0, 29.0, 10.0], "k_i": [11.6, 11.6, 0.0]}),
    ("se3", "nominal", {}),
    ("se3", "mismatch", {}),
])
def test_linear_attitude_loop_reproduces_the_nonlinear_step(tracker, scenario, overrides):
    """Rise time (10-90 %) within 5 %, overshoot within 2 percentage points."""
    nonlinear, linear = _nonlinear_attitude_step(tracker, scenario, overrides)
    assert nonlinear["rise_time_s"] == pytest.approx(linear["rise_time_s"], rel=0.05)
    assert abs(nonlinear["overshoot_pct"] - linear["overshoot_pct"]) <= 2.0


def test_settings_validate():
    with pytest.raises(Exception, match="pade_order"):
        AnalysisSettings.from_overrides({"pade_order": 12})
    with pytest.raises(Exception, match="unknown parameter"):
        AnalysisSettings.from_overrides({"nope": 1})


# ---------------------------------------------------------------- design
def test_design_meets_its_margin_targets():
    from perchbench.analysis.design import DesignTargets, design_pd_geometric
    veh = load_vehicle("default")
    targets = DesignTargets()
    coarse = AnalysisSettings(n_omega=300)
    res = design_pd_geometric(_config("pd-geometric"), veh, load_scenario("mismatch"), targets, coarse)
    for label, m in res.margins.items():
        assert m.stable, label
        if "/rate/" in label:
            assert m.phase_margin_deg >= targets.rate_phase_margin_deg - 1e-6, label
        if "/position/" in label:
            assert m.phase_margin_deg >= targets.position_phase_margin_deg - 1e-6, label
    g = res.gains
    assert g["k_p"][0] == pytest.approx(2 * targets.attitude_zeta * res.attitude_omega_radps, rel=1e-6)
    assert g["k_R"][0] * g["k_p"][0] == pytest.approx(res.attitude_omega_radps ** 2, rel=1e-6)
    assert g["k_x"][0] == pytest.approx(res.position_omega_radps ** 2, rel=1e-6)
    # a faster motor allows a faster loop: the gains follow the plant
    fast = design_pd_geometric(_config("pd-geometric"), veh,
                               load_scenario("mismatch").with_values(motor_time_constant_s=0.01), targets, coarse)
    assert fast.gains["k_p"][0] > g["k_p"][0]


# ---------------------------------------------------------------- CLI
def test_cli_writes_analysis_md_and_pngs(tmp_path: Path):
    out = tmp_path / "ana"
    assert main(["analyze", "--tracker", "pd-geometric", "--scenario", "mismatch", "--out", str(out),
                 "--set", "analysis.n_omega=500"]) == 0
    text = (out / "analysis.md").read_text()
    assert "| hover | rate | pitch |" in text and "perch-III" in text
    for name in ("bode-hover-rate.png", "bode-hover-attitude.png", "bode-hover-position.png",
                 "bode-perch-position.png"):
        assert (out / name).stat().st_size > 1000, name
    data = json.loads((out / "analysis.json").read_text())
    assert data["context"]["motor_time_constant_s"] == 0.03
    assert data["context"]["delay_s"] == pytest.approx(0.011)
    # an existing folder needs --force
    assert main(["analyze", "--tracker", "se3", "--out", str(out)]) == 2
    assert main(["analyze", "--tracker", "se3", "--out", str(out), "--force", "--set", "se3.k_R=[1,1,0.2]",
                 "--set", "analysis.n_omega=500"]) == 0
    assert "[1.0, 1.0, 0.2]" in (out / "analysis.md").read_text()


@pytest.mark.parametrize("argv", [
    ["analyze", "--tracker", "nope"],
    ["analyze", "--tracker", "policy"],
    ["analyze", "--tracker", "se3", "--design"],
    ["analyze", "--tracker", "se3", "--set", "pd-geometric.k_p=3"],
    ["analyze", "--tracker", "pd-geometric", "--set", "pd-geometric.k_p=3"],   # derived unless gains=manual
    ["analyze", "--tracker", "pd-geometric", "--set", "pd-geometric.gains=auto"],
    ["analyze", "--tracker", "pd-geometric", "--set", "pd-geometric.design.nope=1"],
    ["analyze", "--tracker", "pd-geometric", "--set", "pd-geometric.epsilon_m.x=1"],
    ["analyze", "--tracker", "se3", "--set", "se3.nope=3"],
    ["analyze", "--tracker", "se3", "--scenario", "nope"],
    ["analyze", "--tracker", "se3", "--set", "analysis.pade_order=0"],
])
def test_cli_bad_input_exits_2(argv, tmp_path: Path, capsys):
    assert main(argv + ["--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("perchbench: error: ")


def test_cli_design_prints_toml(capsys):
    try:
        import tomllib
    except ImportError:  # python 3.10
        import tomli as tomllib
    assert main(["analyze", "--tracker", "pd-geometric", "--design", "--set", "analysis.n_omega=300"]) == 0
    data = tomllib.loads(capsys.readouterr().out)
    assert set(data) == {"k_x", "k_v", "k_R", "k_p", "k_i", "k_d"}
    assert all(len(v) == 3 and all(isinstance(x, float) for x in v) for v in data.values())


# ---------------------------------------------------------------- gains = "design" (the default)
def test_design_targets_defaults_are_the_tracker_toml_table():
    from dataclasses import asdict

    from perchbench.analysis.design import DesignTargets
    from perchbench.config import load_defaults
    cls = tracker_class("pd-geometric")
    assert load_defaults(cls.config_file)["design"] == asdict(DesignTargets())


def test_default_pd_geometric_gains_are_derived_and_follow_the_vehicle():
    from dataclasses import replace

    from perchbench.analysis.design import DESIGNED_KEYS, DesignTargets, design_pd_geometric
    cls = tracker_class("pd-geometric")
    veh = load_vehicle("default")
    tracker = cls(veh, Target.default())
    assert tracker.config["gains"] == "design"
    res = design_pd_geometric(tracker.config, veh, load_scenario("mismatch"), DesignTargets())
    for key in DESIGNED_KEYS:
        assert tracker.config[key] == pytest.approx(res.gains[key], rel=1e-12), key
    np.testing.assert_allclose(tracker.k_p, res.gains["k_p"], rtol=1e-12)
    np.testing.assert_allclose(tracker.k_x, res.gains["k_x"], rtol=1e-12)
    # the hand-tuned set is still there, as gains = "manual"
    manual = cls(veh, Target.default(), {"gains": "manual"})
    np.testing.assert_array_equal(manual.k_p, [50.0, 50.0, 20.0])
    # a design scenario that keeps the vehicle's motor lag: a faster motor gets faster loops
    sc = {"design_scenario": "latency"}
    slow = cls(replace(veh, motor_time_constant_s=0.04), Target.default(), sc)
    fast = cls(replace(veh, motor_time_constant_s=0.01), Target.default(), sc)
    assert fast.k_p[0] > 1.2 * slow.k_p[0] and fast.k_R[0] > slow.k_R[0]


def test_derived_gains_conflict_with_explicit_ones():
    cls = tracker_class("pd-geometric")
    veh = load_vehicle("default")
    with pytest.raises(UserInputError, match="derived when gains = 'design'"):
        cls(veh, Target.default(), {"k_p": [3.0, 3.0, 3.0]})
    with pytest.raises(UserInputError, match="'design' or 'manual'"):
        cls(veh, Target.default(), {"gains": "auto"})
    with pytest.raises(UserInputError, match="unknown parameter 'nope'"):
        cls(veh, Target.default(), {"design": {"nope": 1.0}})


def test_cli_nested_set_reaches_the_design_table(tmp_path: Path):
    """``--set pd-geometric.design.KEY=VALUE`` changes the targets, and config.json records the gains
    that were flown: position PM >= 30 deg gives w_p = 5.71 rad/s, k_x = w_p^2 (docs/analysis.md)."""
    out = tmp_path / "run"
    assert main(["run", "--planner", "minsnap", "--n", "2", "--seed", "0", "--out", str(out), "--quiet",
                 "--workers", "1", "--set", "pd-geometric.design.position_phase_margin_deg=30"]) == 0
    cfg = json.loads((out / "config.json").read_text())["trackers"]["pd-geometric"]["config"]
    assert cfg["design"]["position_phase_margin_deg"] == 30.0
    assert cfg["k_x"][0] == pytest.approx(5.71 ** 2, rel=0.01)
