"""The benchmark scripts whose tables the docs quote still run: a tiny seeded run of each prints its table."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_hybrid_against_direct_prints_one_row_per_scenario(tmp_path):
    """Every scenario the script writes (the four mismatch factors as TOML files, the presets) is accepted by
    ``perchbench compare``, and the table has a row per scenario with its interval."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_hybrid_vs_direct.py"), "--n", "2",
                          "--seed", "3", "--vehicles", "default", "--trackers", "pd-geometric", "--workers", "1",
                          "--out", str(tmp_path / "hybrid")], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = [line for line in out.stdout.splitlines() if line.startswith("| default |")]
    scenarios = {row.split("|")[2].strip() for row in rows}
    assert scenarios == {"nominal", "mass+15pct", "inertia+20pct", "lag-30ms", "delay-10ms", "mismatch", "latency",
                         "noise", "wind"}
    assert all(row.rstrip().endswith("% |") and "/2 |" in row for row in rows)


@pytest.mark.slow
def test_collocation_replan_benchmark_prints_a_row_per_variant():
    """The warm-against-cold replan benchmark runs its default pair (the replans' grid and the launch grid)
    and prints a table row with a ratio for each."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_collocation_replan.py"), "--n", "1",
                          "--seed", "3"], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = [line.split("|") for line in out.stdout.splitlines() if line.startswith("| replans-grid-20 |")
            or line.startswith("| launch-grid-40 |")]
    assert len(rows) == 2
    assert all(0 < float(row[5]) < 1 and row[6].strip().endswith("of 29") for row in rows)


def test_rl_benchmark_compares_settings_and_refuses_bad_ones():
    """``bench_rl.py --settings`` builds one planner per set of rl.toml settings (text values, booleans
    included) and prints each with its ratio to the first; a bad set is a one-line error with exit 2."""
    script = str(ROOT / "benchmarks" / "bench_rl.py")
    out = subprocess.run([sys.executable, script, "--n", "2", "--seed", "3", "--settings", "",
                          "--settings", "margins_fallback=false,pitch_trim_distance_m=0.08"],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = [line for line in out.stdout.splitlines() if "rl plan (one launch)" in line]
    assert len(lines) == 2 and "1.00x the first" in lines[0]
    assert lines[1].startswith("shipped [margins_fallback=false,pitch_trim_distance_m=0.08]")
    for bad, needle in (("bogus=1", "unknown parameter 'bogus'"), ("oops", "expected KEY=VALUE"),
                        ("pitch_trim_distance_m=-1", "pitch_trim_distance_m")):
        out = subprocess.run([sys.executable, script, "--n", "1", "--settings", bad],
                             capture_output=True, text=True, timeout=600, cwd=ROOT)
        assert out.returncode == 2 and out.stderr.count("\n") == 1 and needle in out.stderr, out.stderr
        assert "Traceback" not in out.stderr
