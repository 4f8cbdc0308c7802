"""Answers to what a ground station sends: a pure function of the request and the vehicle's
state (parameters, stream rates, current epoch) to the reply messages.

Handled: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET (read-only: the unchanged
value comes back), COMMAND_LONG and COMMAND_INT (SET/GET_MESSAGE_INTERVAL,
REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION are ACCEPTED; anything
else is UNSUPPORTED), the mission protocol (always an empty mission, uploads denied),
MAVLink FTP (no files: every open/list is NAK'ed, so a ground station falls back to the
parameter protocol at once), TIMESYNC, PING. REQUEST_DATA_STREAM (deprecated) is ignored.

Stream rates are per link: ``handle(msg, streams)`` is given the rate table of the link the
request came on; a rate change is answered with the ACK and the changed RATE_* parameter's
PARAM_VALUE (unsolicited, as the parameter protocol asks of a vehicle whose parameter
changed), on that link only: the other stations' rates did not change.
"""
from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

from harness.telemetry import messages as m
from harness.telemetry.params import ParamTable
from harness.telemetry.streams import BY_ID, StreamSet

SUPPORTED_COMMANDS = (mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_GET_MESSAGE_INTERVAL,
                      mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                      mav.MAV_CMD_GET_HOME_POSITION, mav.MAV_CMD_DO_SET_MISSION_CURRENT)
MESSAGE_INTERVAL_ID = 244
AUTOPILOT_VERSION_ID = 148
# MAVLink FTP (https://mavlink.io/en/services/ftp.html): header <HBBBBBBI, payload 251 bytes
FTP_HDR = struct.Struct("<HBBBBBBI")
FTP_ACK, FTP_NAK = 128, 129
FTP_TERMINATE, FTP_RESET = 1, 2
FTP_ERR_UNKNOWN_COMMAND, FTP_ERR_FILE_NOT_FOUND = 7, 10
FTP_FILE_OPS = (3, 4, 6, 8, 9, 10, 11, 13, 14, 16)  # list, open, create, remove, ..., crc


@dataclass
class Reply:
    """Messages to send back to the requester; ``param_list`` = send the whole table."""

    messages: list = field(default_factory=list)
    param_list: bool = False
    handled: bool = True


