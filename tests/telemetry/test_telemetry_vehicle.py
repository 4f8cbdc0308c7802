"""The vehicle as a ground station sees it, over loopback while a replay plays: parameters,
commands and their ACKs, message intervals, the (empty) mission, FTP refusal; and the
robustness of the stream against closed ports, garbage, truncation and floods."""
from __future__ import annotations

import json
import time

import pytest
from mav_helpers import GroundStation, StreamProcess, StreamThread, free_udp_port
from pymavlink.dialects.v20 import ardupilotmega as mav

from harness.telemetry.gcs import FTP_HDR
from harness.telemetry.tlog import read_tlog


def cmd(command, *params, target=(1, 1)):
    p = list(params) + [0.0] * (7 - len(params))
    return mav.MAVLink_command_long_message(target[0], target[1], command, 0, *p)


def ack_for(gs, command, after_index):
    return gs.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command
                       and id(m) not in after_index, 5.0)


@pytest.fixture(scope="module")
def session(run_dir, tmp_path_factory):
    """The 60 s replay at half speed (120 s wall) in its own process, with a ground station
    talking to it; the last session test ends it (SIGINT, as Ctrl-C), so the replay
    outlasts the tests on a loaded machine instead of racing them (a 9 s and a 12 s
    session each once ended before the command test's last requests). Half speed also
    sends less per second beside the paced live stream of test_telemetry_live."""
    tmp = tmp_path_factory.mktemp("gcs")
    gs = GroundStation()
    st = StreamProcess(["stream", "--from", str(run_dir), "--to",
                        f"udpout:127.0.0.1:{gs.port}", "--speed", "0.5", "--quiet",
                        "--tlog", str(tmp / "g.tlog"), "--summary", str(tmp / "s.json")],
                       tmp / "stream.out")
    try:
        # (a new interpreter: its imports take seconds on a loaded machine)
        assert gs.wait_for(lambda m: m.get_type() == "HEARTBEAT", 120.0) is not None
        yield gs, st, tmp
    finally:
        st.interrupt()
        gs.close()


def test_parameters_are_listed_read_and_read_only(session):
    gs, _, _ = session
    gs.wait_for(lambda m: m.get_type() == "ATTITUDE", 60.0)
    gs.send(mav.MAVLink_param_request_list_message(1, 1))
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and len({p.param_index for p in
                                                gs.of("PARAM_VALUE")}) < 23:
        time.sleep(0.02)
    values = {p.param_id: p for p in gs.of("PARAM_VALUE")}
    assert {p.param_index for p in values.values()} == set(range(23))
    assert all(p.param_count == 23 for p in values.values())
    assert values["HRN_SEED"].param_value == 1.0
    assert values["HRN_IMU_CLASS"].param_value == 4.0  # tactical
    assert values["HRN_SCHEME"].param_value == 0.0  # free
    assert values["HRN_IMU_RATE_HZ"].param_value == 200.0
    assert values["RATE_ATTITUDE"].param_value == 20.0
    assert values["HRN_SPEED"].param_value == 0.5
    n = len(gs.of("PARAM_VALUE"))
    gs.send(mav.MAVLink_param_request_read_message(1, 1, b"HRN_GNSS_RATE_HZ", -1))
    gs.send(mav.MAVLink_param_request_read_message(1, 1, b"", 2))
    gs.send(mav.MAVLink_param_set_message(1, 1, b"HRN_SEED", 42.0, mav.MAV_PARAM_TYPE_INT32))
    gs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "read-only" in m.text, 5.0)
    time.sleep(0.3)
    later = gs.of("PARAM_VALUE")[n:]
    assert [(p.param_id, p.param_value) for p in later] == [
        ("HRN_GNSS_RATE_HZ", 1.0), ("HRN_SEED", 1.0), ("HRN_SEED", 1.0)]


