"""The units of work of a campaign, run in a worker process (local pool or Dask worker).

Both are plain functions of picklable, self-contained specs (the parsed profile, aircraft and
IMU spec travel with the task, so a remote Dask worker needs no access to this machine's
files); they return results and never write into the campaign folder themselves, except
that the local pool's flight task writes the shared truth next to it. A failure is a result
(status "failed" with its reason and the traceback in the log), not an exception.
"""
from __future__ import annotations

import io
import math
import os
import socket
import time
import traceback
import warnings
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from functools import lru_cache

import numpy as np
import pandas as pd

from harness.campaign.matrix import FlightSpec, RunSpec

CURVE_RATE_HZ = 1.0


@dataclass(frozen=True)
class FlightOutcome:
    flight_id: str
    key: dict
    status: str  # "ok" | "failed"
    reason: str | None
    stage: str | None
    sim_s: float
    wall_s: float
    segments: list = field(default_factory=list)
    log: str = ""
    truth_path: str | None = None  # local pool: the truth written to disk
    truth: pd.DataFrame | None = field(default=None, repr=False)  # Dask: kept in memory

    def meta(self) -> "FlightOutcome":
        """The outcome without the truth frame (small, for the client)."""
        return replace(self, truth=None)


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


class _Log:
    """The run's log text, kept in memory and written atomically by the campaign."""

    def __init__(self, title: str):
        self.t0 = time.perf_counter()
        self.buf = io.StringIO()
        self.line(f"{title} on {socket.gethostname()} pid {os.getpid()} at {utc_now()}")

    def line(self, text: str) -> None:
        self.buf.write(f"[{time.perf_counter() - self.t0:8.3f} s] {text}\n")

    def text(self, caught: list) -> str:
        for w in caught:
            self.line(f"warning: {w.category.__name__}: {w.message}")
        return self.buf.getvalue()


def fly_truth(spec: FlightSpec, truth_path: str | None = None) -> FlightOutcome:
    """Fly one truth; write it to ``truth_path`` (atomically) or keep it in the outcome."""
    from harness.flight.fly import FlightFailure, fly
    from harness.flight.jsbsim_model import TrimError
    from harness.io import write_parquet

    log = _Log(f"flight {spec.flight_id}")
    t0 = time.perf_counter()
    status, reason, stage, truth, segments = "ok", None, None, None, []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = fly(spec.profile, spec.aircraft, truth_rate_hz=spec.truth_rate_hz,
                      seed=spec.env_seed, progress=False)
            truth, segments = res.truth, res.segments
        except TrimError as exc:
            status, reason, stage = "failed", f"trim: {exc}", "trim"
        except FlightFailure as exc:
            status, reason, stage = "failed", exc.reason, "flight"
            segments = exc.partial.segments if exc.partial is not None else []
        except ValueError as exc:
            status, reason, stage = "failed", f"bad input: {exc}", "input"
        except Exception as exc:  # a campaign goes on whatever one flight does
            status, reason, stage = "failed", f"{type(exc).__name__}: {exc}", "flight"
            log.line(traceback.format_exc())
    sim_s = float(truth.index[-1]) if truth is not None and len(truth) else 0.0
    log.line(f"{status}: {sim_s:.1f} s flown" + (f"; {reason}" if reason else ""))
    if truth is not None and truth_path is not None:
        write_parquet(truth, truth_path)
        log.line(f"truth written to {truth_path}")
        truth = None
    return FlightOutcome(spec.flight_id, spec.key(), status, reason, stage, sim_s,
                         time.perf_counter() - t0, segments, log.text(caught),
                         truth_path if status == "ok" else None, truth)


def flight_meta(outcome: FlightOutcome) -> FlightOutcome:
    return outcome.meta()


@lru_cache(maxsize=2)
def _read_truth(path: str, mtime_ns: int) -> pd.DataFrame:
    return pd.read_parquet(path)


def _truth_of(ref) -> tuple[pd.DataFrame | None, str | None]:
    """(truth, failure reason) from a truth path or a FlightOutcome."""
    if isinstance(ref, str):
        return _read_truth(ref, os.stat(ref).st_mtime_ns), None
    if ref.status != "ok":
        return None, f"flight failed: {ref.reason}"
    if ref.truth is not None:
        return ref.truth, None
    return _read_truth(ref.truth_path, os.stat(ref.truth_path).st_mtime_ns), None


