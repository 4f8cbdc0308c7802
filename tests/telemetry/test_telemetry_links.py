"""Issue 15, the ground-station side: rates are per link (one station cannot silence the
others), HEARTBEAT cannot be disabled, rate changes come back as PARAM_VALUE, the boot-time
rate table is the one applied after boot, EXTENDED_SYS_STATE / MISSION_SET_CURRENT / PING."""
from __future__ import annotations

import time
from pathlib import Path

import pytest
from mav_helpers import GroundStation, StreamThread
from pymavlink.dialects.v20 import ardupilotmega as mav

from harness.cli import main
from harness.telemetry import messages as m
from harness.telemetry.gcs import Responder
from harness.telemetry.params import ParamTable
from harness.telemetry.streams import StreamSet
from harness.telemetry.timeline import RunInfo

PROFILE = Path(__file__).parents[1] / "flight" / "profiles" / "level_short.toml"
INFO = RunInfo("p", "c172x", "tactical", "free", 1, 100.0, 1.0, 100.0)


def cmd(command, *params, target=(1, 1)):
    p = list(params) + [0.0] * (7 - len(params))
    return mav.MAVLink_command_long_message(target[0], target[1], command, 0, *p)


def _frame(msg, sysid=255, compid=190):
    """``msg`` as a ground station's frame would decode (source ids set)."""
    tx = mav.MAVLink(None, sysid, compid)
    return mav.MAVLink(None).decode(bytearray(msg.pack(tx)))


def responder() -> tuple[Responder, StreamSet]:
    s = StreamSet(gnss_rate_hz=INFO.gnss_rate_hz, nav_rate_hz=INFO.imu_rate_hz)
    return Responder(ParamTable(INFO, s, 1.0, None), s), s


def test_heartbeat_cannot_be_disabled_or_slowed():
    """Off (-1) or slower than 1 Hz is DENIED and changes nothing; faster is accepted;
    ``--rate HEARTBEAT=0`` (or 0.5) is bad input (exit 2)."""
    r, s = responder()
    for interval_us in (-1, 2_000_000, 1e7):
        reply = r.handle(_frame(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, interval_us)))
        assert reply.messages[0].result == mav.MAV_RESULT_DENIED, interval_us
        assert s.rate_hz("HEARTBEAT") == 1.0
    reply = r.handle(_frame(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 500_000)))
    assert reply.messages[0].result == mav.MAV_RESULT_ACCEPTED
    assert s.rate_hz("HEARTBEAT") == 2.0
    for bad in ("HEARTBEAT=0", "heartbeat=0.5"):
        assert main(["stream", str(PROFILE), "--rate", bad, "--quiet"]) == 2


def test_a_rate_change_is_answered_with_the_parameter_value():
    r, s = responder()
    reply = r.handle(_frame(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 200_000)))
    ack, pv = reply.messages
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert pv.get_type() == "PARAM_VALUE" and pv.param_id == "RATE_ATTITUDE"
    assert pv.param_value == pytest.approx(5.0) and pv.param_count == len(r.params)
    reply = r.handle(_frame(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1)))
    assert reply.messages[1].param_value == 0.0
    reply = r.handle(_frame(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 424242, 1000)))
    assert [x.get_type() for x in reply.messages] == ["COMMAND_ACK"]  # DENIED: no change


def test_rate_gps_raw_is_the_gnss_rate_during_boot_and_the_cap_is_known():
    """Before the run is computed: RATE_GPS_RAW = the GNSS rate (it read -1); a request
    faster than the navigation rate is capped at once, so what a station reads during boot
    is what plays after (SCALED_PRESSURE at 1 kHz asked, 100 Hz reported and played)."""
    r, s = responder()
    i = r.params.index("RATE_GPS_RAW")
    msg = _frame(mav.MAVLink_param_request_read_message(1, 1, b"RATE_GPS_RAW", -1))
    assert r.handle(msg).messages[0].param_value == 1.0 and i >= 0
    r.handle(_frame(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 29, 1000)))
    assert s.get_interval_us(29) == 10_000  # the 100 Hz navigation rate
    s2 = StreamSet({"ATTITUDE": 500.0}, nav_rate_hz=100.0)
    assert s2.rate_hz("ATTITUDE") == 100.0


def test_mission_set_current_and_ping_are_answered():
    r, _ = responder()
    out = r.handle(_frame(mav.MAVLink_mission_set_current_message(1, 1, 3))).messages
    kinds = [x.get_type() for x in out]
    assert kinds == ["STATUSTEXT", "MISSION_CURRENT"]
    assert out[1].seq == 0 and out[1].total == 0
    assert out[1].mission_state == mav.MISSION_STATE_NO_MISSION
    out = r.handle(_frame(cmd(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 3))).messages
    assert out[0].result == mav.MAV_RESULT_FAILED and out[1].get_type() == "MISSION_CURRENT"
    ping = r.handle(_frame(mav.MAVLink_ping_message(123456789, 42, 0, 0), 250, 1))
    (p,) = ping.messages
    assert (p.time_usec, p.seq, p.target_system, p.target_component) == (123456789, 42, 250, 1)
    answer = r.handle(_frame(mav.MAVLink_ping_message(1, 2, 1, 1)))
    assert not answer.handled and not answer.messages  # someone's answer, not a request


