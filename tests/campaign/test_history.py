"""The SQLite results history: schema version, campaigns, `harness history` trends and pins."""
from __future__ import annotations

import shutil
import sqlite3

import pytest
from conftest import harness

from harness.history import SCHEMA_VERSION, History


def test_schema_is_versioned(tmp_path):
    db = tmp_path / "h.sqlite"
    with History(db) as h:
        assert h.version == SCHEMA_VERSION == 1
        tables = {r[0] for r in h.db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        assert {"campaigns", "flights", "runs", "metrics", "baselines"} <= tables
    with History(db) as h:  # opening again migrates nothing
        assert h.version == SCHEMA_VERSION
    con = sqlite3.connect(db)
    con.execute("PRAGMA user_version = 99")
    con.close()
    with pytest.raises(ValueError, match="schema version 99 is newer"):
        History(db)


def test_record_run_replaces_in_one_transaction(pool_campaign, tmp_path):
    rec = next(r for r in pool_campaign["outcome"].records if r["status"] == "ok")
    with History(tmp_path / "h.sqlite") as h:
        args = ("t", "f", str(tmp_path), {}, "unknown", {}, "local", "now", 1)
        cid = h.start_campaign(*args)
        assert h.start_campaign(*args) == cid  # same folder and fingerprint: same campaign
        h.record_run(cid, rec)
        h.record_run(cid, rec)  # a resumed campaign records a skipped run again
        n_runs = h.db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
        names = h.db.execute("SELECT COUNT(*), COUNT(DISTINCT name) FROM metrics").fetchone()
        assert n_runs == 1 and names[0] == names[1] > 10
        bad = dict(rec, metrics={"position": {"rms_h_m": 1.0}}, run_id=None)
        with pytest.raises(sqlite3.IntegrityError):
            h.record_run(cid, bad)
        assert h.db.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 1  # rolled back


def test_history_cli_trend_list_and_pin(nights):
    db = nights["db"]
    r = harness("history", "position.rms_h_m", "--last", "30", "--db", db, check_rc=0)
    lines = r.stdout.splitlines()
    assert lines[0].startswith("position.rms_h_m: Monte Carlo mean per group over 3 campaign(s)")
    assert any("/gap/free/tactical" in x for x in lines)
    assert "campaigns: 1 (" in r.stdout
    r = harness("history", "position.rms_h_m", "--db", db, "--group", "none/free/aircraft",
                check_rc=0)
    assert sum("/free/" in x for x in r.stdout.splitlines()[2:-1]) == 1
    r = harness("history", "--db", db, check_rc=0)
    assert "tiny_nightly" in r.stdout and "complete" in r.stdout
    r = harness("history", "--metrics", "--db", db, check_rc=0)
    assert "drift.time_to_100m_s" in r.stdout.split()
    r = harness("history", "no.such_metric", "--db", db)
    assert r.returncode == 2 and "no values of metric" in r.stderr
    r = harness("history", "--pin", "1", "--db", db, check_rc=0)
    assert "pinned baseline of 'tiny_nightly'" in r.stdout
    with History(db) as h:
        assert h.baseline("tiny_nightly")["id"] == 1


def test_pinned_baseline_from_history(nights, tmp_path):
    """With campaign 1 pinned, a nightly compares against it (on copies of the nights'
    database and night-2 folder, so the other tests see the nights as they were)."""
    from harness.campaign import load_matrix
    from harness.campaign.nightly import run_nightly
    from harness.campaign.work import utc_now

    shutil.copyfile(nights["db"], tmp_path / "h.sqlite")
    shutil.copytree(nights["dir"] / "n2" / "campaign", tmp_path / "n2" / "campaign")
    with History(tmp_path / "h.sqlite") as h:
        h.pin_baseline(1, utc_now())
        res = run_nightly(load_matrix(nights["matrix"]), tmp_path / "n2", h, progress=False)
    comp = res.report["comparisons"]["pinned baseline"]
    assert comp["campaign"]["id"] == 1 and comp["rows"]
    assert res.outcome.n_skipped == 8  # every run found finished in the folder: none re-run
    assert not any(r["regressed"] for r in comp["rows"])
