"""`harness fly --scheme free`: outputs, metrics, and the drift ordering of IMU classes."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from analysis.scoring import metrics, nav_errors

HARNESS = [sys.executable, "-m", "harness.cli"]
PROFILE = Path(__file__).parents[1] / "flight" / "profiles" / "level_short.toml"


def _start(out, imu, *extra) -> subprocess.Popen:
    return subprocess.Popen(HARNESS + ["fly", "acceptance", "--scheme", "free", "--imu", imu,
                                       "--quiet", "--out", str(out), *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _metrics(proc: subprocess.Popen, out) -> dict:
    err = proc.communicate()[1]
    assert proc.returncode == 0, err
    return json.loads((out / "metrics.json").read_text())


def _fly(out, imu, *extra):
    return _metrics(_start(out, imu, *extra), out)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The three classes flown side by side (independent processes, same commands)."""
    base = tmp_path_factory.mktemp("free")
    procs = {imu: _start(base / imu, imu) for imu in ("ideal", "aircraft", "tactical")}
    return {imu: (_metrics(p, base / imu), base / imu) for imu, p in procs.items()}


def test_free_outputs_and_metric_keys(runs):
    m, out = runs["tactical"]
    for f in ("nav.parquet", "errors.parquet", "metrics.json", "errors.png", "track.png",
              "imu.parquet", "gnss.parquet", "truth.parquet", "config.toml"):
        assert (out / f).exists(), f
    for group, key in (("position", "rms_h_m"), ("position", "max_h_m"), ("position", "final_h_m"),
                       ("position", "rms_v_m"), ("velocity", "rms_h_m_s"),
                       ("attitude", "rms_roll_deg"), ("attitude", "rms_pitch_deg"),
                       ("attitude", "rms_yaw_deg"), ("drift", "h_err_at_100s_m"),
                       ("drift", "time_to_100m_s"), ("rates", "rms_deg_s"), ("accel", "rms_m_s2")):
        assert key in m[group]
    assert m["imu"] == "tactical" and m["scheme"] == "free" and m["seed"] == 1
    assert m["duration_s"] > 600
    nav = pd.read_parquet(out / "nav.parquet")
    for col in ("lat_rad", "vn_m_s", "roll_rad", "q_nb_w", "w_ib_b_x_rad_s", "wdot_ib_b_x_rad_s2",
                "f_ib_b_z_m_s2", "nz_g", "gps_tow_s"):
        assert col in nav.columns


def test_ideal_free_inertial_reproduces_truth(runs):
    m, _ = runs["ideal"]
    assert m["position"]["final_h_m"] < 1.0 and m["drift"]["time_to_100m_s"] is None
    assert m["attitude"]["rms_yaw_deg"] < 1e-4


def test_drift_ordering_by_class(runs):
    ideal, aircraft, tactical = (runs[k][0] for k in ("ideal", "aircraft", "tactical"))
    assert ideal["position"]["final_h_m"] < aircraft["position"]["final_h_m"] \
        < tactical["position"]["final_h_m"]
    assert tactical["drift"]["time_to_100m_s"] < 300.0


def test_initial_heading_error_follows_error_equation(tmp_path, runs):
    """With the initial velocity right, a heading error psi only rotates the specific force
    (Groves 14.2): the velocity error is psi x (v(t) - v(0)), so it appears in the turn."""
    import numpy as np

    m0 = runs["ideal"][0]  # the same command without the heading error
    m1 = _fly(tmp_path / "b", "ideal", "--init-att-error-deg", "0,0,0.1")
    err = pd.read_parquet(tmp_path / "b" / "errors.parquet").loc[:100.0]
    tr = pd.read_parquet(tmp_path / "b" / "truth.parquet").loc[err.index]
    psi = np.radians(0.1)
    dvn = tr.vn_m_s - tr.vn_m_s.iloc[0]
    dve = tr.ve_m_s - tr.ve_m_s.iloc[0]
    # psi (down axis) x dv: (-psi dve, psi dvn)
    pred_n, pred_e = -psi * dve, psi * dvn
    late = err.index > 60.0  # after most of the first 90 deg turn
    assert np.hypot(pred_n, pred_e)[late].min() > 0.05
    np.testing.assert_allclose(err.vn_m_s[late], pred_n[late], atol=0.02 * 0.1 + 0.01)
    np.testing.assert_allclose(err.ve_m_s[late], pred_e[late], atol=0.02 * 0.1 + 0.01)
    assert m1["attitude"]["rms_yaw_deg"] > 0.05 > m0["attitude"]["rms_yaw_deg"]


def test_errors_of_truth_against_itself_are_zero():
    sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
    from flight_cache import flown

    tr = flown("level_short", "c172x").truth
    nav = tr.iloc[::2]
    err = nav_errors(nav, tr)
    assert err.abs().max().max() < 1e-6
    m = metrics(err, imu="none")
    assert m["position"]["max_h_m"] < 1e-6 and m["drift"]["time_to_100m_s"] is None


def test_airborne_gnss_init_within_stated_uncertainty(tmp_path):
    import numpy as np

    from harness.nav.alignment import airborne_init

    m = _fly(tmp_path / "g", "ideal", "--init", "gnss")
    err = pd.read_parquet(tmp_path / "g" / "errors.parquet")
    fixes = pd.read_parquet(tmp_path / "g" / "gnss.parquet")
    a = airborne_init(fixes)
    first = err.iloc[0]
    assert abs(first.yaw_rad) < 3 * a.yaw_sigma_rad
    assert np.hypot(first.north_m, first.east_m) < 3 * np.sqrt(2) * a.pos_sigma_m + 1.0
    assert abs(first.roll_rad) < 3 * a.tilt_sigma_rad
    assert m["init"] == "gnss" and m["position"]["final_h_m"] > 1.0  # initial errors grow
