"""The command line: end-to-end runs on small seeded sets, the report, determinism, and bad input."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from perchbench.cli import main
from perchbench.errors import UserInputError
from perchbench.results import RESULT_COLUMNS, TIMING_COLUMNS


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def minsnap_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "minsnap10"
    assert main(["run", "--planner", "minsnap", "--n", "10", "--out", str(out), "--quiet"]) == 0
    return out


def test_run_minsnap_end_to_end(minsnap_run: Path):
    rows = _rows(minsnap_run / "results.csv")
    assert len(rows) == 10
    assert list(rows[0].keys()) == list(RESULT_COLUMNS)
    assert [int(r["launch"]) for r in rows] == list(range(10))
    assert all(r["planner"] == "minsnap" and r["tracker"] == "pd-geometric" and r["scenario"] == "nominal"
               for r in rows)
    perched = [r for r in rows if r["reason"] == "perched"]
    assert len(perched) >= 9
    for r in perched:
        assert r["success"] == "True"
        assert abs(float(r["contact_y_cm"])) < 5 and abs(float(r["contact_z_cm"])) < 5
        assert abs(float(r["pitch_deg"]) - 90) < 10
        assert float(r["plan_time_ms"]) > 0
    for name in ("summary.md", "config.json", "contacts.png", "pitch.png"):
        assert (minsnap_run / name).is_file(), name
    assert list(minsnap_run.glob("paths3d-*.png"))
    # the first four launches are traced for the figures
    assert len(list((minsnap_run / "flights").glob("*.csv"))) == 4


def test_config_json_has_the_plant(minsnap_run: Path):
    import json
    cfg = json.loads((minsnap_run / "config.json").read_text())
    plant = cfg["scenarios"]["nominal"]
    assert plant["mass_kg"] == 1.0
    assert len(plant["inertia_kgm2"]) == 3 and len(plant["inertia_kgm2"][0]) == 3
    assert plant["gravity_mps2"] == [0.0, 0.0, -9.81]
    assert len(plant["allocation_matrix"]) == 4 and all(len(r) == 4 for r in plant["allocation_matrix"])
    assert cfg["seed"] == 0 and cfg["n"] == 10
    assert cfg["versions"]["numpy"]
    assert "minsnap" in cfg["planners"] and cfg["planners"]["minsnap"]["build_time_ms"] is not None


def test_report_rebuilds_summary(minsnap_run: Path, capsys):
    (minsnap_run / "summary.md").unlink()
    (minsnap_run / "contacts.png").unlink()
    assert main(["report", str(minsnap_run)]) == 0
    text = (minsnap_run / "summary.md").read_text()
    assert "minsnap" in text and "pitch angle" in text and "contacts.png" in text
    assert (minsnap_run / "contacts.png").is_file()


def test_same_seed_same_results(minsnap_run: Path, tmp_path: Path):
    out = tmp_path / "again"
    assert main(["run", "--planner", "minsnap", "--n", "10", "--out", str(out), "--quiet"]) == 0
    a, b = _rows(minsnap_run / "results.csv"), _rows(out / "results.csv")
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]  # noqa: E731
    assert strip(a) == strip(b)
    assert main(["run", "--planner", "minsnap", "--n", "3", "--seed", "1", "--out", str(tmp_path / "s1"),
                 "--quiet"]) == 0
    assert _rows(tmp_path / "s1" / "results.csv")[0]["x0"] != a[0]["x0"]


def test_compare_every_combination_on_the_same_launches(tmp_path: Path, capsys):
    out = tmp_path / "cmp"
    code = main(["compare", "--planners", "minsnap", "--trackers", "pd-geometric,se3",
                 "--scenarios", "nominal,mismatch", "--n", "3", "--out", str(out), "--quiet", "--save-flights"])
    assert code == 0
    rows = _rows(out / "results.csv")
    combos = {(r["tracker"], r["scenario"]) for r in rows}
    assert combos == {("pd-geometric", "nominal"), ("pd-geometric", "mismatch"), ("se3", "nominal"),
                      ("se3", "mismatch")}
    by_combo = {}
    for r in rows:
        by_combo.setdefault((r["tracker"], r["scenario"]), []).append((r["launch"], r["x0"], r["vz0"]))
    assert len({tuple(v) for v in by_combo.values()}) == 1
    printed = capsys.readouterr().out
    assert "se3" in printed and "mismatch" in printed and "plan median" in printed
    flights = sorted((out / "flights").glob("*.csv"))
    assert len(flights) == 12
    header = flights[0].read_text().splitlines()[0].split(",")
    assert header == ["t", "x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz",
                      "T1", "T2", "T3", "T4", "ref_x", "ref_y", "ref_z", "cmd1", "cmd2", "cmd3", "cmd4", "plan"]


def test_set_overrides_reach_the_components(tmp_path: Path):
    import json
    out = tmp_path / "set"
    assert main(["run", "--planner", "minsnap", "--n", "2", "--out", str(out), "--quiet",
                 "--set", "criteria.contact_error_max_cm=0.0001", "--set", "pd-geometric.rate_hz=250"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["criteria"]["contact_error_max_cm"] == 0.0001
    assert cfg["trackers"]["pd-geometric"]["config"]["rate_hz"] == 250
    assert all(r["reason"] in ("missed", "bad_attitude", "too_fast", "floor", "timeout", "diverged")
               for r in _rows(out / "results.csv"))


def test_one_number_sets_a_gain_on_every_axis(tmp_path: Path):
    """``--set se3.k_x=32`` is k_x = [32, 32, 32], as the trackers' TOML says; three values stay per axis."""
    import json

    from perchbench.config import merge_config
    out = tmp_path / "gains"
    assert main(["run", "--planner", "minsnap", "--tracker", "se3", "--n", "1", "--out", str(out), "--quiet",
                 "--set", "se3.k_x=32", "--set", "se3.k_v=[10,11,12]"]) == 0
    cfg = json.loads((out / "config.json").read_text())["trackers"]["se3"]["config"]
    assert cfg["k_x"] == [32.0, 32.0, 32.0] and cfg["k_v"] == [10.0, 11.0, 12.0]
    assert merge_config({"k": [1.0, 2.0, 3.0]}, {"k": 4}, "t") == {"k": [4.0, 4.0, 4.0]}  # from Python or TOML
    assert merge_config({"r": [0.9, 1.1]}, {"r": [1.0, 1.2]}, "t") == {"r": [1.0, 1.2]}
    with pytest.raises(UserInputError, match="must be a list of 2 values"):
        merge_config({"r": [0.9, 1.1]}, {"r": 1.0}, "t")  # a range is not per axis


