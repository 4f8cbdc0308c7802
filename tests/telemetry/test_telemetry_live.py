"""The acceptance run: `harness stream PROFILE --speed 1` for a 60 s flight, with a real
ground station (MAVProxy, headless, `--non-interactive`) and a pymavlink receiver attached.

One 60 s stream serves all the tests of this module: pacing against the wall clock, MAVProxy
detecting vehicle 1:1, downloading the parameters and seeing the position, the tlog holding
every frame. It is started in the background by tests/telemetry/conftest.py with the first
telemetry test (these tests run last and wait for it). Marked `gcs` (needs MAVProxy, a test
dependency); not `slow`, so the default suite and CI's `make test` run it.
"""
from __future__ import annotations

import re

import pytest

from harness.telemetry.tlog import read_tlog

pytestmark = pytest.mark.gcs


@pytest.fixture(scope="module")
def live(live_run):
    res = live_run.finish()
    assert res["rc"] == 0, res["stream_out"][-3000:]
    print(res["stream_out"])
    return res


def test_pacing_60_s_at_speed_1(live):
    """The stream's 60 s of flight take 60 s of wall time at the receiver (within 0.5 s),
    with no message far from its absolute deadline; the first HEARTBEAT goes out while the
    flight is still being computed. Arrival times are the kernel's receive timestamps,
    carried to the monotonic clock the stream paces on (a wall-clock step during the run,
    NTP or a suspended machine, once made a 60.0 s stream span 112 s at the receiver).
    The stream's waits for its live pipeline are reported beside it (summary
    ``producer_waits``; a wait is not lateness by itself: the sender asks for the next fix
    up to a second ahead), and a stall shows in the deviation: the events after it go out
    late."""
    gs, s = live["gs"], live["summary"]
    att = [(t, m) for t, m in gs.msgs if m.get_type() == "ATTITUDE"]
    assert att[0][1].time_boot_ms == 0 and att[-1][1].time_boot_ms == 60000
    span = att[-1][0] - att[0][0]
    dev = max(abs((t - att[0][0]) - m.time_boot_ms / 1000) for t, m in att)
    waits = s.get("producer_waits", {})
    report = (f"receiver span {span:.4f} s for 60 s of run time; worst deviation from the "
              f"absolute schedule {dev * 1e3:.1f} ms; stream says wall {s['wall_s']:.4f} s, "
              f"max late {s['max_late_s'] * 1e3:.1f} ms (run time {s.get('max_late_at_s')} s); "
              f"receiver wall-clock jump {gs.clock_jump_s:.3f} s; the stream waited for "
              f"its pipeline {waits}")
    print(report)
    assert abs(span - 60.0) < 0.5, report
    assert abs(s["wall_s"] - 60.0) < 0.5, report
    assert dev < 0.25, report
    first_hb = next(t for t, m in gs.msgs if m.get_type() == "HEARTBEAT")
    boot = [m for _, m in gs.msgs if m.get_type() == "HEARTBEAT" and m.system_status == 1]
    print(f"first HEARTBEAT {first_hb - live['t_launch']:.2f} s after launch, timeline "
          f"started {att[0][0] - live['t_launch']:.2f} s after launch")
    # the order is the property (heartbeats while the flight is computed); how many seconds
    # Python and JSBSim take to start is machine speed, reported above, not asserted
    assert boot and first_hb < att[0][0]
    # how long the process takes to exit after its last message is reported, not asserted
    # (in full-suite runs about 12 s, alone about 0.2 s: the live pipeline's shutdown)
    print(f"exit {live['t_exit'] - att[-1][0]:.2f} s after the last ATTITUDE")


def test_mavproxy_detects_downloads_parameters_and_sees_position(live):
    out = live["mavproxy"]
    assert "Detected vehicle 1:1" in out, out[-3000:]
    assert "Received 23 parameters" in out, out[-3000:]
    parm = (live["state"] / "mav.parm").read_text()
    values = dict(line.split()[:2] for line in parm.splitlines() if line.strip())
    assert float(values["HRN_SEED"]) == 1 and float(values["HRN_IMU_CLASS"]) == 4
    assert float(values["HRN_SPEED"]) == 1 and float(values["RATE_ATTITUDE"]) == 20
    seen = [tuple(int(x) for x in g) for g in re.findall(
        r"< GLOBAL_POSITION_INT \{time_boot_ms : (\d+), lat : (-?\d+), lon : (-?\d+)", out)]
    sent = {(m.time_boot_ms, m.lat, m.lon) for m in read_tlog(live["tlog"])
            if m.get_type() == "GLOBAL_POSITION_INT"}
    print(f"MAVProxy printed {len(seen)} of {len(sent)} GLOBAL_POSITION_INT")
    assert len(seen) > 0.9 * len(sent) and set(seen) <= sent
    assert all(abs(lat - 450000000) < 100000 for _, lat, _ in seen)  # level_short: 45 N, 6 E


def test_tlog_and_receiver_hold_every_frame(live):
    s, gs = live["summary"], live["gs"]
    assert s["tlog_records"] == s["sent_total"] == len(read_tlog(live["tlog"]))
    to_gs = s["links"][1]
    assert to_gs["datagrams"] == len(gs.msgs) and not gs.bad
    assert s["send_errors"] == 0
    assert s["received"].get("PARAM_REQUEST_LIST", 0) >= 1  # MAVProxy's, answered
    assert s["sent"]["PARAM_VALUE"] >= 23
