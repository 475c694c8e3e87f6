"""Execution: worker processes give the same results as a serial run, and a run killed with SIGKILL
and resumed ends with the same results.csv (timing columns aside): no row lost, none twice; a torn
file is refused, not trimmed."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

from perchbench.cli import main
from perchbench.results import TIMING_COLUMNS, read_results
from run_helpers import kill_after_lines

ARGS = ["compare", "--planners", "minsnap", "--trackers", "pd-geometric", "--scenarios", "nominal,noise",
        "--n", "6", "--seed", "3", "--quiet"]


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "run"
    assert main(ARGS + ["--out", str(out), "--workers", "1"]) == 0
    return out


def test_workers_give_the_serial_results(reference, tmp_path):
    out = tmp_path / "w2"
    assert main(ARGS + ["--out", str(out), "--workers", "2", "--batch-size", "2"]) == 0
    assert _rows(out / "results.csv") == _rows(reference / "results.csv")
    assert json.loads((out / "config.json").read_text())["workers"] == 2


def test_sigkill_then_resume_gives_the_same_file(reference, tmp_path, capsys):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "perchbench.cli", *ARGS, "--out", str(out), "--workers", "1", "--batch-size", "2"]
    results = out / "results.csv"
    kill_after_lines(cmd, results, 2, timeout_s=120)  # header + a task's rows
    partial = _rows(results)
    assert 0 < len(partial) < 12, "the run must have been killed half way"
    read_results(results)  # commits are atomic: what a kill leaves passes the strict reader
    # a torn line, as an outside copy cut short would leave, is refused with its line, not dropped
    intact = results.read_bytes()
    with results.open("a") as fh:
        fh.write("minsnap,pd-geometric,noise,3,5,Tru")
    assert main(["compare", "--resume", str(out), "--quiet", "--workers", "1", "--batch-size", "2"]) == 2
    assert f"line {len(partial) + 2}: incomplete last line" in capsys.readouterr().err
    assert results.read_bytes() == intact + b"minsnap,pd-geometric,noise,3,5,Tru"
    results.write_bytes(intact)
    assert main(["compare", "--resume", str(out), "--quiet", "--workers", "1", "--batch-size", "2"]) == 0
    assert _rows(results) == _rows(reference / "results.csv")


def test_resume_flags_must_agree(reference, tmp_path, capsys):
    assert main(["compare", "--resume", str(reference), "--n", "7", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "n is 6 in that run, not 7" in err and err.count("\n") == 1
    # agreeing flags are fine, and a complete run has nothing left to do
    before = _rows(reference / "results.csv")
    assert main(["compare", "--resume", str(reference), "--n", "6", "--seed", "3", "--quiet"]) == 0
    assert _rows(reference / "results.csv") == before
    assert main(["run", "--resume", str(tmp_path / "nothing"), "--quiet"]) == 2


def test_a_folder_being_written_is_refused(reference, tmp_path, capsys):
    """While another process holds a results folder (a run still writing it), --resume and --force on it
    are one-line errors that leave it as it is; once the holder is gone the resume runs."""
    import fcntl
    import os
    import shutil

    out = tmp_path / "busy"
    shutil.copytree(reference, out)
    before = (out / "results.csv").read_bytes()
    fd = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # what a live run holds
        assert main(["compare", "--resume", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "is being written by another run" in err and err.count("\n") == 1
        assert main(ARGS + ["--out", str(out), "--force", "--workers", "1"]) == 2
        assert "is being written by another run" in capsys.readouterr().err
        assert (out / "results.csv").read_bytes() == before
    finally:
        os.close(fd)
    assert main(["compare", "--resume", str(out), "--quiet"]) == 0
    assert _rows(out / "results.csv") == _rows(reference / "results.csv")


@pytest.mark.parametrize("section, path, value, words", [
    ("planners", ("minsnap", "config", "body_rate_max_radps"), 9.0, "planners.minsnap.body_rate_max_radps: 9.0 in the folder"),
    ("replanning", ("stop_time_s",), None, "replanning.stop_time_s: none in the folder, 0.8 now"),
    ("scenarios", ("noise", "mass_kg"), 1.3, "scenarios.noise.mass_kg: 1.3 in the folder, 1.0 now"),
])
def test_resume_refuses_rows_flown_with_other_settings(reference, tmp_path, capsys, section, path, value, words):
    """A folder whose stored settings (defaults included) differ from what this perchbench resolves to, as
    after an upgrade that moved a default, is refused with the first differing setting; nothing changes.
    A folder older than a whole section (no such key in config.json) is compared on the others."""
    import shutil

    out = tmp_path / "other"
    shutil.copytree(reference, out)
    rows = (out / "results.csv").read_text().splitlines(keepends=True)
    (out / "results.csv").write_text("".join(rows[:4]))  # some rows left to compute
    cfg = json.loads((out / "config.json").read_text())
    node = cfg[section]
    for key in path[:-1]:
        node = node[key]
    if value is None:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    (out / "config.json").write_text(json.dumps(cfg))
    before = (out / "results.csv").read_bytes()
    assert main(["compare", "--resume", str(out), "--quiet", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "cannot resume" in err and words in err and err.count("\n") == 1, err
    assert (out / "results.csv").read_bytes() == before
    del cfg[section]  # a config.json from before that section existed
    (out / "config.json").write_text(json.dumps(cfg))
    assert main(["compare", "--resume", str(out), "--quiet", "--workers", "1"]) == 0
    assert _rows(out / "results.csv") == _rows(reference / "results.csv")


def test_resume_refuses_a_spec_with_an_unknown_key(reference, tmp_path, capsys):
    """A config.json whose spec holds a key no run writes (edited, or from another program) is refused in
    one line naming it; nothing changes."""
    import shutil

    out = tmp_path / "edited"
    shutil.copytree(reference, out)
    cfg = json.loads((out / "config.json").read_text())
    cfg["spec"]["launch_count"] = 6
    (out / "config.json").write_text(json.dumps(cfg))
    before = (out / "results.csv").read_bytes()
    assert main(["compare", "--resume", str(out), "--quiet", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "unknown key(s) launch_count" in err and err.count("\n") == 1, err
    assert (out / "results.csv").read_bytes() == before


def test_a_seed_the_results_file_cannot_hold_is_refused_before_any_work(tmp_path, capsys):
    """The largest seed results.csv holds (18 digits) runs and reads back; one digit more is a one-line
    error from the CLI and the API before any folder is written."""
    import perchbench
    from perchbench.errors import UserInputError
    from perchbench.results_schema import SEED_MAX

    ok = tmp_path / "ok"
    assert main(["run", "--planner", "minsnap", "--n", "1", "--seed", str(SEED_MAX), "--quiet", "--out", str(ok)]) == 0
    assert int(read_results(ok / "results.csv")[0]["seed"]) == SEED_MAX
    bad = tmp_path / "bad"
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--planner", "minsnap", "--n", "1", "--seed", str(SEED_MAX + 1), "--out", str(bad)])
    assert exit_.value.code == 2 and "--seed" in capsys.readouterr().err and not bad.exists()
    with pytest.raises(UserInputError, match=r"--seed must be a whole number in \[0, 999999999999999999\]"):
        perchbench.run("minsnap", n=1, seed=10 ** 40, out=bad)
    assert not bad.exists()