def test_a_list_setting_of_any_length_takes_another_length(tmp_path: Path):
    """``setting(any_length=True)`` (minsnap's ``thrust_turn_durations_s``): ``--set`` gives it a list of
    another length, each element checked against the range; a list of fixed length keeps refusing one."""
    import json

    from perchbench.config import merge_config
    out = tmp_path / "turns"
    assert main(["run", "--planner", "minsnap", "--n", "1", "--out", str(out), "--quiet", "--surface", "ceiling",
                 "--set", "minsnap.thrust_turn_durations_s=[0.7,0.5]"]) == 0
    cfg = json.loads((out / "config.json").read_text())["planners"]["minsnap"]["config"]
    assert cfg["thrust_turn_durations_s"] == [0.7, 0.5]
    assert main(["run", "--planner", "minsnap", "--n", "1", "--out", str(tmp_path / "bad"), "--quiet",
                 "--set", "minsnap.thrust_turn_durations_s=[0.5,0]"]) == 2
    assert merge_config({"r": [1.0, 2.0]}, {"r": [3.0]}, "t", {"r"}) == {"r": [3.0]}
    with pytest.raises(UserInputError, match="must be a list of 2 values"):
        merge_config({"r": [1.0, 2.0]}, {"r": [3.0]}, "t")


