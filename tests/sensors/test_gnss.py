"""GNSS receiver: lever arm, observables minus models, noise levels, clock, outages,
jamming, airframe shading, latency, determinism and stream independence.

Statistical bounds as in test_imu.py: two-sided false-alarm probability 1e-6 per check.
"""
from __future__ import annotations

import dataclasses
import io

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from harness import earth, frames
from harness.conventions import TRUTH_REQUIRED, validate, vec
from harness.flight.analytic import circular_turn_truth, stationary_truth
from harness.sensors import clock
from harness.sensors.columns import GNSS_FIX_COLS, GNSS_RAW_COLS
from harness.sensors.constellation import C_M_S, L1_WAVELENGTH_M, rotate_earth
from harness.sensors.gnss import (
    GnssConfig,
    emulate_gnss,
    parse_jamming,
    parse_outage,
    valid_fixes,
)
from harness.sensors.imu import emulate_imu
from harness.sensors.streams import sensor_rngs

ALPHA = 1e-6
Z = stats.norm.ppf(1 - ALPHA / 2)
LAT, LON = np.radians(45.0), np.radians(10.0)
ARM = np.array([1.5, -0.4, -2.0])  # antenna 1.5 m ahead, 2 m above the CG

NOISELESS = GnssConfig(sigma_pos_h_m=0.0, sigma_pos_v_m=0.0, sigma_vel_h_m_s=0.0,
                       sigma_vel_v_m_s=0.0, corr_sigma_pos_h_m=0.0, corr_sigma_pos_v_m=0.0,
                       fix_source="model")


def assert_std_normal(z: np.ndarray, what: str):
    """Samples that should be iid N(0, 1): chi-square bound on the variance, normal on mean."""
    z = np.asarray(z, dtype=float).ravel()
    k = z.size
    lo, hi = stats.chi2.ppf(ALPHA / 2, k) / k, stats.chi2.ppf(1 - ALPHA / 2, k) / k
    assert lo < np.mean(z**2) < hi, f"{what}: variance ratio {np.mean(z**2):.4f} (k={k})"
    assert abs(z.mean()) < Z / np.sqrt(k), f"{what}: mean {z.mean():.4f}"


@pytest.fixture(scope="module")
def still():
    return stationary_truth(LAT, LON, 150.0, 1200.0, 20.0)


@pytest.fixture(scope="module")
def turn():
    return circular_turn_truth(LAT, LON, 1500.0, 60.0, np.radians(45.0), 120.0, 50.0)


# ---------------------------------------------------------------------- lever arm
def test_lever_arm_velocity_in_steady_turn(turn):
    validate(turn, TRUTH_REQUIRED, "turn truth")
    fixes, _ = emulate_gnss(turn, dataclasses.replace(NOISELESS, rate_hz=10.0), ARM,
                            np.random.default_rng(0))
    cg = turn.loc[fixes.index]
    assert (fixes["fix_type"] == 3).all()
    # antenna velocity back in ECEF (fix NED is at the antenna's lat / lon)
    v_ant = frames.ned_to_ecef_vel(fixes["lat_rad"], fixes["lon_rad"],
                                   vec(fixes, ("vn_m_s", "ve_m_s", "vd_m_s")))
    v_cg = vec(cg, ("vel_e_x_m_s", "vel_e_y_m_s", "vel_e_z_m_s"))
    # expected w x r from the closed-form turn: w_nb_b = psi_dot [0, sin phi, cos phi]
    bank = np.radians(45.0)
    psi_dot = earth.normal_gravity(LAT, 1500.0) * np.tan(bank) / 60.0
    w_nb_b = psi_dot * np.array([0.0, np.sin(bank), np.cos(bank)])
    c_nb = frames.euler_to_dcm(cg["roll_rad"], cg["pitch_rad"], cg["yaw_rad"])
    expected = frames.ned_to_ecef_vel(cg["lat_rad"], cg["lon_rad"], c_nb @ np.cross(w_nb_b, ARM))
    diff = v_ant - v_cg
    assert np.linalg.norm(np.cross(w_nb_b, ARM)) > 0.25  # a 0.3 m/s effect (0.16 rad/s) ...
    # ... reproduced to 1 mm/s (the transport + Earth rate, ~1e-4 rad/s x 2.5 m, is the rest)
    np.testing.assert_allclose(diff, expected, atol=1e-3)
    # antenna position = CG + C_nb l (in NED, to 1 mm)
    r_ant = frames.lla_to_ecef(fixes["lat_rad"], fixes["lon_rad"], fixes["alt_m"])
    r_cg = vec(cg, ("pos_e_x_m", "pos_e_y_m", "pos_e_z_m"))
    arm_n = frames.ecef_to_ned_vel(cg["lat_rad"], cg["lon_rad"], r_ant - r_cg)
    np.testing.assert_allclose(arm_n, c_nb @ ARM, atol=1e-3)


