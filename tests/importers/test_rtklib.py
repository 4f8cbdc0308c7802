"""RTKLIB-style logger folder (walk_0827): the readers against what the files themselves say,
and the walk_0827 acceptance run."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from importer_data import REPO, WALK, need

from harness.importers import ImportOptions, load_log
from harness.importers import pos as posmod
from harness.importers.rtklib import read_tag
from harness.vehicle import load_vehicle

VEHICLE = REPO / "vehicles" / "handheld_walk_0827.toml"


@pytest.fixture(scope="module")
def log():
    need(WALK)
    return load_log([WALK], "auto", ImportOptions(vehicle=load_vehicle(str(VEHICLE))))


def test_time_tag_maps_the_crlf_byte_stream():
    """The tag's last byte count is the CRLF size of the CSV: the LF copy's size plus one
    byte per line (README: offsets refer to the CRLF original)."""
    t_open, tick, fpos = read_tag(need(WALK / "imu_1730.csv.tag"))
    data = (WALK / "imu_1730.csv").read_bytes()
    assert fpos[-1] == len(data) + data.count(b"\n")
    assert np.all(np.diff(tick) >= 0)
    # the tag was opened in 2025 (GPS week 2381): 1980-01-06 + 2381 weeks = 2025-08-24
    assert int(t_open // 604800) == 2381


def test_imu_counts_rate_units_and_span(log):
    data = (WALK / "imu_1730.csv").read_bytes().splitlines()
    complete = sum(1 for ln in data if len(ln.split(b",")) == 7 and all(ln.split(b",")))
    imu = log.imu
    assert len(imu) == complete  # every complete line, none invented (no resampling)
    t = imu.index.to_numpy()
    counter = np.array([float(ln.split(b",")[6]) for ln in data
                        if len(ln.split(b",")) == 7 and all(ln.split(b","))])
    # span: the sensor counter's span, corrected by its fitted drift (ppm level)
    assert t[-1] - t[0] == pytest.approx((counter[-1] - counter[0]) / 1000.0, rel=1e-4)
    rep = log.timing["imu"]
    assert rep["rate_hz"] == pytest.approx(1000.0 / np.median(np.diff(counter)), rel=1e-3)
    assert rep["gaps"] == int(np.sum(np.diff(counter) > 1.5 * np.median(np.diff(counter))))
    # units: at rest (first 2 s) |f| is g (1 g in the file), in body axes z down
    f = imu[["f_ib_b_x_m_s2", "f_ib_b_y_m_s2", "f_ib_b_z_m_s2"]].to_numpy()[t < t[0] + 2.0]
    assert np.linalg.norm(f.mean(axis=0)) == pytest.approx(9.80, abs=0.15)
    assert f.mean(axis=0)[2] < -9.5  # mounting roll 180 deg: the sensor's +z points up


def test_nav_pvt_fixes_match_the_stream(log):
    """536 NAV-PVT epochs (README), at 4 Hz, GPS week 2381, sigmas from hAcc/vAcc."""
    g = log.gnss
    assert len(g) == 536 == log.source["ubx_counts"]["NAV-PVT"]
    assert log.timing["gnss"]["rate_hz"] == pytest.approx(4.0)
    assert (g.gps_week == 2381).all()
    assert g.sigma_n_m.median() == pytest.approx(0.014 / math.sqrt(2), abs=0.002)
    assert log.source["ubx_counts"]["RXM-RAWX"] == 536


def test_pos_file_against_its_own_header():
    p = need(WALK / "gnss_1730_sf.pos")
    s = posmod.header_summary(p)
    rows = [ln for ln in p.read_text().splitlines() if ln and not ln.startswith("%")]
    assert s["epochs"] == len(rows)
    assert s["rate_hz"] == pytest.approx(4.0)
    first, last = rows[0].split()[1], rows[-1].split()[1]
    h0, m0, s0 = map(float, first.split(":"))
    h1, m1, s1 = map(float, last.split(":"))
    assert s["span_s"] == pytest.approx((h1 - h0) * 3600 + (m1 - m0) * 60 + (s1 - s0))
    assert sum(s["q_counts"].values()) == len(rows)


def test_the_pos_reference_is_the_receivers_own_solution(log):
    """Why the walk_0827 filter cannot beat the fixes: the .pos file is NAV-PVT itself.
    Its horizontal positions equal the fixes' to the time-stamp rounding (1 ms at < 2 m/s:
    < 2 mm) and its heights are the fixes' MSL heights (geoid separation N apart)."""
    from harness.process_cli import load_reference
    from analysis.reference import track_errors

    ref = load_reference(WALK / "gnss_1730_sf.pos", log)
    e = track_errors(log.gnss, ref)
    assert float(np.sqrt(np.mean(e.h_m**2))) < 2e-3
    assert "geoid separation" in ref.attrs.get("height_datum", "")
    assert abs(float(e.down_m.mean())) < 0.01


