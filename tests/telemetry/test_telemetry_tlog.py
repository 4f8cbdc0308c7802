"""The .tlog writer: record format, periodic flush, crash safety."""
from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from harness.telemetry import messages as m
from harness.telemetry.tlog import TlogWriter, read_tlog

MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"


def frames(n: int) -> list[bytes]:
    tx = mav.MAVLink(None, 1, 1)
    out = []
    for k in range(n):
        msg = m.attitude({"t_s": k * 0.05, "roll_rad": 0.01 * k, "pitch_rad": 0.0,
                          "yaw_rad": 1.0, "w_ib_b_x_rad_s": 0.0, "w_ib_b_y_rad_s": 0.0,
                          "w_ib_b_z_rad_s": 0.0})
        out.append(msg.pack(tx))
        tx.seq = (tx.seq + 1) % 256
    return out


def write(path, fr, t0_usec=1_700_000_000_000_000):
    with TlogWriter(path) as w:
        for k, f in enumerate(fr):
            w.write(t0_usec + k * 50_000, f)
    return path


def test_record_format_is_big_endian_usec_then_frame(tmp_path):
    fr = frames(3)
    p = write(tmp_path / "a.tlog", fr)
    raw = p.read_bytes()
    off = 0
    for k, f in enumerate(fr):
        (usec,) = struct.unpack(">Q", raw[off:off + 8])
        assert usec == 1_700_000_000_000_000 + k * 50_000
        assert raw[off + 8:off + 8 + len(f)] == f
        off += 8 + len(f)
    assert off == len(raw)
    msgs = read_tlog(p)
    assert [x.get_type() for x in msgs] == ["ATTITUDE"] * 3
    assert msgs[1]._timestamp == pytest.approx(1_700_000_000.05)


def test_timestamps_never_go_backwards(tmp_path):
    fr = frames(2)
    with TlogWriter(tmp_path / "b.tlog") as w:
        w.write(2_000_000, fr[0])
        w.write(1_000_000, fr[1])
    raw = (tmp_path / "b.tlog").read_bytes()
    assert struct.unpack(">Q", raw[len(fr[0]) + 8:len(fr[0]) + 16])[0] == 2_000_000


def test_flushes_every_second_of_wall_time(tmp_path):
    now = [0.0]
    w = TlogWriter(tmp_path / "c.tlog", clock=lambda: now[0])
    fr = frames(10)
    for f in fr[:5]:
        w.write(1, f)
    assert os.path.getsize(tmp_path / "c.tlog") == 0  # still in the buffer
    now[0] = 1.0
    w.write(1, fr[5])
    assert os.path.getsize(tmp_path / "c.tlog") == w.bytes  # flushed (and fsync'ed)
    now[0] = 2.5
    w.maybe_flush()
    w.close()
    assert len(read_tlog(tmp_path / "c.tlog")) == 6


def test_fsync_runs_off_the_sending_thread(tmp_path, monkeypatch):
    """A periodic flush hands the buffer to the kernel in the caller and leaves the fsync
    (seconds on a busy disk) to the writer's own thread; close() fsyncs in the caller,
    after the last record, so nothing written is left unsynced."""
    import threading

    import harness.telemetry.tlog as tl

    calls, synced = [], threading.Event()
    real = os.fsync

    def fsync(fd):
        calls.append(threading.current_thread().name)
        real(fd)
        synced.set()
    monkeypatch.setattr(tl.os, "fsync", fsync)
    now = [0.0]
    w = TlogWriter(tmp_path / "d.tlog", clock=lambda: now[0])
    fr = frames(3)
    w.write(1, fr[0])
    now[0] = 1.0
    w.write(1, fr[1])  # the periodic flush
    assert os.path.getsize(tmp_path / "d.tlog") == w.bytes
    assert synced.wait(10.0)
    assert calls == ["tlog-fsync"]
    w.write(1, fr[2])
    w.close()
    assert calls[-1] == threading.current_thread().name and len(read_tlog(
        tmp_path / "d.tlog")) == 3
    assert not w._syncer.is_alive()


def test_a_truncated_last_record_does_not_break_readers(tmp_path):
    """A crash mid-write leaves a partial last record: every cut inside it still reads
    back all complete records, with pymavlink and with mavlogdump.py."""
    fr = frames(20)
    whole = write(tmp_path / "whole.tlog", fr).read_bytes()
    last = 8 + len(fr[-1])
    for cut in range(1, last):
        p = tmp_path / "cut.tlog"
        p.write_bytes(whole[:len(whole) - cut])
        assert len(read_tlog(p)) == 19, cut
    p.write_bytes(whole[:len(whole) - last // 2])
    r = subprocess.run([sys.executable, str(MAVLOGDUMP), str(p)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert sum("ATTITUDE" in line for line in r.stdout.splitlines()) == 19


def test_bad_path_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="--tlog .*folder"):
        TlogWriter(tmp_path)


def test_an_existing_tlog_is_refused_unless_overwrite_or_append(tmp_path):
    """Issue 15: --tlog onto an existing file overwrote it silently. The writer refuses an
    existing file by default (naming it), replaces it with mode 'overwrite' and adds to it
    with mode 'append' (the old records stay, readable, in front)."""
    fr = frames(4)
    p = write(tmp_path / "old.tlog", fr[:2])
    before = p.read_bytes()
    with pytest.raises(ValueError, match=r"--tlog .*old\.tlog.*exists.*--force.*--append"):
        TlogWriter(p)
    assert p.read_bytes() == before  # untouched
    with TlogWriter(p, mode="append") as w:
        w.write(1_800_000_000_000_000, fr[2])
    assert p.read_bytes()[:len(before)] == before and len(read_tlog(p)) == 3
    with TlogWriter(p, mode="overwrite") as w:
        w.write(1_800_000_000_000_000, fr[3])
    assert len(read_tlog(p)) == 1
    with pytest.raises(ValueError, match="mode"):
        TlogWriter(tmp_path / "x.tlog", mode="truncate")
