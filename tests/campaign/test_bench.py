"""`harness bench --quick`: one JSON line per stage, fast enough for a smoke test."""
from __future__ import annotations

import json

import pytest

from conftest import harness

from harness.bench import STAGES


CHEAP = ("fly", "sensors", "free")  # the CI subset (the stages that must run): seconds each


def _check_lines(stdout: str, stages) -> dict:
    lines = [json.loads(x) for x in stdout.splitlines() if x.strip()]
    assert [x["stage"] for x in lines] == list(stages)
    must_run = {"fly", "sensors", "free", "campaign"}  # stages that work today
    for x in lines:
        if "error" in x:
            assert x["stage"] not in must_run, x
            continue
        for k in ("sim_s", "wall_s", "x_real_time", "peak_rss_mb"):
            assert x[k] > 0, x
        assert abs(x["x_real_time"] - x["sim_s"] / x["wall_s"]) <= 0.05 * x["x_real_time"] + 0.1
        assert x["quick"] is True
    return {x["stage"]: x for x in lines}


def test_bench_quick_prints_one_line_per_requested_stage():
    args = [a for s in CHEAP for a in ("--stage", s)]
    r = harness("bench", "--quick", *args, timeout=900)
    assert r.returncode == 0, r.stderr
    by = _check_lines(r.stdout, CHEAP)
    assert by["fly"]["sim_s"] == 60.0


@pytest.mark.slow
def test_bench_quick_prints_one_line_per_stage():
    r = harness("bench", "--quick", timeout=1800)
    assert r.returncode == 0, r.stderr
    by = _check_lines(r.stdout, STAGES)
    assert by["fly"]["sim_s"] == 60.0
    assert by["campaign"]["runs"] == 10 and by["campaign"]["sim_s"] == 600.0


def test_bench_rejects_unknown_stage():
    r = harness("bench", "--stage", "warp")
    assert r.returncode == 2 and "--stage 'warp' unknown" in r.stderr
