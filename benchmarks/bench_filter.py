"""Benchmark: loosely coupled EKF + RTS smoother and tightly coupled EKF + RTS over one hour.

The JSBSim cruise_1h flight (flown once, cached in runs/bench/cruise_1h_truth.parquet),
tactical IMU at 100 Hz, GNSS at 1 Hz; the time is ``navigate()``: strapdown, covariance
propagation, updates, RTS smoother and both navigation solutions (filtered and smoothed,
NavSolution frames at 100 Hz). Median of 3 runs after a warm-up run (numba JIT).
With ``--cov-rates`` also the effect of the covariance sub-step rate on time and on the
solution (RMS difference of the filtered horizontal position against 100 Hz sub-steps).

Prints one JSON line per stage: stage, sim_s, wall_s, x_real_time, peak_rss_mb (+ extras).
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import time
from pathlib import Path

import numpy as np
import pandas as pd

from harness.config import load_aircraft, load_profile
from harness.nav.filter import FilterOptions
from harness.nav.navigate import navigate
from harness.pipeline import emulate_sensors
from harness.sensors.gnss_config import gnss_config_from_table

CACHE = Path("runs/bench/cruise_1h_truth.parquet")


def truth() -> pd.DataFrame:
    if CACHE.exists():
        return pd.read_parquet(CACHE)
    from harness.flight.fly import fly
    from harness.io import write_parquet

    prof = load_profile("cruise_1h")
    res = fly(prof, load_aircraft(prof.aircraft), progress=False)
    write_parquet(res.truth, CACHE)
    return res.truth


def _rss() -> float:
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def timed(fn, reps: int = 3):
    fn()  # warm-up
    walls = []
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cov-rates", action="store_true", help="also compare sub-step rates")
    args = ap.parse_args()
    tr = truth()
    prof = load_profile("cruise_1h")
    ac = load_aircraft(prof.aircraft)
    s = emulate_sensors(tr, ac, "tactical", gnss_config_from_table(prof.gnss), 1, 100.0)
    sim = float(s.imu.index[-1] - s.imu.index[0])
    sats = s.gnss_raw.groupby("t_s").size()
    for scheme in ("loose", "tight"):
        wall, res = timed(lambda: navigate(scheme, tr, s, ac))
        line = {"stage": f"{scheme}_rts", "sim_s": round(sim, 1), "wall_s": round(wall, 3),
                "x_real_time": round(sim / wall), "peak_rss_mb": _rss(),
                "imu_hz": 100, "gnss_hz": 1, "states": res.info["filter"]["states"]}
        if scheme == "tight":
            line["satellites_mean"] = round(float(sats.mean()), 1)
        print(json.dumps(line), flush=True)
    if args.cov_rates:
        ref = navigate("loose", tr, s, ac, options=FilterOptions(cov_rate_hz=100.0)).nav
        for hz in (1.0, 2.0, 10.0, 100.0):
            wall, res = timed(lambda: navigate("loose", tr, s, ac,
                                               options=FilterOptions(cov_rate_hz=hz)), reps=1)
            d = np.hypot((res.nav.lat_rad - ref.lat_rad) * 6.37e6,
                         (res.nav.lon_rad - ref.lon_rad) * 6.37e6 * np.cos(ref.lat_rad))
            print(json.dumps({"stage": "loose_cov_rate", "cov_rate_hz": hz,
                              "wall_s": round(wall, 3), "x_real_time": round(sim / wall),
                              "rms_h_diff_vs_100hz_m": float(np.sqrt(np.mean(d**2)))}),
                  flush=True)


if __name__ == "__main__":
    main()
