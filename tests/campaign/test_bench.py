"""`harness bench --quick`: one JSON line per stage, fast enough for a smoke test."""
from __future__ import annotations

import json

from conftest import harness

from harness.bench import STAGES


def test_bench_quick_prints_one_line_per_stage():
    r = harness("bench", "--quick", timeout=900)
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in r.stdout.splitlines() if x.strip()]
    assert [x["stage"] for x in lines] == list(STAGES)
    must_run = {"fly", "sensors", "free", "campaign"}  # stages that work today
    for x in lines:
        if "error" in x:
            assert x["stage"] not in must_run, x
            continue
        for k in ("sim_s", "wall_s", "x_real_time", "peak_rss_mb"):
            assert x[k] > 0, x
        assert abs(x["x_real_time"] - x["sim_s"] / x["wall_s"]) <= 0.05 * x["x_real_time"] + 0.1
        assert x["quick"] is True
    by = {x["stage"]: x for x in lines}
    assert by["fly"]["sim_s"] == 60.0
    assert by["campaign"]["runs"] == 10 and by["campaign"]["sim_s"] == 600.0


def test_bench_rejects_unknown_stage():
    r = harness("bench", "--stage", "warp")
    assert r.returncode == 2 and "--stage 'warp' unknown" in r.stderr
