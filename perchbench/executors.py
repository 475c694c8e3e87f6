"""Where tasks run: in this process, in a pool of worker processes, or on a Ray cluster.

:func:`run_tasks` picks one from the run spec and yields ``(task, result)`` as tasks finish (in any
order: the harness sorts the rows at the end). Worker processes exit when the main process dies,
however it dies, and are killed when the run stops early. A task whose plug-in raises ends the run
with :class:`TaskError`; a worker process that dies, with :class:`WorkerDied`.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from perchbench.errors import UserInputError
from perchbench.run_spec import RunSpec
from perchbench.work_units import PlannerCache, Task, TaskResult, run_task
from perchbench.timing import limit_threads, thread_limits

EXECUTORS = ("local", "ray")
"""Values of ``--executor``: ``local`` (this process, or ``workers`` processes) and ``ray``."""

RAY_CONNECT_TIMEOUT_S = 30.0
"""How long connecting to ``--ray-address`` may take before the run is refused (Ray itself retries for
minutes)."""

_RAY_PROBE = "import sys, ray; ray.init(address=sys.argv[1], log_to_driver=False); ray.shutdown()"


class WorkerDied(Exception):
    """A worker process ended without returning its task's result."""

    def __str__(self) -> str:
        return "a worker process died (killed, or out of memory)"


class TaskError(Exception):
    """A planner, tracker or other plug-in raised while running a task."""

    def __init__(self, task: Task, err: BaseException):
        super().__init__(task, err)
        self.task, self.err = task, err

    def __str__(self) -> str:
        la = self.task.launches
        message = " ".join(str(self.err).split())[:200]
        return (f"planner '{self.task.planner}', launches {la[0].index}-{la[-1].index}: "
                f"{type(self.err).__name__}: {message} (set PERCHBENCH_DEBUG=1 for the traceback)")


# ----------------------------------------------------------------------------------- checks
def check_executor(spec: RunSpec) -> None:
    """Refuse a worker count below 1, an unknown executor, ``ray`` without Ray installed, a Ray address
    that cannot be joined (:func:`check_ray_address`) and a Ray address without ``ray``."""
    if spec.workers < 1:
        raise UserInputError(f"--workers must be >= 1, got {spec.workers}")
    if spec.executor not in EXECUTORS:
        raise UserInputError(f"unknown executor '{spec.executor}'; allowed: {', '.join(EXECUTORS)}")
    if spec.executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise UserInputError("--executor ray needs Ray: pip install 'perchbench[ray]'") from None
        if spec.ray_address:
            check_ray_address(spec.ray_address)
    elif spec.ray_address:
        raise UserInputError("--ray-address needs --executor ray")


