"""A timeline that grows while it is played: the live pipeline in a producer thread.

:class:`LiveTimeline` runs :func:`harness.live.live_chunks` (flight, sensors, free-inertial
navigation, chunk by chunk) in a background thread that hands each chunk over through a
bounded queue, so the producer is never more than ``QUEUE_CHUNKS`` chunks ahead of the
stream (memory stays bounded whatever the profile length). The driver asks it what a
batch :class:`~harness.telemetry.timeline.Timeline` answers (``epoch(t)``, the GNSS fix
deliveries, the end); a question about a time not yet produced waits for the producer,
serving the ground station meanwhile (``idle``). Chunks older than the stream's time are
dropped. Each chunk is also appended to the run folder (:class:`LiveRunWriter`) by the
producer, before it is queued.
"""
from __future__ import annotations

import math
import queue
import threading
from collections import deque
from pathlib import Path

import numpy as np

from harness.telemetry.messages import FilterSnapshot
from harness.telemetry.timeline import (EPS_S, IMU_NEEDS, NAV_NEEDS, TRUTH_NEEDS, Epoch,
                                        Row, Table)

QUEUE_CHUNKS = 8  # chunks the producer may be ahead of the stream (8 x 2 s by default)
KEEP_S = 2.0  # played chunks kept this long behind the stream's time (requests)


class LiveRunWriter:
    """The run folder written as the run is produced: each table a Parquet file written by
    row groups (pyarrow.ParquetWriter) in a staging folder (:class:`harness.io.RunFolder`),
    which replaces the target atomically at :meth:`close`. A stream that stops early
    (Ctrl-C, ``--duration-s``, a flight failure) closes every file it opened, so the folder
    holds valid tables of what was produced, and says why in stream.json (and failure.json,
    the harness's record of a run that did not finish, unless it was stopped on purpose)."""

    TABLES = ("truth", "imu", "gnss", "gnss_raw", "nav")

    def __init__(self, target, config: dict, force: bool = False):
        from harness.io import RunFolder, write_toml

        self.folder = RunFolder(target, force=force, flag="--out")
        self.path = self.folder.path
        self._writers: dict = {}
        self.rows = {k: 0 for k in self.TABLES}
        self.t_last_s = 0.0
        write_toml(config, self.path / "config.toml")

    def write(self, chunk) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        for name in self.TABLES:
            df = getattr(chunk, name)
            if not len(df):
                continue
            table = pa.Table.from_pandas(df, preserve_index=name != "gnss_raw")
            w = self._writers.get(name)
            if w is None:
                w = self._writers[name] = pq.ParquetWriter(self.path / f"{name}.parquet",
                                                           table.schema)
            w.write_table(table.cast(w.schema))
            self.rows[name] += len(df)
        if len(chunk.nav):
            self.t_last_s = float(chunk.nav.index[-1])

    def close(self, status: str, reason: str = "") -> Path:
        """Finish every file, record ``status`` ("complete", "stopped", "interrupted",
        "failed") and move the folder into place; returns the target."""
        from harness.io import write_json

        for w in self._writers.values():
            w.close()
        self._writers = {}
        info = {"status": status, "reason": reason, "rows": dict(self.rows),
                "streamed_to_s": self.t_last_s}
        write_json(info, self.path / "stream.json")
        if status in ("interrupted", "failed"):
            write_json({"status": "failed", "reason": status, "detail": reason,
                        "stage": "stream", "flown_s": self.t_last_s},
                       self.path / "failure.json")
        return self.folder.commit()

    def discard(self) -> None:
        for w in self._writers.values():
            w.close()
        self.folder.discard()


class _Parts:
    """Consecutive chunks of one record as Tables, for 'latest row at or before t'."""

    def __init__(self, name: str, needs):
        self.name, self.needs = name, needs
        self.parts: deque[Table] = deque()
        self.t_last = -math.inf

    def add(self, df) -> None:
        if len(df):
            self.parts.append(Table(df, self.name, self.needs))
            self.t_last = float(self.parts[-1].t[-1])

    def at(self, t_s: float) -> Row | None:
        for tab in reversed(self.parts):
            if tab.t[0] <= t_s + EPS_S:
                return tab.at(t_s)
        return None

    def first(self) -> Row | None:
        return self.parts[0].row(0) if self.parts else None

    def drop_before(self, t_s: float) -> None:
        while len(self.parts) > 2 and self.parts[1].t[-1] < t_s:
            self.parts.popleft()


