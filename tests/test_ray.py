"""The Ray executor: a local Ray instance gives the same results as a serial run."""

from __future__ import annotations

import csv
from pathlib import Path

import ray  # the `ray` extra; the README's test command and .ci/run install it

from perchbench.cli import main
from perchbench.results import TIMING_COLUMNS


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(fh)]


def test_ray_matches_serial(tmp_path):
    args = ["compare", "--planners", "minsnap", "--trackers", "se3", "--scenarios", "nominal,noise", "--n", "4",
            "--seed", "5", "--quiet", "--batch-size", "2"]
    assert main(args + ["--out", str(tmp_path / "serial"), "--workers", "1"]) == 0
    assert main(args + ["--out", str(tmp_path / "ray"), "--workers", "2", "--executor", "ray"]) == 0
    assert _rows(tmp_path / "ray" / "results.csv") == _rows(tmp_path / "serial" / "results.csv")
    assert not ray.is_initialized()  # the instance it started is shut down
