"""Test helpers: a pymavlink ground station on a free loopback port, and running
`harness stream` in a thread."""
from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mav


def free_udp_port() -> int:
    """A UDP port that was free a moment ago (bind to 0, read it back, release)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux


class GroundStation:
    """Receives on 127.0.0.1:<free port> in a thread, decoding every datagram with
    pymavlink; keeps (arrival time, message), the arrival time being the kernel's receive
    timestamp (Unix seconds, SO_TIMESTAMPNS), so a busy test process cannot distort it,
    corrected for any jump of the wall clock while receiving (``clock_jump_s``).
    ``send`` answers the vehicle from the same socket (to the address its frames come
    from)."""

    def __init__(self, key: bytes | None = None, sysid: int = 255, compid: int = 190):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        try:  # root may go past rmem_max (the tests then cannot lose datagrams at max speed)
            self.sock.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), 8 << 20)
        except OSError:
            pass
        self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.key = key
        self.rx = mav.MAVLink(None)
        self.rx.robust_parsing = True
        self.tx = mav.MAVLink(None, sysid, compid)
        if key is not None:
            self.rx.signing.secret_key = key
            self.tx.signing.secret_key = key
            self.tx.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.msgs: list[tuple[float, object]] = []
        self.bad: list[object] = []
        self._offset0 = None  # wall-clock minus monotonic time at the first datagram
        self.clock_jump_s = 0.0  # largest change of that offset since (a wall-clock jump)
        self.vehicle_addr = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        # stop only once the socket has gone quiet: datagrams still queued when close() is
        # called (a loaded machine reads slower than the vehicle sends) are counted too
        while True:
            try:
                data, anc, _flags, addr = self.sock.recvmsg(65535, socket.CMSG_SPACE(16))
            except socket.timeout:
                if self._stop.is_set():
                    break
                continue
            except OSError:
                if self._stop.is_set():
                    break
                continue
            read_mono, read_unix = time.monotonic(), time.time()
            now = read_unix
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= 16:
                    sec, nsec = struct.unpack("qq", payload[:16])
                    now = sec + nsec * 1e-9
            # the kernel's stamp is wall-clock (CLOCK_REALTIME) time, which jumps when the
            # clock is stepped (NTP) or the machine is suspended; the stream paces on the
            # monotonic clock. Carried to the monotonic clock with the offset between the
            # two at read time (constant unless the wall clock jumped; a read lags its
            # arrival by ms, so only a datagram in flight across a jump is misplaced)
            offset = read_unix - read_mono
            if self._offset0 is None:
                self._offset0 = offset
            self.clock_jump_s = max(self.clock_jump_s, offset - self._offset0, key=abs)
            now -= offset - self._offset0
            self.vehicle_addr = addr
            for m in self.rx.parse_buffer(data) or []:
                with self._lock:
                    (self.bad if m.get_type() == "BAD_DATA" else self.msgs).append((now, m))

    def of(self, kind: str) -> list:
        with self._lock:
            return [m for _, m in self.msgs if m.get_type() == kind]

    def types(self) -> set[str]:
        with self._lock:
            return {m.get_type() for _, m in self.msgs}

    def wait_for(self, pred, timeout_s: float = 10.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._lock:
                for _, m in self.msgs:
                    if pred(m):
                        return m
            time.sleep(0.01)
        return None

    def send(self, msg, signed: bool = False) -> None:
        self.tx.signing.sign_outgoing = bool(signed)
        frame = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        self.sock.sendto(frame, self.vehicle_addr)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.vehicle_addr)

    def close(self):
        self._stop.set()
        self._thread.join()
        self.sock.close()


class StreamThread:
    """`harness stream ARGS` via harness.cli.main in a background thread."""

    def __init__(self, argv: list[str]):
        from harness.cli import main

        self.rc = None
        self.error = None

        def run():
            try:
                self.rc = main(argv)
            except BaseException as exc:  # noqa: BLE001  reported by join()
                self.error = exc
        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()

    def join(self, timeout_s: float = 120.0) -> int:
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise TimeoutError("harness stream did not finish")
        if self.error is not None:
            raise self.error
        return self.rc


class StreamProcess:
    """`harness stream ARGS` in a child process that plays until it is told to stop:
    :meth:`interrupt` sends SIGINT (what Ctrl-C does: the stream closes its tlog, prints
    and writes its summary and exits 130). A session that must outlast the tests talking
    to it runs long and is ended by them, instead of racing its own end."""

    def __init__(self, argv: list[str], log: Path):
        self._log = open(log, "w")
        self.log = log
        self.proc = subprocess.Popen([sys.executable, "-m", "harness.cli", *argv],
                                     stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)
        self.rc = None

    def interrupt(self, timeout_s: float = 60.0) -> int:
        """Stop it (if it still plays) and return its exit code."""
        if self.rc is None:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGINT)
            try:
                self.rc = self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
                raise
            finally:
                self._log.close()
        return self.rc


try:  # loaded here, not in the child: only the prctl call runs between fork and exec
    import ctypes

    _PRCTL = ctypes.CDLL(None).prctl
except (OSError, AttributeError):
    _PRCTL = None


def _die_with_parent() -> None:
    """Child-side (preexec_fn): on Linux, get SIGTERM if the test process dies, so a killed
    test run cannot leave MAVProxy behind."""
    if _PRCTL is not None:
        _PRCTL(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG


class LiveRun:
    """MAVProxy (headless, udpin on a free port) plus `harness stream PROFILE --speed 1`
    to it and to a :class:`GroundStation`, started in the background; ``finish()`` waits
    for the stream to end and returns what every party saw."""

    def __init__(self, tmp: Path, profile: Path):
        self.tmp, self.profile = tmp, profile
        self.result = None
        self.gcs = self.stream = None

    def start(self) -> "LiveRun":
        port = free_udp_port()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.gcs_log = open(self.tmp / "mavproxy.out", "w")
        self.gcs = subprocess.Popen(
            [sys.executable, "-u", "-m", "MAVProxy.mavproxy", "--master",
             f"udpin:127.0.0.1:{port}", "--non-interactive", "--state-basedir",
             str(self.tmp / "mavproxy"), "--cmd", "watch GLOBAL_POSITION_INT"],
            stdin=subprocess.DEVNULL, stdout=self.gcs_log, stderr=subprocess.STDOUT, env=env,
            cwd=self.tmp, preexec_fn=_die_with_parent)
        self.gs = GroundStation()
        self.t_launch = time.time()
        self.stream_log = open(self.tmp / "stream.out", "w")
        self.stream = subprocess.Popen(
            [sys.executable, "-m", "harness.cli", "stream", str(self.profile), "--aircraft",
             "c172x", "--imu", "tactical", "--scheme", "free", "--speed", "1", "--quiet",
             "--to", f"udpout:127.0.0.1:{port}", "--to", f"udpout:127.0.0.1:{self.gs.port}",
             "--tlog", str(self.tmp / "live.tlog"), "--summary",
             str(self.tmp / "summary.json")],
            stdin=subprocess.DEVNULL, stdout=self.stream_log, stderr=subprocess.STDOUT,
            cwd=self.tmp, preexec_fn=_die_with_parent)
        # the exit time is taken when the process ends, not when finish() is called: the
        # stream plays while the other telemetry tests run, and in a loaded full-suite run
        # finish() comes well after the stream has ended (that wait, up to ~12 s, was once
        # read as the process lingering after its last message)
        self.t_exit = None
        self._exit_watch = threading.Thread(target=self._watch_exit, daemon=True)
        self._exit_watch.start()
        return self

    def _watch_exit(self) -> None:
        self.stream.wait()
        self.t_exit = time.time()

    def finish(self) -> dict:
        if self.result is None:
            rc = self.stream.wait(300)
            self._exit_watch.join(5.0)
            t_exit = self.t_exit if self.t_exit is not None else time.time()
            time.sleep(0.5)  # let MAVProxy print what it received last
            self.stop()
            self.result = {
                "rc": rc, "t_launch": self.t_launch, "t_exit": t_exit, "gs": self.gs,
                "stream_out": (self.tmp / "stream.out").read_text(),
                "mavproxy": (self.tmp / "mavproxy.out").read_text(),
                "summary": (json.loads((self.tmp / "summary.json").read_text())
                            if (self.tmp / "summary.json").exists() else {}),
                "tlog": self.tmp / "live.tlog", "state": self.tmp / "mavproxy"}
        return self.result

    def stop(self) -> None:
        """End what we started (by its process handle), close the receiver."""
        for proc in (self.stream, self.gcs):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5)
        for fh in (getattr(self, "gcs_log", None), getattr(self, "stream_log", None)):
            if fh is not None and not fh.closed:
                fh.close()
        if getattr(self, "gs", None) is not None and self.gs._thread.is_alive():
            self.gs.close()