# ---------------------------------------------------------------------- raw observables
def test_pseudorange_minus_models_is_configured_noise(still):
    cfg = GnssConfig(rate_hz=1.0, sigma_pr_m=0.8, sigma_rr_m_s=0.03, world="known")
    _, raw = emulate_gnss(still, cfg, ARM, np.random.default_rng(4))
    assert list(raw.columns) == list(GNSS_RAW_COLS)
    assert len(raw) > 6 * 1200
    res = (raw["pseudorange_m"] - raw["range_m"] - raw["clock_bias_m"] + raw["sat_clock_m"]
           - raw["iono_m"] - raw["tropo_m"] - raw["multipath_m"])
    assert_std_normal(res / raw["sigma_pr_m"], "pseudorange residual / sigma")
    rr_res = (raw["range_rate_m_s"] - raw["range_rate_geom_m_s"] - raw["clock_drift_m_s"]
              + raw["sat_clock_drift_m_s"])
    assert_std_normal(rr_res / raw["sigma_rr_m_s"], "range-rate residual / sigma")
    np.testing.assert_allclose(raw["doppler_hz"], -raw["range_rate_m_s"] / L1_WAVELENGTH_M)
    # sigma follows C/N0: sigma_ref at the reference C/N0, x sqrt(10) per 10 dB less
    expected = 0.8 * 10 ** ((45.0 - raw["cn0_db_hz"]) / 20.0)
    np.testing.assert_allclose(raw["sigma_pr_m"], expected, rtol=1e-12)
    # modelled terms are present and physical
    assert raw["iono_m"].min() > 0 and raw["tropo_m"].min() > 2.0
    assert raw["elevation_rad"].min() >= np.radians(10.0)
    assert 0.13 < raw["multipath_m"].std() < 0.7


def test_raw_range_is_independent_geometry(still):
    """range_m recomputed from the satellite state, the transit time and the true antenna
    position (truth + lever arm computed here), with the Earth-rotation correction."""
    _, raw = emulate_gnss(still, GnssConfig(rate_hz=1.0), ARM, np.random.default_rng(4))
    t = raw["t_s"].to_numpy()
    row = still.loc[t]
    c_en = frames.C_en(row["lat_rad"].to_numpy(), row["lon_rad"].to_numpy())
    c_nb = frames.quat_to_dcm(vec(row, ("q_nb_w", "q_nb_x", "q_nb_y", "q_nb_z")))
    r_ant = vec(row, ("pos_e_x_m", "pos_e_y_m", "pos_e_z_m")) + (c_en @ c_nb) @ ARM
    np.testing.assert_allclose(vec(raw, ("ant_x_m", "ant_y_m", "ant_z_m")), r_ant, atol=1e-6)
    sat = rotate_earth(vec(raw, ("sat_x_m", "sat_y_m", "sat_z_m")),
                       7.2921151467e-5 * raw["transit_time_s"].to_numpy())
    rho = np.linalg.norm(sat - r_ant, axis=1)
    np.testing.assert_allclose(raw["range_m"], rho, atol=1e-4)
    np.testing.assert_allclose(raw["transit_time_s"] * C_M_S, rho, atol=1e-4)


