"""The live pipeline's process, forked at launch: it imports and warms up the pipeline
while the sender (the process the user started) checks the inputs, opens its links and
imports only what it sends.

Before: the sender imported everything the pipeline needs (numpy, pandas, numba, JSBSim,
the harness's stages) and then forked it, so the two processes' start-up work came one
after the other. Now ``harness stream PROFILE`` forks :class:`EarlyPipeline` as its first
step (:func:`prefork_stream`, from harness.cli.main before the parser is built; nothing
heavy is imported yet, no socket or thread exists): the child imports the stages and
loads numba's registries (the first dispatch of a cached kernel, ~0.3 s) on one core
while the sender, on the other, loads the profile, checks every input (bad input: exit 2,
the child is cancelled before it flies anything), creates the run folder and opens the
vehicle. The sender then hands over the job (the checked inputs and the run folder
writer, :meth:`EarlyPipeline.submit`); the child answers first whether the run can go
live (``("live", why, expected_s)``: :func:`harness.live.live_supported`, which the
sender cannot ask without the stages), then runs
:func:`harness.telemetry.livefeed._produce` as before. Chunks cross as plain column
arrays (:func:`plain_chunk`): the sender never imports pandas, numba, JSBSim or pyarrow
before its first position (tests/telemetry/test_live_startup.py).
"""
from __future__ import annotations

import os
import signal

#: modules the sender does not import before its first position (summary "sender_heavy")
HEAVY_MODULES = ("pandas", "numba", "scipy", "pyarrow", "jsbsim", "filterpy")


def heavy_modules_loaded() -> list[str]:
    import sys

    return [m for m in HEAVY_MODULES if m in sys.modules]


_PREFORKED: "EarlyPipeline | None" = None  # forked by prefork_stream, not claimed yet
_GLOBAL_VALUED = ("--aircraft-dir", "--profile-dir")  # harness's options before the command


def prefork_stream(argv: list[str]) -> None:
    """At launch, before the parser is built (harness.cli.main from the command line):
    when ``argv`` is a ``harness stream PROFILE`` that may go live (no --from, --batch or
    --help), fork the pipeline process now; ``cmd_stream`` claims it (:func:`claim`). A
    guess that the parser then refuses costs nothing: the child waits for a job, and
    multiprocessing ends it with this process."""
    global _PREFORKED
    if _PREFORKED is None and _may_go_live(argv):
        _PREFORKED = EarlyPipeline()


def _may_go_live(argv: list[str]) -> bool:
    k = 0
    while k < len(argv) and argv[k].startswith("-"):  # harness's own options first
        k += 2 if argv[k] in _GLOBAL_VALUED else 1
    if k >= len(argv) or argv[k] != "stream":
        return False
    rest = argv[k + 1:]
    return not any(a in ("--from", "--batch", "-h", "--help") or a.startswith("--from=")
                   for a in rest)


def claim() -> "EarlyPipeline | None":
    """The pipeline process forked at launch (None if there is none), now this caller's."""
    global _PREFORKED
    early, _PREFORKED = _PREFORKED, None
    return early


class EarlyPipeline:
    """The forked pipeline process, waiting for its job (see the module docstring)."""

    def __init__(self):
        import gc
        import multiprocessing as mp

        from harness.telemetry.livefeed import QUEUE_CHUNKS

        ctx = mp.get_context("fork")
        self.q = ctx.Queue(maxsize=QUEUE_CHUNKS)  # child -> sender: chunks, then its last word
        self.stop_event = ctx.Event()
        self._jobs_r, self._jobs_w = ctx.Pipe(duplex=False)  # sender -> child: the job
        self.proc = ctx.Process(target=_child, name="live-pipeline", daemon=True,
                                args=(self._jobs_r, self.q, self.stop_event, os.getpid()))
        gc.freeze()  # what exists now is never collected in either process (no page copies)
        self.proc.start()
        self._jobs_r.close()
        self.submitted = False

    def submit(self, job: dict) -> None:
        """Hand over the checked inputs: ``inputs`` (profile, aircraft, gnss, RunInfo),
        ``imu``, ``args`` (the parsed command line: the filter flags), ``writer``
        (a LiveRunWriter without its config.toml, or None)."""
        self._jobs_w.send(job)
        self.submitted = True

    def cancel(self) -> None:
        """No job (bad input, or the run is computed in batch): the child ends. Without a
        job it holds nothing (no file, no socket): it is terminated at once, not waited
        for through its warm-up; with one (it said the run is not live) it ends itself."""
        if not self.submitted:
            self.proc.terminate()
        self.stop_event.set()
        self.proc.join(5.0)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(5.0)