class LiveTimeline:
    """The Timeline interface of the driver over the live pipeline (see the module)."""

    def __init__(self, info, make_chunks, writer: LiveRunWriter | None = None,
                 expected_s: float = 0.0):
        """``make_chunks(stop)``: the chunk iterator (harness.live.live_chunks with its
        arguments bound). ``expected_s``: the run's expected length (progress bar only)."""
        self.info = info
        self.writer = writer
        self.expected_s = float(expected_s)
        self._make = make_chunks
        self._q: queue.Queue = queue.Queue(maxsize=QUEUE_CHUNKS)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._produce, name="live-pipeline",
                                        daemon=True)
        self.nav, self.truth = _Parts("nav", NAV_NEEDS), _Parts("truth", TRUTH_NEEDS)
        self.imu = _Parts("imu", IMU_NEEDS)
        self._fix_parts: list = []
        self.fixes: dict = {}
        self.t_deliver = np.empty(0)
        self.home: Row | None = None
        self.finished = False
        self.error: BaseException | None = None
        self.idle = lambda s: threading.Event().wait(s)
        self.chunks = 0

    # ----------------------------------------------------------------- producer thread
    def start(self) -> "LiveTimeline":
        self._thread.start()
        return self

    def _produce(self) -> None:
        try:
            for chunk in self._make(self._stop.is_set):
                if self.writer is not None:
                    self.writer.write(chunk)
                if not self._put(("chunk", chunk)):
                    return
            self._put(("end", None))
        except BaseException as exc:  # handed to the consumer, raised or reported there
            self._put(("error", exc))

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def stop(self, timeout_s: float = 30.0) -> None:
        """Stop the producer (between two chunks) and wait for it."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    # ----------------------------------------------------------------- consumer side
    def _pull(self) -> None:
        """Take one item from the producer, or idle a little (serving the station)."""
        try:
            kind, x = self._q.get_nowait()
        except queue.Empty:
            self.idle(0.02)
            return
        if kind == "chunk":
            self._add(x)
        else:
            self.finished = True
            self.error = x

    def _add(self, chunk) -> None:
        self.chunks += 1
        self.nav.add(chunk.nav)
        self.truth.add(chunk.truth)
        self.imu.add(chunk.imu)
        if self.home is None:
            self.home = self.nav.first()
        if len(chunk.gnss):
            fx = chunk.gnss.sort_values("t_deliver_s", kind="stable")
            cols = {c: fx[c].to_numpy() for c in fx.columns}
            cols["t_s"] = np.asarray(fx.index, dtype=float)
            self._fix_parts.append(cols)
            self.fixes = {c: np.concatenate([p[c] for p in self._fix_parts])
                          for c in cols}
            self.t_deliver = self.fixes["t_deliver_s"].astype(float)

    def wait_first(self) -> None:
        """Wait for the first navigation row (or the end: a trim failure, say)."""
        while self.home is None and not self.finished:
            self._pull()
        if self.home is None:
            raise self.error if self.error is not None else ValueError(
                "live stream: the run produced no navigation row")

    def _ensure(self, t_s: float) -> None:
        while not self.finished and self.nav.t_last < t_s - EPS_S:
            self._pull()

    @property
    def t_start(self) -> float:
        return float(self.home["t_s"])

    @property
    def t_end(self) -> float:
        """The expected end (for a progress bar); the real end is :meth:`end_at`'s."""
        return self.nav.t_last if self.finished else max(self.expected_s, self.nav.t_last)

    @property
    def nav_period_s(self) -> float:
        return 1.0 / self.info.imu_rate_hz

    def end_at(self, t_s: float) -> float:
        """The last navigation time if the run ends before ``t_s``, else inf (waits until
        the producer has reached ``t_s``)."""
        self._ensure(t_s)
        return self.nav.t_last if self.finished else math.inf

    def first_fix_index(self, t_s: float) -> int:
        return int(np.searchsorted(self.t_deliver, t_s - EPS_S, side="left"))

    def fix_delivery(self, k: int) -> float:
        while k >= self.t_deliver.size and not self.finished:
            self._pull()
        return float(self.t_deliver[k]) if k < self.t_deliver.size else math.inf

    def fix(self, k: int) -> Row:
        return Row(self.fixes, k)

    def latest_fix(self, t_s: float) -> Row | None:
        k = int(np.searchsorted(self.t_deliver, t_s + EPS_S, side="right")) - 1
        return None if k < 0 else Row(self.fixes, k)

    def epoch(self, t_s: float) -> Epoch:
        self._ensure(t_s)
        for p in (self.nav, self.truth, self.imu):
            p.drop_before(t_s - KEEP_S)
        nav = self.nav.at(t_s) or self.nav.first()
        truth = self.truth.at(t_s) or self.truth.first()
        return Epoch(t_s, nav, truth, self.imu.at(t_s), self.latest_fix(t_s),
                     FilterSnapshot(sigma=None, aided=False), self.home)

