"""One writer per results folder: an exclusive lock that a run holds on its folder while it runs.

A second run on the same folder (``--resume`` or ``--force`` while the first one is still writing) would
interleave rows from two processes; it is refused with a one-line error instead. The lock is
``flock`` on the folder itself (no lock file is left behind), and the operating system releases it when
the process ends, however it ends, so a run killed half way can be resumed at once. Where ``fcntl``
does not exist (Windows) runs are not locked.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from perchbench.errors import UserInputError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None


@contextmanager
def locked_folder(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on the existing folder ``folder`` inside the block; raise
    :class:`UserInputError` at once if another process holds it."""
    if fcntl is None:
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserInputError(f"results folder {folder} is being written by another run; wait for it to end "
                                 "or choose another --out") from None
        yield
    finally:
        os.close(fd)
