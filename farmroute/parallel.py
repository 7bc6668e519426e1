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