def run_one(spec: RunSpec, truth_ref) -> dict:
    """Sensors -> navigation -> scoring of one run; returns {"record", "curve", "log"}."""
    from harness.pipeline import emulate_sensors, receiver_config, run_navigation

    log = _Log(f"run {spec.run_id}")
    started, t0 = utc_now(), time.perf_counter()
    timings: dict[str, float] = {}
    status, reason, stage, metrics, curve = "ok", None, None, None, None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            stage = "truth"
            truth, why = _truth_of(truth_ref)
            if why:
                raise _RunFailed(why)
            aircraft = spec.aircraft_config
            timings["truth_s"] = time.perf_counter() - t0
            stage = "sensors"
            s = emulate_sensors(truth, aircraft, spec.imu_spec,
                                receiver_config(spec.scheme, spec.gnss), spec.seed,
                                imu_rate_hz=spec.imu_rate_hz)  # deep: the tracking receiver
            timings["sensors_s"] = time.perf_counter() - t0 - timings["truth_s"]
            log.line(f"sensors: {len(s.imu)} IMU samples, {len(s.gnss)} GNSS fixes")
            stage = "navigation"
            out = run_navigation(truth, aircraft, spec.imu_spec, spec.scheme, spec.seed,
                                 spec.gnss, imu_rate_hz=spec.imu_rate_hz, sensors=s)
            timings["navigation_s"] = (time.perf_counter() - t0 - timings["truth_s"]
                                       - timings["sensors_s"])
            stage = "scoring"
            metrics = out.metrics
            rms = metrics.get("position", {}).get("rms_h_m")
            if rms is None or not math.isfinite(rms):
                raise _RunFailed(f"diverged: horizontal RMS error is {rms}")
            curve = _curve(out, truth)
            stage = None
        except _RunFailed as exc:
            status, reason = "failed", str(exc)
        except Exception as exc:  # a failed run is a result, not a crash
            status, reason = "failed", f"{stage}: {type(exc).__name__}: {exc}"
            log.line(traceback.format_exc())
    timings["total_s"] = time.perf_counter() - t0
    if status == "ok":
        log.line(f"ok: RMS h {metrics['position']['rms_h_m']:.4g} m, "
                 f"final {metrics['position']['final_h_m']:.4g} m")
    else:
        log.line(f"failed: {reason}")
    record = {"run_id": spec.run_id, "flight_id": spec.flight_id, "key": spec.key(),
              "status": status, "reason": reason, "stage": stage if status != "ok" else None,
              "config_hash": spec.config_hash, "metrics": metrics, "timings": timings,
              "started_utc": started, "finished_utc": utc_now(),
              "host": socket.gethostname(), "pid": os.getpid()}
    return {"record": record, "curve": curve, "log": log.text(caught)}


class _RunFailed(Exception):
    pass


def _curve(out, truth: pd.DataFrame) -> pd.DataFrame:
    """The run at ~1 Hz for the report: horizontal / NED errors, the estimated and true
    ground track, and the smoothed horizontal error for filter schemes."""
    from analysis.scoring import align_truth

    err, nav = out.errors, out.result.nav
    t = err.index.to_numpy()
    step = max(1, int(round(1.0 / (CURVE_RATE_HZ * np.median(np.diff(t)))))) if len(t) > 1 else 1
    idx = np.arange(0, len(t), step)
    tt = t[idx]
    tr = align_truth(truth, tt)
    navs = nav.reindex(tt)
    d = {"h_m": err.h_m.to_numpy()[idx], "north_m": err.north_m.to_numpy()[idx],
         "east_m": err.east_m.to_numpy()[idx], "down_m": err.down_m.to_numpy()[idx],
         "lat_rad": navs.lat_rad.to_numpy(), "lon_rad": navs.lon_rad.to_numpy(),
         "truth_lat_rad": tr.lat_rad.to_numpy(), "truth_lon_rad": tr.lon_rad.to_numpy()}
    if out.errors_smoothed is not None:
        d["h_smoothed_m"] = out.errors_smoothed.h_m.reindex(tt).to_numpy()
    return pd.DataFrame(d, index=pd.Index(tt, name="t_s"))
