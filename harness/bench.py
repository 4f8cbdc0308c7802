"""`harness bench [--quick]`: time every stage of the pipeline, one JSON line per stage.

Stages (full / --quick):
    fly         cruise_1h at 200 Hz (JSBSim + autopilot + truth)   / a 60 s level flight
    sensors     IMU (tactical, 100 Hz) + GNSS (1 Hz) emulation over that truth
    free        free-inertial navigation, 100 Hz IMU
    loose_rts   loosely coupled EKF + RTS smoother, 100 Hz IMU, 1 Hz GNSS
    tight       tightly coupled EKF + RTS smoother
    end_to_end  fly + sense + loose + smooth + score
    process     harness process of that flight's 200 Hz IMU and 5 Hz GNSS written as CSV in
                the import contract: import + loose EKF + RTS (import_wall_s: the reader alone;
                cpu_s / x_real_time_cpu: process CPU time; parquet_*: the same from Parquet)
    campaign    a campaign of 10 runs (5 classes x 2 seeds, loose) sharing one truth, on the
                local process pool (flying included)
    stream      `harness stream PROFILE --speed max` (free, tactical; live) from launch to
                a ground station on loopback: ``stream_first_position_s`` = launch to the
                first GLOBAL_POSITION_INT received, ``stream_peak_rss_mb`` = the stream
                process's peak resident set; ``wall_s`` = launch to exit (2 s streamed);
                ``stream_whole_*``: the whole profile streamed unthrottled (peak RSS of a
                whole live run, its wall time); ``stream_loose_*``: the same 2 s stream
                with the loose filter (live)
    tracking    tracking-model GNSS receiver (--gnss-model tracking: correlators + loops,
                20 ms epochs, 8-12 channels, fixes) over the acceptance flight / the 60 s one
    deep        the deep scheme (vector tracking: the EKF driving the receiver's channel
                bank, 20 ms epochs) + RTS smoother over the acceptance flight / the 60 s
                one (the sensors, scalar receiver included, are built before the timing)
    fly_speed   cruise_1h on c172x: x real time of JSBSim alone at the integrated internal
                rate, of fly (integrated) and of fly --truth-increments inverted, and their
                ratio (harness/flight/speed.py)

Each line: ``stage``, ``sim_s`` (simulated seconds processed; for ``campaign`` the sum over
its runs), ``wall_s`` (median of ``repeat`` timed repetitions after one warm-up on a short
flight: imports, JIT, file cache), ``x_real_time`` = sim_s / wall_s, ``peak_rss_mb``.
Every stage runs in a fresh subprocess (``python -m harness.bench --stage NAME``), so
``peak_rss_mb`` is that process's own peak resident set (``ru_maxrss``: interpreter,
imports, the stage's inputs and its work); for ``campaign`` ``peak_rss_workers_mb`` is the
largest worker process. The truth flown by ``fly`` is cached in a temporary folder for the
later stages. A stage that cannot run prints a line with an ``error`` field instead; the
others go on.
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAGES = ("fly", "sensors", "free", "loose_rts", "tight", "end_to_end", "process", "campaign",
          "stream", "tracking", "deep")
STAGES += ("fly_speed",)  # JSBSim alone vs fly, integrated and inverted: harness/flight/speed.py
QUICK_PROFILE = """name = "bench_quick"
description = "harness bench --quick: one minute of level flight"
aircraft = "c172x"
[start]
mode = "airborne"
lat_deg = 45.0
lon_deg = 6.0
heading_deg = 90
[[maneuver]]
type = "level"
duration_s = 60
"""
IMU_CLASS = "tactical"


def run_bench(quick: bool = False, stages=None, repeat: int | None = None) -> int:
    """Run each stage in its own subprocess and print its JSON line (exit code 0, or 1 when
    a stage crashed without reporting)."""
    stages = list(stages or STAGES)
    bad = [s for s in stages if s not in STAGES]
    if bad:
        raise ValueError(f"--stage {bad[0]!r} unknown; choose from {', '.join(STAGES)}")
    if repeat is not None and repeat < 1:
        raise ValueError("--repeat must be >= 1")
    rc = 0
    with tempfile.TemporaryDirectory(prefix="harness-bench-") as cache:
        for stage in stages:
            cmd = [sys.executable, "-m", "harness.bench", "--stage", stage, "--cache", cache]
            cmd += ["--quick"] if quick else []
            cmd += ["--repeat", str(repeat)] if repeat else []
            try:
                r = subprocess.run(cmd, capture_output=True, text=True,
                                   timeout=300 if quick else 3600)
                line = _json_line(r.stdout)
                if line is None:
                    tail = (r.stderr.strip().splitlines() or ["no output"])[-1]
                    line = {"stage": stage, "error": f"exit {r.returncode}: {tail}"}
                    rc = 1
            except subprocess.TimeoutExpired as exc:
                line, rc = {"stage": stage, "error": f"timed out after {exc.timeout} s"}, 1
            print(json.dumps(line), flush=True)
    return rc


def _json_line(stdout: str) -> dict | None:
    for text in reversed(stdout.strip().splitlines()):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError:
            continue
        if isinstance(obj, dict) and "stage" in obj:
            return obj
    return None


# --------------------------------------------------------------------------- child
class _Ctx:
    def __init__(self, cache: Path, quick: bool):
        from harness.config import load_aircraft, load_profile

        self.cache, self.quick = cache, quick
        short = cache / "bench_quick.toml"
        if not short.is_file():
            short.write_text(QUICK_PROFILE)
        self.short = load_profile(str(short))
        self.profile = self.short if quick else load_profile("cruise_1h")
        self.aircraft = load_aircraft("c172x")
        self.truth_file = cache / f"truth-{self.profile.name}.parquet"

    def fly(self, profile=None):
        from harness.flight.fly import fly

        return fly(profile or self.profile, self.aircraft, truth_rate_hz=200.0).truth

    def truth(self):
        import pandas as pd

        from harness.io import write_parquet

        if self.truth_file.is_file():
            return pd.read_parquet(self.truth_file)
        truth = self.fly()
        write_parquet(truth, self.truth_file)
        return truth

    def gnss(self):
        from harness.sensors.gnss_config import GnssConfig

        return GnssConfig(rate_hz=1.0)

    def sensors(self, truth):
        from harness.pipeline import emulate_sensors

        return emulate_sensors(truth, self.aircraft, IMU_CLASS, self.gnss(), 1, imu_rate_hz=100.0)


def _timed(fn, repeat: int) -> float:
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def _stage_fly(ctx: _Ctx, repeat: int) -> dict:
    from harness.io import write_parquet

    ctx.fly(ctx.short)  # warm-up
    out = {}

    def once():
        out["truth"] = ctx.fly()
    wall = _timed(once, repeat)
    write_parquet(out["truth"], ctx.truth_file)
    return {"sim_s": float(out["truth"].index[-1]), "wall_s": wall,
            "profile": ctx.profile.name, "truth_rate_hz": 200.0}


def _stage_sensors(ctx: _Ctx, repeat: int) -> dict:
    truth = ctx.truth()
    ctx.sensors(truth.iloc[:2001])  # warm-up
    wall = _timed(lambda: ctx.sensors(truth), repeat)
    return {"sim_s": float(truth.index[-1]), "wall_s": wall, "imu": IMU_CLASS,
            "imu_rate_hz": 100.0, "gnss_rate_hz": 1.0}


def _nav_stage(scheme: str):
    def stage(ctx: _Ctx, repeat: int) -> dict:
        from harness.nav.navigate import navigate

        truth = ctx.truth()
        short = truth.iloc[:6001]
        navigate(scheme, short, ctx.sensors(short), ctx.aircraft)  # warm-up (JIT)
        s = ctx.sensors(truth)
        wall = _timed(lambda: navigate(scheme, truth, s, ctx.aircraft), repeat)
        return {"sim_s": float(truth.index[-1]), "wall_s": wall, "imu": IMU_CLASS,
                "imu_rate_hz": 100.0, "gnss_rate_hz": 1.0}
    return stage


def _stage_end_to_end(ctx: _Ctx, repeat: int) -> dict:
    from harness.pipeline import run_navigation

    def once(profile):
        truth = ctx.fly(profile)
        run_navigation(truth, ctx.aircraft, IMU_CLASS, "loose", 1, ctx.gnss(),
                       imu_rate_hz=100.0)
        return truth
    once(ctx.short)  # warm-up
    out = {}

    def timed():
        out["truth"] = once(ctx.profile)
    wall = _timed(timed, repeat)
    return {"sim_s": float(out["truth"].index[-1]), "wall_s": wall,
            "scheme": "loose", "profile": ctx.profile.name}


def _process_csv(ctx: _Ctx, truth, folder: Path, parquet: bool = False) -> Path:
    """The flight's emulated 200 Hz IMU and 5 Hz GNSS as contract CSV (or Parquet) files."""
    from harness.pipeline import emulate_sensors
    from harness.sensors.gnss_config import GnssConfig

    folder.mkdir(parents=True, exist_ok=True)
    s = emulate_sensors(truth, ctx.aircraft, IMU_CLASS, GnssConfig(rate_hz=5.0), 1,
                        imu_rate_hz=200.0)
    cols = ["dtheta_b_x_rad", "dtheta_b_y_rad", "dtheta_b_z_rad", "dv_b_x_m_s", "dv_b_y_m_s",
            "dv_b_z_m_s"]
    if parquet:
        s.imu[cols].to_parquet(folder / "imu.parquet")
        s.gnss.to_parquet(folder / "gnss.parquet")
    else:
        s.imu[cols].to_csv(folder / "imu.csv", float_format="%.17g")
        s.gnss.to_csv(folder / "gnss.csv", float_format="%.17g")
    return folder


