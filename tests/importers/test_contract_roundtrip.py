"""The project's own contract round-trips: a simulated run exported to CSV (harness export
--csv) and processed back (harness process) scores the same as the simulated run."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from analysis.scoring import nav_errors
from harness.cli import main
from harness.flight.analytic import circular_turn_truth
from harness.io import write_parquet
from harness.pipeline import emulate_sensors, run_navigation
from harness.sensors.gnss_config import GnssConfig
from harness.vehicle import Vehicle

LAT, LON = math.radians(47.0), math.radians(8.0)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """A 120 s level turn at 30 m/s, tactical IMU at 100 Hz, 1 Hz GNSS fixes, loose EKF."""
    run_dir = tmp_path_factory.mktemp("sim")
    truth = circular_turn_truth(LAT, LON, 500.0, 30.0, math.radians(10.0), 120.0, 100.0)
    veh = Vehicle("test", "aircraft", "", gnss_antenna_b_m=(0.0, 0.0, 0.0))
    cfg = GnssConfig()  # least-squares fixes, as a real receiver makes them
    s = emulate_sensors(truth, veh, "tactical", cfg, seed=3, imu_rate_hz=100.0)
    run = run_navigation(truth, veh, s.imu_spec, "loose", 3, cfg, sensors=s, init="gnss")
    write_parquet(s.imu, run_dir / "imu.parquet")
    write_parquet(s.gnss, run_dir / "gnss.parquet")
    write_parquet(truth, run_dir / "truth.parquet")
    write_parquet(run.result.nav, run_dir / "nav.parquet")
    return run_dir, run, truth


def test_export_then_process_gives_the_simulated_metrics(simulated, tmp_path):
    run_dir, run, truth = simulated
    assert main(["export", str(run_dir), "--csv", "--kml", "--gpx",
                 "--out", str(tmp_path / "x")]) == 0
    for f in ("imu.csv", "gnss.csv", "reference.csv", "tracks.kml", "tracks.gpx"):
        assert (tmp_path / "x" / f).is_file()
    out = tmp_path / "proc"
    rc = main(["process", str(tmp_path / "x"), "--format", "csv", "--imu", "tactical",
               "--scheme", "loose", "--init", "gnss", "--out", str(out)])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    sim = run.metrics
    # the nav epochs are the truth epochs (100 Hz both): scoring at the reference epochs
    # interpolates nothing, and CSV with 17 significant digits is exact for float64, so
    # the only difference left is floating-point noise of the degree round trip (~1e-9 m)
    assert m["position"]["rms_h_m"] == pytest.approx(sim["position"]["rms_h_m"], abs=1e-6)
    assert m["velocity"]["rms_h_m_s"] == pytest.approx(sim["velocity"]["rms_h_m_s"], abs=1e-6)
    assert m["smoothed"]["position"]["rms_h_m"] == pytest.approx(
        sim["smoothed"]["position"]["rms_h_m"], abs=1e-6)
    assert m["attitude"]["rms_yaw_deg"] == pytest.approx(sim["attitude"]["rms_yaw_deg"], abs=1e-6)
    for f in ("nav.parquet", "nav_smoothed.parquet", "sigma.parquet", "innovations.parquet",
              "states.parquet", "errors.parquet", "config.toml", "track.png", "filter.png"):
        assert (out / f).is_file(), f
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".proc.")]


def test_pos_vel_nees_of_a_consistent_filter(simulated, tmp_path):
    """Position/velocity NEES from the reference alone (no attitude truth) on the simulated
    run: for a consistent filter it is chi-square with 6 dof, mean 6 (NEES/6 = 1); the
    simulated run's own 9-state NEES/9 is the yardstick it must agree with to a factor 2."""
    run_dir, run, truth = simulated
    from analysis.reference import pos_vel_nees

    nees = pos_vel_nees(run.result.nav, truth, run.result.covariance, "filtered")
    assert nees["epochs"] > 100
    assert 0.5 * run.metrics["consistency"]["nees_norm"] < nees["nees_norm"] < \
        2.0 * run.metrics["consistency"]["nees_norm"] + 0.5


def test_time_offset_shifts_the_imu_clock_only(simulated, tmp_path):
    from harness.importers import ImportOptions, load_log

    run_dir, run, truth = simulated
    a = load_log([run_dir], "csv", ImportOptions())
    b = load_log([run_dir], "csv", ImportOptions(time_offset_s=0.25))
    assert np.allclose(b.imu.index.to_numpy() - a.imu.index.to_numpy(), 0.25)
    assert np.array_equal(b.gnss.index.to_numpy(), a.gnss.index.to_numpy())


def test_gpx_and_kml_hold_every_track_with_gps_time_as_utc(simulated, tmp_path):
    from datetime import datetime, timedelta, timezone

    import gpxpy

    run_dir, run, truth = simulated
    assert main(["export", str(run_dir), "--gpx", "--kml", "--out", str(tmp_path)]) == 0
    g = gpxpy.parse((tmp_path / "tracks.gpx").read_text())
    names = [t.name for t in g.tracks]
    assert names == ["navigation", "truth", "GNSS fixes"]
    fixes = run.sensors.gnss[run.sensors.gnss.fix_type >= 3]
    p0 = g.tracks[2].segments[0].points[0]
    f0 = fixes.iloc[0]
    # GPX wants UTC: GPS time minus the 18 leap seconds of 2017-01-01 onwards
    want = (datetime(1980, 1, 6, tzinfo=timezone.utc)
            + timedelta(weeks=int(f0.gps_week), seconds=float(f0.gps_tow_s) - 18))
    assert abs((p0.time - want).total_seconds()) < 1e-3
    assert p0.latitude == pytest.approx(math.degrees(f0.lat_rad), abs=1e-9)
    assert len(g.tracks[2].segments[0].points) == len(fixes)
    kml = (tmp_path / "tracks.kml").read_text()
    assert kml.count("<LineString") == 3 and "GNSS fixes" in kml
