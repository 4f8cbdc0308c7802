"""`harness fly --scheme loose|tight` and `harness compare --scheme free,loose`: files,
metrics keys, outage tables, clear errors."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from harness.nav.schemes import INNOVATION_COLS, SIGMA_COLS

HARNESS = [sys.executable, "-m", "harness.cli"]
PROFILE = Path(__file__).parents[1] / "flight" / "profiles" / "level_short.toml"


def _run(*args):
    return subprocess.run(HARNESS + list(args), capture_output=True, text=True)


@pytest.mark.parametrize("scheme", ["loose", "tight"])
def test_fly_filter_scheme_writes_the_run_folder(tmp_path, scheme):
    out = tmp_path / scheme
    r = _run("fly", str(PROFILE), "--scheme", scheme, "--imu", "tactical", "--imu-rate-hz",
             "100", "--gnss-outage", "20:15", "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr
    for f in ("nav.parquet", "nav_smoothed.parquet", "sigma.parquet", "sigma_smoothed.parquet",
              "innovations.parquet", "states.parquet", "errors.parquet",
              "errors_smoothed.parquet", "metrics.json", "filter.png", "errors.png", "track.png"):
        assert (out / f).exists(), f
    m = json.loads((out / "metrics.json").read_text())
    assert m["scheme"] == scheme and m["imu"] == "tactical"
    assert m["smoothed"]["position"]["rms_h_m"] < m["position"]["rms_h_m"] < 3.0
    assert 0.0 <= m["consistency"]["frac_in_95"] <= 1.0 and m["consistency"]["nees_mean"] > 0
    assert isinstance(m["gnss"]["rejected"], int)
    (o,) = m["outages"]
    assert o["start_s"] == 20.0 and o["duration_s"] == 15.0 and o["max_h_drift_m"] > 0.0
    sig = pd.read_parquet(out / "sigma.parquet")
    assert set(SIGMA_COLS) <= set(sig.columns) and (sig.sigma_n_m > 0).all()
    inn = pd.read_parquet(out / "innovations.parquet")
    assert list(inn.columns) == list(INNOVATION_COLS)
    assert set(inn.kind) == ({"pos", "vel"} if scheme == "loose" else {"pr", "rr"})
    # inside the outage there are no innovations and the sigma grows: the drift variance
    # it adds is more than 3x the pre-outage variance (sigma x2), counted above the fix's
    # correlated floor (loose: the fix-error state's sigma), which the outage does not
    # change and the filter cannot resolve before it (honest GNSS world; without a floor
    # this is sigma_end > 2 sigma_start). Tight carries the same slow budget as range
    # states (signal in space, ionosphere, troposphere: harness.sensors.budget); its floor
    # is that budget through the geometry, the receiver's own slow share of its fix
    # (gnss.parquet sigma_corr_n_m: the same budget, least-squares weights)
    assert not ((inn.t_s > 20.0) & (inn.t_s < 35.0)).any()
    s0, s1 = sig.sigma_n_m.loc[19.0:20.0].iloc[0], sig.sigma_n_m.loc[34.0:35.0].iloc[0]
    if scheme == "loose":
        floor = sig.sigma_gnss_err_n_m.loc[19.0:20.0].iloc[0]
    else:
        floor = pd.read_parquet(out / "gnss.parquet").sigma_corr_n_m.loc[19.0:20.0].iloc[0]
    assert s1 > s0 and s1**2 - s0**2 > 3 * max(s0**2 - floor**2, 0.0), (s0, s1, floor)


def test_bad_filter_options_fail_before_flying(tmp_path):
    r = _run("fly", str(PROFILE), "--scheme", "ultra", "--out", str(tmp_path / "a"))
    assert r.returncode == 2 and "ultra" in r.stderr and "loose" in r.stderr
    r = _run("fly", str(PROFILE), "--scheme", "loose", "--filter-states", "18",
             "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and "--filter-states" in r.stderr
    r = _run("fly", str(PROFILE), "--scheme", "loose", "--init", "ground",
             "--out", str(tmp_path / "c"))
    assert r.returncode == 2 and "--align-s" in r.stderr
    assert not (tmp_path / "a" / "truth.parquet").exists()


def test_compare_free_and_loose_with_an_outage(tmp_path):
    out = tmp_path / "cmp"
    r = _run("compare", str(PROFILE), "--imu", "tactical,automotive", "--scheme", "free,loose",
             "--runs", "2", "--gnss-outage", "20:20", "--workers", "2", "--quiet",
             "--out", str(out))
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "compare.json").read_text())
    assert len(data["runs"]) == 8 and all(x["status"] == "ok" for x in data["runs"])
    free, loose = data["summary"]["free"], data["summary"]["loose"]
    for imu in ("tactical", "automotive"):
        d_free = free[imu]["outages"][0]["max_h_drift_m"]["mean"]
        d_loose = loose[imu]["outages"][0]["max_h_drift_m"]["mean"]
        assert d_loose < d_free  # the filter had calibrated the IMU before the outage
        assert loose[imu]["smoothed_rms_h_m"]["mean"] < loose[imu]["rms_h_m"]["mean"]
    assert (loose["automotive"]["outages"][0]["max_h_drift_m"]["mean"]
            > loose["tactical"]["outages"][0]["max_h_drift_m"]["mean"])
    md = (out / "compare.md").read_text()
    assert "scheme: loose" in md and "NEES" in md and "20 s from 20 s (no GNSS)" in md
