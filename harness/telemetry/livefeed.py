"""A timeline that grows while it is played: the live pipeline in a producer process.

:class:`LiveTimeline` runs :func:`harness.live.live_chunks` (flight, sensors, free-inertial
navigation, chunk by chunk) in a child process (forked at launch, before the heavy imports
and the vehicle's sockets or threads: harness.telemetry.producer) that hands each chunk
over, as plain column arrays, through a bounded queue, so the producer is never
more than ``QUEUE_CHUNKS`` chunks ahead of the stream (memory stays bounded whatever the
profile length). A process, not a thread: a thread computing the flight holds the GIL in
bursts, and on a loaded machine the sender then waits for it (measured: 324 ms late at
--speed 1 with the producer in a thread, 27 ms in batch mode, same load); the process also
has the second core to itself. The driver asks the timeline what a batch
:class:`~harness.telemetry.timeline.Timeline` answers (``epoch(t)``, the GNSS fix
deliveries, the end); a question about a time not yet produced waits for the producer,
serving the ground station meanwhile (``idle``). Chunks older than the stream's time are
dropped. The producer appends each chunk to the run folder (:class:`LiveRunWriter`)
before it queues it; it ignores SIGINT (the parent stops it between two chunks, then
the files are closed and the folder is committed with the reason).
"""
from __future__ import annotations

import math
import os
import queue
import signal
import threading
from collections import deque
from pathlib import Path

import numpy as np

from harness.telemetry.messages import FilterSnapshot
from harness.telemetry.timeline import (AIDING_TIMEOUT_S, EPS_S, IMU_NEEDS, NAV_NEEDS,
                                        SIGMA_NEEDS, TRUTH_NEEDS, Epoch, Row, Table, n_rows)

QUEUE_CHUNKS = 8  # chunks the producer may be ahead of the stream (8 x 2 s by default)
KEEP_S = 2.0  # played chunks kept this long behind the stream's time (requests)
INNOV_KEEP_S = AIDING_TIMEOUT_S + 25.0  # innovations kept behind the newest update


