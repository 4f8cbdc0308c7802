"""The shipped nightly matrix end to end (slow: about a minute or two on 2 cores)."""
from __future__ import annotations

import json
import time

import pytest
from conftest import ROOT, harness


@pytest.mark.slow
def test_shipped_nightly_runs_every_run(tmp_path):
    t0 = time.monotonic()
    r = harness("nightly", ROOT / "trajectories" / "nightly.toml", "--out", tmp_path / "rep",
                "--db", tmp_path / "h.sqlite", "--quiet", timeout=1500)
    wall = time.monotonic() - t0
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert s["meta"]["counts"]["runs"] == 82
    failed = s["failed"]
    assert all(f["key"]["scheme"] != "free" for f in failed), failed
    print(f"shipped nightly: {wall:.0f} s wall (a figure, not a test: harness bench times stages)")
    free = s["groups"]["acceptance/c172x/none/free/nautical"]["metrics"]
    worst = s["groups"]["acceptance/c172x/none/free/automotive"]["metrics"]
    assert free["drift.h_err_at_100s_m"]["mean"] < worst["drift.h_err_at_100s_m"]["mean"]