def _stage_process(ctx: _Ctx, repeat: int) -> dict:
    """Import + loose + RTS + scoring (no reference) of the contract files, CSV then
    Parquet; ``wall_s`` / ``cpu_s`` are the CSV run's (the slower reader)."""
    from harness.importers import load_log
    from harness.process_cli import process_log
    from harness.sensors.presets import load_imu_spec
    from harness.vehicle import Vehicle

    truth = ctx.truth()
    veh = Vehicle("c172x", "aircraft", "", ctx.aircraft.imu_lever_arm_b_m,
                  ctx.aircraft.gnss_antenna_b_m)
    spec = load_imu_spec(IMU_CLASS)
    warm = _process_csv(ctx, truth.iloc[:12001], ctx.cache / "process-warm")
    process_log(load_log([warm], "csv"), veh, spec, "loose", "gnss", (), None, "")
    out = {"sim_s": float(truth.index[-1]), "imu_rate_hz": 200.0, "gnss_rate_hz": 5.0,
           "scheme": "loose", "format": "csv"}
    for fmt in ("csv", "parquet"):
        full = _process_csv(ctx, truth, ctx.cache / f"process-{fmt}", fmt == "parquet")
        imports = []

        def once():
            t0 = time.perf_counter()
            log = load_log([full], "csv")
            imports.append(time.perf_counter() - t0)
            process_log(log, veh, spec, "loose", "gnss", (), None, "")
        cpu0 = time.process_time()
        wall = _timed(once, repeat)
        cpu = (time.process_time() - cpu0) / repeat  # less sensitive than wall to a shared CPU
        key = "" if fmt == "csv" else "parquet_"
        out.update({f"{key}wall_s": wall,
                    f"{key}import_wall_s": round(statistics.median(imports), 4),
                    f"{key}cpu_s": round(cpu, 4),
                    f"{key}x_real_time_cpu": round(out["sim_s"] / cpu, 1)})
    out["parquet_wall_s"] = round(out["parquet_wall_s"], 4)
    return out


