"""The vehicle endpoint: packs and sends MAVLink 2 frames (signed when a key is given) to
every link and to the tlog, reads what ground stations send on the same sockets and answers
through :class:`harness.telemetry.gcs.Responder`.

Robustness: a send that fails is counted, never raised; incoming datagrams are parsed one
by one with a fresh parser (a truncated or garbage datagram cannot corrupt the next), at
most ``RECV_BUDGET`` per link and poll; replies wait in a bounded queue drained at most
``REPLY_BUDGET`` per poll (a flood of requests cannot starve the stream: excess replies are
dropped and counted), and repeated PARAM_REQUEST_LISTs from one station collapse into one
pending list. Every frame sent is written to the tlog whatever the network did.

Signing (MAVLink 2, https://mavlink.io/en/guide/message_signing.html): with a key every
outgoing frame is signed (link id 0, timestamp from the wall clock in 10 us units since
2015-01-01) and incoming frames that are unsigned or badly signed are dropped and counted.
"""
from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

from harness.telemetry import messages as m
from harness.telemetry.gcs import Responder
from harness.telemetry.link import Link, wait_readable
from harness.telemetry.tlog import TlogWriter

RECV_BUDGET = 256
REPLY_BUDGET = 200
REPLY_QUEUE_MAX = 2000
SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z


class Vehicle:
    def __init__(self, links: list[Link], tlog: TlogWriter | None = None,
                 signing_key: bytes | None = None, wall_clock: Callable[[], float] = time.time):
        self.links = links
        self.tlog = tlog
        self.wall_clock = wall_clock
        self.mav = mav.MAVLink(None, m.SYSTEM_ID, m.COMPONENT_ID)
        self.signing = signing_key is not None
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError(f"signing key must be 32 bytes, got {len(signing_key)}")
            s = self.mav.signing
            s.secret_key, s.sign_outgoing, s.link_id = signing_key, True, 0
            s.timestamp = int((wall_clock() - SIGNING_EPOCH_UNIX_S) * 1e5)
            s.allow_unsigned_callback = None  # reject every unsigned frame
        self.responder: Responder | None = None
        self.link_streams = None  # LinkStreams: each link's own rate table
        self.sent = Counter()  # message type -> frames
        self.received = Counter()  # message type -> frames (valid, accepted)
        self.rejected = Counter()  # reason -> datagrams/frames dropped
        self.replies_dropped = 0
        self._replies: deque[tuple[object, Link]] = deque()
        self._param_pending: dict[int, list[int]] = {}  # id(link) -> param indices to send
        self._param_links: dict[int, Link] = {}
        self._unix0: float | None = None  # tlog time of run time t0 (timeline playing)
        self._t0 = 0.0
        self._t_now = 0.0

    # ------------------------------------------------------------ time
    def start_timeline(self, t0: float) -> None:
        """From now on tlog stamps are the run time mapped to the wall clock."""
        self._unix0, self._t0, self._t_now = self.wall_clock(), t0, t0

    def set_time(self, t_s: float) -> None:
        self._t_now = t_s
        if self.responder is not None:
            self.responder.t_now = t_s

    def stamp_usec(self) -> int:
        if self._unix0 is None:
            return int(self.wall_clock() * 1e6)
        return int(round((self._unix0 + (self._t_now - self._t0)) * 1e6))

    # ------------------------------------------------------------ sending
    def pack(self, msg) -> bytes:
        frame = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return frame

    def send(self, msg, link: Link | None = None, links: list | None = None) -> bytes | None:
        """Pack once, write to the tlog, send to one link, the given ``links`` or all.
        Returns the frame."""
        if msg is None:
            return None
        frame = self.pack(msg)
        self.sent[msg.get_type()] += 1
        if self.tlog is not None:
            self.tlog.write(self.stamp_usec(), frame)
        targets = [link] if link is not None else self.links if links is None else links
        for lk in targets:
            if lk is not None:
                lk.send(frame)
        return frame

    def max_link_bytes(self) -> int:
        """Bytes sent so far on the busiest link (0 without links)."""
        return max((lk.stats.bytes_out for lk in self.links), default=0)

    def total_sent(self) -> int:
        return sum(self.sent.values())

    # ------------------------------------------------------------ receiving
    def poll(self, timeout_s: float = 0.0) -> int:
        """Wait up to ``timeout_s`` for ground-station traffic, handle what arrived, send
        pending replies. Returns the number of frames handled."""
        n = 0
        pending = self._replies or self._param_pending
        ready = wait_readable(self.links, 0.0 if pending else timeout_s)
        for link in ready:
            for data, addr in link.receive(RECV_BUDGET):
                n += self._datagram(link, data, addr)
        self._drain()
        if self.tlog is not None:
            self.tlog.maybe_flush()
        return n

    def _parser(self) -> mav.MAVLink:
        p = mav.MAVLink(None)
        p.robust_parsing = True
        p.signing = self.mav.signing  # shared replay-protection state and key
        return p

    def _datagram(self, link: Link, data: bytes, addr) -> int:
        p = self._parser()
        stamps = dict(self.mav.signing.stream_timestamps) if self.signing else None
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:  # noqa: BLE001  pymavlink raises assorted errors on garbage
            self.rejected["garbage"] += 1
            return 0
        if stamps is not None:
            self._keep_good_stamps(stamps, msgs)
        if p.buf_len() > 0:
            self.rejected["truncated"] += 1
        n = 0
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.rejected[_bad_reason(msg)] += 1
                continue
            if kind == "UNKNOWN" or kind.startswith("UNKNOWN_"):
                self.rejected["unknown_message"] += 1
                continue
            if (msg.get_srcSystem(), msg.get_srcComponent()) == (m.SYSTEM_ID, m.COMPONENT_ID):
                self.rejected["own_echo"] += 1
                continue
            if link.spec.kind == "udpin":
                link.peer = addr
            self.received[kind] += 1
            n += 1
            self._dispatch(msg, link)
        return n

    def _keep_good_stamps(self, before: dict, msgs: list) -> None:
        """pymavlink records a stream's signing timestamp before it checks the signature,
        so a forged frame with a future timestamp would lock the real station out (its
        next frames look replayed). Undo what rejected frames did; keep accepted ones'."""
        if not any(x.get_type() == "BAD_DATA" for x in msgs):
            return
        after = self.mav.signing.stream_timestamps
        keep = {k: after[k] for k in after
                if any(x.get_type() != "BAD_DATA" and x.get_signed()
                       and (x.get_link_id(), x.get_srcSystem(), x.get_srcComponent()) == k
                       for x in msgs)}
        after.clear()
        after.update(before)
        after.update(keep)

    def streams_of(self, link: Link | None):
        """The rate table of ``link`` (None without per-link tables)."""
        return self.link_streams.of(link) if self.link_streams is not None else None

    def _dispatch(self, msg, link: Link) -> None:
        if self.responder is None:
            return
        reply = self.responder.handle(msg, self.streams_of(link))
        if not reply.handled:
            self.rejected["ignored"] += 1
        if reply.param_list:
            self._param_pending[id(link)] = list(range(len(self.responder.params)))
            self._param_links[id(link)] = link
        for out in reply.messages:
            if len(self._replies) >= REPLY_QUEUE_MAX:
                self.replies_dropped += 1
                continue
            self._replies.append((out, link))

    def _drain(self) -> None:
        budget = REPLY_BUDGET
        while self._replies and budget > 0:
            out, link = self._replies.popleft()
            self.send(out, link)
            budget -= 1
        for key in list(self._param_pending):
            todo = self._param_pending[key]
            while todo and budget > 0:
                link = self._param_links[key]
                self.send(self.responder.params.value_message(todo.pop(0),
                                                              self.streams_of(link)), link)
                budget -= 1
            if not todo:
                del self._param_pending[key], self._param_links[key]

    def flush_replies(self, timeout_s: float = 0.5) -> None:
        """Send what is still queued (at the end of a stream)."""
        end = time.monotonic() + timeout_s
        while (self._replies or self._param_pending) and time.monotonic() < end:
            self._drain()

    # ------------------------------------------------------------ life cycle
    def send_errors(self) -> int:
        return sum(sum(lk.stats.send_errors.values()) for lk in self.links)

    def comm_errors(self) -> int:
        return sum(v for k, v in self.rejected.items() if k not in ("ignored", "own_echo"))

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()
        for lk in self.links:
            lk.close()