class LiveRunWriter:
    """The run folder written as the run is produced: each table a Parquet file written by
    row groups (pyarrow.ParquetWriter) in a staging folder (:class:`harness.io.RunFolder`),
    which replaces the target atomically at :meth:`close`. A stream that stops early
    (Ctrl-C, ``--duration-s``, a flight failure) closes every file it opened, so the folder
    holds valid tables of what was produced, and says why in stream.json (and failure.json,
    the harness's record of a run that did not finish, unless it was stopped on purpose)."""

    #: filter schemes add sigma, innovations and states (the forward pass; the smoothed
    #: tables need the whole run and are not written live)
    #: the tracking receiver (--gnss-model tracking, deep) adds its per-channel log
    TABLES = ("truth", "imu", "gnss", "gnss_raw", "nav", "sigma", "innovations", "states",
              "tracking")
    NO_INDEX = ("gnss_raw", "innovations", "tracking")  # tables without a time index
    ROW_GROUP_ROWS = 20_000  # 100 s of 200 Hz truth per row group at most
    #: ... and at most this many bytes buffered per table (truth: ~450 B a row, so a row
    #: group of ~23 s): the buffers and their copies while a row group is converted and
    #: written were ~40 MB of the live pipeline's memory with 20,000-row groups alone
    ROW_GROUP_BYTES = 2 << 20
    #: a table's buffered chunk frames are joined into one frame at this count: the small
    #: tables (fixes, raw observables, sigma, states, innovations: a few rows per chunk)
    #: reach ROW_GROUP_ROWS only after an hour or more, and thousands of small DataFrames
    #: cost far more than their rows (measured on cruise_1h, loose: +76 MB over 200
    #: chunks before, flat after)
    COMPACT_PARTS = 50

    def __init__(self, target, config: dict | None, force: bool = False):
        """``config``: config.toml's content; None: written later (:meth:`write_config`,
        by the live pipeline's process, which has the stages that resolve it)."""
        from harness.io import RunFolder

        self.folder = RunFolder(target, force=force, flag="--out")
        self.path = self.folder.path
        self._writers: dict = {}
        self._buffer: dict = {}  # table -> frames not yet written
        self._buffered: dict = {}  # rows
        self._buffered_b: dict = {}  # bytes (numeric columns and index)
        self.rows = {k: 0 for k in self.TABLES[:5]}
        self.t_last_s = 0.0
        if config is not None:
            self.write_config(config)

    def write_config(self, config: dict) -> None:
        from harness.io import write_toml

        write_toml(config, self.path / "config.toml")

    def write(self, chunk) -> None:
        """Buffer the chunk's rows; a table's buffer becomes a row group at ROW_GROUP_ROWS
        rows (row groups per chunk would keep ~10 kB of footer metadata each in memory
        until the file is closed: tens of MB over an hour)."""
        for name in self.TABLES:
            df = getattr(chunk, name, None)
            if df is not None and len(df):
                self.rows.setdefault(name, 0)
                self._buffer.setdefault(name, []).append(df)
                self._buffered[name] = self._buffered.get(name, 0) + len(df)
                self._buffered_b[name] = (self._buffered_b.get(name, 0)
                                          + int(df.memory_usage(index=True).sum()))
                self.rows[name] += len(df)
                if (self._buffered[name] >= self.ROW_GROUP_ROWS
                        or self._buffered_b[name] >= self.ROW_GROUP_BYTES):
                    self._flush(name)
                elif len(self._buffer[name]) >= self.COMPACT_PARTS:
                    self._buffer[name] = [self._joined(name, self._buffer[name])]
        if len(chunk.nav):
            self.t_last_s = float(chunk.nav.index[-1])

    def _joined(self, name: str, parts: list):
        """The frames as one (categorical columns stay categorical: their categories
        differ from chunk to chunk, which pandas' concat turns into plain objects)."""
        import pandas as pd

        df = pd.concat(parts, ignore_index=name in self.NO_INDEX)
        for col, dtype in parts[0].dtypes.items():
            if isinstance(dtype, pd.CategoricalDtype) and not isinstance(df[col].dtype,
                                                                          pd.CategoricalDtype):
                df[col] = df[col].astype("category")
        return df

    def _flush(self, name: str) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        parts = self._buffer.pop(name, [])
        self._buffered[name] = self._buffered_b[name] = 0
        if not parts:
            return
        df = self._joined(name, parts)
        table = pa.Table.from_pandas(df, preserve_index=name not in self.NO_INDEX)
        w = self._writers.get(name)
        if w is None:
            w = self._writers[name] = pq.ParquetWriter(self.path / f"{name}.parquet",
                                                       table.schema)
        w.write_table(table.cast(w.schema))

    def close_files(self) -> dict:
        """Finish every Parquet file (each then a valid table of the rows written);
        returns what was written (rows per table, last navigation time)."""
        for name in list(self._buffer):
            self._flush(name)
        for w in self._writers.values():
            w.close()
        self._writers = {}
        return {"rows": dict(self.rows), "t_last_s": self.t_last_s}

    def close(self, status: str, reason: str = "", written: dict | None = None,
              extra: dict | None = None) -> Path:
        """Record ``status`` ("complete", "stopped", "interrupted", "failed") and move the
        folder into place; returns the target. ``written``: what the producer process
        wrote (its :meth:`close_files`); None: this process wrote it. ``extra``: more
        stream.json entries (the producer waits)."""
        from harness.io import write_json

        written = written or self.close_files()
        self.rows, self.t_last_s = written["rows"], written["t_last_s"]
        info = {"status": status, "reason": reason, "rows": dict(self.rows),
                "produced_to_s": self.t_last_s, **(extra or {})}
        write_json(info, self.path / "stream.json")
        if status in ("interrupted", "failed"):
            write_json({"status": "failed", "reason": status, "detail": reason,
                        "stage": "stream", "flown_s": self.t_last_s},
                       self.path / "failure.json")
        return self.folder.commit()

    def discard(self) -> None:
        self._buffer = {}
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
        if n_rows(df):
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


def _error_item(exc: BaseException) -> tuple:
    """An exception as plain data (the harness's exceptions do not all pickle)."""
    import traceback

    from harness.flight.fly import FlightFailure
    from harness.flight.jsbsim_model import TrimError

    kind = ("trim" if isinstance(exc, TrimError) else
            "flight" if isinstance(exc, FlightFailure) else
            "input" if isinstance(exc, ValueError) else "bug")
    text = exc.reason if isinstance(exc, FlightFailure) else str(exc)
    if kind == "bug":
        text = "".join(traceback.format_exception(exc))[-3000:]
    return ("error", kind, text)


