"""Where a sweep's (or a multi-start fit's) tasks run: local worker processes that die with their parent, or Dask.

:func:`map_tasks` maps a module-level function over argument tuples and yields (index, result) as they finish;
a ``scheduler`` address (``tcp://host:8786``) sends them to a Dask cluster (the optional ``[dask]`` extra).
docs/landscapes.md has the detail (parent-death signal, SIGTERM).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from contextlib import contextmanager

from plir_twin.exceptions import SweepError


def _check_run_arguments(workers, chunk, max_points) -> None:
    for name, v in (("workers", workers), ("chunk", chunk), ("max_points", max_points)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise SweepError(f"{name} must be a whole number >= 1, got {v!r}")


SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


DASK_EXTRA = "pip install 'plir-twin[dask]'"


def _distributed():
    """Dask's ``distributed`` package, an optional dependency (the ``[dask]`` extra): only a scheduler needs it."""
    try:
        import distributed
    except ImportError:
        raise SweepError(f"a Dask scheduler (--scheduler) needs Dask's 'distributed' package, which is not installed: {DASK_EXTRA}") from None
    return distributed


def check_scheduler(address: str) -> str:
    """A Dask scheduler address, ``[SCHEME://]HOST:PORT``, checked before anything connects or is written; and
    Dask's ``distributed`` package (the ``[dask]`` extra) must be installed."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    host, sep, port = rest.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if scheme not in SCHEDULER_SCHEMES or not sep or not host or not port.isdigit() or not 0 < int(port) < 65536 or "/" in host:
        raise SweepError(f"--scheduler must be a Dask scheduler address SCHEME://HOST:PORT (scheme {', '.join(SCHEDULER_SCHEMES)}; "
                         f"e.g. tcp://10.0.0.5:8786), got {address!r}")
    _distributed()
    return address


def _connect(address: str, what: str):
    check_scheduler(address)
    try:
        return _distributed().Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"cannot reach the Dask scheduler at {address} ({exc.__class__.__name__}); {what}") from None


def _run_dask(client, address: str, fn, args_list, what: str):
    as_completed = _distributed().as_completed
    futures = [client.submit(fn, *a, pure=False) for a in args_list]
    index = {f.key: i for i, f in enumerate(futures)}
    try:
        for f in as_completed(futures):
            try:
                result = f.result()
            except (OSError, TimeoutError) as exc:
                raise SweepError(f"lost the Dask scheduler at {address} ({exc.__class__.__name__}); {what}") from None
            yield index[f.key], result
    finally:
        client.cancel(futures)


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _die_with_parent(parent_pid: int) -> None:
    """Initializer of every local worker process: on Linux, ask the kernel for SIGKILL when the parent dies (however it
    dies: SIGKILL included), then check the parent is still the one that started us (it may have died before the signal
    was armed). Elsewhere the workers end when the parent's pool shuts down."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no libc prctl
            pass
    if os.getppid() != parent_pid:
        os._exit(1)


@contextmanager
def _sigterm_ends_the_pool():
    """While a local pool runs: SIGTERM (whose default would end the parent and orphan the workers) raises SystemExit(143)
    in the main thread, so the pool is shut down on the way out. A handler someone else installed is left alone."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def handler(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _kill_workers(pool) -> None:
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            proc.kill()
        except (OSError, AttributeError, ValueError):
            pass


def map_tasks(fn, args_list, workers: int | None = None, scheduler: str | None = None, what: str = "nothing was computed"):
    """Run ``fn(*args)`` for every ``args`` of ``args_list``; yields ``(index, result)`` as they finish.

    The executor of sweeps and multi-start fits: in this process (one worker), in spawned local
    worker processes, or on a Dask scheduler (``scheduler`` = its address). ``fn`` must be a
    module-level function and its arguments picklable. Local workers die with this process (a
    parent-death signal on Linux; SIGTERM and any exception shut the pool down and kill them).
    """
    args_list = list(args_list)
    _check_run_arguments(workers, None, None)
    if scheduler:
        client = _connect(scheduler, what)
        try:
            yield from _run_dask(client, scheduler, fn, args_list, what)
        finally:
            client.close()
        return
    workers = workers or os.cpu_count() or 1
    if workers <= 1 or len(args_list) <= 1:
        for i, a in enumerate(args_list):
            yield i, fn(*a)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")  # no fork after MuJoCo threads; plain, portable workers
    with _sigterm_ends_the_pool():
        pool = ProcessPoolExecutor(max_workers=min(workers, len(args_list)), mp_context=ctx, initializer=_die_with_parent,
                                   initargs=(os.getpid(),))
        finished = False
        try:
            futures = {pool.submit(fn, *a): i for i, a in enumerate(args_list)}
            for f in as_completed(futures):
                try:
                    result = f.result()
                except BrokenProcessPool:
                    raise SweepError(f"a worker process died (killed, or out of memory); {what}") from None
                yield futures[f], result
            finished = True
        finally:
            manager = getattr(pool, "_executor_manager_thread", None)  # shutdown() drops the reference
            if not finished:  # an error, SIGTERM, Ctrl-C or a consumer that stopped early: no worker outlives this
                _kill_workers(pool)
            pool.shutdown(wait=finished, cancel_futures=True)
            if not finished and manager is not None:
                # let the pool's manager thread close its wake-up pipe before this process exits: CPython 3.11's exit
                # hook (concurrent.futures.process._python_exit) writes to that pipe without the pool's lock, and
                # racing the close it printed "OSError: [Errno 9] Bad file descriptor" after a SIGTERM
                manager.join(timeout=10.0)
