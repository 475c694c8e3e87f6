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
