"""Process pools whose workers end with their parent, however the parent ends.

A plain ``ProcessPoolExecutor`` leaves its workers behind as orphans when the parent is killed
(SIGKILL, the out-of-memory killer): they keep computing and holding memory. ``worker_pool``
makes one whose workers watch their parent:

* on Linux the kernel sends them SIGTERM when the parent dies (``prctl(PR_SET_PDEATHSIG)``);
* everywhere a daemon thread in each worker checks every ``WATCH_INTERVAL_S`` whether the parent
  is still there and ends the worker (``os._exit``) when it is not.

Workers also ignore SIGINT: Ctrl-C reaches the whole process group, and it is the parent's to
handle (one message, exit code 130); without this every worker would print a traceback. When the
``with`` block ends by an exception (Ctrl-C included), the pending tasks are cancelled and the
workers terminated at once instead of finishing their current tasks first.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor

WATCH_INTERVAL_S = 0.5
PR_SET_PDEATHSIG = 1


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _watch_parent(parent_pid: int) -> None:
    """End this process when ``parent_pid`` ends (kernel signal on Linux, polling thread everywhere)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    by_ppid = os.getppid() == parent_pid  # else started by a fork server (or the parent is gone)

    def gone() -> bool:  # reparented, or (fork server) the pid itself is gone
        return os.getppid() != parent_pid if by_ppid else not _alive(parent_pid)

    if gone():
        os._exit(1)

    def loop():
        while True:
            time.sleep(WATCH_INTERVAL_S)
            if gone():
                os._exit(1)

    threading.Thread(target=loop, name="farmroute-parent-watch", daemon=True).start()


def _init_worker(parent_pid: int, initializer, initargs) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _watch_parent(parent_pid)
    if initializer is not None:
        initializer(*initargs)


class _WorkerPool(ProcessPoolExecutor):
    """A ``ProcessPoolExecutor`` that terminates its workers when its ``with`` block fails."""

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            return super().__exit__(exc_type, exc, tb)
        self.terminate()
        return False

    def terminate(self) -> None:
        """Cancel what is pending and end the workers now (not after their current tasks)."""
        processes = list((getattr(self, "_processes", None) or {}).values())
        self.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            if p.is_alive():
                p.terminate()
        deadline = time.monotonic() + 5.0
        for p in processes:  # the executor's own thread may be joining them too: wait until gone
            while p.is_alive() and time.monotonic() < deadline:
                p.join(0.1)


