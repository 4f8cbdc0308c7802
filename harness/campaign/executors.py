"""Where the work runs: a local process pool (default) or a Dask distributed cluster.

Both offer the same four calls to the campaign runner: ``submit_flight``, ``truth_ref``
(what a run task gets to find its truth), ``submit_run`` and ``wait``. The local pool's
flight task writes the truth to the campaign folder and each worker process reads it once
(cached); on Dask the flight task's result stays in the cluster's memory and the scheduler
moves it to the workers that run on it, so remote workers need no shared file system.
"""
from __future__ import annotations

import concurrent.futures as cf
import os
import uuid

from harness.campaign import work
from harness.run_limits import DEFAULT_TIMEOUT_S  # the local pool's per-run limit, s

_MAX_REQUEUES = 3  # a task whose pool broke this often without being the culprit fails
_MAX_QUEUED_REQUEUES = 100  # ... or this often before it even started (workers cannot start)


class LocalExecutor:
    """A process pool whose workers die with the campaign, which survives a worker that
    crashes and enforces a wall-clock limit per task.

    Each task posts (task id, pid, start time) to a queue when it starts, so when the pool
    breaks (a worker segfaulted, was killed or timed out) the culprit is known: its task
    fails with the reason and every other task in flight is queued again on a new pool."""

    truth_on_disk = True

    def __init__(self, workers: int | None = None, timeout_s: float | None = DEFAULT_TIMEOUT_S):
        import multiprocessing as mp

        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {workers}")
        self.timeout_s = timeout_s
        self._ctx = mp.get_context("fork") if hasattr(os, "fork") else mp.get_context()
        self._started = self._ctx.SimpleQueue()
        self._running: dict[str, tuple[int, float]] = {}  # task id -> (pid, start time)
        self._timed_out: dict[str, float] = {}
        self._requeues: dict[str, int] = {}
        self._queued_requeues: dict[str, int] = {}
        self._procs: dict = {}  # every worker process seen, by pid (exit codes for blame)
        self.pool = self._new_pool()
        self.description = f"local process pool ({self.workers} workers)"

    def _new_pool(self):
        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=self._ctx,
                                      initializer=_worker_init,
                                      initargs=(os.getpid(), self._started))

    def _submit(self, fn, task_id: str, *args):
        if getattr(self.pool, "_broken", False):
            self.pool.shutdown(wait=False, cancel_futures=True)
            self.pool = self._new_pool()
        return self.pool.submit(_tracked, task_id, fn, *args)

    def submit_flight(self, spec, truth_path: str):
        return self._submit(work.fly_truth, f"flight:{spec.flight_id}", spec, truth_path)

    def truth_ref(self, flight_id: str, outcome):
        return outcome.truth_path

    def submit_run(self, spec, truth_ref):
        return self._submit(work.run_one, f"run:{spec.run_id}", spec, truth_ref)

    def release(self, flight_id: str) -> None:
        pass

    def wait(self, futures, timeout: float):
        done, pending = cf.wait(futures, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        self._procs.update(getattr(self.pool, "_processes", None) or {})
        self._drain()
        self._enforce_timeout()
        return done, pending

    def _drain(self) -> None:
        while not self._started.empty():
            task_id, pid, t0 = self._started.get()
            self._running[task_id] = (pid, t0)

    def _enforce_timeout(self) -> None:
        if not self.timeout_s:
            return
        import signal
        import time

        now = time.time()
        for task_id, (pid, t0) in list(self._running.items()):
            if task_id not in self._timed_out and now - t0 > self.timeout_s:
                self._timed_out[task_id] = now - t0
                try:
                    os.kill(pid, signal.SIGKILL)  # the pool breaks; blame() names this task
                except ProcessLookupError:
                    pass

    def lost(self, exc: BaseException, task_id: str) -> str | None:
        """Why the task ``task_id`` whose future raised ``exc`` failed: a reason if its own
        worker died (crash or timeout), None if it was only caught in a broken pool (then it
        is run again)."""
        import signal

        from concurrent.futures.process import BrokenProcessPool

        if not isinstance(exc, BrokenProcessPool):
            return f"worker lost: {type(exc).__name__}: {exc}"
        self._drain()
        if task_id in self._timed_out:
            return (f"timeout: still running after {self._timed_out[task_id]:.0f} s (limit "
                    f"{self.timeout_s:g} s, --run-timeout-s); the worker was killed")
        if task_id not in self._running:  # still queued when the pool broke: innocent
            self._queued_requeues[task_id] = self._queued_requeues.get(task_id, 0) + 1
            if self._queued_requeues[task_id] > _MAX_QUEUED_REQUEUES:
                return "worker lost: the pool kept breaking before this task could start"
            return None
        pid = self._running.pop(task_id)[0]
        self._procs.update(getattr(self.pool, "_processes", None) or {})
        code = _exit_code(self._procs, pid)
        if code is not None and code not in (0, -signal.SIGTERM):
            how = (f"killed by signal {signal.Signals(-code).name}" if code < 0
                   else f"exit code {code}")
            return f"worker lost: the worker process died ({how})"
        self._requeues[task_id] = self._requeues.get(task_id, 0) + 1
        if self._requeues[task_id] > _MAX_REQUEUES:
            return f"worker lost: the pool broke {_MAX_REQUEUES + 1} times while it ran"
        return None

    def close(self, cancel: bool = False) -> None:
        if cancel:
            # Stop the runs in progress too: their results would be thrown away anyway.
            for p in list((getattr(self.pool, "_processes", None) or {}).values()):
                p.terminate()
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


def _exit_code(procs: dict, pid: int | None) -> int | None:
    p = procs.get(pid) if pid is not None else None
    if p is None:
        return None
    p.join(timeout=1.0)
    return p.exitcode


def _worker_init(parent_pid: int, started) -> None:
    """In each pool worker: die with the campaign. The kernel sends SIGKILL when the parent
    goes (Linux prctl PR_SET_PDEATHSIG); a watchdog thread polling the parent's pid covers
    other systems and a parent that died before the prctl took effect."""
    import threading

    import signal

    global _STARTED
    _STARTED = started
    # The campaign turns SIGTERM into KeyboardInterrupt; a worker just stops on it.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _set_parent_death_signal()
    if os.getppid() != parent_pid:
        os._exit(1)

    def watch() -> None:
        import time

        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _set_parent_death_signal() -> None:
    import ctypes
    import ctypes.util
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        pr_set_pdeathsig = 1  # linux/prctl.h
        libc.prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):
        pass  # the watchdog thread still applies