def test_fix_noise_matches_configured_sigmas(still):
    cfg = GnssConfig(rate_hz=5.0, sigma_pos_h_m=1.2, sigma_pos_v_m=2.5, sigma_vel_h_m_s=0.04,
                     sigma_vel_v_m_s=0.09, corr_sigma_pos_h_m=0.0, corr_sigma_pos_v_m=0.0,
                     fix_source="model")
    fixes, _ = emulate_gnss(still, cfg, ARM, np.random.default_rng(8))
    ref, _ = emulate_gnss(still, dataclasses.replace(NOISELESS, rate_hz=5.0), ARM,
                          np.random.default_rng(8))
    r_n, r_e = earth.radii(ref["lat_rad"])
    d_n = (fixes["lat_rad"] - ref["lat_rad"]) * (r_n + ref["alt_m"])
    d_e = (fixes["lon_rad"] - ref["lon_rad"]) * (r_e + ref["alt_m"]) * np.cos(ref["lat_rad"])
    d_d = -(fixes["alt_m"] - ref["alt_m"])
    assert_std_normal(np.concatenate([d_n, d_e]) / 1.2, "horizontal position error")
    assert_std_normal(d_d / 2.5, "vertical position error")
    dv = vec(fixes, ("vn_m_s", "ve_m_s", "vd_m_s")) - vec(ref, ("vn_m_s", "ve_m_s", "vd_m_s"))
    assert_std_normal(dv[:, :2] / 0.04, "horizontal velocity error")
    assert_std_normal(dv[:, 2] / 0.09, "vertical velocity error")
    assert np.all(fixes["sigma_n_m"] == 1.2) and np.all(fixes["sigma_d_m"] == 2.5)


def test_correlated_fix_error_is_gauss_markov(still):
    """The correlated component: variance sigma_c^2 and lag correlation exp(-lag/T)."""
    cfg = dataclasses.replace(NOISELESS, rate_hz=1.0, corr_sigma_pos_h_m=2.0, corr_time_s=30.0)
    ref, _ = emulate_gnss(still, dataclasses.replace(NOISELESS, rate_hz=1.0), ARM,
                          np.random.default_rng(0))
    firsts, lagged = [], []
    for seed in range(300):
        fixes, _ = emulate_gnss(still.iloc[:1201], cfg, ARM, np.random.default_rng(seed))
        d_n = (fixes["lat_rad"] - ref["lat_rad"]).to_numpy() * earth.radii(LAT)[0]
        firsts.append(d_n[0])
        lagged.append(d_n[30])
    firsts, lagged = np.array(firsts), np.array(lagged)
    assert_std_normal(firsts / 2.0, "GM fix error at t=0")
    r = np.corrcoef(firsts, lagged)[0, 1]
    assert abs(np.arctanh(r) - np.arctanh(np.exp(-1.0))) < Z / np.sqrt(len(firsts) - 3)


def test_clock_random_walks_follow_oscillator():
    osc = clock.oscillator("tcxo")
    dt = 0.2
    bias, drift = clock.simulate_clock(osc, dt, 50_000, np.random.default_rng(1))
    q = clock.process_noise(osc, dt)
    w_d = np.diff(drift)
    w_b = np.diff(bias) - drift[:-1] * dt
    assert_std_normal(w_d / np.sqrt(q[1, 1]), "drift increments")
    assert_std_normal(w_b / np.sqrt(q[0, 0]), "bias increments minus drift")
    r = np.corrcoef(w_b, w_d)[0, 1]
    rho = q[0, 1] / np.sqrt(q[0, 0] * q[1, 1])
    assert abs(np.arctanh(r) - np.arctanh(rho)) < Z / np.sqrt(len(w_d) - 3)
    s_f, s_g = osc.psd_m2()
    assert s_f == pytest.approx(0.5 * 2e-19 * C_M_S**2)
    assert s_g == pytest.approx(2 * np.pi**2 * 2e-20 * C_M_S**2)
    with pytest.raises(ValueError, match="oscillator 'quartz'"):
        clock.oscillator("quartz")


