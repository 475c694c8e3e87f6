"""Shared by the tests that kill a run: start the CLI in a subprocess and SIGKILL it half way."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


def kill_after_lines(cmd: list[str], results: Path, lines: int, timeout_s: float) -> None:
    """Run ``cmd`` and SIGKILL it once ``results`` has ``lines`` lines (header included), when it exits on
    its own, or after ``timeout_s``."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if results.is_file() and len(results.read_text().splitlines()) >= lines:
            break
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def install_plugin(folder: Path, monkeypatch, module: str, source: str, planners: dict[str, str]) -> None:
    """A plug-in installed as a user would, outside the repository: ``module``.py with ``source`` in
    ``folder``, a ``.dist-info`` whose entry points register ``planners`` (name -> ``module:Class``), and
    ``folder`` on ``sys.path`` (undone by ``monkeypatch``; the caller drops ``module`` from
    ``sys.modules`` when done)."""
    (folder / f"{module}.py").write_text(source)
    dist = folder / f"{module}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module.replace('_', '-')}\nVersion: 0.1\n")
    lines = "".join(f"{name} = {target}\n" for name, target in planners.items())
    (dist / "entry_points.txt").write_text("[perchbench.planners]\n" + lines)
    monkeypatch.syspath_prepend(str(folder))


def benchmark_script(name: str):
    """The module ``benchmarks/NAME.py`` (the scripts that make the docs' tables), imported from its file."""
    import importlib.util

    path = Path(__file__).parent.parent / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
