"""`harness stream`: registered into the main parser by harness.cli.

    harness stream PROFILE [--aircraft A] [--imu CLASS] [--scheme free|loose|tight|deep]
                   [--to udpout:127.0.0.1:14550 ...] [--speed 1|10|max] [--tlog FILE]
                   [--duration-s N] [--signing-key-file FILE] [--rate NAME=HZ ...]
    harness stream --from RUN_DIR [same stream options]

With a PROFILE and the free, loose or tight scheme the run is live: flight, sensors and
navigation (the filter's forward pass) advance chunk by chunk in a producer process, in
lock step with the stream (harness/live.py, harness/nav/forward_stream.py,
harness/telemetry/livefeed.py), so the time to the first position does not grow with the
profile's length. Deep (and ``--batch``) compute the run
first while the vehicle already sends HEARTBEAT and answers the ground station, then play
its timeline epoch by epoch. See docs/telemetry.md.
"""
from __future__ import annotations

import gc
import math
import sys
from dataclasses import dataclass
from pathlib import Path

DEFAULT_TO = "udpout:127.0.0.1:14550"


def register(sub) -> None:
    """Add the `stream` sub-command to the harness argument parser."""
    p = sub.add_parser("stream", help="stream a flight as MAVLink 2 to a ground station "
                                      "(live UDP) and record a .tlog")
    p.add_argument("profile", nargs="?",
                   help="profile name (trajectories/NAME.toml) or TOML path; or use --from")
    p.add_argument("--from", dest="from_dir", metavar="RUN_DIR",
                   help="replay a finished run folder (harness fly ... --scheme) instead")
    p.add_argument("--aircraft", help="aircraft name (default: the profile's own)")
    p.add_argument("--imu", default="tactical", help="IMU class, preset or TOML path")
    p.add_argument("--scheme", default="free", help="navigation scheme: free, loose, tight, deep")
    p.add_argument("--seed", type=int, help="run seed (default: the profile's)")
    p.add_argument("--imu-rate-hz", type=float, default=100.0,
                   help="IMU rate (an integer divisor of the truth rate; default 100)")
    p.add_argument("--gnss-rate-hz", type=float, help="GNSS fix rate, 1 to 20 Hz")
    p.add_argument("--to", action="append", metavar="udpout:HOST:PORT",
                   help=f"ground station link (repeatable; default {DEFAULT_TO}); "
                        "udpin:HOST:PORT listens instead")
    p.add_argument("--bind", help="local address of udpout sockets (default 127.0.0.1)")
    p.add_argument("--speed", default="1",
                   help="run time per wall time: 1 (real time), 10, ... or max")
    p.add_argument("--link-budget", default=None, metavar="BYTES_PER_S|BAUDbaud",
                   help="most bytes/s sent on any link (default 30000, what MAVProxy keeps "
                        "up with; e.g. 57600baud for a serial radio); the stream plays "
                        "slower than --speed when the link cannot carry it")
    p.add_argument("--unthrottled", action="store_true",
                   help="no link budget: send as fast as --speed asks (--speed max: as fast "
                        "as the machine can; a ground station may drop frames)")
    p.add_argument("--duration-s", type=float, help="stream only the first N s of the run")
    p.add_argument("--tlog", help="record every frame sent to this .tlog file (an existing "
                                  "file is refused unless --force or --append)")
    p.add_argument("--force", action="store_true",
                   help="overwrite an existing --tlog file / replace a non-empty --out")
    p.add_argument("--append", action="store_true",
                   help="append to an existing --tlog file")
    p.add_argument("--signing-key-file", help="MAVLink 2 signing key (64 hex digits or a "
                                              "passphrase); unsigned input is then ignored")
    p.add_argument("--rate", action="append", default=[], metavar="NAME=HZ",
                   help="stream rate in Hz of run time, e.g. ATTITUDE=50, SIM_STATE=0 (off)")
    p.add_argument("--out", metavar="DIR",
                   help="also write the run folder (truth/imu/gnss/gnss_raw/nav.parquet, "
                        "config.toml, stream.json) as it is produced; a non-empty DIR is "
                        "refused unless --force")
    p.add_argument("--batch", action="store_true",
                   help="compute the whole run before streaming (not live)")
    p.add_argument("--summary", help="also write the summary as JSON to this file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    from harness.live_flags import add_filter_flags

    add_filter_flags(p)  # --init, --align-s, --adaptive, --stationary-updates
    p.set_defaults(func=cmd_stream)


@dataclass(frozen=True)
class _Plan:
    links: tuple
    speed: float | None
    duration_s: float | None
    rates: dict
    key: bytes | None
    tlog_mode: str = "new"
    budget_b_s: float | None = None  # None: unthrottled


def _plan(args) -> _Plan:
    """Check every stream option before opening anything (bad input -> ValueError)."""
    from harness.telemetry.link import load_signing_key, parse_link
    from harness.telemetry.schedule import parse_speed
    from harness.telemetry.streams import parse_rates

    if bool(args.profile) == bool(args.from_dir):
        raise ValueError("harness stream: give a PROFILE to fly, or --from RUN_DIR to replay "
                         "a finished run (not both)")
    speed = parse_speed(args.speed)
    if args.duration_s is not None and not (math.isfinite(args.duration_s)
                                            and args.duration_s > 0):
        raise ValueError(f"--duration-s {args.duration_s!r}: expected a number of seconds > 0")
    links = tuple(parse_link(t) for t in (args.to or [DEFAULT_TO]))
    key = load_signing_key(args.signing_key_file) if args.signing_key_file else None
    tlog_mode = _tlog_mode(args)
    from harness.live_flags import nav_options

    nav_options(args, build=False)  # the filter flags, checked before anything flies
    return _Plan(links, speed, args.duration_s, parse_rates(args.rate), key, tlog_mode,
                 _budget(args))


def _budget(args) -> float | None:
    from harness.telemetry.schedule import DEFAULT_LINK_BUDGET_B_S, parse_link_budget

    if args.unthrottled:
        if args.link_budget is not None:
            raise ValueError("harness stream: --link-budget or --unthrottled, not both")
        return None
    if args.link_budget is None:
        return DEFAULT_LINK_BUDGET_B_S
    return parse_link_budget(args.link_budget)


def _tlog_mode(args) -> str:
    """'new', 'overwrite' (--force) or 'append' (--append); the target checked now, before
    anything is flown or sent."""
    from harness.telemetry.tlog import check_tlog_target

    if args.force and args.append:
        raise ValueError("harness stream: --force (overwrite the tlog) or --append (add to "
                         "it), not both")
    mode = "overwrite" if args.force else "append" if args.append else "new"
    if args.tlog:
        check_tlog_target(args.tlog, mode)
    return mode


def _profile_inputs(args):
    """Load and check the profile, aircraft, IMU, scheme and GNSS settings (no flying)."""
    from dataclasses import replace

    from harness.config import load_aircraft, load_profile
    from harness.nav.scheme_names import check_scheme_name as check_scheme
    from harness.sensors.gnss_config import gnss_config_from_table
    from harness.sensors.presets import load_imu_spec
    from harness.telemetry.timeline import RunInfo

    profile = load_profile(args.profile)
    aircraft = load_aircraft(args.aircraft or profile.aircraft)
    spec = load_imu_spec(args.imu)
    check_scheme(args.scheme)
    if not (math.isfinite(args.imu_rate_hz) and args.imu_rate_hz > 0):
        raise ValueError(f"--imu-rate-hz {args.imu_rate_hz!r}: expected a rate > 0")
    gnss = gnss_config_from_table(profile.gnss, f"{profile.path} [gnss]")
    if args.gnss_rate_hz:
        gnss = replace(gnss, rate_hz=args.gnss_rate_hz)
    seed = int(args.seed if args.seed is not None else profile.settings["seed"])
    info = RunInfo(profile.name, aircraft.name, spec.name, args.scheme, seed,
                   float(args.imu_rate_hz), float(gnss.rate_hz),
                   float(profile.settings["truth_rate"]))
    return profile, aircraft, gnss, info


class _FlightFailed(Exception):
    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


def _compute(args, inputs, writer=None):
    """Fly, emulate the sensors and navigate (batch; > 100x real time) -> Timeline. The
    stream needs no scoring, so none is computed (run_navigation would score the run)."""
    from harness.flight.fly import FlightFailure, fly
    from harness.flight.jsbsim_model import TrimError
    from harness.nav.navigate import navigate
    from harness.pipeline import emulate_sensors, receiver_config
    from harness.telemetry.timeline import Timeline

    profile, aircraft, gnss, info = inputs
    try:
        truth = fly(profile, aircraft, truth_rate_hz=info.truth_rate_hz, seed=info.seed,
                    progress=not args.quiet).truth
    except TrimError as exc:
        raise _FlightFailed(3, f"harness stream: trim failed: {exc}") from exc
    except FlightFailure as exc:
        raise _FlightFailed(4, f"harness stream: the flight failed: {exc.reason}") from exc
    sensors = emulate_sensors(truth, aircraft, args.imu, receiver_config(info.scheme, gnss),
                              info.seed, imu_rate_hz=info.imu_rate_hz)  # deep: tracking rx
    res = navigate(info.scheme, truth, sensors, aircraft, **_nav_options(args))
    if writer is not None:  # the whole run as one chunk
        from harness.live import LiveChunk

        writer.write(LiveChunk(truth, sensors.imu, sensors.gnss, sensors.gnss_raw, res.nav,
                               res.sigma, res.innovations, res.states))
    return Timeline(res.nav, truth, sensors.imu, sensors.gnss, info, sigma=res.sigma,
                    innovations=res.innovations)


def _open_vehicle(args, plan: _Plan, info):
    """Sockets, tlog, the vehicle and what answers the ground station (no traffic yet)."""
    from harness.telemetry.gcs import Responder
    from harness.telemetry.link import Link
    from harness.telemetry.params import ParamTable
    from harness.telemetry.streams import LinkStreams, StreamSet
    from harness.telemetry.tlog import TlogWriter
    from harness.telemetry.vehicle import Vehicle

    links = []
    try:
        for spec in plan.links:
            links.append(Link(spec, args.bind))
        tlog = TlogWriter(args.tlog, mode=plan.tlog_mode) if args.tlog else None
    except ValueError:
        for lk in links:
            lk.close()
        raise
    vehicle = Vehicle(links, tlog, plan.key)
    def make():
        return StreamSet(plan.rates, comm_errors=vehicle.comm_errors,
                         gnss_rate_hz=info.gnss_rate_hz if info else 0.0,
                         nav_rate_hz=info.imu_rate_hz if info else 0.0)
    streams = LinkStreams(links, make)
    vehicle.link_streams = streams
    params = ParamTable(info, streams.of(None), plan.speed, plan.duration_s)
    vehicle.responder = Responder(params, streams.of(None))
    for lk in links:
        if lk.spec.kind == "udpin":
            print(f"listening on udpin:{lk.local_address[0]}:{lk.local_address[1]}",
                  flush=True)
    return vehicle, streams, params


def cmd_stream(args) -> int:
    """A PROFILE that may go live: the pipeline process is forked first, at once (before
    any heavy import, socket or thread: harness.telemetry.producer), and warms up while
    this process checks the inputs and opens the links; it then says whether the run goes
    live (else the run is computed here, before the stream, as with --batch)."""
    early = _early_pipeline(args)
    try:
        plan = _plan(args)
        if args.out and not args.profile:
            raise ValueError("--out: a replay (--from) writes no run folder; give a PROFILE")
        inputs = _profile_inputs(args) if args.profile else None
    except BaseException:
        if early is not None:
            early.cancel()
        raise
    return _stream(args, plan, inputs, early)


def _early_pipeline(args):
    """The live pipeline's process if this run may go live (a PROFILE, not --batch): the
    one forked at launch (harness.cli.main, before the parser was built) or one forked
    now; None otherwise."""
    from harness.telemetry.producer import EarlyPipeline, claim

    early = claim()
    if not args.profile or args.batch:
        if early is not None:
            early.cancel()
        return None
    return early if early is not None else EarlyPipeline()


def _stream(args, plan, inputs, early) -> int:
    from harness.telemetry.timeline import load_run_folder, read_run_info
    from harness.telemetry.vehicle import Beacon

    live = early is not None  # until the pipeline process says otherwise
    info = inputs[3] if inputs else read_run_info(args.from_dir)
    timeline = None
    writer = None
    try:
        if args.out:  # live: the pipeline process writes config.toml (it has the stages)
            writer = _run_writer(args, inputs, config=not live)
        if live:
            early.submit({"inputs": inputs, "imu": args.imu, "args": args, "writer": writer})
            from harness.telemetry.livefeed import LiveTimeline

            timeline = LiveTimeline(info, early, writer)
        vehicle, streams, params = _open_vehicle(args, plan, info)
    except BaseException:
        if early is not None:
            early.cancel()
        if writer is not None:
            writer.discard()
        raise
    report, code, bar, first = None, 0, None, None
    status, why = "complete", ""
    try:
        with Beacon(vehicle):
            from harness.telemetry.messages import prepare

            prepare()  # the builders' lazy loads, while the run is being computed
            if live:
                live = _producer_failed(lambda: _decide(timeline, early, writer, args,
                                                        inputs))
            if live:
                if not args.quiet:  # the progress bar's import, while the pipeline works
                    import tqdm  # noqa: F401
                _producer_failed(timeline.wait_first)
                first = _first_position_record(timeline)
            else:
                timeline = (_compute(args, inputs, writer) if inputs is not None
                            else load_run_folder(args.from_dir))
        params.set_info(timeline.info)
        gc.collect()  # the batch computation's garbage, before the paced part starts
        gc.freeze()  # what exists now (modules, the run) is never traversed again: a live
        # stream allocates chunks as it plays, and full collections over the imports
        # would pause the sender
        bar = _progress(timeline, plan, args.quiet)
        report = _play(timeline, vehicle, streams, plan, bar)
        if live and timeline.error is not None:
            _producer_failed(lambda: _raise(timeline.error))
        if live and not timeline.finished:
            status, why = "stopped", f"--duration-s {plan.duration_s:g}"
    except _FlightFailed as exc:
        print(str(exc), file=sys.stderr)
        code, status, why = exc.code, "failed", str(exc)
    except KeyboardInterrupt:
        print("harness stream: interrupted", file=sys.stderr)
        code, status, why = 130, "interrupted", "interrupted (Ctrl-C or SIGINT)"
    except BaseException:
        status = "discard"
        raise
    finally:
        if live and timeline is not None:
            timeline.stop()
        if bar is not None:
            bar.close()
        vehicle.close()
        if writer is not None:
            _close_writer(writer, status, why, code, timeline.written if live else None,
                          {"producer_waits": timeline.waits.as_dict()} if live else None)
    extra = {"pipeline_peak_rss_mb": (timeline.written or {}).get("peak_rss_mb"),
             "pipeline_private_mb": (timeline.written or {}).get("private_mb"),
             "first_position": first, "producer_waits": timeline.waits.as_dict()} if live else {}
    _summary(args, vehicle, report, plan, "live" if live else "batch", extra)
    return code


def _decide(timeline, early, writer, args, inputs) -> bool:
    """Whether the run goes live (the pipeline process's first word); if not, it is said
    on stderr, the process ends and the run is computed here (config.toml written)."""
    why = timeline.decision()
    if why is None:
        return True
    print(f"harness stream: computing the run before streaming: {why}", file=sys.stderr)
    early.cancel()
    if writer is not None:
        writer.write_config(_run_config(args, inputs))
    return False


def _first_position_record(timeline) -> dict:
    """When the first navigation row is in (the first position goes out at once): seconds
    since this process started (Linux /proc; None elsewhere) and the CPU seconds the sender
    and the pipeline process had used; on a loaded machine the CPU figures say what the
    wall time would be on an idle one."""
    import os
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    since = None
    try:
        stat = Path("/proc/self/stat").read_text()
        start_ticks = int(stat[stat.rindex(")") + 2:].split()[19])  # field 22, starttime
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        since = round(uptime - start_ticks / os.sysconf("SC_CLK_TCK"), 3)
    except (OSError, ValueError, IndexError):
        pass
    from harness.telemetry.producer import heavy_modules_loaded

    return {"after_launch_s": since, "sender_cpu_s": round(ru.ru_utime + ru.ru_stime, 3),
            "pipeline_cpu_s": timeline.first_chunk_cpu_s,
            "sender_heavy_modules": heavy_modules_loaded()}


def _raise(exc):
    raise exc


def _producer_failed(call):
    """``call()``, the live producer's failures mapped like _compute's: trim 3, flight 4,
    bad input a ValueError (exit 2), anything else a RuntimeError with its traceback."""
    from harness.telemetry.livefeed import ProducerError

    try:
        return call()
    except ProducerError as exc:
        if exc.kind == "trim":
            raise _FlightFailed(3, f"harness stream: trim failed: {exc.text}") from None
        if exc.kind == "flight":
            raise _FlightFailed(4, f"harness stream: the flight failed: {exc.text}") from None
        if exc.kind == "input":
            raise ValueError(exc.text) from None
        raise RuntimeError(f"harness stream: the live pipeline failed:\n{exc.text}") from None


def _close_writer(writer, status: str, why: str, code: int, written=None,
                  extra=None) -> None:
    if status == "discard" or code == 3:
        writer.discard()  # bad input, a crash or no flight: nothing half-written is left
        return
    target = writer.close(status, why, written, extra)
    print(f"run folder: {target} ({status})", file=sys.stderr)


def _nav_options(args) -> dict:
    from harness.live_flags import nav_options

    return nav_options(args)


def _run_config(args, inputs) -> dict:
    """config.toml of the run folder: the resolved inputs, as `harness fly` writes them."""
    from dataclasses import asdict

    from harness.cli import _resolved_config
    from harness.live import imu_instance_of
    from harness.pipeline import instance_table, receiver_config
    from harness.sensors.gnss_config import gnss_config_to_table
    from harness.sensors.presets import load_imu_spec

    profile, aircraft, gnss, info = inputs
    config = _resolved_config(profile, aircraft, info.seed, info.truth_rate_hz)
    spec = load_imu_spec(args.imu)
    config["scheme"] = info.scheme
    config["sensors"] = {
        "seed": info.seed, "imu_rate_hz": info.imu_rate_hz,
        "imu_spec": {k: (v.tolist() if hasattr(v, "tolist") else v)
                     for k, v in asdict(spec).items()},
        "imu_instance": instance_table(imu_instance_of(spec, info.seed)),
        "gnss": gnss_config_to_table(receiver_config(info.scheme, gnss))}
    return config


def _run_writer(args, inputs, config: bool = True):
    """The --out folder (refused now if non-empty without --force); ``config``: with its
    config.toml (else the live pipeline process writes it)."""
    from harness.telemetry.livefeed import LiveRunWriter

    return LiveRunWriter(args.out, _run_config(args, inputs) if config else None,
                         force=args.force)






def _play(timeline, vehicle, streams, plan, bar):
    from harness.telemetry.driver import play
    from harness.telemetry.schedule import LinkBudget, Pacer

    budget = LinkBudget(plan.budget_b_s) if plan.budget_b_s is not None else None
    return play(timeline, vehicle, streams, Pacer(plan.speed), plan.duration_s, bar, budget)


def _progress(timeline, plan, quiet):
    if quiet:
        return None
    from tqdm import tqdm

    total = timeline.t_end - timeline.t_start
    if plan.duration_s is not None:
        total = min(total, plan.duration_s)
    return tqdm(total=round(total, 3), unit="s", desc="stream", file=sys.stderr,
                bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]")


def summary_dict(vehicle, report, plan, mode: str = "batch") -> dict:
    links = [{"to": str(lk.spec), "local": f"{lk.local_address[0]}:{lk.local_address[1]}",
              "datagrams": lk.stats.datagrams_out, "send_errors": dict(lk.stats.send_errors),
              "recv_errors": dict(lk.stats.recv_errors), "no_peer": lk.stats.no_peer}
             for lk in vehicle.links]
    out = {"mode": mode, "sent_total": vehicle.total_sent(), "sent": dict(sorted(vehicle.sent.items())),
           "send_errors": vehicle.send_errors(), "links": links,
           "received": dict(sorted(vehicle.received.items())),
           "rejected": dict(sorted(vehicle.rejected.items())),
           "replies_dropped": vehicle.replies_dropped, "signing": vehicle.signing,
           "speed": plan.speed if plan.speed is not None else "max",
           "link_budget_b_s": plan.budget_b_s,
           "link_bytes": [lk.stats.bytes_out for lk in vehicle.links],
           "tlog": str(vehicle.tlog.path) if vehicle.tlog else None,
           "tlog_records": vehicle.tlog.count if vehicle.tlog else 0}
    if report is not None:
        out.update(run_start_s=report.t_start_s, run_end_s=report.t_end_s,
                   run_s=report.t_end_s - report.t_start_s, wall_s=report.wall_s,
                   max_late_s=report.max_late_s, max_late_at_s=report.max_late_at_s,
                   mean_late_s=report.mean_late_s,
                   events=report.events, budget_wait_s=report.budget_wait_s)
    return out


def _summary(args, vehicle, report, plan, mode: str = "batch", extra=None) -> None:
    import resource

    s = summary_dict(vehicle, report, plan, mode)
    s["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    s.update(extra or {})
    if report is not None:
        speed = "max" if plan.speed is None else f"{plan.speed:g}x"
        budget = ("unthrottled" if plan.budget_b_s is None
                  else f"link budget {plan.budget_b_s:.0f} B/s, waited "
                       f"{s['budget_wait_s']:.2f} s for it")
        print(f"streamed {s['run_s']:.2f} s of run time in {s['wall_s']:.2f} s wall "
              f"(speed {speed}, {budget}; latest {s['max_late_s'] * 1e3:.1f} ms behind "
              f"schedule)")
    stalls = (s.get("producer_waits") or {}).get("stalls_over_1_s")
    if stalls and plan.speed is not None:  # (at --speed max the producer sets the pace)
        print("the live pipeline stalled the stream (run time s, wall s waited): "
              + ", ".join(f"{t:g} {w:.2f}" for t, w in stalls))
    print(f"sent {s['sent_total']} frames: "
          + ", ".join(f"{k} {v}" for k, v in s["sent"].items()))
    for lk in s["links"]:
        errs = ", ".join(f"{k} {v}" for k, v in lk["send_errors"].items()) or "none"
        print(f"  {lk['to']} (from {lk['local']}): {lk['datagrams']} datagrams, "
              f"send errors: {errs}")
    if s["received"] or s["rejected"]:
        print("from ground stations: " + (", ".join(f"{k} {v}" for k, v in
                                                    s["received"].items()) or "nothing valid")
              + ("; dropped: " + ", ".join(f"{k} {v}" for k, v in s["rejected"].items())
                 if s["rejected"] else ""))
    if s["tlog"]:
        print(f"tlog: {s['tlog']} ({s['tlog_records']} records)")
    if args.summary:
        from harness.io import write_json

        write_json(s, Path(args.summary))