def test_a_settings_file_is_the_same_as_its_set_options(tmp_path: Path):
    """``--settings FILE`` gives each key as ``--set`` would, nested tables included; a later file wins over
    an earlier one and ``--set`` over both; the run records what it flew with."""
    import json
    first = tmp_path / "first.toml"
    first.write_text('[criteria]\ncontact_error_max_cm = 0.0001\n\n[pd-geometric]\nrate_hz = 250\n'
                     '\n[pd-geometric.design]\nattitude_zeta = 0.9\n')
    second = tmp_path / "second.toml"
    second.write_text("[pd-geometric]\nrate_hz = 400\nepsilon_m = 0.05\n")
    out = tmp_path / "file"
    assert main(["run", "--planner", "minsnap", "--n", "2", "--out", str(out), "--quiet", "--settings", str(first),
                 "--settings", str(second), "--set", "pd-geometric.epsilon_m=0.03"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["criteria"]["contact_error_max_cm"] == 0.0001
    tracker = cfg["trackers"]["pd-geometric"]["config"]
    assert tracker["rate_hz"] == 400 and tracker["epsilon_m"] == 0.03 and tracker["design"]["attitude_zeta"] == 0.9
    assert all(r["reason"] != "perched" for r in _rows(out / "results.csv"))  # the 1e-4 cm criterion reached the run
    by_set = tmp_path / "set"
    assert main(["run", "--planner", "minsnap", "--n", "2", "--out", str(by_set), "--quiet",
                 "--set", "criteria.contact_error_max_cm=0.0001", "--set", "pd-geometric.rate_hz=400",
                 "--set", "pd-geometric.epsilon_m=0.03", "--set", "pd-geometric.design.attitude_zeta=0.9"]) == 0
    untimed = [[{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in _rows(run / "results.csv")]
               for run in (out, by_set)]
    assert untimed[0] == untimed[1]


@pytest.mark.parametrize("text, message", [
    ("thrust_margin = 0.2\n", "'thrust_margin' is a value outside any table"),
    ("[rl\n", "malformed TOML"),
    ("[pd-geometric]\nno_such_key = 1\n", "unknown parameter 'no_such_key'"),
    ("[pd-geometric]\nrate_hz = \"fast\"\n", "rate_hz' must be a finite number"),
    ("[nope]\nx = 1\n", "scope 'nope' is not in this run"),
])
def test_a_bad_settings_file_is_one_line_and_exit_2(tmp_path: Path, text: str, message: str):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "perchbench.cli", "run", "--planner", "minsnap", "--n", "1",
                           "--out", str(tmp_path / "out"), "--quiet", "--settings", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr and message in proc.stderr
    assert not (tmp_path / "out").exists()  # nothing created
    missing = subprocess.run([sys.executable, "-m", "perchbench.cli", "run", "--planner", "minsnap", "--n", "1",
                              "--quiet", "--settings", str(tmp_path / "absent.toml")], capture_output=True, text=True)
    assert missing.returncode == 2 and "absent.toml" in missing.stderr and "Traceback" not in missing.stderr


def test_the_shipped_settings_files_load_and_name_only_known_settings():
    """Every file in benchmarks/settings parses, and each of its keys is a setting of its scope."""
    from perchbench.config import load_defaults, load_settings_file, merge_config
    from perchbench.registry import planner_class, planner_names, tracker_class
    files = sorted((Path(__file__).resolve().parents[1] / "benchmarks" / "settings").glob("*.toml"))
    assert files
    for path in files:
        for scope, table in load_settings_file(path).items():
            if scope == "replan":
                from perchbench.replanning import ReplanSettings
                ReplanSettings.from_overrides(table)
                continue
            cls = planner_class(scope) if scope in planner_names() else tracker_class(scope)
            merge_config(load_defaults(cls.config_file), table, scope)


def test_console_script_no_traceback(tmp_path: Path):
    proc = subprocess.run([sys.executable, "-m", "perchbench.cli", "run", "--planner", "nope"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "unknown planner 'nope'" in proc.stderr and "minsnap" in proc.stderr


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


BAD_INPUTS = {
    "unknown planner": (["run", "--planner", "nope"], "allowed: "),
    "unknown tracker": (["run", "--planner", "minsnap", "--tracker", "nope"], "unknown tracker 'nope'"),
    "unknown scenario": (["run", "--planner", "minsnap", "--scenario", "windy"], "unknown scenario 'windy'"),
    "bad n": (["run", "--planner", "minsnap", "--n", "-3"], "--n"),
    "bad n text": (["run", "--planner", "minsnap", "--n", "ten"], "whole number"),
    "bad seed": (["run", "--planner", "minsnap", "--seed", "x"], "--seed"),
    "unknown vehicle": (["run", "--planner", "minsnap", "--vehicle", "boeing"], "unknown vehicle 'boeing'"),
    "missing launch file": (["run", "--planner", "minsnap", "--launches", "nowhere.toml"], "file not found"),
    "missing results folder": (["report", "nowhere"], "results folder not found"),
    "bad --set": (["run", "--planner", "minsnap", "--set", "oops"], "SCOPE.KEY=VALUE"),
    "unknown parameter": (["run", "--planner", "minsnap", "--set", "minsnap.bogus=1"], "unknown parameter 'bogus'"),
    "bad parameter value": (["run", "--planner", "minsnap", "--set", "pd-geometric.rate_hz=fast"], "rate_hz"),
    "gain of two axes": (["run", "--planner", "minsnap", "--set", "pd-geometric.k_x=[1,2]"],
                         "one number (for every axis) or a list of 3 values"),
    "unknown command": (["fly"], "invalid choice"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_is_one_line_exit_2(case, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv, needle = BAD_INPUTS[case]
    with pytest.raises(SystemExit) if case in ("bad n", "bad n text", "bad seed", "unknown command") \
            else _no_raise():
        code = main(argv)
        assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("perchbench: error: ") and err.count("\n") == 1, err
    assert needle in err, err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").rglob("results.csv"))


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


FILE_CASES = {
    "malformed vehicle TOML": ("vehicle", "[vehicle\nmass_kg = 1", "malformed TOML"),
    "vehicle cannot hover": ("vehicle", "[vehicle]\nmass_kg = 5.0\ninertia_kgm2 = [0.01, 0.01, 0.02]\n"
                             "arm_length_m = 0.2\ntorque_coefficient_m = 0.016\nthrust_min_n = 0\n"
                             "thrust_max_n = 6.5\n", "cannot hover"),
    "vehicle missing field": ("vehicle", "[vehicle]\nmass_kg = 1.0\n", "missing field"),
    "vehicle bad number": ("vehicle", "[vehicle]\nmass_kg = 'heavy'\ninertia_kgm2 = [0.01, 0.01, 0.02]\n"
                           "arm_length_m = 0.2\ntorque_coefficient_m = 0.016\nthrust_min_n = 0\n"
                           "thrust_max_n = 6.5\n", "mass_kg"),
    "launches behind the wall": ("launches", "[launches]\nposition_min = [-1, -0.5, -0.5]\n"
                                 "position_max = [0.2, 0.5, 0.5]\n", "in front of the wall"),
    "launches malformed": ("launches", "[launches]\nposition_min = [-1, -0.5]\nposition_max = [-0.5, 0.5, 0.5]\n",
                           "position_min"),
}


@pytest.mark.parametrize("case", sorted(FILE_CASES))
def test_bad_files_are_one_line_exit_2(case, capsys, tmp_path):
    flag, text, needle = FILE_CASES[case]
    path = _write(tmp_path / "input.toml", text)
    code = main(["run", "--planner", "minsnap", f"--{flag}", str(path), "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("perchbench: error: ") and err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "o").exists()


def test_existing_output_folder_needs_force(minsnap_run: Path, capsys, tmp_path):
    out = tmp_path / "exists"
    out.mkdir()
    (out / "something.txt").write_text("keep me")
    assert main(["run", "--planner", "minsnap", "--n", "1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--force" in err and err.count("\n") == 1
    assert (out / "something.txt").read_text() == "keep me"
    assert main(["run", "--planner", "minsnap", "--n", "1", "--out", str(out), "--quiet", "--force"]) == 0
    assert (out / "results.csv").is_file()


def test_list_shows_the_registry(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "minsnap" in out and "pd-geometric" in out and "se3" in out and "mismatch" in out
