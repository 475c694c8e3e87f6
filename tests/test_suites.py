"""Benchmark suites and the leaderboard: the presets and their hashes, a tampered suite refused, a suite
run twice giving the same score cards, resuming, and a plug-in planner from outside the repository in
the merged leaderboard."""

from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

import pytest

from perchbench.cli import main
from run_helpers import install_plugin
from perchbench.errors import UserInputError
from perchbench.suites import PRESET_DIR, load_suite, suite_presets

TIMING = ("plan_ms_median", "plan_ms_p95")


def _leaderboard(folder: Path) -> list[dict]:
    with (folder / "leaderboard.csv").open(newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]


def test_every_preset_loads_with_its_hash(capsys):
    assert {"paper-v1", "robust-v1", "transfer-v1", "surfaces-v1"} <= set(suite_presets())
    for name in suite_presets():
        s = load_suite(name)
        assert s.name == name and s.name.endswith(f"-v{s.version}") and re.fullmatch(r"[0-9a-f]{16}", s.hash)
        assert s.runs() and s.n == 1000
    assert load_suite("transfer-v1").runs()[2][0] == "vehicles/low-margin.toml"
    assert main(["suite", "list"]) == 0
    assert "paper-v1  (hash " in capsys.readouterr().out


@pytest.mark.parametrize("old, new", [("seeds = [7]", "seeds = [8]"), ("n = 1000", "n = 999"),
                                      ("contact_error_max_cm = 5.0", "contact_error_max_cm = 6.0")])
def test_a_tampered_suite_is_refused(tmp_path, capsys, old, new):
    """An edited seed, n or criterion no longer matches the hash: one line, exit 2, nothing flown."""
    text = (PRESET_DIR / "paper-v1.toml").read_text()
    assert old in text
    edited = tmp_path / "paper-v1.toml"
    edited.write_text(text.replace(old, new))
    with pytest.raises(UserInputError, match="does not match its hash"):
        load_suite(str(edited))
    out = tmp_path / "run"
    assert main(["suite", "run", str(edited), "--planners", "minsnap", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "needs a new version" in err and err.count("\n") == 1 and not out.exists()


def test_a_suite_names_what_it_resolves_to(tmp_path, monkeypatch):
    """The hash covers the presets the suite names: a scenario preset that changed since is refused too."""
    import perchbench.problem.scenario as scenario

    presets = tmp_path / "scenarios"
    presets.mkdir()
    for p in scenario.PRESET_DIR.glob("*.toml"):
        (presets / p.name).write_text(p.read_text().replace("mass_scale = 1.15", "mass_scale = 1.16"))
    monkeypatch.setattr(scenario, "PRESET_DIR", presets)
    with pytest.raises(UserInputError, match="does not match its hash"):
        load_suite("paper-v1")


def test_protocol_settings_cannot_be_set(tmp_path, capsys):
    assert main(["suite", "run", "paper-v1", "--planners", "minsnap", "--set", "criteria.contact_error_max_cm=9",
                 "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "change the suite's protocol" in capsys.readouterr().err


ARGS = ["suite", "run", "paper-v1", "--trackers", "se3", "--n", "3", "--quiet", "--workers", "1"]


def test_a_suite_run_twice_gives_the_same_leaderboard_and_resumes(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(ARGS + ["--planners", "minsnap,rl", "--out", str(a)]) == 0
    assert main(ARGS + ["--planners", "minsnap,rl", "--out", str(b)]) == 0
    rows = _leaderboard(a)
    assert rows == _leaderboard(b)
    assert {r["planner"] for r in rows} == {"minsnap", "rl"} and all(r["flights"] == "6" for r in rows)
    assert all(r["official"] == "False" and r["settings"] == "defaults" for r in rows)  # n = 3, not the suite's 1000
    md = (a / "leaderboard.md").read_text()
    for words in ("**paper-v1** (version 1, hash `", "**unofficial**: n = 3", "casadi ", "numba ", "cores",
                  "Perched (%) per scenario:", "| nominal | mismatch |"):
        assert words in md, words
    before = (a / "default-wall-seed7" / "results.csv").read_bytes()
    assert main(ARGS + ["--planners", "minsnap,rl", "--out", str(a)]) == 0  # complete: resumes, flies nothing
    assert (a / "default-wall-seed7" / "results.csv").read_bytes() == before
    capsys.readouterr()
    assert main(ARGS + ["--planners", "minsnap", "--out", str(a)]) == 2  # another run in that folder
    assert "holds a run of 'paper-v1' with planners" in capsys.readouterr().err
    changed = tmp_path / "c"
    assert main(ARGS + ["--planners", "minsnap", "--set", "se3.epsilon_m=0.05", "--out", str(changed)]) == 0
    assert re.fullmatch(r"[0-9a-f]{8}", _leaderboard(changed)[0]["settings"])


PLUGIN = '''
import numpy as np
from perchbench.planners.template import QuinticPlanner


class Slower(QuinticPlanner):
    """The template's quintic, registered from outside the repository under another name."""
    name = "slower"
'''


def test_a_plugin_planner_joins_the_merged_leaderboard(tmp_path, monkeypatch, capsys):
    install_plugin(tmp_path, monkeypatch, "outside_planner", PLUGIN, {"slower": "outside_planner:Slower"})
    try:
        ours, theirs, merged = tmp_path / "ours", tmp_path / "theirs", tmp_path / "merged"
        assert main(ARGS + ["--planners", "minsnap", "--out", str(ours)]) == 0
        assert main(ARGS + ["--planners", "slower", "--out", str(theirs)]) == 0
        capsys.readouterr()
        assert main(["suite", "report", str(ours), str(theirs), "--out", str(merged)]) == 0
        rows = _leaderboard(merged)
        assert [r["planner"] for r in rows if r["suite"] == "paper-v1"] and {r["planner"] for r in rows} == {"minsnap", "slower"}
        assert sorted(int(r["rank"]) for r in rows) == [1, 2]
        assert "| slower | se3 |" in (merged / "leaderboard.md").read_text()
    finally:
        sys.modules.pop("outside_planner", None)
