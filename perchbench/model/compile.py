"""numba compilation with an on-disk cache that follows every source file of the compiled model.

numba keys a cached function by its own source file only: a kernel in one file that calls the equations
in another would keep its stale machine code after the equations change. :func:`compiled` compiles
with ``cache=True`` and adds a digest of :data:`SOURCES` to the cache's freshness stamp, so a change in
any of them recompiles every kernel that may inline it.

numba is a dependency; where it cannot be imported, :data:`AVAILABLE` is false and :func:`compiled`
returns the Python function unchanged (correct, very slow).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

try:
    from numba import njit, prange
    from numba.extending import register_jitable
    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is a dependency
    AVAILABLE = False
    prange = range

    def register_jitable(f):
        return f


def jitable(f=None, *, inline: bool = False):
    """Mark a backend-neutral function: called from Python it is ``f`` itself (floats, numpy arrays,
    CasADi symbols); called from a compiled kernel numba compiles it into that kernel (``inline``: into
    the caller's own code, which saves passing the model parameters by value on every call of a small
    hot function)."""
    def wrap(g):
        return register_jitable(inline="always")(g) if (inline and AVAILABLE) else register_jitable(g)
    return wrap(f) if f is not None else wrap

_PACKAGE = Path(__file__).resolve().parents[1]
SOURCES = tuple(sorted(Path(__file__).resolve().parent.glob("*.py"))) + (_PACKAGE / "kernels.py", _PACKAGE / "task.py")
"""The files whose code the compiled kernels inline: the model package, the task rules, the kernels."""


def source_digest() -> str:
    """SHA-256 over the contents of :data:`SOURCES` (missing files count as empty)."""
    h = hashlib.sha256()
    for path in SOURCES:
        h.update(path.name.encode())
        h.update(path.read_bytes() if path.is_file() else b"")
    return h.hexdigest()


_DIGEST = source_digest()


def compiled(fn=None, *, parallel: bool = False):
    """``numba.njit(cache=True)`` whose cache is invalidated by a change in any of :data:`SOURCES`.
    Use as ``@compiled`` or ``@compiled(parallel=True)``. Float division follows IEEE 754 as in numpy
    (``error_model="numpy"``: x / 0 is inf or nan, which the task rules then call diverged) instead of
    raising, which spares a zero check on every division of the equations."""
    def wrap(f):
        if not AVAILABLE:
            return f
        dispatcher = njit(cache=True, parallel=parallel, error_model="numpy")(f)
        cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
        if cache_file is not None and hasattr(cache_file, "_source_stamp"):
            cache_file._source_stamp = (cache_file._source_stamp, _DIGEST)
        return dispatcher
    return wrap(fn) if fn is not None else wrap


def is_cached(dispatcher) -> bool:
    """True when a compiled function has fresh machine code on disk (loading it takes milliseconds;
    compiling takes seconds). Always true without numba."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if cache_file is None:
        return not AVAILABLE
    try:
        return bool(cache_file._load_index())
    except Exception:  # an unreadable index: numba will compile
        return False