@pytest.fixture(scope="module")
def walk_run(tmp_path_factory):
    from harness.cli import main

    need(WALK)
    out = tmp_path_factory.mktemp("walk") / "run"
    rc = main(["process", str(WALK), "--scheme", "loose", "--vehicle", str(VEHICLE),
               "--reference", str(WALK / "gnss_1730_sf.pos"), "--out", str(out)])
    assert rc == 0
    return json.loads((out / "metrics.json").read_text()), out


def test_walk_0827_acceptance_runs_and_scores(walk_run, capsys):
    m, out = walk_run
    filt = m["position"]["rms_h_m"]
    fixes = m["gnss_fixes"]["position"]["rms_h_m"]
    print(f"walk_0827: filtered horizontal RMS {filt:.3f} m, smoothed "
          f"{m['smoothed']['position']['rms_h_m']:.3f} m, NAV-PVT fixes {fixes:.4f} m "
          f"against the .pos reference; NEES/6 {m['consistency']['nees_norm']:.2f}")
    assert m["epochs"] > 500  # 536 reference epochs, the first second before the IMU starts
    assert m["timing"]["imu"]["samples"] > 20000 and m["timing"]["gnss"]["samples"] == 536
    assert m["motion"]["stationary_start_s"] >= 2.0
    # sanity, not a tuned bound: the filter stays within a walker's stride of the track
    assert filt < 1.0
    for f in ("nav.parquet", "nav_smoothed.parquet", "sigma.parquet", "reference.parquet",
              "imu.parquet", "gnss.parquet", "config.toml", "filter.png"):
        assert (out / f).is_file()


@pytest.mark.xfail(strict=True, reason="the .pos reference is the receiver's own NAV-PVT "
                   "solution (see test_the_pos_reference_is_the_receivers_own_solution): "
                   "the fixes sit on it to 1 mm and no filter can be closer")
def test_walk_0827_filter_beats_the_fixes(walk_run):
    m, _ = walk_run
    assert m["position"]["rms_h_m"] < m["gnss_fixes"]["position"]["rms_h_m"]


def test_broadcast_ephemerides_explain_the_pseudoranges(log):
    """RXM-SFRBX -> LNAV ephemerides -> satellite positions and clocks: per epoch the
    pseudorange minus geometric range (Sagnac-corrected) plus satellite clock minus
    troposphere is the receiver clock (common to all satellites) plus the unmodelled
    ionosphere (this log has no Klobuchar page), multipath and noise. L1 slant ionosphere
    above 15 deg elevation stays below ~15 m at mid-latitudes, so the spread across the
    satellites of an epoch is below 20 m; a mis-decoded field would put it at kilometres."""
    from harness import frames

    r = log.gnss_raw
    assert log.source["raw"]["gps_l1_ephemerides"] == [10, 23, 27, 32]
    assert len(r) == log.source["raw"]["rows"]
    g = log.gnss[log.gnss.fix_type >= 3]
    t = r.t_s.to_numpy()
    lat, lon, alt = (np.interp(t, g.index, g[k]) for k in ("lat_rad", "lon_rad", "alt_m"))
    rx = frames.lla_to_ecef(lat, lon, alt)
    sp = r[["sat_x_m", "sat_y_m", "sat_z_m"]].to_numpy()
    th = 7.2921151467e-5 * np.linalg.norm(sp - rx, axis=1) / 299792458.0
    rot = np.stack([sp[:, 0] * np.cos(th) + sp[:, 1] * np.sin(th),
                    -sp[:, 0] * np.sin(th) + sp[:, 1] * np.cos(th), sp[:, 2]], axis=1)
    res = (r.pseudorange_m - np.linalg.norm(rot - rx, axis=1) + r.sat_clock_m - r.tropo_m)
    spread = res.groupby(r.t_s).agg(lambda v: v.max() - v.min())
    assert float(spread.median()) < 20.0
    # raw epochs are the NAV-PVT epochs (the filter's schedule)
    assert set(np.unique(t)) <= set(log.gnss.index)