# ---------------------------------------------------------------------- tracking
def test_outages_jamming_and_fix_bookkeeping(still):
    cfg = GnssConfig(rate_hz=2.0, latency_s=0.08, outages=(parse_outage("300:60"),),
                     jamming=(parse_jamming("600:100:12"),))
    fixes, raw = emulate_gnss(still, cfg, ARM, np.random.default_rng(2))
    clean, raw_clean = emulate_gnss(still, GnssConfig(rate_hz=2.0), ARM,
                                    np.random.default_rng(2))
    assert list(fixes.columns) == list(GNSS_FIX_COLS)
    t = fixes.index.to_numpy()
    assert np.allclose(np.diff(t), 0.5)
    np.testing.assert_allclose(fixes["t_deliver_s"] - t, 0.08, atol=1e-12)
    np.testing.assert_allclose(fixes["gps_tow_s"], 345600.0 + t, atol=1e-9)
    out = (t >= 300) & (t < 360)
    assert (fixes["fix_type"][out] == 0).all() and (fixes["num_sats"][out] == 0).all()
    assert fixes.loc[out, "lat_rad"].isna().all()
    assert (fixes["fix_type"][~out] == 3).all()
    assert not ((raw["t_s"] >= 300) & (raw["t_s"] < 360)).any()
    validate(valid_fixes(fixes), GNSS_FIX_COLS, "fixes")
    # jamming: the same satellites' C/N0 is 12 dB lower, fewer tracked
    jam = (t >= 600) & (t < 700)
    merged = raw.merge(raw_clean, on=["t_s", "prn"], suffixes=("", "_clean"))
    in_jam = (merged["t_s"] >= 600) & (merged["t_s"] < 700)
    np.testing.assert_allclose(merged["cn0_db_hz_clean"][in_jam] - merged["cn0_db_hz"][in_jam],
                               12.0, atol=1e-9)
    np.testing.assert_allclose(merged["cn0_db_hz_clean"][~in_jam], merged["cn0_db_hz"][~in_jam])
    assert fixes["num_sats"][jam].mean() < clean["num_sats"][jam].mean() - 1
    assert raw["cn0_db_hz"].min() >= cfg.cn0_track_db_hz
    # outside the windows, the noise is the same draw as without them
    same = ~out & ~jam
    np.testing.assert_array_equal(fixes["lat_rad"][same], clean["lat_rad"][same])


def test_wing_shading_in_steep_bank():
    bank = np.radians(60.0)
    steep = circular_turn_truth(LAT, LON, 1500.0, 90.0, bank, 60.0, 10.0)
    cfg = dataclasses.replace(NOISELESS, rate_hz=1.0, antenna_mask_rad=np.radians(5.0))
    fixes, raw = emulate_gnss(steep, cfg, ARM, np.random.default_rng(0))
    unmasked, raw_all = emulate_gnss(steep, dataclasses.replace(cfg, antenna_mask_rad=-np.pi / 2),
                                     ARM, np.random.default_rng(0))
    assert len(raw) < len(raw_all)
    assert (fixes["num_sats"] <= unmasked["num_sats"]).all()
    assert (fixes["num_sats"] < unmasked["num_sats"]).mean() > 0.5
    # every tracked satellite is above the antenna mask in body axes
    row = steep.loc[raw["t_s"].to_numpy()]
    c_be = np.swapaxes(frames.C_en(row["lat_rad"].to_numpy(), row["lon_rad"].to_numpy())
                       @ frames.quat_to_dcm(vec(row, ("q_nb_w", "q_nb_x", "q_nb_y", "q_nb_z"))),
                       -1, -2)
    los = rotate_earth(vec(raw, ("sat_x_m", "sat_y_m", "sat_z_m")),
                       7.2921151467e-5 * raw["transit_time_s"].to_numpy())
    los = los - vec(raw, ("ant_x_m", "ant_y_m", "ant_z_m"))
    los_b = np.einsum("nij,nj->ni", c_be, los / np.linalg.norm(los, axis=1, keepdims=True))
    assert np.arcsin(-los_b[:, 2]).min() >= np.radians(5.0) - 1e-9


