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


class LocalExecutor:
    truth_on_disk = True

    def __init__(self, workers: int | None = None):
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {workers}")
        self.pool = cf.ProcessPoolExecutor(max_workers=self.workers)
        self.description = f"local process pool ({self.workers} workers)"

    def submit_flight(self, spec, truth_path: str):
        return self.pool.submit(work.fly_truth, spec, truth_path)

    def truth_ref(self, flight_id: str, outcome):
        return outcome.truth_path

    def submit_run(self, spec, truth_ref):
        return self.pool.submit(work.run_one, spec, truth_ref)

    def release(self, flight_id: str) -> None:
        pass

    @staticmethod
    def wait(futures, timeout: float):
        return cf.wait(futures, timeout=timeout, return_when=cf.FIRST_COMPLETED)

    def close(self, cancel: bool = False) -> None:
        if cancel:
            # Stop the runs in progress too: their results would be thrown away anyway.
            for p in list(getattr(self.pool, "_processes", {}).values()):
                p.terminate()
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


class DaskExecutor:
    """A client of a running Dask scheduler (``tcp://HOST:PORT``)."""

    truth_on_disk = False

    def __init__(self, address: str, timeout_s: float = 30.0):
        try:
            from distributed import Client
        except ImportError as exc:
            raise ValueError("--scheduler needs dask.distributed: pip install "
                             "'dask[distributed]'") from exc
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


def make_executor(scheduler: str | None, workers: int | None):
    if scheduler:
        if not scheduler.startswith(("tcp://", "tls://", "ws://", "wss://", "inproc://")):
            raise ValueError(f"--scheduler {scheduler!r}: expected an address such as "
                             "tcp://HOST:PORT")
        return DaskExecutor(scheduler)
    return LocalExecutor(workers)