_STARTED = None  # in a worker: the queue of task starts (set by _worker_init)


def _tracked(task_id: str, fn, *args):
    """Run one task in a worker, first telling the campaign which worker runs it."""
    import time

    if _STARTED is not None:
        _STARTED.put((task_id, os.getpid(), time.time()))
    return fn(*args)


class DaskExecutor:
    """A client of a running Dask scheduler (``tcp://HOST:PORT``)."""

    truth_on_disk = False

    def __init__(self, address: str, timeout_s: float = 30.0):
        try:
            from distributed import Client
        except ImportError as exc:
            raise ValueError("--scheduler needs Dask, an optional extra: pip install "
                             "'flight-test-nav-harness[cluster]' (or dask[distributed])") from exc
        try:
            self.client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"--scheduler {address}: cannot connect to a Dask scheduler "
                             f"({exc}); start one with `dask scheduler` and workers with "
                             f"`dask worker {address}`") from None
        self._flights: dict = {}
        self._tag = uuid.uuid4().hex[:8]
        n = len(self.client.scheduler_info().get("workers", {}))
        self.description = f"Dask scheduler {address} ({n} workers)"

    def submit_flight(self, spec, truth_path=None):
        fut = self.client.submit(work.fly_truth, spec, None, pure=False,
                                 key=f"fly-{spec.flight_id}-{self._tag}")
        self._flights[spec.flight_id] = fut
        return self.client.submit(work.flight_meta, fut, pure=False,
                                  key=f"flight-meta-{spec.flight_id}-{self._tag}")

    def truth_ref(self, flight_id: str, outcome):
        return self._flights[flight_id]

    def submit_run(self, spec, truth_ref):
        return self.client.submit(work.run_one, spec, truth_ref, pure=False,
                                  key=f"run-{spec.run_id}-{self._tag}")

    @staticmethod
    def lost(exc: BaseException, task_id: str) -> str | None:
        """Dask reschedules the tasks of a lost worker itself; an error here is final."""
        return f"worker lost: {type(exc).__name__}: {exc}"

    def release(self, flight_id: str) -> None:
        """Drop the truth from the cluster once all its runs are done."""
        self._flights.pop(flight_id, None)

    def wait(self, futures, timeout: float):
        from distributed import wait

        try:
            with self.client.as_current():
                return wait(futures, timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return set(), set(futures)

    def close(self, cancel: bool = False) -> None:
        if cancel:
            self.client.cancel(list(self._flights.values()), force=True)
        self._flights.clear()
        self.client.close()


def make_executor(scheduler: str | None, workers: int | None,
                  timeout_s: float | None = DEFAULT_TIMEOUT_S):
    if scheduler:
        if not scheduler.startswith(("tcp://", "tls://", "ws://", "wss://", "inproc://")):
            raise ValueError(f"--scheduler {scheduler!r}: expected an address such as "
                             "tcp://HOST:PORT")
        return DaskExecutor(scheduler)
    return LocalExecutor(workers, timeout_s)
