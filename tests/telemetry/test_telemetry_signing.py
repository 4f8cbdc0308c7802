"""MAVLink 2 signing: a keyed ground station verifies every frame and rejects forgeries; the
vehicle ignores unsigned and badly signed commands."""
from __future__ import annotations

import hashlib
import json
import time

import pytest
from mav_helpers import GroundStation, StreamThread
from pymavlink.dialects.v20 import ardupilotmega as mav

from harness.telemetry.link import load_signing_key

PASSPHRASE = "flight test 2024"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()


def request_version():
    return mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0,
                                            0, 0, 0)


def acks(gs):
    return [m for m in gs.of("COMMAND_ACK") if m.command == mav.MAV_CMD_REQUEST_MESSAGE]


def test_key_file_forms(tmp_path):
    (tmp_path / "pass").write_text(PASSPHRASE + "\n")
    assert load_signing_key(tmp_path / "pass") == KEY  # MAVProxy's `signing setup PASSPHRASE`
    (tmp_path / "hex").write_text(KEY.hex())
    assert load_signing_key(tmp_path / "hex") == KEY
    (tmp_path / "raw").write_bytes(b"\xff" + KEY[1:])
    assert load_signing_key(tmp_path / "raw") == b"\xff" + KEY[1:]
    (tmp_path / "empty").write_text("  \n")
    with pytest.raises(ValueError, match="empty"):
        load_signing_key(tmp_path / "empty")


def test_signed_stream_and_forged_commands(run_dir, tmp_path):
    (tmp_path / "key").write_text(PASSPHRASE)
    gs = GroundStation(key=KEY)
    st = StreamThread(["stream", "--from", str(run_dir), "--to", f"udpout:127.0.0.1:{gs.port}",
                       "--speed", "10", "--unthrottled", "--duration-s", "20", "--quiet",
                       "--signing-key-file",
                       str(tmp_path / "key"), "--summary", str(tmp_path / "s.json")])
    try:
        assert gs.wait_for(lambda m: m.get_type() == "ATTITUDE", 10.0) is not None
        # a forged, unsigned command: the vehicle must not act on it
        gs.send(request_version(), signed=False)
        time.sleep(0.5)
        assert acks(gs) == []
        # signed with another key: rejected too
        other = mav.MAVLink(None, 255, 190)
        other.signing.secret_key, other.signing.sign_outgoing = bytes(32), True
        other.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        gs.send_raw(request_version().pack(other))
        time.sleep(0.5)
        assert acks(gs) == []
        # properly signed: accepted
        gs.send(request_version(), signed=True)
        assert gs.wait_for(lambda m: m.get_type() == "COMMAND_ACK", 5.0).result == 0
        assert st.join() == 0
    finally:
        gs.close()
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["signing"] is True
    assert s["rejected"].get("unsigned") == 1 and s["rejected"].get("bad_signature") == 1
    assert s["received"].get("COMMAND_LONG") == 1
    # every frame the keyed station got carried a valid signature
    assert not gs.bad
    assert len(gs.msgs) == s["sent_total"]
    assert all(m.get_signed() for _, m in gs.msgs)
    assert gs.rx.signing.goodsig_count == s["sent_total"]


def test_keyed_receiver_rejects_an_unsigned_forged_command_long():
    """What a keyed ground station does with forged traffic (pymavlink's signing check, as
    used by the tests' receiver and by MAVProxy)."""
    rx = mav.MAVLink(None)
    rx.robust_parsing = True
    rx.signing.secret_key = KEY
    forger = mav.MAVLink(None, 1, 1)  # pretends to be the vehicle, has no key
    forged = request_version().pack(forger)
    out = rx.parse_buffer(forged)
    assert [m.get_type() for m in out] == ["BAD_DATA"] and "signature" in out[0].reason
    signer = mav.MAVLink(None, 1, 1)
    signer.signing.secret_key, signer.signing.sign_outgoing = KEY, True
    signer.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    ok = rx.parse_buffer(request_version().pack(signer))
    assert [m.get_type() for m in ok] == ["COMMAND_LONG"] and ok[0].get_signed()
