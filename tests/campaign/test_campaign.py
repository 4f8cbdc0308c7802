"""Campaign execution: shared truth, failures recorded, files, history rows, resume after an
interrupt or a kill, and the same numbers on a Dask cluster as on the local pool."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import LEVEL_SHORT, write_matrix

from harness.campaign import load_matrix, run_campaign, store
from harness.history import SCHEMA_VERSION, History


def _metrics(records):
    return {r["run_id"]: (r["status"], r["reason"], r["metrics"]) for r in records}


def test_pool_campaign_records_every_run(pool_campaign):
    o, m, d = pool_campaign["outcome"], pool_campaign["matrix"], pool_campaign["dir"]
    assert o.status == "complete" and o.n_runs == len(m.runs) == 16
    ok = [r for r in o.records if r["status"] == "ok"]
    failed = [r for r in o.records if r["status"] != "ok"]
    assert {r["key"]["profile"] for r in ok} == {"level_short"} and len(ok) == 8
    # The crash flight fails physically: each of its runs is recorded with the reason, and
    # the campaign goes on with the other profile's runs.
    assert len(failed) == 8 and {r["key"]["profile"] for r in failed} == {"crash"}
    assert all(r["reason"].startswith("flight failed: ground impact") for r in failed)
    # Truth flown once per (profile, aircraft, environment seed).
    flights = sorted((d / "out" / "flights").iterdir())
    assert len(flights) == 2
    ok_flight = next(f for f in flights if f.name.startswith("level_short"))
    assert (ok_flight / "truth.parquet").is_file()
    assert json.loads((ok_flight / "flight.json").read_text())["status"] == "ok"
    for r in o.records:
        rd = store.run_dir(d / "out", r["run_id"])
        assert (rd / "result.json").is_file() and (rd / "run.log").is_file()
        assert (rd / "metrics.json").is_file() == (r["status"] == "ok")
        assert (rd / "curve.parquet").is_file() == (r["status"] == "ok")
    log = (store.run_dir(d / "out", ok[0]["run_id"]) / "run.log").read_text()
    assert "sensors:" in log and "ok: RMS h" in log
    # Free-inertial tactical drifts more than aircraft grade; outage drift recorded.
    tac = [r for r in ok if r["key"]["imu"] == "tactical"]
    air = [r for r in ok if r["key"]["imu"] == "aircraft"]
    rms = lambda rs: sum(r["metrics"]["position"]["rms_h_m"] for r in rs) / len(rs)  # noqa: E731
    assert rms(air) < rms(tac)
    gap = next(r for r in ok if r["key"]["outage"] == "gap")
    assert gap["metrics"]["outages"][0]["start_s"] == 20.0
    assert not list((d / "out").rglob("*.tmp"))  # atomic writes leave no temporaries


def test_history_rows(pool_campaign):
    o = pool_campaign["outcome"]
    with History(pool_campaign["db"]) as h:
        assert h.version == SCHEMA_VERSION
        c = h.campaign(o.campaign_id)
        assert c["status"] == "complete" and c["n_ok"] == 8 and c["n_failed"] == 8
        assert c["git_commit"] == "unknown" or len(c["git_commit"]) == 40
        pk = json.loads(c["packages_json"])
        assert pk["numpy"] and pk["flight-test-nav-harness"] == "0.1.0" and "dask" in pk
        assert len(pk["harness_source_sha256"]) == 64
        recs = h.run_records(o.campaign_id)
        assert len(recs) == 16
        assert _metrics(recs) == _metrics(o.records)
        row = h.db.execute("SELECT seed, env_seed, config_json, timings_json FROM runs "
                           "WHERE status = 'ok' LIMIT 1").fetchone()
        assert row["env_seed"] == 1 and row["seed"] in (1, 2)
        assert json.loads(row["config_json"])["imu"]["name"] in ("tactical", "aircraft")
        assert json.loads(row["timings_json"])["total_s"] > 0
        flights = h.db.execute("SELECT status, reason FROM flights ORDER BY profile").fetchall()
        assert [f["status"] for f in flights] == ["failed", "ok"]
        n = h.db.execute("SELECT COUNT(*) FROM metrics WHERE name = 'position.rms_h_m'").fetchone()
        assert n[0] == 8


def test_interrupt_keeps_finished_runs_and_resume_skips_them(pool_campaign, tmp_path):
    """Ctrl-C (KeyboardInterrupt raised after the third saved run): the finished runs stay,
    the campaign is 'interrupted'; the same campaign again skips them and gives the same
    numbers as an uninterrupted one."""
    m = pool_campaign["matrix"]
    seen = []

    def stop_after_three(rec):
        seen.append(rec["run_id"])
        if len(seen) == 3:
            raise KeyboardInterrupt

    db = tmp_path / "h.sqlite"
    with History(db) as h, pytest.raises(KeyboardInterrupt):
        run_campaign(m, tmp_path / "out", history=h, workers=2, progress=False,
                     on_result=stop_after_three)
    done = {p.parent.name: p.stat().st_mtime_ns
            for p in (tmp_path / "out" / "runs").glob("*/result.json")}
    assert set(seen) <= set(done) and 3 <= len(done) < len(m.runs)
    assert json.loads((tmp_path / "out" / "campaign.json").read_text())["status"] == "interrupted"
    with History(db) as h:
        assert h.campaigns()[0]["status"] == "interrupted"
        o = run_campaign(m, tmp_path / "out", history=h, workers=2, progress=False)
        assert len(h.campaigns()) == 1  # the same campaign, resumed
        assert h.campaigns()[0]["status"] == "complete"
        assert len(h.run_records(o.campaign_id)) == len(m.runs)
    assert o.n_skipped == len(done) and o.n_ok + o.n_failed == len(m.runs)
    for rid, mtime in done.items():  # the finished runs were not run again
        assert (tmp_path / "out" / "runs" / rid / "result.json").stat().st_mtime_ns == mtime
    assert _metrics(o.records) == _metrics(pool_campaign["outcome"].records)
    attempts = json.loads((tmp_path / "out" / "campaign.json").read_text())["attempts"]
    assert [a["status"] for a in attempts] == ["interrupted", "complete"]


@pytest.mark.parametrize("sig", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])
def test_signal_to_cli_keeps_runs_and_resumes(tmp_path, sig):  # one signal in CI (same path)
    """`harness campaign` stopped by Ctrl-C (SIGINT) or kill (SIGTERM) mid-way exits 130
    with its finished runs kept; run again it skips them."""
    path = write_matrix(tmp_path, schemes=("free", "loose"))
    path.write_text(path.read_text().replace('imu = ["tactical", "aircraft"]',
                                             'imu = ["nautical", "aircraft", "intermediate", '
                                             '"tactical", "automotive"]')
                    .replace("seeds = [1, 2]", "seeds = [1, 2, 3, 4]"))
    out, db = tmp_path / "out", tmp_path / "h.sqlite"
    cmd = [sys.executable, "-m", "harness.cli", "campaign", str(path), "--out", str(out),
           "--db", str(db), "--quiet", "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(out.glob("runs/*/result.json")) and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(proc.pid, sig)
    # a hang guard, not a speed check: on a fresh clone the workers may still be compiling
    # the numba kernels (no cache yet) when the signal lands, and a worker finishes its
    # compile before it can stop
    _, err = proc.communicate(timeout=300)
    done = {p.parent.name for p in out.glob("runs/*/result.json")}
    total = len(load_matrix(path).runs)
    if proc.returncode == 0:  # pragma: no cover - finished before the signal landed
        pytest.skip("the campaign finished before the signal arrived")
    assert proc.returncode == 130, err
    assert "resume" in err and 1 <= len(done) < total
    assert json.loads((out / "campaign.json").read_text())["status"] == "interrupted"
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{len(done)} resumed of {total} runs" in r.stdout
    assert len(list(out.glob("runs/*/result.json"))) == total


def test_dask_local_cluster_gives_the_same_numbers(pool_campaign, tmp_path):
    distributed = pytest.importorskip("distributed")
    m = pool_campaign["matrix"]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        o = run_campaign(m, tmp_path / "dask", scheduler=cluster.scheduler_address,
                         progress=False)
    assert o.executor.startswith("Dask scheduler tcp://")
    assert o.status == "complete" and o.n_ok == 8 and o.n_failed == 8
    assert _metrics(o.records) == _metrics(pool_campaign["outcome"].records)
    # On a cluster the truth stays in the cluster's memory, not in the campaign folder.
    assert not list((tmp_path / "dask").rglob("truth.parquet"))
    curve_pool = store.read_curve(pool_campaign["dir"] / "out", o.records[-1]["run_id"])
    curve_dask = store.read_curve(tmp_path / "dask", o.records[-1]["run_id"])
    if curve_pool is not None:
        assert curve_pool.equals(curve_dask)


def test_bad_scheduler_address_is_a_value_error(pool_campaign, tmp_path):
    with pytest.raises(ValueError, match="tcp://HOST:PORT"):
        run_campaign(pool_campaign["matrix"], tmp_path / "x", scheduler="localhost:1",
                     progress=False)


def test_level_short_only_matrix_runs_loose_or_records_why(tmp_path):
    """Filter schemes are used like free: each run is ok or failed with its reason."""
    m = load_matrix(write_matrix(tmp_path, profiles=[str(LEVEL_SHORT)], schemes=("loose",)))
    o = run_campaign(m, tmp_path / "out", workers=2, progress=False)
    assert o.n_ok + o.n_failed == len(m.runs) == 8
    for r in o.records:
        if r["status"] == "ok":
            assert "smoothed" in r["metrics"] and "consistency" in r["metrics"]
        else:
            assert r["reason"]
