"""The installed package: one top-level name, ``perchbench``; the plug-in folders inside its namespace."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel of this checkout unpacked into a fresh virtual environment (its dependencies reached
    through a path entry to this environment's site-packages, whose .pth files are not run)."""
    tmp = tmp_path_factory.mktemp("pkg")
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp / "wheel")], check=True)
    wheel = next((tmp / "wheel").glob("perchbench-*.whl"))
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(tmp / "venv")], check=True)
    python = tmp / "venv" / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return wheel, python, tmp


def _run(python: Path, code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(python), "-c", code], cwd=cwd, capture_output=True, text=True)


def test_the_wheel_has_one_top_level_package(installed):
    wheel, _, _ = installed
    with zipfile.ZipFile(wheel) as z:
        tops = {name.split("/")[0] for name in z.namelist()}
        entry_points = next(z.read(n).decode() for n in z.namelist() if n.endswith("entry_points.txt"))
        names = set(z.namelist())
    assert tops == {"perchbench", wheel.name.split("-")[0] + "-" + wheel.name.split("-")[1] + ".dist-info"}
    assert {"perchbench/planners/rl_policy.npz", "perchbench/planners/rl_policy_randomized.npz",
            "perchbench/trackers/se3.toml"} <= names
    for line in entry_points.splitlines():
        if "=" in line:
            assert line.split("=")[1].strip().startswith("perchbench."), line


@pytest.mark.parametrize("name", ["planners", "trackers", "reports"])
def test_no_generic_top_level_package_is_installed(installed, name):
    _, python, tmp = installed
    out = _run(python, f"import {name}", tmp)
    assert out.returncode != 0 and "No module named" in out.stderr


def test_the_namespaced_plugins_import_and_register(installed):
    _, python, tmp = installed
    code = ("import perchbench, perchbench.planners.minsnap, perchbench.trackers.se3, perchbench.reports.tables;"
            "from perchbench.registry import planner_names, tracker_names;"
            "assert perchbench.__file__.startswith(%r), perchbench.__file__;"
            "assert {'minsnap', 'rl', 'collocation'} <= set(planner_names()), planner_names();"
            "assert {'pd-geometric', 'se3', 'policy'} <= set(tracker_names()), tracker_names()") % str(tmp)
    out = _run(python, code, tmp)
    assert out.returncode == 0, out.stderr