def _child(jobs, q, stop_event, parent_pid: int) -> None:
    """The pipeline process: warm up, wait for the job, produce."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides; it stops us
    try:
        _warm_up()
    except BaseException:  # (the job's own run reports the error again, with its kind)
        pass
    job = _wait_job(jobs, stop_event, parent_pid)
    if job is None:
        return
    from harness.telemetry.livefeed import _error_item, _produce

    try:
        make_chunks, writer, why, expected_s = _prepare(job)
    except BaseException as exc:
        q.put(_error_item(exc))
        return
    q.put(("live", why, expected_s))
    if why is None:
        _produce(make_chunks, writer, q, stop_event, parent_pid)


def _wait_job(jobs, stop_event, parent_pid: int):
    while not jobs.poll(0.05):
        if stop_event.is_set() or os.getppid() != parent_pid:
            return None
    try:
        return jobs.recv()
    except (EOFError, OSError):
        return None


def _warm_up() -> None:
    """Import the stages every live run uses and load numba's registries (the first call
    of any cached kernel does: here, a 1-row cross product, whose result is not used), so
    that they are paid while the sender is busy, not after the job arrives (a filter
    scheme's own modules are imported when its run starts; pyarrow's writer with the
    first row group written)."""
    import numpy as np

    import harness.flight.fly  # noqa: F401  (JSBSim, the autopilot, the truth)
    import harness.live  # noqa: F401
    import harness.nav.free  # noqa: F401
    import harness.sensors.gnss  # noqa: F401
    import harness.sensors.imu  # noqa: F401
    from harness.flight.truth import _cross

    import harness.pipeline  # noqa: F401  (receiver_config; the filter's SensorOutputs)

    _cross(np.zeros((1, 3)), np.zeros((1, 3)))


def _prepare(job: dict):
    """(make_chunks, writer, why not live or None, expected run length s) from the job."""
    from functools import partial

    from harness.config import use_user_folders
    from harness.flight.fly import build_maneuvers
    from harness.live import live_chunks, live_supported
    from harness.live_flags import nav_options
    from harness.pipeline import receiver_config

    args = job["args"]
    use_user_folders(args.aircraft_dir, args.profile_dir)  # (as the sender; forked before)
    profile, aircraft, gnss, info = job["inputs"]
    why = live_supported(info.scheme, receiver_config(info.scheme, gnss))
    expected = sum(m.expected_duration_s() for m in build_maneuvers(profile, aircraft))
    writer = job["writer"]
    if why is None and writer is not None:
        from harness.telemetry.cli import _run_config

        writer.write_config(_run_config(job["args"], job["inputs"]))
    live = partial(live_chunks, **(nav_options(job["args"]) or {}))

    def make_chunks(stop):
        return live(profile, aircraft, job["imu"], gnss, info.seed, info.imu_rate_hz,
                    info.truth_rate_hz, stop=stop, scheme=info.scheme)
    return make_chunks, writer, why, expected


#: the chunk tables the sender plays (gnss_raw and states go to the run folder only)
PLAYED = {"truth": True, "imu": True, "nav": True, "gnss": True, "sigma": True,
          "innovations": False}  # name -> has a time index


def plain_chunk(chunk) -> dict:
    """A LiveChunk as {table: column arrays or None} (harness.telemetry.timeline.
    frame_columns) for the sender, without the tables it does not play."""
    from harness.telemetry.timeline import frame_columns

    out = {}
    for name, indexed in PLAYED.items():
        df = getattr(chunk, name, None)
        out[name] = None if df is None else frame_columns(df, index=indexed)
    return out