@pytest.mark.parametrize("text", ["300", "300:", "a:60", "300:0", "-5:10", "300:60:5", ""])
def test_parse_outage_rejects_bad_text(text):
    with pytest.raises(ValueError, match="START_S:DURATION_S"):
        parse_outage(text)


def test_parse_and_config_validation():
    assert parse_outage("300:60") == (300.0, 60.0)
    assert parse_outage(" 12.5:7 ") == (12.5, 7.0)
    assert parse_jamming("10:5:20") == (10.0, 5.0, 20.0)
    with pytest.raises(ValueError, match="rate_hz"):
        GnssConfig(rate_hz=50.0)
    with pytest.raises(ValueError, match="sigma_pr_m"):
        GnssConfig(sigma_pr_m=-1.0)
    with pytest.raises(ValueError, match="oscillator"):
        GnssConfig(oscillator="atomic")
    with pytest.raises(ValueError, match="outages"):
        GnssConfig(outages=((10.0, -1.0),))


# ---------------------------------------------------------------------- determinism
def _bytes(df: pd.DataFrame) -> bytes:
    buf = io.BytesIO()
    df.to_parquet(buf)
    return buf.getvalue()


def test_same_seed_same_bytes_and_gnss_leaves_imu_alone(still):
    cfg = GnssConfig(rate_hz=1.0)
    a = emulate_gnss(still, cfg, ARM, sensor_rngs(5)["gnss"])
    b = emulate_gnss(still, cfg, ARM, sensor_rngs(5)["gnss"])
    c = emulate_gnss(still, cfg, ARM, sensor_rngs(6)["gnss"])
    assert _bytes(a[0]) == _bytes(b[0]) and _bytes(a[1]) == _bytes(b[1])
    assert _bytes(a[0]) != _bytes(c[0])
    truth = still.iloc[:2001]
    imu_alone, _ = emulate_imu(truth, "tactical", sensor_rngs(5)["imu"], rate_hz=20.0)
    rngs = sensor_rngs(5)
    emulate_gnss(still, cfg, ARM, rngs["gnss"])  # GNSS drawn first ...
    imu_with_gnss, _ = emulate_imu(truth, "tactical", rngs["imu"], rate_hz=20.0)  # unchanged
    assert _bytes(imu_alone) == _bytes(imu_with_gnss)


def test_config_from_and_to_table():
    from harness.sensors.gnss import gnss_config_from_table, gnss_config_to_table

    cfg = gnss_config_from_table({"rate_hz": 5, "elevation_mask_deg": 15.0,
                                  "outages": [[300, 60], [900, 30]], "jamming": [[10, 5, 20]],
                                  "oscillator": "ocxo"}, where="p.toml [gnss]")
    assert cfg.rate_hz == 5.0 and cfg.elevation_mask_rad == pytest.approx(np.radians(15.0))
    assert cfg.outages == ((300.0, 60.0), (900.0, 30.0)) and cfg.jamming == ((10.0, 5.0, 20.0),)
    table = gnss_config_to_table(cfg)
    assert gnss_config_from_table(table) == cfg
    with pytest.raises(ValueError, match=r"p\.toml \[gnss\].*'rate'"):
        gnss_config_from_table({"rate": 5}, where="p.toml [gnss]")
    with pytest.raises(ValueError, match=r"p\.toml \[gnss\].*rate_hz"):
        gnss_config_from_table({"rate_hz": 100.0}, where="p.toml [gnss]")
    with pytest.raises(ValueError, match="iono"):
        gnss_config_from_table({"iono": "yes"})
