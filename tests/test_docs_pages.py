"""The docs are a guide: README.md and each page of docs/ fit a newcomer's reading (dated records live
in docs/notes/, without a limit), every page the README lists exists, each notes page is dated, the moving-surface tables of
docs/moving.md are generated from their committed results, and the gains table of docs/trackers.md is the code's."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
README_MAX_LINES = 200
GUIDE_MAX_LINES = 400


def test_the_readme_and_each_guide_page_are_short_enough_to_read():
    assert len((ROOT / "README.md").read_text(encoding="utf-8").splitlines()) <= README_MAX_LINES
    long = {p.name: n for p in sorted((ROOT / "docs").glob("*.md"))
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > GUIDE_MAX_LINES}
    assert not long, f"guide pages over {GUIDE_MAX_LINES} lines (move records to docs/notes/): {long}"


def test_every_docs_page_the_readme_names_exists():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    named = set(re.findall(r"docs/[\w./-]+\.md", text))
    assert named and all((ROOT / n).exists() for n in named), sorted(n for n in named if not (ROOT / n).exists())


@pytest.mark.parametrize("page", sorted(p.name for p in (ROOT / "docs" / "notes").glob("*.md")))
def test_a_notes_page_says_it_is_a_dated_record(page):
    head = (ROOT / "docs" / "notes" / page).read_text(encoding="utf-8")[:600]
    assert re.match(r"\d{4}-\d{2}-\d{2}-", page) and page[:10] in head  # named and dated



def test_the_moving_surface_tables_are_generated_from_their_committed_results():
    from run_helpers import benchmark_script

    module = benchmark_script("moving_table")
    made = module.table(module.rows([ROOT / "docs" / "results" / "moving" / "results.csv.gz"]))
    text = (ROOT / "docs" / "moving.md").read_text(encoding="utf-8")
    inside = text.split("<!-- moving-table -->\n", 1)[1].split("<!-- /moving-table -->", 1)[0]
    assert inside == made


def test_re_flown_moving_cases_replace_theirs_in_the_saved_rows(tmp_path):
    import pandas as pd
    from run_helpers import benchmark_script

    module = benchmark_script("moving_table")
    base = dict(replanning="once", planner="minsnap", tracker="se3", scenario="nominal", reason="perched",
                surface_speed_mps=0.0, contact_error_cm=0.1, rel_normal_speed_mps=1.0)
    old = pd.DataFrame([dict(base, surface=s, launch=i, success=True) for s in ("wall", "sway-wall") for i in range(3)])
    new = pd.DataFrame([dict(base, surface="sway-wall", launch=i, success=False) for i in range(2)])
    old.to_csv(tmp_path / "old.csv", index=False)
    new.to_csv(tmp_path / "new.csv", index=False)
    merged = module.rows([tmp_path / "old.csv", tmp_path / "new.csv"])
    assert len(merged) == 5 and merged[merged.surface == "wall"].success.all()
    assert not merged[merged.surface == "sway-wall"].success.any()


def _gain_cells(row: str) -> list[dict[str, float]]:
    """The ``k_name = value`` pairs of each cell of a Markdown table row."""
    cells = [c.strip() for c in row.strip().strip("|").split("|")]
    return [{k: float(v) for k, v in re.findall(r"(k_\w+) = (-?\d+(?:\.\d+)?)", c)} for c in cells]


def test_the_gains_table_of_the_trackers_page_is_the_code_s_gains():
    """docs/trackers.md's gains table (and the design print-out of docs/analysis.md) show the gains the
    code flies: pd-geometric's derived default gains for the `default` vehicle as the tracker itself
    derives them (perchbench.analysis.design.designed_gains, through the gain cache), rounded to
    2 decimals, its closed-loop omega_n and zeta, and the hand-tuned and se3 columns as the TOML defaults."""
    import math
    import tomllib

    from perchbench.analysis.design import _fmt
    from perchbench.problem.launches import Target
    from perchbench.problem.vehicle import load_vehicle
    from perchbench.registry import tracker_class

    pd_class, se3_class = tracker_class("pd-geometric"), tracker_class("se3")
    derived = pd_class(load_vehicle("default"), Target.default()).config  # gains = "design": derived here
    manual = tomllib.loads(pd_class.config_file.read_text(encoding="utf-8"))
    se3 = tomllib.loads(se3_class.config_file.read_text(encoding="utf-8"))
    assert manual["gains"] == "design" and derived["k_x"] != manual["k_x"]  # the default is the derived set

    text = (ROOT / "docs" / "trackers.md").read_text(encoding="utf-8")
    lines = text.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("| loop | pd-geometric, derived (default) |"))
    rows = {line.split("|")[1].strip(): line for line in lines[head + 2:] if line.startswith("|")}
    # (row, the derived set, the hand-tuned set, se3), axis 0 for roll/pitch and position, 2 for yaw
    expected = {
        "position": ({"k_x": derived["k_x"][0], "k_v": derived["k_v"][0]},
                     {"k_x": manual["k_x"][0], "k_v": manual["k_v"][0]},
                     {"k_x": se3["k_x"][0], "k_v": se3["k_v"][0]}),
        "attitude (roll, pitch)": ({"k_R": derived["k_R"][0], "k_p": derived["k_p"][0]},
                                   {"k_R": manual["k_R"][0], "k_p": manual["k_p"][0]},
                                   {"k_R": se3["k_R"][0], "k_Omega": se3["k_Omega"][0]}),
        "yaw": ({"k_R": derived["k_R"][2], "k_p": derived["k_p"][2]},
                {"k_R": manual["k_R"][2], "k_p": manual["k_p"][2]},
                {"k_R": se3["k_R"][2], "k_Omega": se3["k_Omega"][2]}),
        "rate integral (pd)": ({"k_i": derived["k_i"][0]}, {"k_i": manual["k_i"][0]}, {}),
    }
    for loop, columns in expected.items():
        printed = _gain_cells(rows[loop])[1:4]
        for name, want, got in zip(("derived", "hand-tuned", "se3"), columns, printed):
            if name == "derived":  # printed to 2 decimals; the TOML values as written
                want = {k: round(float(v), 2) for k, v in want.items()}
            assert got == want, (loop, name, got, want)
    assert derived["k_i"][2] == 0.0 and manual["k_i"][2] == 0.0 and "(yaw 0)" in rows["rate integral (pd)"]
    assert _gain_cells(rows["rate derivative (pd)"])[1] == {"k_d": derived["k_d"][0]} == {"k_d": manual["k_d"][0]}
    # the closed-loop column of the derived set: omega_n = sqrt(k_x), zeta = k_v / (2 omega_n); attitude
    # omega_n = sqrt(k_p k_R), zeta = k_p / (2 omega_n)
    w_p = math.sqrt(derived["k_x"][0])
    w_a = math.sqrt(derived["k_p"][0] * derived["k_R"][0])
    closed = [c.strip() for c in rows["position"].strip().strip("|").split("|")][4]
    assert f"derived: omega_n = {w_p:.2f} rad/s, zeta = {derived['k_v'][0] / (2 * w_p):.1f}" in closed
    closed = [c.strip() for c in rows["attitude (roll, pitch)"].strip().strip("|").split("|")][4]
    assert f"derived omega_n = {w_a:.1f} rad/s, zeta = {derived['k_p'][0] / (2 * w_a):.0f}" in closed
    k_p, k_R = manual["k_p"][0], manual["k_R"][0]
    assert f"hand-tuned `s^2 + {k_p:g} s + {k_p * k_R:g}`" in closed

    # docs/analysis.md prints `perchbench analyze --tracker pd-geometric --design`'s output: the same gains
    analysis = (ROOT / "docs" / "analysis.md").read_text(encoding="utf-8")
    w_yaw = math.sqrt(derived["k_p"][2] * derived["k_R"][2])
    assert f"attitude w_a = {w_a:.2f} rad/s, yaw {w_yaw:.2f} rad/s, position w_p = {w_p:.2f} rad/s" in analysis
    for key in ("k_x", "k_v", "k_R", "k_p", "k_i", "k_d"):
        assert f"\n{key} = [{', '.join(_fmt(float(v)) for v in derived[key])}]\n" in analysis, key
