"""The .tlog writer: each record is an 8-byte big-endian count of microseconds since the Unix
epoch followed by one raw MAVLink frame (the format of MAVProxy, Mission Planner and
pymavlink's ``mavlogdump.py``).

A tlog is appended live, so it is written in place rather than through
:mod:`harness.io`'s write-and-rename: each record goes out in a single write to a buffered
file, the buffer is flushed and fsync'ed at least every second of wall time and on close.
The flush (a write to the operating system) happens in the sender; the fsync, which can
block for seconds on a busy disk, in a background thread, so it never delays a paced
message (the fsync of a flushed buffer covers every record written before it).
A crash can therefore lose at most the last second and leave a truncated final record, which
pymavlink's readers skip (tested).

An existing file is never replaced silently: mode ``"new"`` (the default) refuses it,
``"overwrite"`` (``--force``) replaces it, ``"append"`` (``--append``) adds records after
the old ones (a tlog is a plain sequence of records, so the result reads as one log).
"""
from __future__ import annotations

import os
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path

_STAMP = struct.Struct(">Q")
MODES = {"new": "xb", "overwrite": "wb", "append": "ab"}


def check_tlog_target(path: str | Path, mode: str = "new") -> Path:
    """The path if a tlog may be written there in ``mode``; else a ValueError naming it."""
    p = Path(path)
    if mode not in MODES:
        raise ValueError(f"tlog mode {mode!r}: expected one of {', '.join(MODES)}")
    if p.is_dir():
        raise ValueError(f"--tlog {p}: is a folder; give a file name")
    if mode == "new" and p.exists():
        raise ValueError(f"--tlog {p}: the file exists; pass --force to overwrite it or "
                         f"--append to add to it")
    return p


class TlogWriter:
    def __init__(self, path: str | Path, flush_interval_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic, mode: str = "new"):
        self.path = check_tlog_target(path, mode)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, MODES[mode], buffering=64 * 1024)
        except FileExistsError:  # created since the check: still refused
            check_tlog_target(path, mode)
            raise
        except OSError as exc:
            raise ValueError(f"--tlog {self.path}: cannot open for writing ({exc})") from exc
        self.flush_interval_s, self.clock = flush_interval_s, clock
        self._last_flush = clock()
        self._last_usec = 0
        self.count = 0
        self.bytes = 0
        self._sync_wanted = threading.Event()
        self._closing = False
        self._syncer = threading.Thread(target=self._sync_loop, name="tlog-fsync",
                                        daemon=True)
        self._syncer.start()

    def _sync_loop(self) -> None:
        """fsync after each flush, off the sending thread (os.fsync releases the GIL)."""
        while True:
            self._sync_wanted.wait()
            self._sync_wanted.clear()
            if self._closing:
                return
            try:
                os.fsync(self._fh.fileno())
            except (OSError, ValueError):  # closed meanwhile: close() syncs itself
                return

    def write(self, unix_usec: int, frame: bytes) -> None:
        """Append one frame; timestamps never go backwards."""
        usec = max(int(unix_usec), self._last_usec)
        self._last_usec = usec
        rec = _STAMP.pack(usec) + frame
        self._fh.write(rec)
        self.count += 1
        self.bytes += len(rec)
        self.maybe_flush()

    def maybe_flush(self) -> None:
        if self.clock() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Hand the buffer to the operating system now; the fsync follows in the
        background thread."""
        if self._fh.closed:
            return
        self._fh.flush()
        self._sync_wanted.set()
        self._last_flush = self.clock()

    def close(self) -> None:
        """Flush, stop the background thread, fsync here, close."""
        if not self._fh.closed:
            self._fh.flush()
            self._closing = True
            self._sync_wanted.set()
            self._syncer.join()
            os.fsync(self._fh.fileno())
            self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_tlog(path: str | Path) -> list:
    """Every message of a tlog via pymavlink (``mavutil.mavlink_connection``), in order;
    each message's ``_timestamp`` is its record time in seconds since the Unix epoch."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    try:
        while True:
            m = conn.recv_msg()
            if m is None:
                break
            if m.get_type() != "BAD_DATA":
                out.append(m)
    finally:
        conn.close()
    return out
