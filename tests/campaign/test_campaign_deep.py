"""A campaign with scheme deep (issue 13: deep is available in `campaign` like the others):
the runs build the tracking receiver by themselves, finish, and record the deep receiver's
lock summary next to the usual metrics, in the run folders and in the history database."""
from __future__ import annotations

import json

import pytest
from conftest import LEVEL_SHORT

from harness.campaign import load_matrix, run_campaign, store
from harness.history import History

MATRIX = """name = "tiny_deep"
description = "test matrix: tight and deep on one minute of level flight"
profiles = ["{profile}"]
imu = ["tactical"]
schemes = ["tight", "deep"]
seeds = [1]
[outage_scenarios]
none = []
gap = [[20, 15]]
"""


@pytest.fixture(scope="module")
def deep_campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("deep_campaign")
    path = d / "tiny_deep.toml"
    path.write_text(MATRIX.format(profile=LEVEL_SHORT))
    m = load_matrix(path)
    with History(d / "history.sqlite") as h:
        outcome = run_campaign(m, d / "out", history=h, workers=1, progress=False)
    return {"dir": d, "matrix": m, "outcome": outcome, "db": d / "history.sqlite"}


def test_deep_campaign_runs_and_records(deep_campaign):
    o, d = deep_campaign["outcome"], deep_campaign["dir"]
    assert o.status == "complete" and o.n_runs == 4
    assert all(r["status"] == "ok" for r in o.records), [r.get("reason") for r in o.records]
    deep = [r for r in o.records if r["key"]["scheme"] == "deep"]
    assert len(deep) == 2
    for r in deep:
        m = json.loads((store.run_dir(d / "out", r["run_id"]) / "metrics.json").read_text())
        # the run used the deep receiver (vector tracking), not the scalar loops, and says so
        assert m["tracking"]["receiver"] == "deep" and m["tracking_scalar"]["receiver"] == "scalar"
        for key in ("cn0_lost_db_hz", "time_to_reacquire_s", "reacquisition_attempts"):
            assert key in m["tracking"]
        # a benign minute of level flight with a tactical IMU: metre level (tests/nav/
        # test_deep.py measures 0.5-0.7 m on a 1-2 min turn)
        assert m["position"]["rms_h_m"] < 3.0
        assert r["metrics"]["position"]["rms_h_m"] == m["position"]["rms_h_m"]


def test_deep_campaign_numbers_are_the_pipelines(deep_campaign):
    """What the campaign recorded for deep is exactly what the pipeline computes for the
    same truth, inputs and seed (campaign runs are deterministic and use the scheme)."""
    import pandas as pd

    from harness.pipeline import run_navigation

    o, m, d = deep_campaign["outcome"], deep_campaign["matrix"], deep_campaign["dir"]
    spec = next(r for r in m.runs if r.scheme == "deep" and r.outage == "none")
    rec = next(r for r in o.records if r["run_id"] == spec.run_id)
    truth = pd.read_parquet(store.flight_dir(d / "out", spec.flight_id) / "truth.parquet")
    out = run_navigation(truth, spec.aircraft_config, spec.imu_spec, "deep", spec.seed,
                         spec.gnss, imu_rate_hz=spec.imu_rate_hz)
    assert out.metrics["position"]["rms_h_m"] == rec["metrics"]["position"]["rms_h_m"]
    assert out.metrics["tracking"]["receiver"] == "deep"


def test_deep_campaign_outage_and_history(deep_campaign):
    o = deep_campaign["outcome"]
    deep = [r for r in o.records if r["key"]["scheme"] == "deep"]
    # the outage scenario removes GNSS from 20 to 35 s for deep too (its drift is recorded)
    gap = next(r for r in deep if r["key"]["outage"] == "gap")
    assert gap["metrics"]["outages"][0]["start_s"] == 20.0
    with History(deep_campaign["db"]) as h:
        rows = h.run_records(o.campaign_id)
    assert sorted(r["key"]["scheme"] for r in rows) == ["deep", "deep", "tight", "tight"]
    assert all(r["status"] == "ok" for r in rows)
