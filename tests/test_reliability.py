"""Fault injection: hostile inputs, torn and edited results folders, full disks, dying workers.

The promises (docs/reliability.md): bad input is one line on stderr, exit 2, no traceback, and nothing
is created; a fault during a run is one line, exit 1, with every row computed before it on disk; a
resumed run equals an uninterrupted one; a results folder that fails its check is refused with its
line and left as it was.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import perchbench.harness as harness
import perchbench.results as results
import perchbench.work_units as work_units
from perchbench.cli import main
from perchbench.results import TIMING_COLUMNS

RUN = ["run", "--planner", "minsnap", "--n", "2", "--quiet"]
COMPARE = ["compare", "--planners", "minsnap", "--trackers", "pd-geometric", "--scenarios", "nominal,noise",
           "--n", "6", "--seed", "3", "--quiet", "--batch-size", "2"]


def _call(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse errors
        return int(exc.code)


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("perchbench: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    return err


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(fh)]


# ----------------------------------------------------------------------------------- bad flags
BAD_ARGV = {
    "no planner": (["run", "--n", "2"], "--planner"),
    "n zero": (RUN + ["--n", "0"], "--n"),
    "n negative": (RUN + ["--n", "-1"], "--n"),
    "n float": (RUN + ["--n", "1e3"], "whole number"),
    "n too large to allocate": (RUN + ["--n", "10000001"], "--n must be in [1, 10000000]"),
    "n astronomically large": (RUN + ["--n", "99999999999999999999999"], "--n must be in"),
    "seed negative": (RUN + ["--seed", "-1"], "--seed"),
    "seed text": (RUN + ["--seed", "abc"], "--seed"),
    "seed float": (RUN + ["--seed", "1.5"], "--seed"),
    "workers zero": (RUN + ["--workers", "0"], "--workers"),
    "batch size zero": (RUN + ["--batch-size", "0"], "--batch-size"),
    "unknown planner": (["run", "--planner", "nope", "--n", "2"], "unknown planner 'nope'"),
    "planner with a path": (["run", "--planner", "../minsnap", "--n", "2"], "unknown planner"),
    "unknown tracker": (RUN + ["--tracker", "nope"], "unknown tracker 'nope'"),
    "unknown scenario": (RUN + ["--scenario", "windy"], "unknown scenario 'windy'"),
    "scenario path escape": (RUN + ["--scenario", "../x"], "unknown scenario '../x'"),
    "unknown vehicle": (RUN + ["--vehicle", "boeing"], "unknown vehicle 'boeing'"),
    "unknown launch set": (RUN + ["--launches", "moon"], "unknown launch set 'moon'"),
    "missing launch file": (RUN + ["--launches", "nowhere.toml"], "file not found"),
    "launch file is a folder": (RUN + ["--launches", "."], "not a file"),
    "empty planner list": (["compare", "--planners", ",", "--n", "2"], "comma-separated"),
    "bad retime": (RUN + ["--retime", "fast"], "invalid choice"),
    "bad executor": (RUN + ["--executor", "cloud"], "invalid choice"),
    "ray address without ray": (RUN + ["--ray-address", "127.0.0.1:1"], "needs --executor ray"),
    "ray address refused": (RUN + ["--executor", "ray", "--ray-address", "127.0.0.1:1"], "cannot connect within"),
    "ray address malformed": (RUN + ["--executor", "ray", "--ray-address", "nonsense"], "expected HOST:PORT"),
    "ray address bad port": (RUN + ["--executor", "ray", "--ray-address", "host:99999"], "expected HOST:PORT"),
    "ray client refused": (RUN + ["--executor", "ray", "--ray-address", "ray://127.0.0.1:1"], "cannot connect"),
    "tracker tied to another planner": (["run", "--planner", "minsnap", "--tracker", "policy", "--n", "2"],
                                        "only works with --planner rl"),
    "resume and out differ": (["run", "--resume", "a", "--out", "b"], "leave --out out"),
    "resume nothing": (["run", "--resume", "nowhere", "--quiet"], "nothing to resume in nowhere: folder not found"),
    "unknown command": (["fly"], "invalid choice"),
    "report nowhere": (["report", "nowhere"], "results folder not found"),
    "report a file": (["report", "README.md"], "results folder not found"),
    "sweep without param": (["sweep", "--planners", "minsnap", "--n", "2"], "at least one --param"),
    "sweep unknown scenario": (["sweep", "--planners", "minsnap", "--n", "2", "--param", "mass_scale=1:2:2",
                                "--scenario", "nope"], "unknown scenario"),
}
SETS = {  # --set SCOPE.KEY=VALUE on `run --planner minsnap` (tracker pd-geometric) unless noted
    "no equals": ("oops", "SCOPE.KEY=VALUE"),
    "no key": ("minsnap.=1", "SCOPE.KEY=VALUE"),
    "no scope": (".x=1", "SCOPE.KEY=VALUE"),
    "scope not in run": ("se3.k_x=1", "not in this run"),
    "retime scope without retime": ("retime.thrust_fraction=0.5", "not in this run"),
    "unknown planner key": ("minsnap.bogus=1", "unknown parameter 'bogus'"),
    "unknown tracker key": ("pd-geometric.bogus=1", "unknown parameter 'bogus'"),
    "rate zero": ("pd-geometric.rate_hz=0", "'rate_hz' must be in (0, 100000]"),
    "rate negative": ("pd-geometric.rate_hz=-5", "rate_hz"),
    "rate nan": ("pd-geometric.rate_hz=nan", "finite number"),
    "rate inf": ("pd-geometric.rate_hz=inf", "finite number"),
    "rate huge": ("pd-geometric.rate_hz=1e9", "rate_hz"),
    "rate text": ("pd-geometric.rate_hz=fast", "finite number"),
    "gain list too short": ("pd-geometric.k_x=[1,2]", "list of 3"),
    "gain negative": ("pd-geometric.gains=manual", None),  # placeholder replaced below
    "gains mode": ("pd-geometric.gains=bogus", "'design' or 'manual'"),
    "design zeta zero": ("pd-geometric.design.attitude_zeta=0", "design.attitude_zeta"),
    "design unknown key": ("pd-geometric.design.bogus=1", "unknown parameter 'bogus'"),
    "table as value": ("pd-geometric.design=1", "is a table"),
    "value as table": ("pd-geometric.rate_hz.x=1", "is a value, not a table"),
    "epsilon negative": ("pd-geometric.epsilon_m=-0.1", "epsilon_m"),
    "plant dt zero": ("simulation.plant_dt_s=0", "plant_dt_s"),
    "plant dt negative": ("simulation.plant_dt_s=-1", "plant_dt_s"),
    "plant dt huge": ("simulation.plant_dt_s=10", "plant_dt_s"),
    "integrator": ("simulation.integrator=bogus", "'integrator' must be one of"),
    "max time huge": ("simulation.max_time_s=1e9", "max_time_s"),
    "steps too many": ("simulation.plant_dt_s=0.000001", "plant steps"),
    "simulation unknown key": ("simulation.bogus=1", "unknown parameter 'bogus'"),
    "threshold negative": ("criteria.contact_error_max_cm=-1", "contact_error_max_cm"),
    "threshold zero": ("criteria.pitch_error_max_deg=0", "pitch_error_max_deg"),
    "threshold nan": ("criteria.normal_speed_max_mps=nan", "finite number"),
    "criteria unknown key": ("criteria.bogus=1", "unknown parameter 'bogus'"),
    "segments zero": ("minsnap.segments=0", "segments"),
    "segments fraction": ("minsnap.segments=1.5", "integer"),
    "margin above one": ("minsnap.feasibility_margin=1.5", "feasibility_margin"),
    "eps negative": ("minsnap.osqp_eps_abs=-1", "osqp_eps_abs"),
    "bool garbage": ("minsnap.use_toppra=maybe", "true or false"),
    "body rate zero": ("minsnap.body_rate_max_radps=0", "body_rate_max_radps"),
}
SETS["gain negative"] = ("pd-geometric.k_x=-1", "k_x")
OTHER_SETS = {  # (planner, tracker, --set, needle)
    "se3 gain negative": ("minsnap", "se3", "se3.k_R=-1", "k_R"),
    "collocation intervals": ("collocation", "pd-geometric", "collocation.intervals=1", "intervals"),
    "collocation method": ("collocation", "pd-geometric", "collocation.method=bogus", "method"),
    "collocation thrust margin": ("collocation", "pd-geometric", "collocation.thrust_margin=0.7", "thrust_margin"),
    "collocation tolerance": ("collocation", "pd-geometric", "collocation.ipopt_tol=0", "ipopt_tol"),
    "rl aim corrections": ("rl", "pd-geometric", "rl.aim_corrections=-1", "aim_corrections"),
    "rl max time": ("rl", "pd-geometric", "rl.max_time_s=0", "max_time_s"),
    "rl thrust margin": ("rl", "pd-geometric", "rl.thrust_margin=0.6", "thrust_margin"),
    "rl missing policy": ("rl", "pd-geometric", "rl.policy=nowhere.npz", "not found"),
    "rl rollout vehicle": ("rl", "pd-geometric", "rl.rollout_vehicle=mine", "rollout_vehicle"),
    "policy tracker missing policy": ("rl", "policy", "policy.policy=nowhere.npz", "not found"),
}
PARAMS = {  # sweep --param
    "no equals": ("mass", "NAME=START:STOP:COUNT"),
    "unknown name": ("weight=1:2:3", "unknown parameter 'weight'"),
    "two parts": ("mass_scale=1:2", "START:STOP:COUNT"),
    "text start": ("mass_scale=a:2:3", "must be numbers"),
    "count zero": ("mass_scale=1:2:0", "COUNT must be in [1, 1000]"),
    "count float": ("mass_scale=1:2:1e9", "COUNT a whole number"),
    "count huge": ("mass_scale=1:2:1000000000", "COUNT must be in [1, 1000]"),
    "nan start": ("mass_scale=nan:1:2", "finite"),
    "inf stop": ("mass_scale=1:inf:2", "finite"),
    "scale zero": ("mass_scale=0:1:3", "must be a number in (0, 100]"),
    "scale huge": ("mass_scale=1:1000:2", "must be a number in (0, 100]"),
    "delay too long": ("actuation_delay_s=2:3:2", "actuation_delay_s"),
    "wind huge": ("wind_x_mps=1000:1:2", "wind_mps"),
    "unknown setting": ("minsnap.bogus=1:2:2", "unknown parameter 'bogus'"),
    "setting out of range": ("pd-geometric.rate_hz=0:10:2", "rate_hz"),
    "setting scope not in run": ("nope.x=1:2:2", "not a planner or tracker of this run"),
}


def _argv_cases():
    cases = {f"argv: {k}": v for k, v in BAD_ARGV.items()}
    cases.update({f"--set {k}": (RUN + ["--set", text], needle) for k, (text, needle) in SETS.items()})
    cases.update({f"--set {k}": (["run", "--planner", p, "--tracker", t, "--n", "1", "--quiet", "--set", text], needle)
                  for k, (p, t, text, needle) in OTHER_SETS.items()})
    cases.update({f"--param {k}": (["sweep", "--planners", "minsnap", "--trackers", "pd-geometric", "--n", "1",
                                    "--quiet", "--param", text], needle) for k, (text, needle) in PARAMS.items()})
    cases["--param grid too big"] = (["sweep", "--planners", "minsnap", "--n", "1", "--param", "mass_scale=1:2:1000",
                                      "--param", "inertia_scale=1:2:1000"], "at most 10000")
    cases["--param twice"] = (["sweep", "--planners", "minsnap", "--n", "1", "--param", "mass_scale=1:2:2",
                               "--param", "mass_scale=1:3:2"], "each parameter once")
    return cases


ARGV_CASES = _argv_cases()


@pytest.mark.parametrize("case", sorted(ARGV_CASES))
def test_bad_flag_is_one_line_exit_2_and_creates_nothing(case, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv, needle = ARGV_CASES[case]
    assert _call(argv) == 2
    err = _one_error_line(capsys)
    assert needle in err, err
    assert not (tmp_path / "runs").exists()


def test_out_dir_problems_are_input_errors(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    cases = {
        "a file": (str(a_file), "is a file"),
        "under a file": (str(a_file / "sub"), "is a file, not a folder"),
        "name too long": (str(tmp_path / ("n" * 300)), "longer than 255 bytes"),
    }
    for what, (out, needle) in cases.items():
        assert _call(RUN + ["--out", out]) == 2, what
        assert needle in _one_error_line(capsys), what
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("keep")
    assert _call(RUN + ["--out", str(full)]) == 2
    assert "--force" in _one_error_line(capsys)
    assert (full / "keep.txt").read_text() == "keep"
    # a folder this session may not write in (root can write anywhere, so the permission is taken away here)
    real_access = os.access
    monkeypatch.setattr(harness.os, "access", lambda p, mode: False if "locked" in str(p) else real_access(p, mode))
    (tmp_path / "locked").mkdir()
    assert _call(RUN + ["--out", str(tmp_path / "locked" / "run")]) == 2
    assert "no permission to write" in _one_error_line(capsys)
    assert not (tmp_path / "locked" / "run").exists()


def test_a_late_input_error_leaves_no_half_made_folder(capsys, tmp_path):
    """Every input is checked before the folder is made: the corrected command then runs."""
    out = tmp_path / "run"
    assert _call(RUN + ["--out", str(out), "--set", "pd-geometric.rate_hz=0"]) == 2
    _one_error_line(capsys)
    assert not out.exists()
    assert _call(RUN + ["--out", str(out)]) == 0


# ----------------------------------------------------------------------------------- bad files
VEHICLE = ("[vehicle]\nmass_kg = 1.0\ninertia_kgm2 = [0.0023, 0.0023, 0.004]\narm_length_m = 0.17\n"
           "torque_coefficient_m = 0.016\nthrust_min_n = 0.0\nthrust_max_n = 6.5\n")
LAUNCHES = "[launches]\nposition_min = [-1.5, -0.5, -0.5]\nposition_max = [-0.5, 0.5, 0.5]\n"


def _vehicle(**changes) -> str:
    lines = dict(line.split(" = ", 1) for line in VEHICLE.splitlines()[1:])
    lines.update({k: v for k, v in changes.items() if v is not None})
    for k in [k for k, v in changes.items() if v is None]:
        del lines[k]
    return "[vehicle]\n" + "".join(f"{k} = {v}\n" for k, v in lines.items())


FILES = {  # (flag, content: str or bytes, needle)
    "vehicle malformed": ("vehicle", "[vehicle\nmass_kg = 1", "malformed TOML"),
    "vehicle not UTF-8": ("vehicle", b"[vehicle]\nname = \"\xff\xfe\"\n", "not UTF-8"),
    "vehicle binary": ("vehicle", bytes(range(256)), "not UTF-8"),
    "vehicle empty": ("vehicle", "", "missing field"),
    "vehicle table is a scalar": ("vehicle", "vehicle = 3\n", "must be a table"),
    "vehicle table is a list": ("vehicle", "vehicle = [1, 2]\n", "must be a table"),
    "vehicle unknown field": ("vehicle", _vehicle(colour='"red"'), "unknown field(s) colour"),
    "vehicle mass text": ("vehicle", _vehicle(mass_kg="'heavy'"), "mass_kg"),
    "vehicle mass nan": ("vehicle", _vehicle(mass_kg="nan"), "finite"),
    "vehicle mass inf": ("vehicle", _vehicle(mass_kg="inf"), "finite"),
    "vehicle mass negative": ("vehicle", _vehicle(mass_kg="-1.0"), "mass_kg"),
    "vehicle mass zero": ("vehicle", _vehicle(mass_kg="0.0"), "mass_kg"),
    "vehicle mass 1e308": ("vehicle", _vehicle(mass_kg="1e308"), "mass_kg"),
    "vehicle mass boolean": ("vehicle", _vehicle(mass_kg="true"), "must be a number"),
    "vehicle mass missing": ("vehicle", _vehicle(mass_kg=None), "missing field 'mass_kg'"),
    "vehicle inertia shape": ("vehicle", _vehicle(inertia_kgm2="[1, 2]"), "inertia_kgm2"),
    "vehicle inertia text": ("vehicle", _vehicle(inertia_kgm2="['a', 'b', 'c']"), "inertia_kgm2"),
    "vehicle inertia negative": ("vehicle", _vehicle(inertia_kgm2="[-1, 1, 1]"), "positive definite"),
    "vehicle inertia asymmetric": ("vehicle", _vehicle(inertia_kgm2="[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]"),
                                   "symmetric"),
    "vehicle inertia nested": ("vehicle", _vehicle(inertia_kgm2="[[[1]]]"), "inertia_kgm2"),
    "vehicle thrust order": ("vehicle", _vehicle(thrust_min_n="7.0"), "must be below"),
    "vehicle cannot hover": ("vehicle", _vehicle(thrust_max_n="2.0"), "cannot hover"),
    "vehicle lag negative": ("vehicle", _vehicle(motor_time_constant_s="-0.1"), "motor_time_constant_s"),
    "vehicle name a number": ("vehicle", _vehicle(name="3"), "field 'name' must be a string"),
    "vehicle name a path": ("vehicle", _vehicle(name='"../x"'), "no path separators"),
    "vehicle deeply nested": ("vehicle", "a = " + "[" * 5000 + "]" * 5000 + "\n", "nested too deeply"),
    "vehicle huge file": ("vehicle", "# " + "x" * (2 << 20) + "\n", "larger than"),
    "scenario table is a string": ("scenario", 'scenario = "x"\n', "must be a table"),
    "scenario name path escape": ("scenario", '[scenario]\nname = "../x"\n', "no path separators"),
    "scenario name slash": ("scenario", '[scenario]\nname = "a/b"\n', "no path separators"),
    "scenario name hidden": ("scenario", '[scenario]\nname = ".hidden"\n', "not starting with a dot"),
    "scenario name empty": ("scenario", '[scenario]\nname = ""\n', "scenario"),
    "scenario mass zero": ("scenario", "[scenario]\nmass_scale = 0.0\n", "mass_scale"),
    "scenario mass negative": ("scenario", "[scenario]\nmass_scale = -1.0\n", "mass_scale"),
    "scenario mass huge": ("scenario", "[scenario]\nmass_scale = 1e308\n", "mass_scale"),
    "scenario delay long": ("scenario", "[scenario]\nactuation_delay_s = 5.0\n", "actuation_delay_s"),
    "scenario lag negative": ("scenario", "[scenario]\nmotor_time_constant_s = -0.1\n", "motor_time_constant_s"),
    "scenario gust time zero": ("scenario", "[scenario]\ngust_time_constant_s = 0.0\n", "gust_time_constant_s"),
    "scenario noise nan": ("scenario", "[scenario]\nposition_noise_m = nan\n", "finite"),
    "scenario wind text": ("scenario", "[scenario]\nwind_mps = [1, 'a', 0]\n", "wind_mps"),
    "scenario wind short": ("scenario", "[scenario]\nwind_mps = [1, 0]\n", "wind_mps"),
    "scenario wind huge": ("scenario", "[scenario]\nwind_mps = [1e308, 0, 0]\n", "wind_mps"),
    "scenario unknown field": ("scenario", "[scenario]\nmass = 1.2\n", "unknown field(s) mass"),
    "scenario description number": ("scenario", "[scenario]\ndescription = 3\n", "description"),
    "scenario not UTF-8": ("scenario", b"[scenario]\nname = \"\xc3\x28\"\n", "not UTF-8"),
    "scenario malformed": ("scenario", "[scenario\n", "malformed TOML"),
    "launches table is a number": ("launches", "launches = 1\n", "must be a table"),
    "launches table missing": ("launches", "[target]\npoint = [0, 0, 0]\n", "missing table [launches]"),
    "launches target a number": ("launches", "target = 5\n" + LAUNCHES, "must be a table"),
    "launches box 1e308": ("launches", "[launches]\nposition_min = [-1e308, -1e308, -1e308]\n"
                           "position_max = [-0.5, 1e308, 1e308]\n", "position_min"),
    "launches box inverted": ("launches", "[launches]\nposition_min = [-0.5, -0.5, -0.5]\n"
                              "position_max = [-1.5, 0.5, 0.5]\n", "must not exceed"),
    "launches behind the wall": ("launches", "[launches]\nposition_min = [-1, -0.5, -0.5]\n"
                                 "position_max = [0.2, 0.5, 0.5]\n", "in front of the wall"),
    "launches floor above perch": ("launches", LAUNCHES + "[target]\nfloor_z = 0.5\n", "must lie below the perch point"),
    "launches tilt 90": ("launches", LAUNCHES + "tilt_max_deg = 90.0\n", "tilt_max_deg"),
    "launches tilt negative": ("launches", LAUNCHES + "tilt_max_deg = -1.0\n", "tilt_max_deg"),
    "launches velocity short": ("launches", LAUNCHES + "velocity_min = [0, 0]\n", "velocity_min"),
    "launches velocity huge": ("launches", LAUNCHES + "velocity_max = [1e308, 0, 0]\n", "velocity_max"),
    "launches unknown field": ("launches", LAUNCHES + "speed = 3\n", "unknown field(s) speed"),
    "launches name path": ("launches", 'name = "a/b"\n' + LAUNCHES, "no path separators"),
    "launches date value": ("launches", LAUNCHES + "[target]\nfloor_z = 1979-05-27\n", "floor_z"),
}


@pytest.mark.parametrize("case", sorted(FILES))
def test_bad_file_is_one_line_exit_2(case, capsys, tmp_path):
    flag, content, needle = FILES[case]
    path = tmp_path / "input.toml"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    out = tmp_path / "o"
    assert _call(["run", "--planner", "minsnap", "--n", "1", "--quiet", f"--{flag}", str(path), "--out", str(out)]) == 2
    assert needle in _one_error_line(capsys)
    assert not out.exists()


def test_file_that_is_a_folder_or_unreadable(capsys, tmp_path, monkeypatch):
    folder = tmp_path / "v.toml"
    folder.mkdir()
    assert _call(RUN + ["--vehicle", str(folder)]) == 2
    assert "not a file" in _one_error_line(capsys)
    path = tmp_path / "s.toml"
    path.write_text("[scenario]\n")
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: (_ for _ in ()).throw(PermissionError(13, "Permission denied"))
                        if self.name == "s.toml" else real(self))
    assert _call(RUN + ["--scenario", str(path)]) == 2
    assert "cannot read" in _one_error_line(capsys)


def test_policy_file_that_is_not_a_policy(capsys, tmp_path):
    bad = tmp_path / "p.npz"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    assert _call(["run", "--planner", "rl", "--n", "1", "--quiet", "--set", f"rl.policy={bad}"]) == 2
    assert "not a readable .npz policy" in _one_error_line(capsys)


# ----------------------------------------------------------------------------------- torn and edited folders
@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reference") / "run"
    assert main(COMPARE + ["--out", str(out), "--workers", "1"]) == 0
    return out


def _edit_cell(column: str, value: str, line: int = 3):
    def edit(text: str) -> str:
        lines = text.splitlines(keepends=True)
        header = lines[0].rstrip("\n").split(",")
        cells = next(csv.reader([lines[line - 1]]))
        cells[header.index(column)] = value
        lines[line - 1] = ",".join(f'"{c}"' if "," in c else c for c in cells) + "\n"
        return "".join(lines)
    return edit


def _replace_line(line: int, new: str):
    def edit(text: str) -> str:
        lines = text.splitlines(keepends=True)
        lines[line - 1] = new
        return "".join(lines)
    return edit


RESULTS_EDITS = {  # name: (edit of the text, needle, also refused by `report`)
    "launch not a number": (_edit_cell("launch", "x"), "column 'launch' is 'x'", True),
    "launch negative": (_edit_cell("launch", "-1"), "column 'launch'", True),
    "launch out of the run": (_edit_cell("launch", "99"), "the launches of this run", False),
    "seed edited": (_edit_cell("seed", "4"), "the seed of this run", False),
    "seed text": (_edit_cell("seed", "three"), "column 'seed'", True),
    "planner unknown": (_edit_cell("planner", "nope"), "a planner of this run", False),
    "planner empty": (_edit_cell("planner", ""), "column 'planner'", True),
    "tracker unknown": (_edit_cell("tracker", "se3"), "a tracker of this run", False),
    "scenario unknown": (_edit_cell("scenario", "wind"), "a scenario of this run", False),
    "success not a boolean": (_edit_cell("success", "maybe"), "True or False", True),
    "success disagrees with reason": (_edit_cell("reason", "missed"), "column 'success'", True),
    "reason torn": (_edit_cell("reason", "per"), "column 'reason' is 'per'", True),
    "plan time text": (_edit_cell("plan_time_ms", "abc"), "column 'plan_time_ms'", True),
    "plan time negative": (_edit_cell("plan_time_ms", "-5"), "a number >= 0", True),
    "plan time nan": (_edit_cell("plan_time_ms", "nan"), "finite number", True),
    "plan time missing": (_edit_cell("plan_time_ms", ""), "column 'plan_time_ms'", True),
    "contact inf": (_edit_cell("contact_y_cm", "inf"), "column 'contact_y_cm'", True),
    "contact time missing": (_edit_cell("time_to_contact_s", ""), "column 'time_to_contact_s'", True),
    "feasible garbage": (_edit_cell("feasible", "yes"), "column 'feasible'", True),
    "launch state edited": (_edit_cell("x0", "-0.1"), "launch 1 of this run's launch set", False),
    "extra cell": (lambda t: t.replace("\n", ",extra\n", 2).replace(",extra\n", "\n", 1), "cells, the header has", True),
    "missing cell": (_replace_line(3, "minsnap,pd-geometric,nominal,3,1,True\n"), "cells, the header has", True),
    "duplicate row": (lambda t: t + t.splitlines(keepends=True)[2], "a second row for", True),
    "torn inside a number": (lambda t: t[:-7], "incomplete last line", True),
    "torn inside a quoted field": (lambda t: t + 'minsnap,pd-geometric,noise,3,5,False,plan_failed,"no plan', "line", True),
    "header edited": (lambda t: t.replace("planner", "planer", 1), "not the results.csv header", True),
    "header reordered": (lambda t: t.replace("planner,tracker", "tracker,planner", 1), "header", True),
    "empty file": (lambda t: "", "is empty", True),
    "empty line inside": (lambda t: t.replace("\n", "\n\n", 2).replace("\n\n", "\n", 1), "empty line", True),
    "NUL byte": (lambda t: t[:100] + "\x00" + t[100:], "binary data", True),
    "binary": (lambda t: bytes(range(256)) * 4, "not UTF-8", True),
    "UTF-16": (lambda t: t.encode("utf-16"), "not UTF-8", True),
}


def _corrupt(reference: Path, tmp_path: Path, edit) -> tuple[Path, bytes]:
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    path = out / "results.csv"
    new = edit(path.read_text())
    path.write_bytes(new if isinstance(new, bytes) else new.encode())
    return out, path.read_bytes()


@pytest.mark.parametrize("case", sorted(RESULTS_EDITS))
def test_resume_refuses_a_bad_results_file_and_changes_nothing(case, reference, tmp_path, capsys):
    edit, needle, _ = RESULTS_EDITS[case]
    out, before = _corrupt(reference, tmp_path, edit)
    flights = sorted(p.name for p in (out / "flights").iterdir())
    assert _call(["compare", "--resume", str(out), "--quiet", "--workers", "1"]) == 2
    err = _one_error_line(capsys)
    assert needle in err and "line" in err, err
    assert (out / "results.csv").read_bytes() == before
    assert sorted(p.name for p in (out / "flights").iterdir()) == flights


@pytest.mark.parametrize("case", sorted(c for c, (_, _, report) in RESULTS_EDITS.items() if report))
def test_report_refuses_a_bad_results_file(case, reference, tmp_path, capsys):
    edit, needle, _ = RESULTS_EDITS[case]
    out, before = _corrupt(reference, tmp_path, edit)
    assert _call(["report", str(out)]) == 2
    assert needle in _one_error_line(capsys)
    assert (out / "results.csv").read_bytes() == before


def _edit_json(change):
    def edit(text: str):
        data = json.loads(text)
        change(data)
        return json.dumps(data)
    return edit


CONFIG_EDITS = {  # name: (edit of config.json, needle, command: resume or report)
    "binary": (lambda t: bytes(range(256)), "not UTF-8", "both"),
    "cut short": (lambda t: t[: len(t) // 2], "not valid JSON", "both"),
    "an array": (lambda t: "[1, 2]", "must hold a JSON object", "both"),
    "no spec": (_edit_json(lambda d: d.pop("spec")), "no run settings", "resume"),
    "spec n text": (_edit_json(lambda d: d["spec"].update(n="six")), "spec.n has the wrong type", "resume"),
    "spec n boolean": (_edit_json(lambda d: d["spec"].update(n=True)), "spec.n has the wrong type", "resume"),
    "spec planners empty": (_edit_json(lambda d: d["spec"].update(planners=[])), "spec.planners", "resume"),
    "spec scenarios numbers": (_edit_json(lambda d: d["spec"].update(scenarios=[5])), "spec.scenarios", "resume"),
    "spec scenario table bad": (_edit_json(lambda d: d["spec"].update(scenarios=[{"name": "../x"}])),
                                "no path separators", "resume"),
    "spec key missing": (_edit_json(lambda d: d["spec"].pop("seed")), "spec lacks seed", "resume"),
    "spec overrides not tables": (_edit_json(lambda d: d["spec"].update(overrides={"minsnap": 3})),
                                  "spec.overrides", "resume"),
    "criteria a string": (_edit_json(lambda d: d.update(criteria="strict")), "criteria must be an object", "report"),
    "target point text": (_edit_json(lambda d: d["launch_set"]["target"].update(point="x")),
                          "point must be a list", "report"),
    "threshold text": (_edit_json(lambda d: d["criteria"].update(contact_error_max_cm="5")),
                       "contact_error_max_cm must be", "report"),
    "build time text": (_edit_json(lambda d: d["planners"]["minsnap"].update(build_time_ms="fast")),
                        "build_time_ms must be", "report"),
    "sweep points wrong": (_edit_json(lambda d: d.update(sweep={"points": 3})), "points must be a list", "report"),
}


@pytest.mark.parametrize("case", sorted(CONFIG_EDITS))
def test_bad_config_json_is_refused(case, reference, tmp_path, capsys):
    edit, needle, where = CONFIG_EDITS[case]
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    path = out / "config.json"
    new = edit(path.read_text())
    path.write_bytes(new if isinstance(new, bytes) else new.encode())
    before = (out / "results.csv").read_bytes()
    commands = {"resume": [["compare", "--resume", str(out), "--quiet"]], "report": [["report", str(out)]]}
    commands["both"] = commands["resume"] + commands["report"]
    for argv in commands[where]:
        assert _call(argv) == 2, argv
        assert needle in _one_error_line(capsys), argv
    assert (out / "results.csv").read_bytes() == before and path.read_bytes() == (new if isinstance(new, bytes) else new.encode())


# ----------------------------------------------------------------------------------- faults during a run
def test_disk_full_on_results_keeps_the_rows_and_resumes_to_the_same_file(reference, tmp_path, capsys, monkeypatch):
    real = results.write_atomic
    commits = {"n": 0}

    def full_after_three(path, text):
        if Path(path).name == "results.csv":
            commits["n"] += 1
            if commits["n"] == 4:  # the header, then two tasks, then the disk is full
                raise OSError(errno.ENOSPC, "No space left on device")
        real(path, text)

    monkeypatch.setattr(results, "write_atomic", full_after_three)
    out = tmp_path / "run"
    assert _call(COMPARE + ["--out", str(out), "--workers", "1"]) == 1
    err = _one_error_line(capsys)
    assert "No space left on device" in err and "free some space" in err and f"--resume {out}" in err
    kept = _rows(out / "results.csv")
    assert len(kept) == 8 and all(r in _rows(reference / "results.csv") for r in kept)  # two tasks of 2 x 2 rows
    monkeypatch.setattr(results, "write_atomic", real)
    assert _call(["compare", "--resume", str(out), "--quiet", "--workers", "1"]) == 0
    assert _rows(out / "results.csv") == _rows(reference / "results.csv")


def test_no_space_for_config_json_computes_nothing(tmp_path, capsys, monkeypatch):
    real = results.write_atomic
    monkeypatch.setattr(results, "write_atomic", lambda path, text: (_ for _ in ()).throw(
        OSError(errno.ENOSPC, "No space left on device")) if Path(path).name == "config.json" else real(path, text))
    assert _call(RUN + ["--out", str(tmp_path / "run")]) == 1
    assert "nothing was computed" in _one_error_line(capsys)


def test_permission_lost_mid_run(reference, tmp_path, capsys, monkeypatch):
    real = results.write_atomic
    calls = {"n": 0}

    def lose_permission(path, text):
        calls["n"] += 1
        if calls["n"] > 3:
            raise PermissionError(errno.EACCES, "Permission denied")
        real(path, text)

    monkeypatch.setattr(results, "write_atomic", lose_permission)
    out = tmp_path / "run"
    assert _call(COMPARE + ["--out", str(out), "--workers", "1"]) == 1
    assert "Permission denied" in _one_error_line(capsys)
    monkeypatch.setattr(results, "write_atomic", real)
    assert _call(["compare", "--resume", str(out), "--quiet", "--workers", "1"]) == 0
    assert _rows(out / "results.csv") == _rows(reference / "results.csv")


def test_disk_full_on_flights_keeps_the_rows_and_resume_rewrites_the_flights(reference, tmp_path):
    """A real write failure: the process may not write files larger than 64 kB (as a nearly full disk);
    results.csv stays small, the first flight CSV does not. The rows of that task are kept."""
    out = tmp_path / "run"
    limit = 64 * 1024

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.run([sys.executable, "-m", "perchbench.cli", *COMPARE, "--out", str(out), "--workers", "1"],
                          capture_output=True, text=True, preexec_fn=small_files, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr and "cannot write flights/" in proc.stderr
    kept = _rows(out / "results.csv")
    assert kept and all(r in _rows(reference / "results.csv") for r in kept)
    assert main(["compare", "--resume", str(out), "--quiet", "--workers", "1"]) == 0
    assert _rows(out / "results.csv") == _rows(reference / "results.csv")
    assert sorted(p.name for p in (out / "flights").iterdir()) == sorted(p.name for p in (reference / "flights").iterdir())
    assert not list(out.rglob(".*.tmp"))


def test_a_worker_that_dies_ends_the_run_with_its_rows_safe(reference, tmp_path, capsys, monkeypatch):
    real = work_units.plan_launches

    def die_on_launch_4(planner, launches, *args, **kwargs):
        if any(la.index == 4 for la in launches):
            os._exit(3)  # a worker killed (e.g. out of memory); inherited by the forked workers
        return real(planner, launches, *args, **kwargs)

    monkeypatch.setattr(work_units, "plan_launches", die_on_launch_4)
    out = tmp_path / "run"
    assert _call(COMPARE + ["--out", str(out), "--workers", "2"]) == 1
    assert "a worker process died" in _one_error_line(capsys)
    assert all(r in _rows(reference / "results.csv") for r in _rows(out / "results.csv"))
    monkeypatch.setattr(work_units, "plan_launches", real)
    assert _call(["compare", "--resume", str(out), "--quiet", "--workers", "2"]) == 0
    assert _rows(out / "results.csv") == _rows(reference / "results.csv")


def test_a_plugin_error_is_one_line_and_resumable(reference, tmp_path, capsys, monkeypatch):
    from perchbench.trackers.pd_geometric import PDGeometricTracker
    real = PDGeometricTracker.reset

    def broken_reset(self, trajectories, launches, horizon_s):
        if any(la.index >= 4 for la in launches):
            raise ZeroDivisionError("a bug in a tracker")
        return real(self, trajectories, launches, horizon_s)

    monkeypatch.setattr(PDGeometricTracker, "reset", broken_reset)
    out = tmp_path / "run"
    assert _call(COMPARE + ["--out", str(out), "--workers", "1"]) == 1
    err = _one_error_line(capsys)
    assert "ZeroDivisionError: a bug in a tracker" in err and "launches 4-5" in err
    monkeypatch.setattr(PDGeometricTracker, "reset", real)
    assert _call(["compare", "--resume", str(out), "--quiet", "--workers", "1"]) == 0
    assert _rows(out / "results.csv") == _rows(reference / "results.csv")


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(c) for c in text]
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs /proc")
def test_workers_die_with_a_sigkilled_main_process(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "perchbench.cli", "compare", "--planners", "minsnap", "--trackers", "pd-geometric",
           "--scenarios", "nominal,noise,mismatch", "--n", "200", "--batch-size", "4", "--workers", "2", "--quiet",
           "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    workers: list[int] = []
    while time.monotonic() < deadline and proc.poll() is None:
        workers = _children(proc.pid)
        if len(workers) >= 2 and (out / "results.csv").is_file():
            break
        time.sleep(0.1)
    assert len(workers) >= 2, "the run must have started its workers"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "orphaned workers"


def test_ray_extra_includes_the_client():
    import tomllib
    extra = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]["optional-dependencies"]["ray"]
    assert any(dep.replace(" ", "").startswith("ray[client") for dep in extra)


@pytest.mark.parametrize("drop", ["dt_s", "integrator"])
def test_policy_whose_metadata_lacks_a_field(drop, capsys, tmp_path):
    import numpy as np
    shipped = Path(__file__).parents[1] / "planners" / "rl_policy.npz"
    with np.load(shipped) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["metadata"]))
    del meta["env"][drop]
    arrays["metadata"] = np.array(json.dumps(meta))
    path = tmp_path / "p.npz"
    np.savez(path, **arrays)
    assert _call(["run", "--planner", "rl", "--n", "1", "--quiet", "--set", f"rl.policy={path}"]) == 2
    assert f"env.{drop}" in _one_error_line(capsys)


def test_ray_address_that_never_answers_times_out():
    from perchbench.errors import UserInputError
    started = time.monotonic()
    # no Ray there: the TCP port may not answer (times out) or answer for a client that then refuses
    # (newer Ray clients fail at once, e.g. on token authentication); either way one line, no hang
    with pytest.raises(UserInputError, match=r"^--ray-address 10\.255\.255\.1:6379: cannot connect"):
        harness.check_ray_address("10.255.255.1:6379", timeout_s=3.0)
    assert time.monotonic() - started < 10


def test_a_setting_for_a_component_without_settings_says_so():
    """A plug-in without parameters: an override is refused with a line that says it takes none."""
    from perchbench.config import merge_config
    from perchbench.errors import UserInputError

    with pytest.raises(UserInputError, match=r"^planner 'p': unknown parameter 'x'; it takes no parameters$"):
        merge_config({}, {"x": 1}, "planner 'p'")
    with pytest.raises(UserInputError, match=r"unknown parameter 'x'; allowed: a, b$"):
        merge_config({"a": 1, "b": 2}, {"x": 1}, "planner 'p'")