def test_extended_sys_state_landed_state_from_the_truth():
    on = mav.MAVLink_extended_sys_state_message.unpacker
    assert on  # the dialect has it
    tx = mav.MAVLink(None, 1, 1)
    for ground, state in ((True, mav.MAV_LANDED_STATE_ON_GROUND),
                          (False, mav.MAV_LANDED_STATE_IN_AIR)):
        msg = m.extended_sys_state({"on_ground": ground})
        back = mav.MAVLink(None).decode(bytearray(msg.pack(tx)))
        assert back.landed_state == state
        assert back.vtol_state == mav.MAV_VTOL_STATE_UNDEFINED


def test_extended_sys_state_follows_a_runway_takeoff(run_frames):
    """A truth on the ground for its first 10 s (a runway phase) then airborne: the stream's
    EXTENDED_SYS_STATE says ON_GROUND up to 10 s and IN_AIR after."""
    from harness.telemetry.streams import BY_NAME
    from harness.telemetry.timeline import Timeline

    truth = run_frames["truth"].copy()
    truth["on_ground"] = truth.index < 10.0
    tl = Timeline(run_frames["nav"], truth, run_frames["imu"], run_frames["gnss"], INFO)
    states = {t: BY_NAME["EXTENDED_SYS_STATE"].build(tl.epoch(t), None).landed_state
              for t in (0.0, 9.99, 10.0, 30.0)}
    assert states == {0.0: 1, 9.99: 1, 10.0: 2, 30.0: 2}


def test_one_station_cannot_silence_another(run_dir):
    """Two stations on one stream: A turns ATTITUDE off and tries to turn HEARTBEAT off
    (DENIED); B still gets both at their rates, and only A hears of its change."""
    a, b = GroundStation(sysid=255), GroundStation(sysid=254)
    st = StreamThread(["stream", "--from", str(run_dir), "--to", f"udpout:127.0.0.1:{a.port}",
                       "--to", f"udpout:127.0.0.1:{b.port}", "--speed", "5", "--unthrottled",
                       "--duration-s",
                       "30", "--quiet"])
    try:
        assert a.wait_for(lambda x: x.get_type() == "ATTITUDE", 15.0) is not None
        a.send(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1))
        a.send(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, -1))
        assert a.wait_for(lambda x: x.get_type() == "PARAM_VALUE"
                          and x.param_id == "RATE_ATTITUDE", 5.0).param_value == 0.0
        time.sleep(0.3)
        n_a, n_b = len(a.of("ATTITUDE")), len(b.of("ATTITUDE"))
        hb_a, hb_b = len(a.of("HEARTBEAT")), len(b.of("HEARTBEAT"))
        time.sleep(1.2)  # 6 s of run time at 5x
        assert len(a.of("ATTITUDE")) == n_a  # A: off
        assert len(b.of("ATTITUDE")) - n_b >= 100  # B: 20 Hz x 6 s = 120 (minus slack)
        assert len(a.of("HEARTBEAT")) - hb_a >= 4 and len(b.of("HEARTBEAT")) - hb_b >= 4
        acks = [x for x in a.of("COMMAND_ACK") if x.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL]
        assert sorted(x.result for x in acks) == [mav.MAV_RESULT_ACCEPTED,
                                                  mav.MAV_RESULT_DENIED]
        assert not b.of("PARAM_VALUE") and not b.of("COMMAND_ACK")
        b.send(mav.MAVLink_param_request_read_message(1, 1, b"RATE_ATTITUDE", -1))
        assert b.wait_for(lambda x: x.get_type() == "PARAM_VALUE", 5.0).param_value == 20.0
        assert st.join() == 0
    finally:
        a.close()
        b.close()


def test_rates_set_during_boot_are_the_ones_played(tmp_path):
    """While the run is still being computed (MAV_STATE_BOOT): SCALED_PRESSURE asked at
    1 kHz and SYSTEM_TIME at 4 Hz, RATE_GPS_RAW read. Boot answers: interval 10 ms (the
    100 Hz navigation rate, it said 1 ms before), GPS rate 1 Hz (it said -1); after boot
    exactly those rates play."""
    gs = GroundStation()
    st = StreamThread(["stream", str(PROFILE), "--to", f"udpout:127.0.0.1:{gs.port}",
                       "--speed", "5", "--unthrottled", "--duration-s", "6", "--quiet"])
    try:
        hb = gs.wait_for(lambda x: x.get_type() == "HEARTBEAT", 15.0)
        assert hb is not None and hb.system_status == mav.MAV_STATE_BOOT
        gs.send(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 29, 1000))
        gs.send(cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 2, 250_000))
        gs.send(cmd(mav.MAV_CMD_GET_MESSAGE_INTERVAL, 29))
        gs.send(mav.MAVLink_param_request_read_message(1, 1, b"RATE_GPS_RAW", -1))
        mi = gs.wait_for(lambda x: x.get_type() == "MESSAGE_INTERVAL", 5.0)
        gps = gs.wait_for(lambda x: x.get_type() == "PARAM_VALUE"
                          and x.param_id == "RATE_GPS_RAW", 5.0)
        booting = not gs.of("ATTITUDE")
        assert st.join() == 0
    finally:
        gs.close()
    assert booting, "the requests must be answered before the timeline starts"
    assert mi.interval_us == 10_000 and gps.param_value == 1.0
    sp = [x.time_boot_ms for x in gs.of("SCALED_PRESSURE")]
    ss = [x.time_boot_ms for x in gs.of("SYSTEM_TIME")]
    assert {b - a for a, b in zip(sp, sp[1:])} == {10}
    assert {b - a for a, b in zip(ss, ss[1:])} == {250}