def test_walk_0827_tight_runs_on_real_pseudoranges(tmp_path):
    from harness.cli import main

    need(WALK)
    out = tmp_path / "tight"
    assert main(["process", str(WALK), "--scheme", "tight", "--vehicle", str(VEHICLE),
                 "--reference", str(WALK / "gnss_1730_sf.pos"), "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    print(f"walk_0827 tight (4 GPS L1 satellites, no ionosphere model): horizontal RMS "
          f"{m['position']['rms_h_m']:.2f} m, NEES/6 {m['consistency']['nees_norm']:.1f}")
    assert m["gnss"]["accepted"] > 1000  # pseudoranges and range rates were used
    # 4 satellites with an unmodelled ionosphere: standalone-GNSS level, not RTK level;
    # a broken geometry (wrong satellite positions) would be hundreds of metres off
    assert m["position"]["rms_h_m"] < 30.0


def test_crlf_original_and_lf_copy_give_the_same_times(tmp_path):
    """The tag's byte counts refer to the CRLF file as logged; the shared copy has LF
    endings. Both must map to identical sample times."""
    from harness.importers.rtklib import read_imu_csv

    lf = need(WALK / "imu_1730.csv").read_bytes()
    crlf = tmp_path / "imu_1730.csv"
    crlf.write_bytes(lf.replace(b"\n", b"\r\n"))
    tag = WALK / "imu_1730.csv.tag"
    t_lf, v_lf, _ = read_imu_csv(WALK / "imu_1730.csv", tag, ImportOptions())
    t_cr, v_cr, _ = read_imu_csv(crlf, tag, ImportOptions())
    assert np.array_equal(t_lf, t_cr) and np.array_equal(v_lf, v_cr)


def test_nav_pvt_equals_the_reference_numbers(log, capsys):
    """The fact behind the xfail above, printed: NAV-PVT against the .pos reference."""
    from analysis.reference import track_errors
    from harness.process_cli import load_reference

    ref = load_reference(WALK / "gnss_1730_sf.pos", log)
    e = track_errors(log.gnss[log.gnss.fix_type >= 3], ref, max_gap_s=0.6)
    rms = float(np.sqrt(np.mean(e.h_m**2)))
    print(f"walk_0827: NAV-PVT fixes vs gnss_1730_sf.pos horizontal RMS {rms * 1000:.2f} mm "
          f"over {len(e)} epochs")
    assert rms < 2e-3  # time-tag truncation (1 ms) at walking speed (< 2 m/s): < 2 mm


@pytest.fixture(scope="module")
def spp_run(tmp_path_factory):
    from harness.cli import main

    need(WALK)
    out = tmp_path_factory.mktemp("walk_spp") / "run"
    rc = main(["process", str(WALK), "--scheme", "loose", "--fixes", "spp", "--vehicle",
               str(VEHICLE), "--reference", str(WALK / "gnss_1730_sf.pos"), "--out", str(out)])
    assert rc == 0
    return json.loads((out / "metrics.json").read_text())


def test_spp_fixes_are_independent_standalone_fixes(log, spp_run):
    """The harness's own single-point fixes from RAWX + SFRBX (4 GPS satellites, no
    ionosphere model in the log): standalone level against the RTK reference, i.e. metres
    (the unmodelled L1 ionosphere is 2-10 m vertical, times DOP), not the receiver's
    millimetres; a broken solver (wrong clock sign, no Sagnac) is off by hundreds of metres."""
    m = spp_run
    fixes = m["gnss_fixes"]["position"]["rms_h_m"]
    filt, smooth = m["position"]["rms_h_m"], m["smoothed"]["position"]["rms_h_m"]
    print(f"walk_0827 loose on SPP fixes: filtered horizontal RMS {filt:.2f} m, smoothed "
          f"{smooth:.2f} m, SPP fixes {fixes:.2f} m against the .pos reference; NEES/6 "
          f"{m['consistency']['nees_norm']:.1f}")
    assert m["source"]["fixes"]["kind"] == "spp"
    assert m["source"]["fixes"]["solved"] > 500  # 528 of 536 epochs have 4 satellites
    assert 1.0 < fixes < 30.0
    # the filter follows its fixes: within their own error level of the reference
    assert filt < 2.0 * fixes


@pytest.mark.xfail(strict=True, reason="the SPP error on walk_0827 is a slow bias (mean "
                   "N 4.1 m, E 7.2 m: the unmodelled ionosphere through a 4-satellite "
                   "geometry) with 0.7 m of slow wander on it; a filter removes white noise, "
                   "not a bias common to every fix (filtered ~9.0 m, smoothed ~8.4 m, fixes "
                   "8.35 m)")
def test_walk_0827_filter_beats_the_spp_fixes(spp_run):
    m = spp_run
    assert m["position"]["rms_h_m"] < m["gnss_fixes"]["position"]["rms_h_m"]
