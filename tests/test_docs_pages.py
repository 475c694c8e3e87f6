"""The docs are a guide: README.md and each page of docs/ fit a newcomer's reading (dated records live
in docs/notes/, without a limit), every page the README lists exists, each notes page is dated, and the moving-surface tables of
docs/moving.md are generated from their committed results."""

from __future__ import annotations

import importlib.util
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
    spec = importlib.util.spec_from_file_location("moving_table", ROOT / "benchmarks" / "moving_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    made = module.table(module.rows([ROOT / "docs" / "results" / "moving" / "results.csv.gz"]))
    text = (ROOT / "docs" / "moving.md").read_text(encoding="utf-8")
    inside = text.split("<!-- moving-table -->\n", 1)[1].split("<!-- /moving-table -->", 1)[0]
    assert inside == made