def worker_pool(
    max_workers: int | None = None, initializer=None, initargs: tuple = (), **kwargs
) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` (same arguments) whose workers end when this process ends.

    ``initializer(*initargs)`` still runs in each worker, after the watch is set up. The pool must
    be used from a thread that outlives it (on Linux the kernel watches the thread that started
    the workers), as the main thread does.
    """
    if "mp_context" not in kwargs and "fork" in multiprocessing.get_all_start_methods():
        # fork where there is one (as Python 3.11 does on Linux; 3.14 changed the default): the
        # workers start at once with the parent's imports and settings
        kwargs["mp_context"] = multiprocessing.get_context("fork")
    return _WorkerPool(
        max_workers=max_workers,
        initializer=_init_worker,
        initargs=(os.getpid(), initializer, tuple(initargs)),
        **kwargs,
    )


def spare_core() -> bool:
    """Whether this process may run on more than one core."""
    try:
        return len(os.sched_getaffinity(0)) > 1
    except AttributeError:  # pragma: no cover - not Linux
        return (os.cpu_count() or 1) > 1


@contextlib.contextmanager
def aside(fn, *args):
    """``fn(*args)`` in one worker process (:func:`worker_pool`) while the ``with`` block runs;
    its end waits for it and raises its exception. The block failing (Ctrl-C included) ends the
    worker at once. Without a second core ``fn`` runs first, in this process."""
    if not spare_core():
        fn(*args)
        yield
        return
    with worker_pool(1) as pool:
        future = pool.submit(fn, *args)
        yield
        future.result()


# --- where embarrassingly parallel work runs: this machine's processes, or a Dask cluster -------

SCHEDULER_LOCAL = "local"  # a Dask LocalCluster on the loopback address, ``workers`` processes
_SCHEMES = ("tcp://", "tls://", "inproc://", "ucx://", "ws://", "wss://")
CONNECT_TIMEOUT_S = 20.0


def check_scheduler(scheduler: str | None) -> str | None:
    """``scheduler`` checked: None or "" (this machine's process pool), ``local`` (a Dask
    LocalCluster) or a Dask scheduler address (``tcp://HOST:PORT``; a bare ``HOST:PORT`` means tcp)."""
    from farmroute.errors import InputError

    if not scheduler:
        return None
    s = scheduler.strip()
    if s == SCHEDULER_LOCAL or s.startswith(_SCHEMES):
        return s
    host, _, port = s.rpartition(":")
    if host and port.isdigit() and "/" not in s:
        return f"tcp://{s}"
    raise InputError(
        f"{scheduler!r} is not a Dask scheduler address",
        param="scheduler",
        fix="give tcp://HOST:PORT (the address 'dask scheduler' prints) or local",
    )


def _with_shared(item, fn, shared):
    return fn(item, shared)


class _ProcessTasks:
    """:func:`task_pool` on this machine: a :func:`worker_pool` whose workers hold ``shared``
    (inherited at the fork, or sent once to each worker at its start)."""

    def __init__(self, workers: int, shared):
        self.pool = worker_pool(max_workers=workers, initializer=_hold_shared, initargs=(shared,))

    def map(self, fn, items, chunksize: int = 1):
        import functools

        return self.pool.map(functools.partial(_call_held, fn), items, chunksize=chunksize)


_HELD: list = [None]  # in a process-pool worker: the pool's shared objects


def _hold_shared(shared) -> None:
    _HELD[0] = shared


def _call_held(fn, item):
    return fn(item, _HELD[0])


class _DaskTasks:
    """:func:`task_pool` on a Dask cluster: ``shared`` is scattered once (each worker fetches it
    once and keeps it); results come back in the order of the items."""

    def __init__(self, client, shared):
        self.client = client
        self.shared = client.scatter(shared, broadcast=True, hash=False) if shared is not None else None

    def map(self, fn, items, chunksize: int = 1):  # chunksize: Dask batches by itself
        futures = self.client.map(_with_shared, list(items), fn=fn, shared=self.shared, pure=False)

        def results():
            try:
                for f in futures:
                    yield f.result()
            finally:
                self.client.cancel([f for f in futures if not f.done()])

        return results()


@contextlib.contextmanager
def task_pool(workers: int, scheduler: str | None = None, shared=None):
    """A pool for independent tasks: ``pool.map(fn, items)`` yields ``fn(item, shared)`` for each
    item, in the items' order. ``scheduler`` None: ``workers`` processes of this machine (the
    default); ``local``: a Dask LocalCluster of ``workers`` processes on 127.0.0.1; an address
    (``tcp://HOST:8786``): the Dask cluster of that scheduler, whose workers must have farmroute
    installed (the same version). ``fn`` must be a module-level function; ``shared`` (read-only,
    picklable) is sent to each worker once, not with every task."""
    scheduler = check_scheduler(scheduler)
    if scheduler is None:
        tasks = _ProcessTasks(workers, shared)
        with tasks.pool:
            yield tasks
        return
    with _dask_client(scheduler, workers) as client:
        yield _DaskTasks(client, shared)


@contextlib.contextmanager
def _dask_client(scheduler: str, workers: int):
    """A Dask client of a new LocalCluster (``local``) or of the scheduler at ``scheduler``."""
    from farmroute.errors import InputError

    try:
        import distributed
    except ImportError:
        raise InputError(
            "Dask distributed is not installed",
            param="scheduler",
            fix="install it with pip install 'farmroute[cluster]', or leave the setting out (process pool)",
        ) from None
    import logging

    quiet = logging.ERROR
    if scheduler == SCHEDULER_LOCAL:
        cluster = distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=":0",  # its HTTP server on a free port: two LocalClusters do not collide
            silence_logs=quiet,
        )
        with cluster, distributed.Client(cluster) as client:
            yield client
        return
    for name in ("distributed", "distributed.client", "distributed.comm"):
        logging.getLogger(name).setLevel(quiet)
    try:
        client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(
            f"cannot reach the Dask scheduler at {scheduler} ({type(exc).__name__}: {exc})",
            param="scheduler",
            fix="start one with 'dask scheduler' (and workers with 'dask worker ADDRESS'), "
            "check the address, or give local",
        ) from None
    with client:
        yield client
