"""`harness compare`: one truth, many IMU classes and seeds, run in parallel on local cores."""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np
import pandas as pd

CLASSES = ("nautical", "aircraft", "intermediate", "tactical", "automotive")
CHECKPOINTS_S = (100.0, 300.0, 600.0)

_WORKER: dict = {}


@dataclass(frozen=True)
class RunSpec:
    imu: str
    seed: int
    scheme: str


def _init_worker(truth_path: str, aircraft_name: str, gnss_table: dict,
                 imu_rate_hz: float = 100.0) -> None:
    from harness.config import load_aircraft
    from harness.sensors.gnss_config import gnss_config_from_table

    _WORKER["truth"] = pd.read_parquet(truth_path)
    _WORKER["aircraft"] = load_aircraft(aircraft_name)
    _WORKER["gnss"] = gnss_config_from_table(gnss_table)
    _WORKER["imu_rate_hz"] = imu_rate_hz


def run_one(spec: RunSpec) -> dict:
    """Sensors + navigation + scoring for one (class, seed, scheme) on the shared truth.
    Free: from the true initial state; filters: from the truth plus initial errors drawn
    from the filter's initial sigmas (seeded), so the covariance starts honest."""
    from analysis.scoring import h_error_at
    from harness.pipeline import run_navigation

    truth, ac = _WORKER["truth"], _WORKER["aircraft"]
    from harness.nav.free import InitialErrors

    run = run_navigation(truth, ac, spec.imu, spec.scheme, spec.seed, _WORKER["gnss"],
                         imu_rate_hz=_WORKER.get("imu_rate_hz", 100.0),
                         errors=InitialErrors() if spec.scheme == "free" else None)
    m = run.metrics
    m["imu"] = spec.imu
    err = run.errors
    m["h_err_at"] = h_error_at(err, CHECKPOINTS_S)
    step = max(1, int(round(1.0 / np.median(np.diff(err.index)))))  # ~1 Hz curve
    m["curve"] = {"t_s": err.index.to_numpy()[::step].tolist(),
                  "h_m": err.h_m.to_numpy()[::step].tolist()}
    return m


def run_matrix(truth_path: str, aircraft_name: str, gnss_table: dict, specs: list[RunSpec],
               workers: int | None = None, progress: bool = True,
               imu_rate_hz: float = 100.0) -> list[dict]:
    """Run every spec; a failed run is recorded with its reason and the others go on."""
    from tqdm import tqdm

    workers = workers or os.cpu_count() or 1
    results: list[dict] = []
    with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker,
                             initargs=(truth_path, aircraft_name, gnss_table,
                                       imu_rate_hz)) as pool:
        futs = {pool.submit(run_one, s): s for s in specs}
        bar = tqdm(total=len(futs), unit="run", disable=not progress, desc="compare")
        for fut in as_completed(futs):
            s = futs[fut]
            try:
                results.append({"status": "ok", **fut.result()})
            except Exception as exc:  # a failed run is a result, not a crash
                results.append({"status": "failed", "imu": s.imu, "seed": s.seed,
                                "scheme": s.scheme, "reason": f"{type(exc).__name__}: {exc}"})
            bar.update(1)
        bar.close()
    results.sort(key=lambda r: (r["scheme"], r["imu"], r["seed"]))
    return results


def _stat(values) -> dict:
    v = np.array([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
            "n": int(v.size)}


def summarize(results: list[dict]) -> dict:
    """Per (scheme, class): mean and spread over seeds of the drift figures."""
    out: dict = {}
    for r in results:
        if r["status"] != "ok":
            continue
        out.setdefault(r["scheme"], {}).setdefault(r["imu"], []).append(r)
    table: dict = {}
    for scheme, by_imu in out.items():
        for imu, rs in by_imu.items():
            row = {f"h_err_at_{int(t)}s_m": _stat([x["h_err_at"][f"{int(t)}s"] for x in rs])
                   for t in CHECKPOINTS_S}
            ttm = [x["drift"]["time_to_100m_s"] for x in rs]
            row["time_to_100m_s"] = _stat(ttm)
            row["never_reached_100m"] = sum(v is None for v in ttm)
            row["rms_h_m"] = _stat([x["position"]["rms_h_m"] for x in rs])
            row["rms_v_m"] = _stat([x["position"]["rms_v_m"] for x in rs])
            row["rms_yaw_deg"] = _stat([x["attitude"]["rms_yaw_deg"] for x in rs])
            if "smoothed" in rs[0]:
                row["smoothed_rms_h_m"] = _stat([x["smoothed"]["position"]["rms_h_m"] for x in rs])
                row["nees_norm"] = _stat([x["consistency"]["nees_norm"] for x in rs])
                row["frac_in_95"] = _stat([x["consistency"]["frac_in_95"] for x in rs])
                row["gnss_rejected"] = _stat([x["gnss"]["rejected"] for x in rs])
                row["diverged"] = sum(bool(x["divergence"]["diverged"]) for x in rs)
            row["outages"] = [
                {"kind": o.get("kind", "outage"), "n_sats": o.get("n_sats"),
                 "start_s": o["start_s"], "duration_s": o["duration_s"],
                 "max_h_drift_m": _stat([x["outages"][i]["max_h_drift_m"] for x in rs]),
                 **({"smoothed_max_h_drift_m": _stat(
                     [x["smoothed"]["outages"][i]["max_h_drift_m"] for x in rs])}
                    if "smoothed" in rs[0] else {})}
                for i, o in enumerate(rs[0].get("outages", []))]
            table.setdefault(scheme, {})[imu] = row
    return table