def _campaign_matrix(ctx: _Ctx, profile_path: str, seeds: list[int]):
    from harness.campaign.matrix import matrix_from_table

    table = {"name": "bench", "profiles": [profile_path],
             "imu": ["nautical", "aircraft", "intermediate", "tactical", "automotive"],
             "schemes": ["loose"], "seeds": seeds, "imu_rate_hz": 100}
    return matrix_from_table(table, "harness bench matrix", ctx.cache)


def _stage_campaign(ctx: _Ctx, repeat: int) -> dict:
    import os

    from harness.campaign.runner import run_campaign

    m = _campaign_matrix(ctx, ctx.profile.path, [1, 2])
    warm = _campaign_matrix(ctx, ctx.short.path, [1])
    with tempfile.TemporaryDirectory(dir=ctx.cache) as d:
        run_campaign(warm, Path(d) / "warm", progress=False)
    walls, sims = [], []
    for k in range(repeat):
        with tempfile.TemporaryDirectory(dir=ctx.cache) as d:
            t0 = time.perf_counter()
            o = run_campaign(m, Path(d) / f"c{k}", progress=False)
            walls.append(time.perf_counter() - t0)
        failed = [r for r in o.records if r["status"] != "ok"]
        if failed:
            raise RuntimeError(f"{len(failed)} campaign runs failed: {failed[0]['reason']}")
        sims.append(sum(r["metrics"]["duration_s"] for r in o.records))
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {"sim_s": sims[-1], "wall_s": statistics.median(walls), "runs": len(m.runs),
            "flights": len(m.flights), "scheme": "loose", "workers": os.cpu_count(),
            "peak_rss_workers_mb": round(kids, 1)}


