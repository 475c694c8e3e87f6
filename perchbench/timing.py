"""Fair planning timings: one thread per worker, CPU time beside wall time, and the machine recorded.

A planner's wall time depends on what else runs on the cores. With ``--workers 2`` on a 2-core machine,
each worker's BLAS / OpenMP / numba pools would otherwise start one thread per core, four threads fight
for two cores, and planning looks 3x slower than with ``--workers 1``. So a benchmark run gives each
worker ``threads_per_worker`` threads (default 1), set in the environment before numpy, scipy or CasADi
load (:func:`limit_threads_in_environment`, called by the ``perchbench`` command) and again through
threadpoolctl and numba in every worker (:func:`limit_threads`, :func:`thread_limits`). Each plan is timed twice: wall time (``plan_time_ms``,
``time.perf_counter``) and the process's CPU time (``plan_cpu_ms``, ``time.process_time``). With one
thread the two agree unless the core was shared; CPU time is the figure that does not depend on the
load. ``config.json`` and ``summary.md`` record the workers, threads, CPU model and load average
(:func:`machine_info`). Isolated timings: ``--workers 1`` on an otherwise idle machine
(``benchmarks/bench_workers_timing.py`` compares 1 and 2 workers in one script run).
"""

from __future__ import annotations

import contextlib
import os
import platform

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
"""The environment variables the thread pools of numpy/scipy (BLAS, OpenMP) and CasADi's MUMPS read at
load. numba's pool is capped with ``numba.set_num_threads`` instead: numba refuses a changed
``NUMBA_NUM_THREADS`` once its threads run."""


def limit_threads_in_environment(threads: int) -> None:
    """Cap every thread pool at ``threads`` for libraries not loaded yet (a variable already set by the
    user is kept)."""
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, str(threads))


def limit_threads(threads: int):
    """Cap the thread pools of libraries already loaded in this process (BLAS and OpenMP through
    threadpoolctl, numba's parallel pool) at ``threads``; returns a function that restores them."""
    import numba
    from threadpoolctl import threadpool_limits

    numba_before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    limiter = threadpool_limits(threads)

    def restore() -> None:
        limiter.restore_original_limits()
        numba.set_num_threads(numba_before)
    return restore


@contextlib.contextmanager
def thread_limits(threads: int):
    """:func:`limit_threads` for the duration of a ``with`` block (the serial path runs in the caller's
    process, whose pools are restored afterwards)."""
    restore = limit_threads(threads)
    try:
        yield
    finally:
        restore()


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else ``platform.processor()``)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def load_average() -> float | None:
    """The 1-minute load average (None where the platform has none)."""
    try:
        return round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):  # pragma: no cover - Windows
        return None


def machine_info(workers: int, threads_per_worker: int) -> dict:
    """What a timing depends on: workers, threads per worker, CPU model and count, load average now."""
    return {"workers": workers, "threads_per_worker": threads_per_worker, "cpu_model": cpu_model(),
            "cpu_count": os.cpu_count(), "load_average_1min": load_average()}