def _bad_reason(msg) -> str:
    reason = str(getattr(msg, "reason", ""))
    if "signature" in reason.lower():
        data = bytes(msg.data)
        signed = len(data) > 2 and data[0] == 0xFD and data[2] & 0x01
        return "bad_signature" if signed else "unsigned"
    if "CRC" in reason:
        return "bad_crc"
    if "prefix" in reason.lower():
        return "garbage"
    return "bad_frame"


class Beacon:
    """HEARTBEAT (MAV_STATE_BOOT) at 1 Hz of wall time and ground-station service from a
    background thread while the run is being computed, so a ground station connects at
    once. Use as a context manager; the vehicle is the thread's alone until it stops."""

    #: longest wait for ground-station traffic in one go: the stop (the live stream's first
    #: position is waiting for it) is noticed within this (0.1 s before: 50 ms on average
    #: between the first navigation row and the first position)
    POLL_S = 0.01

    def __init__(self, vehicle: Vehicle, period_s: float = 1.0):
        self.vehicle, self.period_s = vehicle, period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink-beacon", daemon=True)
        self.beats = 0

    def _run(self) -> None:
        next_beat = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_beat:
                self.vehicle.send(m.heartbeat(False))
                self.beats += 1
                next_beat += self.period_s * max(1, int((now - next_beat) / self.period_s) + 1)
            self.vehicle.poll(min(self.POLL_S, max(next_beat - time.monotonic(), 0.0)))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
