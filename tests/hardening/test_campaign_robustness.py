"""Issue 15, campaign robustness: workers die with the parent, a crashed or hung worker
does not stop the campaign, damaged outputs are redone, stray temporaries are removed.

The pipeline itself is replaced by tiny module-level fakes (the local pool forks, so the
workers see the monkeypatched functions): what is tested is the campaign's bookkeeping."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from harness.campaign import load_matrix, run_campaign, store, work
from hardening.helpers import LEVEL_SHORT

MATRIX = f"""name = "robust"
profiles = ["{LEVEL_SHORT}"]
imu = ["tactical", "automotive"]
schemes = ["free"]
seeds = [1, 2, 3]
[outage_scenarios]
none = []
"""
# The run every test picks on: (class, seed) = (automotive, 2).
VICTIM = "automotive-free-s2"
CALLS = "HARNESS_TEST_CALLS"  # a file each fake run appends its run id to


def fake_fly(spec, truth_path=None):
    return work.FlightOutcome(spec.flight_id, spec.key(), "ok", None, None, 60.0, 0.0, [],
                              "fake flight\n", truth_path, None)


def _fake_result(spec) -> dict:
    with open(os.environ[CALLS], "a") as fh:
        fh.write(spec.run_id + "\n")
    metrics = {"position": {"rms_h_m": 1.0 + spec.seed, "final_h_m": 2.0}, "duration_s": 60.0}
    curve = pd.DataFrame({"h_m": [0.0, 1.0]}, index=pd.Index([0.0, 1.0], name="t_s"))
    now = work.utc_now()
    rec = {"run_id": spec.run_id, "flight_id": spec.flight_id, "key": spec.key(),
           "status": "ok", "reason": None, "stage": None, "config_hash": spec.config_hash,
           "metrics": metrics, "timings": {"total_s": 0.0}, "started_utc": now,
           "finished_utc": now, "host": "test", "pid": os.getpid()}
    return {"record": rec, "curve": curve, "log": "fake run\n"}


def fake_run_crash(spec, truth_ref):
    if VICTIM in spec.run_id:
        os.kill(os.getpid(), signal.SIGKILL)  # as a segfault or the OOM killer would
    return _fake_result(spec)


def fake_run_crash_often(spec, truth_ref):
    if "-s1-" not in spec.run_id:
        os.kill(os.getpid(), signal.SIGKILL)
    return _fake_result(spec)


def fake_run_hang(spec, truth_ref):
    if VICTIM in spec.run_id:
        time.sleep(3600)
    return _fake_result(spec)


def fake_run(spec, truth_ref):
    return _fake_result(spec)


@pytest.fixture
def campaign(tmp_path, monkeypatch):
    path = tmp_path / "robust.toml"
    path.write_text(MATRIX)
    monkeypatch.setenv(CALLS, str(tmp_path / "calls.txt"))
    monkeypatch.setattr(work, "fly_truth", fake_fly)
    return load_matrix(path), tmp_path / "out"


def _calls(tmp_path: Path) -> list[str]:
    p = tmp_path / "calls.txt"
    return p.read_text().split() if p.is_file() else []


def _by_status(outcome) -> dict[str, str]:
    return {r["run_id"]: (r["status"], r.get("reason") or "") for r in outcome.records}


def test_a_crashed_worker_fails_its_run_only(campaign, monkeypatch):
    matrix, out = campaign
    monkeypatch.setattr(work, "run_one", fake_run_crash)
    o = run_campaign(matrix, out, workers=2, progress=False, timeout_s=None)
    assert o.status == "complete" and o.n_runs == 6
    status = _by_status(o)
    bad = {k: v for k, v in status.items() if v[0] != "ok"}
    assert list(bad) == [r.run_id for r in matrix.runs if VICTIM in r.run_id]
    assert "worker lost" in next(iter(bad.values()))[1]
    assert "SIGKILL" in next(iter(bad.values()))[1]
    assert o.n_ok == 5


def test_many_crashes_fail_only_the_crashing_runs(campaign, monkeypatch):
    # 4 of the 6 runs crash: the pool breaks 4 times, and the 2 good runs, queued behind
    # the crashes, are run again each time until they finish.
    matrix, out = campaign
    monkeypatch.setattr(work, "run_one", fake_run_crash_often)
    o = run_campaign(matrix, out, workers=1, progress=False, timeout_s=None)
    status = _by_status(o)
    assert {k for k, v in status.items() if v[0] == "ok"} == {
        r.run_id for r in matrix.runs if r.seed == 1}
    assert all("worker lost" in v[1] for v in status.values() if v[0] != "ok")
    assert o.status == "complete" and o.n_failed == 4


def test_a_hung_run_times_out_and_the_others_finish(campaign, monkeypatch):
    matrix, out = campaign
    monkeypatch.setattr(work, "run_one", fake_run_hang)
    # The fakes take milliseconds; 5 s is far beyond any of them and far below the hang.
    o = run_campaign(matrix, out, workers=2, progress=False, timeout_s=5.0)
    status = _by_status(o)
    bad = {k: v for k, v in status.items() if v[0] != "ok"}
    assert len(bad) == 1 and VICTIM in next(iter(bad))
    assert next(iter(bad.values()))[1].startswith("timeout")
    assert o.n_ok == 5 and o.status == "complete"


def test_damaged_outputs_are_reported_failed_and_redone(campaign, monkeypatch, tmp_path):
    matrix, out = campaign
    monkeypatch.setattr(work, "run_one", fake_run)
    run_campaign(matrix, out, workers=1, progress=False)
    victim = next(r.run_id for r in matrix.runs if VICTIM in r.run_id)
    (store.run_dir(out, victim) / "curve.parquet").write_bytes(b"PAR1 garbage")
    # Summarising never crashes on it: the run is listed as failed with the reason.
    results = store.load_results(out, [r.run_id for r in matrix.runs])
    rec = next(x["record"] for x in results if x["record"]["run_id"] == victim)
    assert rec["status"] == "failed" and "outputs unreadable" in rec["reason"]
    before = len(_calls(tmp_path))
    o = run_campaign(matrix, out, workers=1, progress=False)
    assert _calls(tmp_path)[before:] == [victim]  # only the damaged run was done again
    assert o.n_skipped == 5 and o.n_ok == 6
    assert len(store.read_curve(out, victim)) == 2


def test_stray_temporaries_are_removed_on_resume(campaign, monkeypatch):
    matrix, out = campaign
    monkeypatch.setattr(work, "run_one", fake_run)
    run_campaign(matrix, out, workers=1, progress=False)
    rid = matrix.runs[0].run_id
    strays = [store.run_dir(out, rid) / ".curve.parquet.abc123.tmp",
              store.flight_dir(out, matrix.flights[0].flight_id) / ".truth.parquet.x.tmp",
              out / ".campaign.json.y.tmp"]
    for s in strays:
        s.write_bytes(b"half written")
    run_campaign(matrix, out, workers=1, progress=False)
    assert not any(s.exists() for s in strays)


WORKERS_SCRIPT = textwrap.dedent("""
    import sys, time
    from harness.campaign.executors import LocalExecutor
    ex = LocalExecutor(2, timeout_s=None)
    futs = [ex.pool.submit(time.sleep, 600) for _ in range(2)]
    while len(ex.pool._processes or {}) < 2:
        time.sleep(0.05)
    print(" ".join(str(p) for p in ex.pool._processes), flush=True)
    time.sleep(600)
""")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in state  # a zombie waiting for its reaper is dead


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_pool_workers_die_when_the_campaign_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", WORKERS_SCRIPT], stdout=subprocess.PIPE,
                              text=True)
    try:
        pids = [int(x) for x in parent.stdout.readline().split()]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        parent.kill()  # SIGKILL: no chance to clean up
        parent.wait()
        deadline = time.monotonic() + 30.0  # the watchdog polls every 0.5 s
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(p) for p in pids), "pool workers outlived their campaign"
    finally:
        parent.kill()
        for p in pids if "pids" in dir() else []:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