class Responder:
    def __init__(self, params: ParamTable, streams: StreamSet,
                 sysid: int = m.SYSTEM_ID, compid: int = m.COMPONENT_ID):
        self.params, self.streams = params, streams
        self.sysid, self.compid = sysid, compid
        self.t_now = 0.0  # run time of the vehicle, for interval anchors
        self._cur = streams  # the rate table of the link being answered

    def for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, self.compid)

    def handle(self, msg, streams: StreamSet | None = None) -> Reply:
        """The reply to ``msg``; ``streams``: the rate table of the link it came on."""
        self._cur = streams or self.streams
        kind = msg.get_type()
        fn = getattr(self, "_" + kind.lower(), None)
        if fn is None:
            return Reply(handled=False)
        if not self.for_us(msg):
            return Reply(handled=False)
        return fn(msg)

    # ------------------------------------------------------------ parameters
    def _param_request_list(self, msg) -> Reply:
        return Reply(param_list=True)

    def _param_request_read(self, msg) -> Reply:
        i = msg.param_index
        if i < 0 or i >= len(self.params):
            i = self.params.index(_text(msg.param_id))
        if i < 0:
            return Reply(handled=False)  # unknown parameter: no answer (MAVLink param protocol)
        return Reply([self.params.value_message(i, self._cur)])

    def _param_set(self, msg) -> Reply:
        name = _text(msg.param_id)
        i = self.params.index(name)
        if i < 0:
            return Reply(handled=False)
        return Reply([m.statustext(f"{name} is read-only", mav.MAV_SEVERITY_WARNING),
                      self.params.value_message(i, self._cur)])

    # ------------------------------------------------------------ commands
    def _command_long(self, msg) -> Reply:
        return self._command(msg, msg.command, (msg.param1, msg.param2, msg.param3,
                                                msg.param4))

    def _command_int(self, msg) -> Reply:
        return self._command(msg, msg.command, (msg.param1, msg.param2, msg.param3,
                                                msg.param4))

    def _ack(self, msg, command: int, result: int):
        return mav.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                               msg.get_srcComponent())

    def _command(self, msg, command: int, p) -> Reply:
        if command not in SUPPORTED_COMMANDS:
            return Reply([self._ack(msg, command, mav.MAV_RESULT_UNSUPPORTED)])
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(msg, command, int(p[0]), float(p[1]))
        if command == mav.MAV_CMD_DO_SET_MISSION_CURRENT:  # no mission item to make current
            return Reply([self._ack(msg, command, mav.MAV_RESULT_FAILED), m.mission_current()])
        if command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            return self._with_ack(msg, command, self._interval_message(int(p[0])))
        if command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._with_ack(msg, command, m.autopilot_version())
        if command == mav.MAV_CMD_GET_HOME_POSITION:
            return self._with_ack(msg, command, self._one("HOME_POSITION"))
        return self._request_message(msg, command, int(p[0]), p[1])

    def _set_interval(self, msg, command: int, msg_id: int, interval_us: float) -> Reply:
        result = self._cur.set_interval(msg_id, interval_us, self.t_now)
        out = [self._ack(msg, command, result)]
        if result == mav.MAV_RESULT_ACCEPTED:
            out.append(self.params.value_message(self.params.rate_index(BY_ID[msg_id].name),
                                                 self._cur))
        return Reply(out)

    def _with_ack(self, msg, command: int, out) -> Reply:
        if out is None:
            return Reply([self._ack(msg, command, mav.MAV_RESULT_TEMPORARILY_REJECTED)])
        return Reply([self._ack(msg, command, mav.MAV_RESULT_ACCEPTED), out])

    def _interval_message(self, msg_id: int):
        return mav.MAVLink_message_interval_message(msg_id & 0xFFFF,
                                                    self._cur.get_interval_us(msg_id))

    def _one(self, name: str):
        return self._cur.build(name) if self._cur.epoch is not None else None

    def _request_message(self, msg, command: int, msg_id: int, param2: float) -> Reply:
        """MAV_CMD_REQUEST_MESSAGE: param1 = message id, sent once after the ACK."""
        if msg_id == AUTOPILOT_VERSION_ID:
            return self._with_ack(msg, command, m.autopilot_version())
        if msg_id == MESSAGE_INTERVAL_ID:
            return self._with_ack(msg, command, self._interval_message(int(param2)))
        d = BY_ID.get(msg_id)
        if d is None:
            return Reply([self._ack(msg, command, mav.MAV_RESULT_DENIED)])
        if d.name == "HEARTBEAT" and self._cur.epoch is None:
            return self._with_ack(msg, command, m.heartbeat(False))
        return self._with_ack(msg, command, self._one(d.name))

    # ------------------------------------------------------------ missions (always empty)
    def _mission_request_list(self, msg) -> Reply:
        return Reply([mav.MAVLink_mission_count_message(
            msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)])

    def _mission_ack(self, msg, result: int, mission_type: int) -> Reply:
        return Reply([mav.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type)])

    def _mission_request_int(self, msg) -> Reply:
        return self._mission_ack(msg, mav.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type)

    _mission_request = _mission_request_int

    def _mission_count(self, msg) -> Reply:
        return self._mission_ack(msg, mav.MAV_MISSION_DENIED, msg.mission_type)

    def _mission_clear_all(self, msg) -> Reply:
        return self._mission_ack(msg, mav.MAV_MISSION_ACCEPTED, msg.mission_type)

    def _mission_set_current(self, msg) -> Reply:
        """No item to make current: MISSION_CURRENT (0 of 0, no mission) as the protocol
        asks after every MISSION_SET_CURRENT, and a warning naming the refused item."""
        return Reply([m.statustext(f"no mission item {msg.seq}: the mission is empty",
                                   mav.MAV_SEVERITY_WARNING), m.mission_current()])

    # ------------------------------------------------------------ FTP (no files), TIMESYNC
    def _file_transfer_protocol(self, msg) -> Reply:
        seq, session, opcode, _size, _req, _burst, _pad, _offset = FTP_HDR.unpack(
            bytes(msg.payload[:FTP_HDR.size]))
        if opcode in (FTP_TERMINATE, FTP_RESET):
            reply_op, data = FTP_ACK, b""
        else:
            err = FTP_ERR_FILE_NOT_FOUND if opcode in FTP_FILE_OPS else FTP_ERR_UNKNOWN_COMMAND
            reply_op, data = FTP_NAK, bytes([err])
        payload = FTP_HDR.pack((seq + 1) & 0xFFFF, session, reply_op, len(data), opcode, 0,
                               0, 0) + data
        payload = list(payload + bytes(251 - len(payload)))
        return Reply([mav.MAVLink_file_transfer_protocol_message(
            0, msg.get_srcSystem(), msg.get_srcComponent(), payload)])

    def _timesync(self, msg) -> Reply:
        if msg.tc1 != 0:
            return Reply(handled=False)  # an answer to someone's request, not a request
        return Reply([mav.MAVLink_timesync_message(time.monotonic_ns(), msg.ts1)])

    def _ping(self, msg) -> Reply:
        """A PING request (target 0/0) comes back with its time and sequence, addressed to
        the sender; a PING addressed to someone is an answer, not a request."""
        if msg.target_system != 0 or msg.target_component != 0:
            return Reply(handled=False)
        return Reply([mav.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                               msg.get_srcComponent())])

    def _heartbeat(self, msg) -> Reply:
        return Reply()  # a ground station's presence; nothing to answer


def _text(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00")[0].strip()
