"""`harness stream --scheme deep` (issue 13: deep is available in `stream` like the others),
driven through the CLI: it builds the tracking receiver itself, streams, and what it sends
is the deep solution, the same numbers `harness fly --scheme deep` writes to nav.parquet
(same profile, same seed: deterministic). Issue 15: it streams live (the causal tracking
receiver and the deep filter in lock step with the flight, harness/sensors/
tracking_stream.py), not from a run computed before streaming."""
from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

PROFILE = Path(__file__).parents[1] / "flight" / "profiles" / "level_short.toml"
DURATION_S = 20.0
IMU_RATE_HZ = 100  # given to both (their defaults differ: fly 200 Hz, stream 100 Hz)


def _cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


def _tlog_messages(path: Path, kind: str) -> list:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    try:
        while (m := conn.recv_msg()) is not None:
            if m.get_type() == kind:
                out.append(m)
    finally:
        conn.close()
    return out


@pytest.fixture(scope="module")
def deep_stream(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stream_deep")
    fly = _cli("fly", PROFILE, "--scheme", "deep", "--imu", "tactical", "--imu-rate-hz",
               IMU_RATE_HZ, "--quiet", "--out", tmp / "run")
    assert fly.returncode == 0, fly.stderr[-3000:]
    # a receiving socket that is never read: the datagrams land in its buffer (or are
    # dropped by the kernel), the vehicle's sends never fail; the tlog has every frame
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    try:
        r = _cli("stream", PROFILE, "--scheme", "deep", "--imu", "tactical", "--imu-rate-hz",
                 IMU_RATE_HZ,
                 "--to", f"udpout:127.0.0.1:{rx.getsockname()[1]}", "--speed", "max",
                 "--unthrottled", "--duration-s", DURATION_S, "--tlog", tmp / "deep.tlog",
                 "--summary", tmp / "summary.json", "--quiet")
    finally:
        rx.close()
    return r, pd.read_parquet(tmp / "run" / "nav.parquet"), tmp / "deep.tlog"


def test_stream_scheme_deep_sends_the_deep_solution(deep_stream):
    r, nav, tlog = deep_stream
    assert r.returncode == 0, r.stderr[-3000:]
    assert "computing the run before streaming" not in r.stderr
    assert json.loads((tlog.parent / "summary.json").read_text())["mode"] == "live"
    gpi = _tlog_messages(tlog, "GLOBAL_POSITION_INT")
    # 10 Hz over the first 20 s (inclusive of both ends, a frame or two of slack for the
    # stream's start and end scheduling)
    assert abs(len(gpi) - (10 * DURATION_S + 1)) <= 2, len(gpi)
    t_nav = nav.index.to_numpy()
    lat, lon = np.degrees(nav.lat_rad.to_numpy()), np.degrees(nav.lon_rad.to_numpy())
    for g in gpi:
        i = int(np.argmin(np.abs(t_nav - g.time_boot_ms / 1000.0)))
        assert abs(t_nav[i] - g.time_boot_ms / 1000.0) < 1e-6
        # MAVLink carries degE7 integers: the deep run's value to half a unit
        assert abs(g.lat * 1e-7 - lat[i]) <= 0.5e-7 + 1e-12
        assert abs(g.lon * 1e-7 - lon[i]) <= 0.5e-7 + 1e-12
    # the solution streamed is a filtered one: GNSS fixes arrive (GPS_RAW_INT at 1 Hz)
    assert len(_tlog_messages(tlog, "GPS_RAW_INT")) >= DURATION_S - 2
    assert math.isfinite(nav.lat_rad.iloc[-1])


def test_stream_rejects_an_unknown_scheme_with_exit_2(tmp_path):
    r = _cli("stream", PROFILE, "--scheme", "deeep", "--speed", "max", "--quiet",
             "--tlog", tmp_path / "x.tlog")
    assert r.returncode == 2
    assert "deeep" in r.stderr and "deep" in r.stderr
    assert not (tmp_path / "x.tlog").exists()
