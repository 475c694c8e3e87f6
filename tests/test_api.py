"""The Python API: every example in docs/api.md runs, and the API's numbers are the CLI's."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

DOC = Path(__file__).parents[1] / "docs" / "api.md"
EXAMPLES = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)


def test_the_doc_has_examples():
    assert len(EXAMPLES) >= 5
    assert len([line for line in EXAMPLES[0].splitlines() if line.strip()]) <= 5  # plan, fly, plot in <= 5 lines


@pytest.mark.parametrize("index", range(len(EXAMPLES)))
def test_doc_example_runs(index, tmp_path, monkeypatch):
    code = EXAMPLES[index]
    if "gymnasium" in code:
        pytest.importorskip("torch")
        pytest.importorskip("gymnasium")
    monkeypatch.chdir(tmp_path)
    if "runs/api-example" in code and "perchbench.run(" not in code:
        exec(compile(EXAMPLES[[i for i, c in enumerate(EXAMPLES) if "out=folder" in c][0]], "api.md", "exec"), {})
    exec(compile(code, f"docs/api.md example {index}", "exec"), {})


def test_run_gives_the_cli_rows(tmp_path):
    import perchbench
    from perchbench.cli import main
    from perchbench.results import TIMING_COLUMNS
    df = perchbench.run(planners="minsnap", scenarios=["nominal", "noise"], n=3, seed=2)
    assert main(["compare", "--planners", "minsnap", "--trackers", "pd-geometric", "--scenarios", "nominal,noise",
                 "--n", "3", "--seed", "2", "--quiet", "--workers", "1", "--out", str(tmp_path / "cli")]) == 0
    cli = perchbench.load(tmp_path / "cli")
    drop = list(TIMING_COLUMNS)
    assert df.drop(columns=drop).equals(cli.drop(columns=drop))


def test_fly_gives_the_row_of_run():
    """Row 1 of a 3-launch run: its launch is drawn in a set of 3 (``n``), not of 2."""
    import perchbench
    row = perchbench.run(planners="minsnap", scenarios="mismatch", n=3, seed=5).iloc[1]
    flight = perchbench.fly("minsnap", "pd-geometric", launch=1, scenario="mismatch", seed=5, n=3)
    for column in ("vx0", "vy0", "vz0"):
        assert flight.metrics[column] == pytest.approx(row[column], abs=1e-8), column
    smaller = perchbench.fly("minsnap", "pd-geometric", launch=1, scenario="mismatch", seed=5)
    assert smaller.metrics["x0"] == pytest.approx(row["x0"], abs=1e-8)
    assert abs(smaller.metrics["vx0"] - row["vx0"]) > 1e-3
    with pytest.raises(perchbench.errors.UserInputError, match="not in a set of n = 3"):
        perchbench.fly("minsnap", launch=3, n=3)
    assert flight.metrics["reason"] == row["reason"]
    for column in ("contact_y_cm", "contact_z_cm", "pitch_deg", "time_to_contact_s", "x0"):
        if column in flight.metrics:
            assert flight.metrics[column] == pytest.approx(row[column], abs=1e-6), column
    assert flight.log.shape[1] == 26 and len(flight.log) > 100


def test_bad_settings_are_input_errors():
    import perchbench
    from perchbench.errors import UserInputError
    with pytest.raises(UserInputError, match="unknown parameter 'bogus'"):
        perchbench.fly("minsnap", minsnap={"bogus": 1})
    with pytest.raises(UserInputError, match="must be a dict"):
        perchbench.run(planners="minsnap", n=1, minsnap=3)