def test_commands_are_acknowledged(session):
    gs, _, _ = session
    gs.wait_for(lambda m: m.get_type() == "ATTITUDE", 60.0)
    seen = {id(m) for m in gs.of("COMMAND_ACK")}
    gs.send(cmd(mav.MAV_CMD_NAV_TAKEOFF))
    a = ack_for(gs, mav.MAV_CMD_NAV_TAKEOFF, seen)
    assert a.result == mav.MAV_RESULT_UNSUPPORTED
    assert (a.target_system, a.target_component) == (255, 190)
    gs.send(cmd(mav.MAV_CMD_REQUEST_MESSAGE, 148))  # AUTOPILOT_VERSION once
    assert ack_for(gs, mav.MAV_CMD_REQUEST_MESSAGE, seen).result == mav.MAV_RESULT_ACCEPTED
    v = gs.wait_for(lambda m: m.get_type() == "AUTOPILOT_VERSION", 5.0)
    assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    gs.send(cmd(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1))
    assert ack_for(gs, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, seen).result == 0
    n_home = len(gs.of("HOME_POSITION"))
    gs.send(cmd(mav.MAV_CMD_GET_HOME_POSITION))
    assert ack_for(gs, mav.MAV_CMD_GET_HOME_POSITION, seen).result == 0
    time.sleep(0.2)
    assert len(gs.of("HOME_POSITION")) >= n_home + 1
    gs.send(cmd(mav.MAV_CMD_GET_MESSAGE_INTERVAL, 105))
    mi = gs.wait_for(lambda m: m.get_type() == "MESSAGE_INTERVAL", 5.0)
    assert (mi.message_id, mi.interval_us) == (105, 20000)  # HIGHRES_IMU at 50 Hz
    n_ver = len(gs.of("AUTOPILOT_VERSION"))
    gs.send(cmd(mav.MAV_CMD_REQUEST_MESSAGE, 424242))
    assert ack_for(gs, mav.MAV_CMD_REQUEST_MESSAGE,
                   seen | {id(m) for m in gs.of("COMMAND_ACK")}).result == \
        mav.MAV_RESULT_DENIED
    gs.send(cmd(mav.MAV_CMD_NAV_TAKEOFF, target=(7, 1)))  # another vehicle's: no answer
    time.sleep(0.3)
    assert len(gs.of("AUTOPILOT_VERSION")) == n_ver  # REQUEST_MESSAGE sends once
    assert sum(a.command == mav.MAV_CMD_NAV_TAKEOFF for a in gs.of("COMMAND_ACK")) == 1


def test_set_message_interval_changes_the_rate(session):
    gs, _, _ = session
    gs.wait_for(lambda m: m.get_type() == "ATTITUDE", 60.0)
    seen = {id(m) for m in gs.of("COMMAND_ACK")}
    gs.send(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 200000))  # ATTITUDE at 5 Hz
    assert ack_for(gs, mav.MAV_CMD_SET_MESSAGE_INTERVAL, seen).result == 0
    n0 = len(gs.of("ATTITUDE"))
    gs.send(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 108, -1))  # SIM_STATE off
    time.sleep(0.2)
    n_sim = len(gs.of("SIM_STATE"))
    time.sleep(3.0)  # 1.5 s of run time at half speed: 7 ATTITUDE at 5 Hz
    att = gs.of("ATTITUDE")[n0 + 1:]
    gaps = {b.time_boot_ms - a.time_boot_ms for a, b in zip(att, att[1:])}
    assert gaps == {200}, gaps
    assert len(gs.of("SIM_STATE")) == n_sim
    gs.send(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 0))  # back to the default 20 Hz
    time.sleep(1.0)  # 0.5 s of run time: 10 ATTITUDE
    att = gs.of("ATTITUDE")[-5:]
    assert {b.time_boot_ms - a.time_boot_ms for a, b in zip(att, att[1:])} == {50}


def test_empty_mission_ftp_refusal_and_timesync(session):
    gs, _, _ = session
    gs.send(mav.MAVLink_mission_request_list_message(1, 1, mav.MAV_MISSION_TYPE_MISSION))
    mc = gs.wait_for(lambda m: m.get_type() == "MISSION_COUNT", 5.0)
    assert mc.count == 0 and (mc.target_system, mc.target_component) == (255, 190)
    payload = list(FTP_HDR.pack(7, 0, 4, 5, 0, 0, 0, 0) + b"@PARAM" + bytes(251 - 18))
    gs.send(mav.MAVLink_file_transfer_protocol_message(0, 1, 1, payload))
    f = gs.wait_for(lambda m: m.get_type() == "FILE_TRANSFER_PROTOCOL", 5.0)
    seq, _, opcode, size, req, *_ = FTP_HDR.unpack(bytes(f.payload[:12]))
    assert (seq, opcode, size, req, f.payload[12]) == (8, 129, 1, 4, 10)  # NAK file-not-found
    gs.send(mav.MAVLink_timesync_message(0, 123456789))
    ts = gs.wait_for(lambda m: m.get_type() == "TIMESYNC", 5.0)
    assert ts.ts1 == 123456789 and ts.tc1 > 0