def _produce(make_chunks, writer, q, stop_event, parent_pid: int) -> None:
    """The producer process: every chunk to the run folder, then to the queue; at the end
    (or when told to stop) the files closed and ("closed", written) sent last."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides; it stops us

    def stop() -> bool:
        return stop_event.is_set() or os.getppid() != parent_pid  # the parent died

    def put(item) -> bool:
        while not stop():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    import time

    from harness.telemetry.producer import plain_chunk

    try:
        for chunk in make_chunks(stop):
            if writer is not None:
                writer.write(chunk)
            if not put(("chunk", plain_chunk(chunk), time.process_time())):
                break
        else:
            put(("end",))
    except BaseException as exc:  # reported to the parent, which maps it to an exit code
        put(_error_item(exc))
    finally:
        import resource

        written = writer.close_files() if writer is not None else {}
        written["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        written["private_mb"] = _private_mb()
        try:
            q.put(("closed", written), timeout=30)
        except queue.Full:
            pass


def _private_mb() -> float | None:
    """This process's private memory now (MB; Linux smaps_rollup): its RSS without the pages
    it still shares with the parent it was forked from."""
    try:
        kb = 0
        for line in Path("/proc/self/smaps_rollup").read_text().splitlines():
            if line.startswith(("Private_Clean:", "Private_Dirty:")):
                kb += int(line.split()[1])
        return kb / 1024
    except (OSError, ValueError, IndexError):
        return None


def _get_whole(q, timeout_s: float | None):
    """``q.get(timeout=timeout_s)`` (None: without waiting) that a Ctrl-C cannot cut in the
    middle of a message: a SIGINT meanwhile is raised again once the item is read, to the
    handler that was there (KeyboardInterrupt, by default). (Cut, the
    pipe would be left in the middle of a pickled chunk, the next read would fail and the
    producer, whose queue thread can then never finish writing, would be waited for until
    the stop's deadline: seen as a 60 s hang after Ctrl-C on a loaded machine.) Off the
    main thread (where Python runs signal handlers) a plain get."""
    if threading.current_thread() is not threading.main_thread():
        return q.get(timeout=timeout_s) if timeout_s is not None else q.get_nowait()
    pending = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    try:
        return q.get(timeout=timeout_s) if timeout_s is not None else q.get_nowait()
    finally:
        signal.signal(signal.SIGINT, previous)
        if pending:
            signal.raise_signal(signal.SIGINT)


def _monotonic() -> float:
    import time

    return time.monotonic()


class ProducerWaits:
    """How long the sender waited for the producer while playing: the driver asks for a
    time (or a fix) not produced yet. Short waits are normal (the sender asks ahead of
    the deadline); a long one is a producer stall, which makes the stream late: reported
    in the summary and stream.json (the pacer does not re-base over it: the events after
    a stall go out late, as fast as the link budget allows, and ``max_late_s`` shows it)."""

    STALL_S = 1.0  # a wait this long is listed (run time, seconds)
    MAX_LISTED = 20

    def __init__(self):
        self.count, self.total_s, self.longest_s, self.longest_at_s = 0, 0.0, 0.0, None
        self.stalls: list = []

    def add(self, t_s: float, wait_s: float) -> None:
        self.count += 1
        self.total_s += wait_s
        if wait_s > self.longest_s:
            self.longest_s, self.longest_at_s = wait_s, float(t_s)
        if wait_s >= self.STALL_S and len(self.stalls) < self.MAX_LISTED:
            self.stalls.append([round(float(t_s), 3), round(wait_s, 3)])

    def as_dict(self) -> dict:
        return {"count": self.count, "total_s": round(self.total_s, 3),
                "longest_s": round(self.longest_s, 3), "longest_at_run_s": self.longest_at_s,
                "stalls_over_1_s": list(self.stalls)}


class ProducerError(Exception):
    """The live pipeline failed: ``kind`` "trim", "flight", "input" or "bug"."""

    def __init__(self, kind: str, text: str):
        super().__init__(text)
        self.kind, self.text = kind, text


class LiveTimeline:
    """The Timeline interface of the driver over the live pipeline (see the module)."""

    def __init__(self, info, producer, writer: LiveRunWriter | None = None):
        """``producer``: the pipeline process forked at launch
        (:class:`harness.telemetry.producer.EarlyPipeline`), its job submitted."""
        self.info = info
        self.writer = writer
        self.expected_s = 0.0  # the run's expected length (progress bar only): the child's
        self.producer = producer
        self._q, self._stop, self._proc = producer.q, producer.stop_event, producer.proc
        self.nav, self.truth = _Parts("nav", NAV_NEEDS), _Parts("truth", TRUTH_NEEDS)
        self.imu = _Parts("imu", IMU_NEEDS)
        self.sigma = _Parts("sigma", SIGMA_NEEDS)
        self._innov_parts: deque = deque()  # recent innovation frames (FilterSnapshot)
        self._innov = None
        self.fixes: dict = {}
        self.t_deliver = np.empty(0)
        self.home: Row | None = None
        self.finished = False
        self.error: ProducerError | None = None
        self.written: dict | None = None  # the producer's last word (files closed)
        self.idle = lambda s: threading.Event().wait(s)
        self.chunks = 0
        self.first_chunk_cpu_s: float | None = None
        self.waits = ProducerWaits()  # the sender waiting for the producer while playing

    # ----------------------------------------------------------------- producer process
    def decision(self) -> str | None:
        """Wait for the producer's first word: None when the run goes live, else why not
        (harness.live.live_supported); raises its error (bad input, a bug) as
        ProducerError."""
        while True:
            try:
                item = _get_whole(self._q, 0.05)
            except queue.Empty:
                if not self._proc.is_alive() and self._q.empty():
                    raise ProducerError("bug", f"the live pipeline process ended (exit code "
                                               f"{self._proc.exitcode}) without a word")
                self.idle(0.0)
                continue
            if item[0] == "live":
                self.expected_s = float(item[2])
                return item[1]
            if item[0] == "error":
                self.finished = True
                raise ProducerError(item[1], item[2])

    def stop(self, timeout_s: float = 60.0) -> None:
        """Stop the producer (between two chunks), take its last word, wait for it."""
        import time

        self._stop.set()
        deadline = time.monotonic() + timeout_s
        while self.written is None and time.monotonic() < deadline:
            try:
                item = _get_whole(self._q, 0.2)
            except queue.Empty:
                if not self._proc.is_alive():
                    break
                continue
            except Exception:  # a read cut by Ctrl-C: the files are closed before the
                self._proc.join(max(deadline - time.monotonic(), 0.0))  # last word anyway
                break
            if item[0] == "closed":
                self.written = item[1]
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5.0)

    # ----------------------------------------------------------------- consumer side
    def _pull(self, block_s: float = 0.0) -> None:
        """Take one item from the producer, or idle a little (serving the station);
        ``block_s`` > 0: wait that long for one instead (the vehicle's beacon thread serves
        the station meanwhile: before the stream plays), taking it as soon as it is there."""
        try:
            item = _get_whole(self._q, block_s if block_s > 0 else None)
        except queue.Empty:
            if not self._proc.is_alive() and self._q.empty():
                self.finished = True
                self.error = self.error or ProducerError(
                    "bug", f"the live pipeline process ended (exit code "
                           f"{self._proc.exitcode}) without a word")
            if block_s <= 0:
                self.idle(0.02)
            return
        if item[0] == "chunk":
            if self.chunks == 0:
                self.first_chunk_cpu_s = item[2]  # the producer's CPU time until then
            self._add(item[1])
        elif item[0] == "closed":
            self.written = item[1]
            self.finished = True
        else:
            self.finished = True
            if item[0] == "error":
                self.error = ProducerError(item[1], item[2])

    def _add(self, chunk: dict) -> None:
        """One chunk as :func:`harness.telemetry.producer.plain_chunk` hands it over."""
        self.chunks += 1
        self.nav.add(chunk["nav"])
        self.truth.add(chunk["truth"])
        self.imu.add(chunk["imu"])
        self._add_filter(chunk)
        if self.home is None:
            self.home = self.nav.first()
        gnss = chunk["gnss"]
        if n_rows(gnss):
            order = np.argsort(np.asarray(gnss["t_deliver_s"], dtype=float), kind="stable")
            cols = {c: np.asarray(v)[order] for c, v in gnss.items()}
            # one array per column, extended (a list of per-chunk parts costs a few kB of
            # array headers per chunk: ~15 MB over an hour of 2 s chunks)
            self.fixes = ({c: np.concatenate([self.fixes[c], cols[c]]) for c in cols}
                          if self.fixes else cols)
            self.t_deliver = self.fixes["t_deliver_s"].astype(float)

    def _add_filter(self, chunk) -> None:
        """A filter scheme's sigma rows and innovations (the recent ones: a snapshot needs
        the latest update and the latest accepted position-type update, AIDING_TIMEOUT_S)."""
        if chunk.get("sigma") is not None:
            self.sigma.add(chunk["sigma"])
        innov = chunk.get("innovations")
        if innov is None or not n_rows(innov):
            return
        from harness.telemetry.timeline import _Innovations

        self._innov_parts.append(innov)
        t_new = float(np.max(innov["t_update_s"]))
        while (len(self._innov_parts) > 1
               and float(np.max(self._innov_parts[0]["t_update_s"])) < t_new - INNOV_KEEP_S):
            self._innov_parts.popleft()
        self._innov = _Innovations({c: np.concatenate([p[c] for p in self._innov_parts])
                                    for c in innov})

    def _filter_at(self, t_s: float) -> FilterSnapshot:
        if not self.sigma.parts:
            return FilterSnapshot(sigma=None, aided=False)
        sig = self.sigma.at(t_s)
        if self._innov is None:  # no update yet (a batch run without any update at all
            return FilterSnapshot(sigma=sig, aided=False)  # says aided: it cannot know)
        return self._innov.snapshot(t_s, sig)

    def absorb(self) -> bool:
        """Take one produced chunk if one is waiting (never blocks); True if it did."""
        if self.finished or self._q.empty():
            return False
        n = self.chunks
        self._pull()
        return self.chunks > n or self.finished

    def wait_first(self) -> None:
        """Wait for the first navigation row (or the end: a trim failure, say)."""
        while self.home is None and not self.finished:
            self._pull(block_s=0.05)
        if self.home is None:
            raise self.error if self.error is not None else ProducerError(
                "bug", "live stream: the run produced no navigation row")

    def _ensure(self, t_s: float) -> None:
        if self.finished or self.nav.t_last >= t_s - EPS_S:
            return
        w0 = _monotonic()
        while not self.finished and self.nav.t_last < t_s - EPS_S:
            self._pull()
        self.waits.add(t_s, _monotonic() - w0)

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
        if k >= self.t_deliver.size and not self.finished:
            w0 = _monotonic()
            while k >= self.t_deliver.size and not self.finished:
                self._pull()
            self.waits.add(self.nav.t_last, _monotonic() - w0)
        return float(self.t_deliver[k]) if k < self.t_deliver.size else math.inf

    def fix_delivery_by(self, k: int, t_s: float) -> float:
        """The delivery time of the k-th fix if it has been produced, else inf; waits only
        until the run is produced up to ``t_s`` (the driver's next event), not for the
        fix itself: a fix not produced by then has its time of validity after the last
        truth row produced, so it is delivered after ``t_s``. (Waiting for the next fix
        itself, up to a second ahead, made the sender late at a stream's start, when the
        first 0.5 s chunk is all there is.)"""
        self._ensure(t_s)
        return float(self.t_deliver[k]) if k < self.t_deliver.size else math.inf

    def fix(self, k: int) -> Row:
        return Row(self.fixes, k)

    def latest_fix(self, t_s: float) -> Row | None:
        k = int(np.searchsorted(self.t_deliver, t_s + EPS_S, side="right")) - 1
        return None if k < 0 else Row(self.fixes, k)

    def epoch(self, t_s: float) -> Epoch:
        self._ensure(t_s)
        for p in (self.nav, self.truth, self.imu, self.sigma):
            p.drop_before(t_s - KEEP_S)
        nav = self.nav.at(t_s) or self.nav.first()
        truth = self.truth.at(t_s) or self.truth.first()
        return Epoch(t_s, nav, truth, self.imu.at(t_s), self.latest_fix(t_s),
                     self._filter_at(t_s), self.home)

