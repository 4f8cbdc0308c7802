"""The campaign folder (every file written atomically through harness.io)::

    OUT/campaign.json                 matrix summary, status, timings, git commit, packages
    OUT/flights/FLIGHT_ID/flight.json status, reason, timings, maneuver segments
    OUT/flights/FLIGHT_ID/flight.log
    OUT/flights/FLIGHT_ID/truth.parquet   (local pool; a Dask cluster keeps it in memory)
    OUT/runs/RUN_ID/result.json       written last: status, reason, key, metrics, timings
    OUT/runs/RUN_ID/metrics.json      (ok runs) the run's metrics.json
    OUT/runs/RUN_ID/curve.parquet     (ok runs) ~1 Hz errors and ground tracks for the report
    OUT/runs/RUN_ID/run.log

A run is finished when its result.json exists: a killed campaign keeps every finished run
and a rerun skips them.
"""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pandas as pd

from harness.io import write_json, write_parquet, write_text


def run_dir(out: Path, run_id: str) -> Path:
    return Path(out) / "runs" / run_id


def flight_dir(out: Path, flight_id: str) -> Path:
    return Path(out) / "flights" / flight_id


def write_run(out: Path, result: dict) -> None:
    rec = result["record"]
    d = run_dir(out, rec["run_id"])
    write_text(result.get("log", ""), d / "run.log")
    if rec["status"] == "ok":
        write_json(rec["metrics"], d / "metrics.json")
        if result.get("curve") is not None:
            write_parquet(result["curve"], d / "curve.parquet")
    else:
        (d / "metrics.json").unlink(missing_ok=True)
        (d / "curve.parquet").unlink(missing_ok=True)
    write_json(rec, d / "result.json")  # last: marks the run finished


def read_record(out: Path, run_id: str) -> dict | None:
    p = run_dir(out, run_id) / "result.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # unreadable = not finished; the run is done again


def read_curve(out: Path, run_id: str) -> pd.DataFrame | None:
    p = run_dir(out, run_id) / "curve.parquet"
    return pd.read_parquet(p) if p.is_file() else None


def verify_run(out: Path, rec: dict) -> str | None:
    """None if the outputs of the finished ok run ``rec`` read back, else what is wrong
    (a file a disk error, a crash of another tool or a user damaged after the fact)."""
    d = run_dir(out, rec["run_id"])
    try:
        metrics = json.loads((d / "metrics.json").read_text())
        if not isinstance(metrics, dict):
            return "metrics.json is not a JSON object"
        curve = d / "curve.parquet"
        if curve.exists():
            pd.read_parquet(curve)
        elif rec.get("metrics") is not None:
            return "curve.parquet is missing"
    except (OSError, ValueError) as exc:  # pyarrow's ArrowInvalid is a ValueError
        return f"{type(exc).__name__}: {exc}"
    return None


def remove_stray_temporaries(out: Path) -> list[Path]:
    """Delete the half-written temporary files (``.NAME.*.tmp`` of harness.io) a killed
    attempt left anywhere in the campaign folder; returns what was removed."""
    removed = []
    for p in Path(out).rglob(".*.tmp"):
        if p.is_file():
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def write_flight(out: Path, outcome) -> None:
    d = flight_dir(out, outcome.flight_id)
    write_text(outcome.log, d / "flight.log")
    meta = {k: v for k, v in asdict(outcome.meta()).items() if k not in ("truth", "log")}
    write_json(meta, d / "flight.json")


def read_flight(out: Path, flight_id: str) -> dict | None:
    p = flight_dir(out, flight_id) / "flight.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def truth_path(out: Path, flight_id: str) -> Path:
    return flight_dir(out, flight_id) / "truth.parquet"


def load_results(out: Path, run_ids, with_curves: bool = True) -> list[dict]:
    """The finished runs among ``run_ids`` as {"record", "curve"}, in run-id order."""
    results = []
    for rid in sorted(run_ids):
        rec = read_record(out, rid)
        if rec is None:
            continue
        curve = None
        if rec["status"] == "ok":
            bad = verify_run(out, rec)
            if bad is not None:  # never crash a report on one damaged run: it failed
                rec = {**rec, "status": "failed", "stage": "outputs", "metrics": None,
                       "reason": f"outputs unreadable ({bad}); rerun the campaign to redo it"}
            elif with_curves:
                curve = read_curve(out, rid)
        results.append({"record": rec, "curve": curve})
    return results