def test_session_tlog_holds_every_frame_sent(session):
    """Ended by SIGINT (exit 130) while it plays: the tlog holds every frame sent."""
    _, st, tmp = session
    assert st.interrupt() == 130, st.log.read_text()[-2000:]
    s = json.loads((tmp / "s.json").read_text())
    assert s["tlog_records"] == s["sent_total"] == len(read_tlog(tmp / "g.tlog"))
    assert s["received"]["COMMAND_LONG"] >= 10 and s["sent"]["PARAM_VALUE"] >= 25


def test_robust_to_closed_ports_garbage_truncation_and_floods(run_dir, tmp_path):
    """One link to a closed port (ICMP port unreachable -> ECONNREFUSED), one to a station
    that sends garbage, truncated and corrupted frames and floods requests: the run plays to
    the end on time and the tlog has every frame."""
    gs = GroundStation()
    closed = free_udp_port()
    st = StreamThread(["stream", "--from", str(run_dir), "--to", f"udpout:127.0.0.1:{closed}",
                       "--to", f"udpout:127.0.0.1:{gs.port}", "--speed", "10", "--unthrottled",
                       "--duration-s", "20", "--quiet", "--tlog", str(tmp_path / "r.tlog"),
                       "--summary", str(tmp_path / "s.json")])
    try:
        assert gs.wait_for(lambda m: m.get_type() == "ATTITUDE", 10.0) is not None
        tx = mav.MAVLink(None, 255, 190)
        good = mav.MAVLink_param_request_list_message(1, 1).pack(tx)
        ping = mav.MAVLink_command_long_message(1, 1, 520, 0, 1, 0, 0, 0, 0, 0, 0).pack(tx)
        bad_crc = bytearray(ping)
        bad_crc[-1] ^= 0xFF
        for junk in (b"\x00" * 40, bytes(range(256)), b"\xfd\x09", ping[:-5], bytes(bad_crc),
                     b"\xfe\x09\x00\xff\xbe" + bytes(20), ping[:7] + ping):
            gs.send_raw(junk)
        t0 = time.monotonic()
        for _ in range(3000):  # a flood: 3000 list requests and 3000 commands
            gs.send_raw(good)
            gs.send_raw(ping)
        flood_s = time.monotonic() - t0
        assert st.join() == 0
    finally:
        gs.close()
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["run_s"] == pytest.approx(20.0)
    assert s["wall_s"] == pytest.approx(2.0, abs=0.3 + flood_s)
    assert s["tlog_records"] == s["sent_total"] == len(read_tlog(tmp_path / "r.tlog"))
    assert s["sent"]["ATTITUDE"] == 401 and s["sent"]["HIGHRES_IMU"] == 1001  # nothing lost
    closed_link = s["links"][0]
    assert closed_link["send_errors"].get("ECONNREFUSED", 0) > 0
    rej = s["rejected"]
    assert rej.get("garbage", 0) >= 2 and rej.get("bad_crc", 0) >= 1
    assert rej.get("truncated", 0) >= 1
    assert s["received"]["PARAM_REQUEST_LIST"] > 100  # the flood was read...
    assert s["sent"]["PARAM_VALUE"] < 23 * 200  # ...but collapsed, not answered 3000 times


def test_udpin_answers_the_station_that_calls(run_dir, tmp_path):
    """`--to udpin:HOST:PORT`: nothing goes out until a station sends a valid frame; then the
    stream follows it (the frames before are still in the tlog)."""
    port = free_udp_port()
    gs = GroundStation()
    st = StreamThread(["stream", "--from", str(run_dir), "--to", f"udpin:127.0.0.1:{port}",
                       "--speed", "10", "--unthrottled", "--duration-s", "10", "--quiet", "--tlog",
                       str(tmp_path / "u.tlog"), "--summary", str(tmp_path / "s.json")])
    try:
        time.sleep(0.5)
        gs.vehicle_addr = ("127.0.0.1", port)
        gs.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID,
                                              0, 0, 0, 3))
        assert gs.wait_for(lambda m: m.get_type() == "ATTITUDE", 5.0) is not None
        assert st.join() == 0
    finally:
        gs.close()
    s = json.loads((tmp_path / "s.json").read_text())
    link = s["links"][0]
    assert link["no_peer"] > 0 and link["datagrams"] > 0
    assert link["no_peer"] + link["datagrams"] == s["sent_total"] == s["tlog_records"]
    assert len(gs.msgs) == link["datagrams"]
