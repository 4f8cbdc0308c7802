"""The tracking-model receiver (harness/sensors/tracking.py) on closed-form truths."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness.conventions import G0_M_S2
from harness.flight.analytic import circular_turn_truth
from harness.sensors import gnss
from harness.sensors.columns import GNSS_RAW_COLS
from harness.sensors.constellation import C_M_S
from harness.sensors.gnss_config import GnssConfig
from harness.sensors.tracking import TRACKING_COLS, emulate_gnss_tracking, lock_events
from harness.sensors.tracking_jamming import effective_cn0_db_hz

LEVER = np.array([0.5, 0.0, -1.0])


@pytest.fixture(scope="module")
def turn():
    """90 s of a 30 deg banked turn at 60 m/s, 200 Hz."""
    return circular_turn_truth(np.radians(45.0), 0.2, 1000.0, 60.0, np.radians(30.0), 90.0,
                               200.0)


def test_observables_come_from_the_loops(turn):
    from harness.sensors.tracking import build_receiver

    fixes, raw = gnss.emulate_gnss(turn, GnssConfig(model="tracking"), LEVER,
                                   np.random.default_rng(1))
    assert list(raw.columns[:len(GNSS_RAW_COLS)]) == list(GNSS_RAW_COLS)
    assert (raw.phase_lock == 1.0).all()
    # the code the DLL tracks: the measurement model's noise-free pseudorange (Receiver.full)
    rx = build_receiver(turn, GnssConfig(model="tracking"), LEVER, np.random.default_rng(1))
    k = np.rint((raw.t_s - turn.index[0]) * 1.0).astype(int).to_numpy()
    s = np.searchsorted(rx.alm.prn, raw.prn.to_numpy())
    true_pr = rx.sky.col("pseudorange_m")[k, s]
    # the pseudorange error is the DLL's: its spread matches the reported sigma (the DLL
    # theory at the estimated C/N0, checked against Monte Carlo in test_tracking_loops);
    # ~500 samples 1 s apart with 0.5 s loop time constant: 10 % covers the sampling error
    z = (raw.pseudorange_m - true_pr) / raw.sigma_pr_m
    assert abs(z.mean()) < 0.2 and z.std() == pytest.approx(1.0, rel=0.2)
    # range rate from the carrier loop: centimetres per second, unbiased
    rr_err = raw.range_rate_m_s - (raw.range_rate_geom_m_s + raw.clock_drift_m_s
                                   - raw.sat_clock_drift_m_s)
    assert abs(rr_err.mean()) < 0.01 and rr_err.std() < 0.1
    # the estimated C/N0 follows the true one (1 s NWPR blocks: a few tenths of a dB)
    assert (raw.cn0_db_hz - raw.cn0_true_db_hz).abs().median() < 0.5
    assert (fixes.fix_type == 3).mean() > 0.95


def test_deterministic_and_tracking_frame(turn):
    a = emulate_gnss_tracking(turn, GnssConfig(model="tracking"), LEVER,
                              np.random.default_rng(4))
    b = emulate_gnss_tracking(turn, GnssConfig(model="tracking"), LEVER,
                              np.random.default_rng(4))
    pd.testing.assert_frame_equal(a.raw, b.raw)
    pd.testing.assert_frame_equal(a.frame, b.frame)
    assert tuple(a.frame.columns) == TRACKING_COLS
    assert np.allclose(np.diff(np.unique(a.frame.t_s)), 0.1)  # 10 Hz log
    locked = a.frame[a.frame.phase_lock]
    assert locked.carrier_err_cyc.abs().quantile(0.99) < 0.1  # within +-36 deg


def test_js_jammer_breaks_lock_and_reacquisition_follows(turn):
    js = 45.0  # 45 dB-Hz -> 18 dB-Hz effective: below the 22 dB-Hz loss threshold
    cfg = GnssConfig(model="tracking", jamming_js=((30.0, 20.0, js),), antenna_mask_rad=-1.5)
    out = emulate_gnss_tracking(turn, cfg, LEVER, np.random.default_rng(2))
    f = out.frame
    inside = f[(f.t_s >= 33.0) & (f.t_s < 50.0)]
    ref = f[(f.t_s >= 20.0) & (f.t_s < 29.0)].groupby("channel").cn0_true_db_hz.mean()
    got = inside[inside.t_s < 34.0].groupby("channel").cn0_true_db_hz.mean()
    np.testing.assert_allclose(got, effective_cn0_db_hz(ref, js, cfg.jamming_q), atol=0.3)
    assert not inside[inside.t_s >= 34.0].code_lock.any()  # 1 s blocks: lost by 32 s
    assert (out.fixes.loc[33.0:49.0].fix_type == 0).all()
    # back above the 30 dB-Hz acquisition threshold at 50 s: acquired after 1 s, used after
    # the 3 s settling time, so fixes resume from 54 s
    assert (out.fixes.loc[56.0:].fix_type == 3).all()
    assert (out.fixes.loc[50.0:53.0].fix_type == 0).all()
    ev = lock_events(f)
    jammed = ev[(ev.t_lost_s > 30.0) & (ev.t_lost_s < 33.0)]
    assert set(jammed.channel) == set(inside.channel)  # every channel lost once, by 33 s
    assert (jammed.cn0_lost_db_hz < 22.0).all()  # below the loss threshold when declared
    # regained 1 s after the jammer stops (the 30 dB-Hz search), at the pre-jamming C/N0
    np.testing.assert_allclose(jammed.t_regained_s, 51.0, atol=0.11)
    assert (jammed.outage_s > 18.0).all() and (jammed.cn0_regained_db_hz > 30.0).all()


def test_bad_tracking_inputs(turn):
    with pytest.raises(ValueError, match="model"):
        GnssConfig(model="sampled")
    with pytest.raises(ValueError, match="jamming_js"):
        GnssConfig(jamming_js=((10.0, -1.0, 40.0),))
    from harness.sensors.tracking_loops import TrackingConfig

    with pytest.raises(ValueError, match="truth steps"):
        emulate_gnss_tracking(turn, GnssConfig(model="tracking"), LEVER,
                              np.random.default_rng(1), TrackingConfig(t_int_s=0.005))


def test_measurement_model_takes_js_windows_too(turn):
    cfg = GnssConfig(jamming_js=((30.0, 20.0, 45.0),))
    fixes, raw = gnss.emulate_gnss(turn, cfg, LEVER, np.random.default_rng(1))
    base_f, base = gnss.emulate_gnss(turn, GnssConfig(), LEVER, np.random.default_rng(1))
    assert raw[(raw.t_s >= 30) & (raw.t_s < 50)].empty  # 18 dB-Hz < the 28 dB-Hz threshold
    outside = raw[raw.t_s < 30].reset_index(drop=True)
    pd.testing.assert_frame_equal(outside, base[base.t_s < 30].reset_index(drop=True))


PROFILE = Path(__file__).parents[1] / "flight" / "profiles" / "level_short.toml"


@pytest.mark.slow
def test_fly_gnss_model_tracking_writes_tracking_parquet(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "harness.cli", "fly", str(PROFILE),
                        "--sensors-only", "--quiet", "--out", str(out), "--gnss-model",
                        "tracking", "--gnss-jamming", "20:10:js=50"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    trk = pd.read_parquet(out / "tracking.parquet")
    assert tuple(trk.columns) == TRACKING_COLS
    assert not trk[(trk.t_s > 23) & (trk.t_s < 30)].code_lock.any()


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["loose", "tight"])
def test_benign_sky_navigation_accuracy_matches_the_measurement_model(scheme):
    # 5 minutes of banked turn, 3 seeds per model: the 20 % bound on position RMS
    # (the seed-to-seed spread of the mean RMS over 3 seeds is ~5 %)
    from harness.config import load_aircraft
    from harness.pipeline import run_navigation

    truth = circular_turn_truth(np.radians(45.0), 0.2, 1000.0, 60.0, np.radians(20.0), 300.0,
                                200.0)
    ac = load_aircraft("c172x")
    rms = {}
    for model in ("measurement", "tracking"):
        runs = [run_navigation(truth, ac, "tactical", scheme, seed, GnssConfig(model=model),
                               imu_rate_hz=100.0).metrics for seed in (1, 2, 3)]
        rms[model] = {k: np.mean([m["position"][k] for m in runs]) for k in ("rms_h_m", "rms_v_m")}
        rms[model]["vel"] = np.mean([m["velocity"]["rms_h_m_s"] for m in runs])
    for k in ("rms_h_m", "rms_v_m"):
        assert rms["tracking"][k] == pytest.approx(rms["measurement"][k], rel=0.2), rms
    # velocity: the loops' range rates (~0.04 m/s) are no worse than the model's 0.05 m/s
    assert rms["tracking"]["vel"] < 1.2 * rms["measurement"]["vel"], rms


def test_jamming_ramp_profile_is_a_stepwise_js_ramp():
    from harness.config import load_profile
    from harness.sensors.gnss_config import gnss_config_from_table

    p = load_profile("jamming_ramp")
    cfg = gnss_config_from_table(p.gnss, "jamming_ramp [gnss]")
    assert cfg.model == "tracking"
    js = np.array(cfg.jamming_js)
    np.testing.assert_array_equal(np.diff(js[:, 2]), 5.0)  # 5 dB steps
    np.testing.assert_array_equal(js[1:, 0], js[:-1, 0] + js[:-1, 1])  # back to back
    level_s = sum(m.params.get("duration") or 0.0 for m in p.maneuvers)  # turns add more
    assert js[-1, 0] + js[-1, 1] < level_s  # the jammer stops before the flight ends


def test_config_table_round_trip_keeps_model_and_jammers():
    from harness.sensors.gnss_config import gnss_config_from_table, gnss_config_to_table

    cfg = GnssConfig(model="tracking", jamming_js=((10.0, 5.0, 40.0),), jamming_q=1.0)
    table = gnss_config_to_table(cfg)
    assert table["jamming_js"] == [[10.0, 5.0, 40.0]]
    assert gnss_config_from_table(table) == cfg


def _strong_signal_run(truth, tcfg):
    cfg = GnssConfig(model="tracking", cn0_zenith_db_hz=62.0, cn0_horizon_db_hz=60.0,
                     sigma_cn0_db=0.0, oscillator="rubidium")  # thermal jitter ~0.5 deg
    return emulate_gnss_tracking(truth, cfg, np.zeros(3), np.random.default_rng(1), tcfg)


def test_oscillator_phase_noise_reaches_the_pll():
    from harness.sensors.tracking_loops import TrackingConfig

    truth = circular_turn_truth(np.radians(45.0), 0.2, 1000.0, 60.0, np.radians(1.0), 60.0,
                                200.0)
    sig = []
    for h0 in (0.0, 2e-21, 2e-20):
        f = _strong_signal_run(truth, TrackingConfig(osc_h0_short=h0)).frame
        f = f[f.phase_lock & (f.t_s > 5.0)]
        sig.append(np.degrees(2 * np.pi * f.carrier_err_cyc.std()))
    osc = np.sqrt(np.square(sig[1:]) - sig[0] ** 2)  # thermal part removed
    # white FM: the loop error grows as sqrt(h0) (10x h0 -> sqrt(10)); ~8 channels x 550
    # samples of a ~0.1 s correlated error -> a few % sampling error on each sigma
    assert osc[1] / osc[0] == pytest.approx(np.sqrt(10.0), rel=0.1)
    # K&H eq. 5.15 (3rd order): 160 sigma_y(1/Bn) f_L / Bn deg, an approximation for the
    # continuous loop; the 20 ms discrete loop's wider real bandwidth (24.8 vs 12 Hz) puts
    # the simulation above it, within a factor of 2
    kh = 160.0 * np.sqrt(2e-21 / 2.0 * 12.0) * 1575.42e6 / 12.0
    assert kh < osc[0] < 2.0 * kh


def test_g_sensitivity_shifts_the_tracked_clock_drift():
    from harness.sensors.tracking_loops import TrackingConfig

    truth = circular_turn_truth(np.radians(45.0), 0.2, 1000.0, 60.0, np.radians(1.0), 40.0,
                                200.0)
    truth = truth.copy()
    fz = truth["f_ib_b_z_m_s2"].to_numpy()
    truth["f_ib_b_z_m_s2"] = np.where(truth.index >= 20.0, 1.5 * fz, fz)  # a 0.5 g pull-up
    a = _strong_signal_run(truth, TrackingConfig(g_sensitivity_b_per_g=(0.0, 0.0, 1e-9))).raw
    b = _strong_signal_run(truth, TrackingConfig(g_sensitivity_b_per_g=(0.0, 0.0, 0.0))).raw
    # c Gamma delta_f / g0 = 299792458 * 1e-9 * 0.5 * (-g) / g0 -> -0.15 m/s of clock drift,
    # which the carrier loops follow in every range rate
    step = -C_M_S * 1e-9 * 0.5 * np.abs(fz[0]) / G0_M_S2
    late = a.t_s >= 25.0
    # rtol: the turn truth's specific force varies by ~1e-2 m/s^2 (Coriolis terms)
    np.testing.assert_allclose((a.clock_drift_m_s - b.clock_drift_m_s)[late], step, rtol=1e-3)
    d_rr = (a.range_rate_m_s - b.range_rate_m_s)[late]
    assert d_rr.mean() == pytest.approx(step, abs=0.01)
    # before the pull-up only the ~1e-2 m/s^2 wobble of the truth's f acts: c 1e-9 1e-3 g
    np.testing.assert_allclose(a.clock_drift_m_s[a.t_s < 20.0], b.clock_drift_m_s[b.t_s < 20.0],
                               rtol=0, atol=1e-5)


def test_receiver_stepped_epoch_by_epoch_gives_the_same_outputs(turn):
    # the deep scheme's path: a clone of the bank stepped epoch by epoch (here with NaN
    # commands = the scalar loops) logs what the scalar run logged (tracking.parquet)
    cfg = GnssConfig(model="tracking")
    ref = emulate_gnss_tracking(turn, cfg, LEVER, np.random.default_rng(3))
    rx = ref.receiver
    bank = rx.bank.clone()
    n = bank.signal.n_epochs
    nan = np.full(bank.signal.n_channels, np.nan)
    rows = np.array([bank.step(nan, nan) for _ in range(n)])
    epochs = np.arange(0, n, rx.log_every)
    got = rx._frame_rows(epochs, rows[epochs])
    pd.testing.assert_frame_equal(got, ref.frame.iloc[:len(got)])
    extra = ref.frame.iloc[len(got):]  # the final boundary's row, if it is a logged epoch
    assert (extra.t_s == bank.signal.t0_s + n * rx.tcfg.t_int_s).all()