STREAM_SECONDS = 2.0


def _stream_once(profile_path: str, extra: tuple = ("--duration-s", str(STREAM_SECONDS))
                 ) -> tuple[float, float, float]:
    """(launch to first GLOBAL_POSITION_INT, launch to exit, peak RSS MB) of one stream."""
    import os
    import socket

    from pymavlink.dialects.v20 import ardupilotmega as mav

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    import tempfile

    summary = Path(tempfile.mkdtemp(prefix="bench-stream-")) / "summary.json"
    cmd = [sys.executable, "-m", "harness.cli", "stream", profile_path, "--speed", "max",
           *extra, "--quiet", "--to", f"udpout:127.0.0.1:{sock.getsockname()[1]}",
           "--summary", str(summary)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    first = None
    try:
        while first is None and proc.poll() is None:
            try:
                data = sock.recv(65535)
            except socket.timeout:
                continue
            msgs = parser.parse_buffer(data) or []
            if any(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs):
                first = time.perf_counter() - t0
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    finally:
        sock.close()
    wall = time.perf_counter() - t0
    if proc.returncode != 0 or first is None:
        raise RuntimeError(f"harness stream exit {proc.returncode}: "
                           f"{proc.stderr.read().decode()[-300:]}")
    # peak RSS of the stream process plus its live-pipeline process (a sum: conservative,
    # the pages they share after the fork are counted twice); each is in the summary
    s = json.loads(summary.read_text())
    import shutil
    shutil.rmtree(summary.parent, ignore_errors=True)
    own, pipe = s.get("peak_rss_mb", usage.ru_maxrss / 1024), s.get("pipeline_peak_rss_mb")
    _stream_once.last = (own, pipe, s.get("pipeline_private_mb"), s.get("first_position"))
    return first, wall, own + (pipe or 0.0)


def _stage_stream(ctx: _Ctx, repeat: int) -> dict:
    path = str(ctx.profile.path)
    if not ctx.quick:  # warm-up (file cache, numba cache); --quick streams the short one
        _stream_once(str(ctx.short.path))
    runs = [_stream_once(path) for _ in range(repeat)]
    cpu = _stream_once.last[3]  # the last run's CPU seconds until its first position
    loose = _stream_once(path, ("--duration-s", str(STREAM_SECONDS), "--scheme", "loose"))
    return {"sim_s": STREAM_SECONDS, "wall_s": statistics.median(r[1] for r in runs),
            "profile": ctx.profile.name,
            "stream_first_position_s": round(statistics.median(r[0] for r in runs), 3),
            "stream_first_position_cpu": cpu,
            "stream_peak_rss_mb": round(max(r[2] for r in runs), 1),
            "stream_loose_first_position_s": round(loose[0], 3),
            "stream_loose_peak_rss_mb": round(loose[2], 1),
            **_stream_whole(path)}



def _stream_whole(path: str) -> dict:
    """The whole profile streamed live, unthrottled at --speed max (the producer's pace):
    peak RSS of the whole run (the live pipeline keeps a few chunks, whatever the length)
    and its wall time."""
    first, wall, rss = _stream_once(path, ("--unthrottled",))
    own, pipe, private, fp = _stream_once.last
    return {"stream_whole_first_position_s": round(first, 3),
            "stream_whole_wall_s": round(wall, 2), "stream_whole_peak_rss_mb": round(rss, 1),
            "stream_whole_sender_rss_mb": round(own, 1),
            "stream_whole_pipeline_rss_mb": round(pipe or 0.0, 1),
            "stream_whole_pipeline_private_mb": round(private or 0.0, 1),
            # the whole stream's memory counted once: the sender's peak plus the pages only
            # the pipeline holds (its private pages at its end; the rest it shares with the
            # sender since the fork)
            "stream_whole_once_mb": round(own + (private or 0.0), 1),
            "stream_first_position_cpu_s": fp}


def _acceptance_truth(ctx: _Ctx):
    """The acceptance flight's truth (cached), or the quick profile's."""
    import pandas as pd

    from harness.config import load_profile
    from harness.io import write_parquet

    if ctx.quick:
        return ctx.truth(), ctx.profile.name
    name, path = "acceptance", ctx.cache / "truth-acceptance.parquet"
    if path.is_file():
        return pd.read_parquet(path), name
    truth = ctx.fly(load_profile(name))
    write_parquet(truth, path)
    return truth, name


def _stage_deep(ctx: _Ctx, repeat: int) -> dict:
    from harness.nav.navigate import navigate
    from harness.pipeline import emulate_sensors
    from harness.sensors.gnss_config import GnssConfig

    truth, name = _acceptance_truth(ctx)
    cfg = GnssConfig(rate_hz=1.0, model="tracking")
    short = truth.iloc[:6001]
    warm = emulate_sensors(short, ctx.aircraft, IMU_CLASS, cfg, 1, imu_rate_hz=100.0)
    navigate("deep", short, warm, ctx.aircraft)  # warm-up (JIT)
    s = emulate_sensors(truth, ctx.aircraft, IMU_CLASS, cfg, 1, imu_rate_hz=100.0)
    cpu0 = time.process_time()
    wall = _timed(lambda: navigate("deep", truth, s, ctx.aircraft), repeat)
    cpu = (time.process_time() - cpu0) / repeat
    return {"sim_s": float(truth.index[-1]), "wall_s": wall, "profile": name,
            "scheme": "deep", "smoother": "rts", "imu": IMU_CLASS, "imu_rate_hz": 100.0,
            "gnss_rate_hz": 1.0, "t_int_s": 0.02, "cpu_s": round(cpu, 4),
            "x_real_time_cpu": round(float(truth.index[-1]) / cpu, 1)}


def _stage_tracking(ctx: _Ctx, repeat: int) -> dict:
    import numpy as np

    from harness.sensors.gnss_config import GnssConfig
    from harness.sensors.tracking import emulate_gnss_tracking

    truth, name = _acceptance_truth(ctx)
    cfg, lever = GnssConfig(model="tracking"), ctx.aircraft.gnss_antenna_b_m
    emulate_gnss_tracking(truth.iloc[:2001], cfg, lever, np.random.default_rng(1))  # JIT
    out = {}

    def once():
        out["o"] = emulate_gnss_tracking(truth, cfg, lever, np.random.default_rng(1))
    cpu0 = time.process_time()
    wall = _timed(once, repeat)
    cpu = (time.process_time() - cpu0) / repeat  # less sensitive than wall to a shared CPU
    sig_epochs = int(out["o"].receiver.signal.n_epochs)
    channels = int((out["o"].prn != 0).any(axis=0).sum())  # channels that had a satellite
    return {"sim_s": float(truth.index[-1]), "wall_s": wall, "profile": name,
            "channels": channels, "t_int_s": 0.02, "cpu_s": round(cpu, 4),
            "x_real_time_cpu": round(float(truth.index[-1]) / cpu, 1),
            "channel_epochs_per_s": round(sig_epochs * channels / wall)}


_STAGE_FUNCS = {"fly": _stage_fly, "sensors": _stage_sensors, "free": _nav_stage("free"),
                "loose_rts": _nav_stage("loose"), "tight": _nav_stage("tight"),
                "end_to_end": _stage_end_to_end, "process": _stage_process,
                "campaign": _stage_campaign, "stream": _stage_stream, "tracking": _stage_tracking,
                "deep": _stage_deep}
from harness.imu_bench import stage_imu as _stage_imu  # noqa: E402  (IMU alone, options off/on)
STAGES += ("imu",)
_STAGE_FUNCS["imu"] = _stage_imu


def _stage_fly_speed(ctx: _Ctx, repeat: int) -> dict:
    from harness.flight.speed import bench_stage

    return bench_stage(ctx, repeat)


_STAGE_FUNCS["fly_speed"] = _stage_fly_speed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="one harness bench stage (internal)")
    ap.add_argument("--stage", required=True, choices=STAGES)
    ap.add_argument("--cache", required=True)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeat", type=int)
    args = ap.parse_args(argv)
    repeat = args.repeat or (1 if args.quick else 3)
    line = {"stage": args.stage}
    try:
        ctx = _Ctx(Path(args.cache), args.quick)
        res = _STAGE_FUNCS[args.stage](ctx, repeat)
        line.update({"sim_s": round(res.pop("sim_s"), 3), "wall_s": round(res.pop("wall_s"), 4)})
        line["x_real_time"] = round(line["sim_s"] / max(line["wall_s"], 1e-9), 1)
        line["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
        line.update(repeat=repeat, quick=args.quick, **res)
    except Exception as exc:  # the stage cannot run (yet): report it, the others go on
        line["error"] = f"{type(exc).__name__}: {exc}"
    print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
