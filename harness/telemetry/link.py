"""UDP links to ground stations, and the signing key.

``udpout:HOST:PORT`` sends to a ground station listening there (MAVProxy's
``--master udpin:HOST:PORT``, QGroundControl's default 14550) from a socket bound to the
``--bind`` address (loopback by default) and connected to HOST:PORT, so that only that
station's replies are read and ICMP errors come back as send/receive errors.
``udpin:HOST:PORT`` listens there and answers whichever station last sent it a valid
MAVLink frame (PORT 0 picks a free port). Every socket error is swallowed and counted:
telemetry is a sink and never stops the run.
"""
from __future__ import annotations

import errno
import hashlib
import ipaddress
import select
import socket
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

MAX_DATAGRAM = 65535
FORMS = "udpout:HOST:PORT or udpin:HOST:PORT (e.g. udpout:127.0.0.1:14550)"


@dataclass(frozen=True)
class LinkSpec:
    kind: str  # "udpout" | "udpin"
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_link(text: str) -> LinkSpec:
    parts = str(text).strip().split(":")
    if len(parts) != 3 or parts[0] not in ("udpout", "udpin") or not parts[1]:
        raise ValueError(f"--to {text!r}: expected {FORMS}")
    kind, host, port_s = parts
    try:
        port = int(port_s)
    except ValueError:
        port = -1
    lo = 0 if kind == "udpin" else 1
    if not lo <= port <= 65535:
        raise ValueError(f"--to {text!r}: port must be an integer {lo}..65535")
    try:
        socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise ValueError(f"--to {text!r}: cannot resolve host {host!r} ({exc})") from exc
    return LinkSpec(kind, host, port)


def _is_loopback(host: str) -> bool:
    try:
        addr = socket.getaddrinfo(host, None, socket.AF_INET)[0][4][0]
        return ipaddress.ip_address(addr).is_loopback
    except (socket.gaierror, ValueError):
        return False


@dataclass
class LinkStats:
    datagrams_out: int = 0
    bytes_out: int = 0
    datagrams_in: int = 0
    send_errors: Counter = field(default_factory=Counter)  # errno name -> count
    recv_errors: Counter = field(default_factory=Counter)
    no_peer: int = 0  # udpin: nothing to send to yet


class Link:
    """One UDP socket; ``send`` and ``receive`` never raise on network errors."""

    def __init__(self, spec: LinkSpec, bind_host: str | None = None):
        self.spec = spec
        self.stats = LinkStats()
        self.peer: tuple[str, int] | None = None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if spec.kind == "udpin":
                sock.bind((spec.host, spec.port))
            else:
                bind = bind_host or "127.0.0.1"
                if bind_host is None and not _is_loopback(spec.host):
                    raise ValueError(
                        f"--to {spec}: the stream binds to loopback unless told otherwise; to "
                        f"reach {spec.host} pass --bind 0.0.0.0 (or this machine's address)")
                sock.bind((bind, 0))
                sock.connect((spec.host, spec.port))
                self.peer = (spec.host, spec.port)
        except OSError as exc:
            sock.close()
            raise ValueError(f"--to {spec}: cannot open the socket ({exc})") from exc
        except ValueError:
            sock.close()
            raise
        sock.setblocking(False)
        self.sock = sock
        self.local_address: tuple[str, int] = sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def _error(self, counter: Counter, exc: OSError) -> None:
        counter[errno.errorcode.get(exc.errno, str(exc.errno))] += 1

    def send(self, frame: bytes) -> bool:
        try:
            if self.spec.kind == "udpout":
                self.sock.send(frame)
            elif self.peer is None:
                self.stats.no_peer += 1
                return False
            else:
                self.sock.sendto(frame, self.peer)
        except OSError as exc:  # ECONNREFUSED (ICMP port unreachable), ENETUNREACH, EAGAIN...
            self._error(self.stats.send_errors, exc)
            return False
        self.stats.datagrams_out += 1
        self.stats.bytes_out += len(frame)
        return True

    def receive(self, budget: int) -> list[tuple[bytes, tuple]]:
        """Up to ``budget`` waiting datagrams (never blocks)."""
        out = []
        attempts = 0
        while len(out) < budget and attempts < 2 * budget:
            attempts += 1
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError as exc:  # e.g. ECONNREFUSED left pending by an ICMP error
                self._error(self.stats.recv_errors, exc)
                continue
            self.stats.datagrams_in += 1
            out.append((data, addr))
        return out

    def close(self) -> None:
        self.sock.close()


def wait_readable(links: list[Link], timeout_s: float) -> list[Link]:
    """Links with data waiting, after at most ``timeout_s``."""
    if not links:
        return []
    try:
        ready, _, _ = select.select(links, [], [], max(timeout_s, 0.0))
    except (OSError, ValueError):
        return []
    return ready


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key from a file: 64 hex digits, or a passphrase (key =
    SHA-256 of it, as MAVProxy's ``signing setup PASSPHRASE`` and Mission Planner do), or
    exactly 32 raw bytes."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"--signing-key-file {p}: cannot read ({exc})") from exc
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        if len(raw) == 32:
            return raw
        raise ValueError(f"--signing-key-file {p}: binary file of {len(raw)} bytes; expected "
                         f"32 raw bytes, 64 hex digits or a passphrase") from None
    if not text:
        raise ValueError(f"--signing-key-file {p}: empty; expected 64 hex digits or a "
                         f"passphrase")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode("utf-8")).digest()