def check_ray_address(address: str, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Refuse, within ``timeout_s``, a Ray address that cannot be joined: a malformed one, a ``ray://``
    address without the Ray Client (``ray[client]``), a port that refuses the connection, or a cluster
    that does not answer. The last is probed by joining it from a child process that is killed at the
    timeout, so a hanging connection attempt never hangs the run."""
    if address not in ("auto", "local"):
        hostport = address[len("ray://"):] if address.startswith("ray://") else address
        host, sep, port_text = hostport.rpartition(":")
        if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
            raise UserInputError(f"--ray-address {address!r:.60}: expected HOST:PORT, ray://HOST:PORT or auto")
        if address.startswith("ray://"):
            try:
                import grpc  # noqa: F401
            except ImportError:
                raise UserInputError("--ray-address ray://... needs the Ray Client: pip install 'perchbench[ray]'") from None
        try:
            with socket.create_connection((host.strip("[]"), int(port_text)), timeout=timeout_s):
                pass
        except OSError as err:
            reason = "timed out" if isinstance(err, socket.timeout) else (err.strerror or str(err))
            raise UserInputError(f"--ray-address {address}: cannot connect within {timeout_s:g} s ({reason})") from None
    try:
        probe = subprocess.run([sys.executable, "-c", _RAY_PROBE, address], capture_output=True, text=True,
                               timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise UserInputError(f"--ray-address {address}: cannot connect within {timeout_s:g} s "
                             "(no Ray cluster answered)") from None
    if probe.returncode != 0:
        lines = [line for line in probe.stderr.splitlines() if line.strip()]
        raise UserInputError(f"--ray-address {address}: cannot connect ({(lines[-1] if lines else 'no output')[:160]})")


# ----------------------------------------------------------------------------------- running
def run_tasks(tasks: list[Task], spec: RunSpec) -> Iterator[tuple[Task, TaskResult]]:
    """Run ``tasks`` where ``spec`` says, yielding (task, result) as each finishes: on Ray, in this
    process (one worker, or at most one task), or in ``spec.workers`` worker processes.

    The caller handles each result while the executor is still open; closing the generator early
    (an error while handling a result) stops the executor and kills its worker processes."""
    if spec.executor == "ray":
        return _run_on_ray(tasks, spec)
    if spec.workers == 1 or len(tasks) <= 1:
        return _run_here(tasks, spec.threads_per_worker)
    return _run_in_worker_pool(tasks, spec.workers, spec.threads_per_worker)


def _run_here(tasks: list[Task], threads: int) -> Iterator[tuple[Task, TaskResult]]:
    """Each task in this process, in order, with its own planner cache and ``threads`` threads."""
    cache = PlannerCache()
    with thread_limits(threads):
        for task in tasks:
            yield task, _guarded(run_task, task, cache)


def _guarded(fn, task: Task, *args):
    """``fn(task, *args)``, its errors other than OSError wrapped as :class:`TaskError` (unless
    ``PERCHBENCH_DEBUG`` is set, for plug-in authors who want the traceback)."""
    try:
        return fn(task, *args)
    except OSError:
        raise
    except Exception as err:  # noqa: BLE001
        if os.environ.get("PERCHBENCH_DEBUG"):
            raise
        raise TaskError(task, err) from err


def _run_in_worker_pool(tasks: list[Task], workers: int, threads: int) -> Iterator[tuple[Task, TaskResult]]:
    """Every task submitted to ``workers`` worker processes; results in the order they complete."""
    with _worker_pool(workers, threads) as pool:
        futures = {pool.submit(run_task, task): task for task in tasks}
        for fut in as_completed(futures):
            task = futures[fut]
            try:
                result = fut.result()
            except BrokenProcessPool:
                raise WorkerDied() from None
            except Exception as err:  # noqa: BLE001 - a plug-in's error, raised in a worker
                if os.environ.get("PERCHBENCH_DEBUG"):
                    raise
                raise TaskError(task, err) from err
            yield task, result


def _worker_init(parent_pid: int, threads: int) -> None:
    """Worker set-up: ``threads`` threads for BLAS / OpenMP / numba (:func:`perchbench.timing.limit_threads`),
    and exit as soon as the main process is gone (SIGKILL included). On Linux the kernel sends SIGKILL
    when the parent dies (``PR_SET_PDEATHSIG``); everywhere a watchdog thread polls the parent id."""
    limit_threads(threads)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # the parent died before the line above took effect
        os._exit(1)

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, name="perchbench-parent-watch", daemon=True).start()


class _worker_pool:
    """A ProcessPoolExecutor whose workers die with the main process, and are killed (not waited for)
    when the run stops early."""

    def __init__(self, workers: int, threads: int):
        self.pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                        initargs=(os.getpid(), threads))

    def __enter__(self) -> ProcessPoolExecutor:
        return self.pool

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.pool.shutdown(wait=True)
            return
        processes = list(getattr(self.pool, "_processes", {}).values())  # no public handle on the workers
        self.pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes:
            proc.kill()
        for proc in processes:
            proc.join(timeout=5)


def _run_on_ray(tasks: list[Task], spec: RunSpec) -> Iterator[tuple[Task, TaskResult]]:
    """Run ``tasks`` on a Ray cluster (``spec.ray_address``; None: a local instance with
    ``spec.workers`` CPUs), yielding (task, result) as they complete."""
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        if spec.ray_address:
            try:
                ray.init(address=spec.ray_address, log_to_driver=False)
            except (ConnectionError, TimeoutError, RuntimeError, ValueError) as err:
                raise UserInputError(f"--ray-address {spec.ray_address}: cannot connect "
                                     f"({' '.join(str(err).split())[:160]})") from None
        else:
            ray.init(num_cpus=spec.workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(run_task)
        pending = {remote.remote(task): task for task in tasks}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                task = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as err:  # noqa: BLE001 - a task that raised, or a node that died
                    raise TaskError(task, err) from err
                yield task, result
    finally:
        if started_here:
            ray.shutdown()
