"""The README's results table is generated, not pasted: it equals the render of the committed `paper-v1`
leaderboard (docs/results/paper-v1/leaderboard.csv), with the commands that make it beside it;
`perchbench suite table` prints that render and refuses bad input in one line, exit 2."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from perchbench.cli import main
from perchbench.reports.leaderboard import COLUMNS, read_leaderboard, results_table
from perchbench.suites import load_suite

ROOT = Path(__file__).parent.parent
FOLDER = ROOT / "docs" / "results" / "paper-v1"
LEADERBOARD = FOLDER / "leaderboard.csv"
COMMANDS = ("perchbench suite run paper-v1 --planners minsnap,collocation,rl --out runs/suite-paper-v1 --workers 2",
            "perchbench suite report runs/suite-paper-v1 --out docs/results/paper-v1",
            "perchbench suite report docs/results/paper-v1 --markdown",
            "docs/results/paper-v1/leaderboard.csv")
START, END = "<!-- results-table -->\n", "<!-- /results-table -->"


def _readme() -> tuple[str, str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert text.count(START) == 1 and text.count(END) == 1, "README.md needs one pair of results-table markers"
    return text, text.split(START, 1)[1].split(END, 1)[0]


def test_the_readme_results_table_is_the_committed_leaderboard():
    text, table = _readme()
    assert table == results_table(read_leaderboard(LEADERBOARD))
    for command in COMMANDS:
        assert command in text, command


def test_the_committed_leaderboard_is_the_official_paper_v1_run_and_small():
    assert list(pd.read_csv(LEADERBOARD).columns) == list(COLUMNS)
    table = read_leaderboard(LEADERBOARD)
    assert set(table["suite"]) == {"paper-v1"} and set(table["hash"]) == {load_suite("paper-v1").hash}
    assert table["official"].all() and (table["settings"] == "defaults").all()
    assert (table["flights"] == 2000).all()  # 1000 launches of seed 7 x nominal, mismatch
    assert {"minsnap", "collocation", "rl"} == set(table["planner"])
    assert list(table["rank"]) == list(range(1, len(table) + 1))
    md = (FOLDER / "leaderboard.md").read_text(encoding="utf-8")
    for r in table.itertuples():  # leaderboard.md was written with the CSV, from the same run
        assert f"| {r.rank} | {r.planner} | {r.tracker} | defaults | {r.perched}/{r.flights} = " in md
    for name in ("leaderboard.csv", "leaderboard.md"):
        assert (FOLDER / name).stat().st_size < 20_000, name


def test_suite_table_prints_it_from_the_file_or_its_folder(capsys):
    expected = results_table(read_leaderboard(LEADERBOARD))
    assert main(["suite", "table", str(LEADERBOARD)]) == 0
    assert capsys.readouterr().out == expected
    assert main(["suite", "table", str(FOLDER)]) == 0
    assert capsys.readouterr().out == expected


def test_the_table_says_what_is_not_the_defaults_or_official():
    table = read_leaderboard(LEADERBOARD)
    other = table.head(2).assign(suite="robust-v1", official=False, settings="0123abcd", rank=[1, 2])
    text = results_table(pd.concat([table, other], ignore_index=True))
    head = text.split("\n", 1)[0]
    assert head.startswith("| suite | rank | planner | tracker | settings | perched [95 % CI] |"), head
    assert "| robust-v1 | 1 (unofficial) |" in text and "| 0123abcd |" in text


def _text(path: Path, text: str | bytes) -> Path:
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


BAD = {
    "missing": (lambda d: d / "nothing.csv", "leaderboard not found"),
    "a folder without one": (lambda d: d, "leaderboard not found"),
    "not a leaderboard": (lambda d: _text(d / "x.csv", "a,b\n1,2\n"), "no column(s) rank"),
    "empty": (lambda d: _text(d / "x.csv", ""), "is not a leaderboard.csv"),
    "no rows": (lambda d: _text(d / "x.csv", ",".join(COLUMNS) + "\n"), "has no rows"),
    "a word for a number": (lambda d: _text(d / "x.csv", LEADERBOARD.read_text().replace(",2000,", ",many,", 1)),
                            "column 'flights'"),
    "binary": (lambda d: _text(d / "x.csv", b"\xff\xfe\x00rank\x00"), "x.csv"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_exit_2(case, tmp_path, capsys):
    make, needle = BAD[case]
    assert main(["suite", "table", str(make(tmp_path))]) == 2
    err = capsys.readouterr().err
    assert err.startswith("perchbench: error: ") and err.count("\n") == 1 and needle in err, err


def test_suite_report_renders_the_committed_leaderboard_folder_as_the_readme_shows_it(capsys):
    from perchbench.cli import main

    assert main(["suite", "report", str(FOLDER), "--markdown"]) == 0
    _, table = _readme()
    assert capsys.readouterr().out == table
    assert main(["suite", "report", str(FOLDER)]) == 2  # a leaderboard is rendered, never rewritten from rows
    err = capsys.readouterr().err.strip()
    assert "--markdown" in err and len(err.splitlines()) == 1
