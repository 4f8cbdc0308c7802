"""Issue 15: how long a ground station waits for the first position. `harness stream
PROFILE` to MAVProxy: the time from launch to MAVProxy printing the first
GLOBAL_POSITION_INT is measured and reported (asserted: it arrives, not how fast). The
stream is live (flight, sensors and navigation advance with it), so the wait does not
grow with the profile's length: cruise_1h (an hour) is slow only for MAVProxy's start-up
and the imports; the 60 s profile runs in the default suite."""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest
from mav_helpers import _die_with_parent, free_udp_port



def test_bench_stream_stage_reports_first_position_and_peak_memory(tmp_path):
    """`harness bench --stage stream --quick`: the 60 s profile streamed from launch; the
    line carries the time to the first GLOBAL_POSITION_INT and the stream's peak RSS (the
    numbers are the machine's; only their presence and order are checked)."""
    r = subprocess.run([sys.executable, "-m", "harness.bench", "--stage", "stream", "--quick",
                        "--cache", str(tmp_path)], capture_output=True, text=True, timeout=300)
    line = json.loads(r.stdout.strip().splitlines()[-1])
    assert "error" not in line, line
    print(line)
    assert 0 < line["stream_first_position_s"] < line["wall_s"]
    assert line["stream_peak_rss_mb"] > 50  # an interpreter with numpy, pandas and JSBSim
    assert line["stream_loose_first_position_s"] > 0  # the loose filter streams live too


def _stop(proc) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _first_position_in_mavproxy(tmp_path, profile: str) -> tuple[float | None, dict, str]:
    """Launch `harness stream PROFILE` (3 s, real time) at a running MAVProxy; the seconds
    from launch to MAVProxy's first GLOBAL_POSITION_INT line, the stream's summary and
    MAVProxy's output."""
    port = free_udp_port()
    mp_out = tmp_path / "mavproxy.out"
    with open(mp_out, "w") as fh:
        mp = subprocess.Popen(
            [sys.executable, "-u", "-m", "MAVProxy.mavproxy", "--master",
             f"udpin:127.0.0.1:{port}", "--non-interactive", "--state-basedir",
             str(tmp_path / "mp"), "--cmd", "watch GLOBAL_POSITION_INT"],
            stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT, cwd=tmp_path,
            preexec_fn=_die_with_parent)
    stream, first, rc = None, None, None
    try:
        time.sleep(3.0)  # MAVProxy's own start-up, before the clock starts
        t_launch = time.monotonic()
        stream = subprocess.Popen(
            [sys.executable, "-m", "harness.cli", "stream", profile, "--imu", "tactical",
             "--scheme", "free", "--speed", "1", "--duration-s", "3", "--quiet", "--to",
             f"udpout:127.0.0.1:{port}", "--summary", str(tmp_path / "s.json")],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            cwd=tmp_path, preexec_fn=_die_with_parent)
        while first is None and time.monotonic() - t_launch < 900:
            if "< GLOBAL_POSITION_INT" in mp_out.read_text(errors="replace"):
                first = time.monotonic() - t_launch
                break
            if stream.poll() is not None and stream.returncode != 0:
                break
            time.sleep(0.05)
        rc = stream.wait(900)
    finally:
        if stream is not None:
            _stop(stream)
        _stop(mp)
    assert rc == 0, stream.stdout.read().decode()[-2000:]
    return first, json.loads((tmp_path / "s.json").read_text()), mp_out.read_text(
        errors="replace")


def test_first_position_reaches_mavproxy_60_s_profile(tmp_path):
    from conftest import PROFILE

    first, s, out = _first_position_in_mavproxy(tmp_path, str(PROFILE))
    print(f"level_short: first GLOBAL_POSITION_INT in MAVProxy {first} s after launch "
          f"({s['mode']}; stream sent {s['sent'].get('GLOBAL_POSITION_INT')} positions)")
    assert first is not None, "MAVProxy never printed a GLOBAL_POSITION_INT"
    assert s["mode"] == "live" and s["sent"]["GLOBAL_POSITION_INT"] == 31  # 3 s at 10 Hz
    assert "Detected vehicle 1:1" in out


@pytest.mark.slow  # (not `gcs`: that would start the 60 s live run beside it)
def test_cruise_1h_first_position_reaches_mavproxy(tmp_path):
    first, s, out = _first_position_in_mavproxy(tmp_path, "cruise_1h")
    print(f"cruise_1h: first GLOBAL_POSITION_INT in MAVProxy {first} s after launch "
          f"({s['mode']}; stream sent {s['sent'].get('GLOBAL_POSITION_INT')} positions)")
    assert first is not None, "MAVProxy never printed a GLOBAL_POSITION_INT"
    assert s["mode"] == "live"
    assert "Detected vehicle 1:1" in out
