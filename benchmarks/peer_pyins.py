"""Real data against a peer: our loose filter vs pyins (PyPI ``python-ins``) on walk_0827.

    .venv/bin/pip install -e '.[peer]'      # python-ins, an optional extra
    .venv/bin/python benchmarks/peer_pyins.py [--imu icm20602] [--seed 1] [--outage S:D ...]

Inputs (the issue's car-test recipe on the walk): the walk's IMU as imported by
``harness process`` (body axes, the vehicle's mounting applied) and fixes made from the RTK
reference (gnss_1730_sf.pos; its velocity, a NAV-PVT window mean, re-timed to the epochs as
``harness process`` does: process_cli.retime_reference_velocity, so both filters get an
instantaneous velocity) plus seeded white noise with honest sigmas:
    position: 1.5 m per axis (north, east, down), sigma = hypot(1.5, reference sigma);
    velocity: 0.1 m/s per axis, sigma = hypot(0.1, reference velocity sigma).
Both filters get the same fixes at the same 4 Hz epochs; both are scored against the
reference at its epochs from the peer's start on (analysis.reference.track_errors).

The peer runs inside pyins only (``pyins.filters.run_feedback_filter``, its EKF with
Position and NedVelocity measurements); this script only hands it the data and reads back
its trajectory. Its settings are printed: the IMU noise and bias figures of the same spec
our filter uses (``--imu``), initial attitude from levelling on the specific force and the
heading from the first fix course above 0.8 m/s (pyins has no alignment of its own), and
the fix sigmas (pyins takes one scalar sigma per measurement type: the median).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT.parent / "shared" / "data" / "walk_0827"
if not WALK.is_dir():
    WALK = Path("/work/shared/data/walk_0827")
POS_NOISE_M, VEL_NOISE_M_S, START_SPEED_M_S = 1.5, 0.1, 0.8


def noisy_fixes(log, ref: pd.DataFrame, seed: int) -> pd.DataFrame:
    """The log's fix table at its epochs, replaced by reference + white noise (seeded)."""
    g = log.gnss.copy()
    t, tr = g.index.to_numpy(float), ref.index.to_numpy(float)
    inside = (t >= tr[0]) & (t <= tr[-1])
    cols = ["lat_rad", "lon_rad", "alt_m", "vn_m_s", "ve_m_s", "vd_m_s", "sigma_n_m",
            "sigma_e_m", "sigma_d_m", "sigma_vn_m_s", "sigma_ve_m_s", "sigma_vd_m_s"]
    r = {c: np.interp(t, tr, ref[c].to_numpy(float)) for c in cols}
    z = np.random.default_rng(seed).standard_normal((len(t), 6))
    dn, de, dd = (z[:, :3] * POS_NOISE_M).T
    lat, lon = r["lat_rad"], r["lon_rad"]
    rm, rn = _radii(lat)
    g["lat_rad"] = lat + dn / (rm + r["alt_m"])
    g["lon_rad"] = lon + de / ((rn + r["alt_m"]) * np.cos(lat))
    g["alt_m"] = r["alt_m"] - dd
    for i, c in enumerate(("vn_m_s", "ve_m_s", "vd_m_s")):
        g[c] = r[c] + VEL_NOISE_M_S * z[:, 3 + i]
    for c in ("sigma_n_m", "sigma_e_m", "sigma_d_m"):
        g[c] = np.hypot(POS_NOISE_M, r[c])
    for c in ("sigma_vn_m_s", "sigma_ve_m_s", "sigma_vd_m_s"):
        g[c] = np.hypot(VEL_NOISE_M_S, r[c])
    g[["sigma_corr_n_m", "sigma_corr_e_m", "sigma_corr_d_m"]] = 0.0
    g["fix_type"] = np.where(inside, 3, 0)
    return g


def synthetic_log(log, fixes):
    """The log with its fixes replaced (and named so: no NAV-PVT velocity window)."""
    return dataclasses.replace(log, gnss=fixes, source={
        **log.source, "fixes": f"RTK reference + {POS_NOISE_M} m / {VEL_NOISE_M_S} m/s noise"})


def _radii(lat):
    """Meridian and prime-vertical radii of curvature (WGS-84; Groves 2nd ed. 2.105-2.106)."""
    a, e2 = 6378137.0, 6.69437999014e-3
    s2 = np.sin(lat) ** 2
    return a * (1 - e2) / (1 - e2 * s2) ** 1.5, a / np.sqrt(1 - e2 * s2)


def run_ours(log, fixes, vehicle, spec, ref, outages, adaptive: bool):
    from harness import process_cli as pc
    from harness.nav.adaptive import AdaptiveOptions

    run = pc.process_log(synthetic_log(log, fixes), vehicle, spec, "loose", "ground",
                         tuple(outages), ref,
                         "RTK reference", adaptive=AdaptiveOptions() if adaptive else None)
    return run["run"].result.nav, run["run"].result.innovations


def rejected_after(inn: pd.DataFrame, outages, window_s: float = 30.0) -> list[str]:
    """Our fix rows (pos, vel) rejected in the ``window_s`` after each outage: every fix
    here is the reference plus white noise of its stated sigma, so each one is consistent
    with the reference (issue 12 item 3: none may be rejected)."""
    out = []
    fix = inn[inn.kind.isin(["pos", "vel"])]
    for s, d in outages:
        w = fix[(fix.t_s >= s + d) & (fix.t_s < s + d + window_s)]
        out.append(f"{s:.0f}+{d:.0f} s: {int((~w.accepted).sum())} of {len(w)} fix rows rejected, "
                   f"{int((w.weight < 1).sum())} down-weighted in the {window_s:.0f} s after")
    return out


def scoring_start(fixes: pd.DataFrame) -> float:
    """The peer's start and both filters' scoring start: the first valid fix above
    START_SPEED_M_S (pyins has no alignment; it starts from that fix's course)."""
    ok = fixes[fixes.fix_type >= 3]
    return float(ok[np.hypot(ok.vn_m_s, ok.ve_m_s) > START_SPEED_M_S].index[0])


def peer_settings(spec, fixes, noise_factor: float = 1.0) -> dict:
    from harness.sensors.presets import bias_model

    ok = fixes[fixes.fix_type >= 3]
    return {"noise_factor": noise_factor,
            "gyro_noise_rad_s_rt_hz": noise_factor * spec.arw_rad_s_rt_hz,
            "accel_noise_m_s2_rt_hz": noise_factor * spec.vrw_m_s2_rt_hz,
            "gyro_bias_sd_rad_s": math.sqrt(bias_model(spec, "gyro").p0_var),
            "accel_bias_sd_m_s2": math.sqrt(bias_model(spec, "accel").p0_var),
            "gyro_bias_walk": math.sqrt(bias_model(spec, "gyro").rw_psd),
            "accel_bias_walk": math.sqrt(bias_model(spec, "accel").rw_psd),
            "position_sd_m": float(np.median(ok.sigma_n_m)),
            "velocity_sd_m_s": float(np.median(ok.sigma_vn_m_s)),
            "level_sd_deg": 5.0, "azimuth_sd_deg": 10.0, "time_step_s": 0.1}


def run_peer(log, fixes, spec, outages, noise_factor: float = 1.0):
    """pyins' feedback EKF on the same IMU increments and fixes; returns (nav, settings)."""
    from pyins import filters, inertial_sensor, measurements

    imu = log.imu
    t = imu.index.to_numpy(float)
    inc = pd.DataFrame({"dt": np.diff(t, prepend=t[0] - np.median(np.diff(t)))}, index=t)
    for ax in "xyz":
        inc[f"theta_{ax}"] = imu[f"dtheta_b_{ax}_rad"].to_numpy()
        inc[f"dv_{ax}"] = imu[f"dv_b_{ax}_m_s"].to_numpy()
    ok = fixes.fix_type.to_numpy() >= 3
    for s, d in outages:
        tf = fixes.index.to_numpy(float)
        ok &= ~((tf >= s) & (tf < s + d))
    fx = fixes[ok]
    speed = np.hypot(fx.vn_m_s, fx.ve_m_s)
    first = fx[speed > START_SPEED_M_S].iloc[0]
    t0 = float(first.name)
    f = imu[[f"f_ib_b_{a}_m_s2" for a in "xyz"]]
    fm = f[(f.index > t0 - 0.5) & (f.index <= t0)].mean().to_numpy()
    roll = math.degrees(math.atan2(-fm[1], -fm[2]))
    pitch = math.degrees(math.atan2(fm[0], math.hypot(fm[1], fm[2])))
    pva = pd.Series({"lat": math.degrees(first.lat_rad), "lon": math.degrees(first.lon_rad),
                     "alt": first.alt_m, "VN": first.vn_m_s, "VE": first.ve_m_s,
                     "VD": first.vd_m_s, "roll": roll, "pitch": pitch,
                     "heading": math.degrees(math.atan2(first.ve_m_s, first.vn_m_s))},
                    name=inc.index[np.searchsorted(inc.index, t0)])
    st = peer_settings(spec, fixes, noise_factor)
    gyro = inertial_sensor.EstimationModel(bias_sd=st["gyro_bias_sd_rad_s"],
                                           noise=st["gyro_noise_rad_s_rt_hz"],
                                           bias_walk=st["gyro_bias_walk"])
    accel = inertial_sensor.EstimationModel(bias_sd=st["accel_bias_sd_m_s2"],
                                            noise=st["accel_noise_m_s2_rt_hz"],
                                            bias_walk=st["accel_bias_walk"])
    pos = pd.DataFrame({"lat": np.degrees(fx.lat_rad), "lon": np.degrees(fx.lon_rad),
                        "alt": fx.alt_m}, index=fx.index.to_numpy(float))
    vel = pd.DataFrame({"VN": fx.vn_m_s, "VE": fx.ve_m_s, "VD": fx.vd_m_s},
                       index=fx.index.to_numpy(float))
    meas = [measurements.Position(pos, st["position_sd_m"]),
            measurements.NedVelocity(vel, st["velocity_sd_m_s"])]
    res = filters.run_feedback_filter(pva, st["position_sd_m"], 0.2, st["level_sd_deg"],
                                      st["azimuth_sd_deg"], inc[inc.index > pva.name], gyro,
                                      accel, meas, time_step=st["time_step_s"])
    tr = res.trajectory
    nav = pd.DataFrame({"lat_rad": np.radians(tr.lat.to_numpy()),
                        "lon_rad": np.radians(tr.lon.to_numpy()), "alt_m": tr.alt.to_numpy(),
                        "vn_m_s": tr.VN.to_numpy(), "ve_m_s": tr.VE.to_numpy(),
                        "vd_m_s": tr.VD.to_numpy()},
                       index=pd.Index(tr.index.to_numpy(float), name="t_s"))
    return nav, {**st, "start_s": t0, "initial_rph_deg": [roll, pitch, pva.heading]}


def horizontal(nav, ref, t_from) -> pd.Series:
    from analysis.reference import track_errors

    e = track_errors(nav, ref[ref.index >= t_from])
    return np.hypot(e.north_m, e.east_m)


#: the end of an outage is the last reference epoch at least this long before the first
#: returning fix: walk_0827's reference epochs sit 1 ms before the fix epochs, so the epoch
#: at s + d - 1 ms is interpolated between the IMU samples before and after the first
#: update (it read 91 m for ours and 2.5-5.5 m for pyins where the drift was 200-550 m)
END_GUARD_S = 0.05


def outage_numbers(h: pd.Series, outages, after_s: float = 30.0) -> list[dict]:
    """Per outage: the horizontal error at its end (END_GUARD_S before the first returning
    fix), the largest inside it and the peak in the ``after_s`` after it."""
    out = []
    for s, d in outages:
        inside = h[(h.index >= s) & (h.index < s + d - END_GUARD_S)]
        after = h[(h.index >= s + d) & (h.index < s + d + after_s)]
        out.append({"start_s": s, "duration_s": d, "end_m": float(inside.iloc[-1]),
                    "max_m": float(inside.max()), "peak_after_m": float(after.max())})
    return out


def outage_rows(h: pd.Series, outages) -> list[str]:
    return [f"{o['start_s']:.0f}+{o['duration_s']:.0f} s: drift at end {o['end_m']:.2f} m "
            f"(max {o['max_m']:.2f}), peak in the 30 s after {o['peak_after_m']:.2f} m"
            for o in outage_numbers(h, outages)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--imu", default="icm20602", help="IMU spec for both filters")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--outage", action="append", default=[], metavar="S:D")
    ap.add_argument("--adaptive", action="store_true", help="our filter with --adaptive")
    ap.add_argument("--peer-noise-factor", type=float, default=1.0,
                    help="pyins: gyro/accel white noise x this (the data author's own filter "
                         "uses 4 for this walk)")
    a = ap.parse_args(argv)
    try:
        import pyins  # noqa: F401
    except ImportError:
        print("pyins is not installed: pip install -e '.[peer]' (python-ins)", file=sys.stderr)
        return 2
    from harness import process_cli as pc
    from harness.importers import ImportOptions, load_log
    from harness.sensors.presets import load_imu_spec
    from harness.vehicle import load_vehicle

    outages = [tuple(float(x) for x in o.split(":")) for o in a.outage]
    vehicle = load_vehicle(str(ROOT / "vehicles" / "handheld_walk_0827.toml"))
    spec = load_imu_spec(a.imu)
    log = load_log([str(WALK)], "auto", ImportOptions(vehicle=vehicle))
    ref = pc.retime_reference_velocity(pc.load_reference(WALK / "gnss_1730_sf.pos", log), log)
    fixes = noisy_fixes(log, ref, a.seed)
    ours, inn = run_ours(log, fixes, vehicle, spec, ref, outages, a.adaptive)
    peer, st = run_peer(log, fixes, spec, outages, a.peer_noise_factor)
    t0 = st["start_s"]
    h_fix = horizontal(fixes[fixes.fix_type >= 3], ref, t0)
    h_ours, h_peer = horizontal(ours, ref, t0), horizontal(peer, ref, t0)
    rms = lambda h: float(np.sqrt(np.mean(h.to_numpy() ** 2)))  # noqa: E731
    print(f"walk_0827, IMU spec {a.imu}, seed {a.seed}, outages {outages or 'none'}; scored "
          f"from {t0:.2f} s against the RTK reference ({len(h_ours)} epochs)")
    print(f"  raw fix noise horizontal RMS   {rms(h_fix):.3f} m")
    print(f"  ours (loose{', adaptive' if a.adaptive else ''}) horizontal RMS "
          f"{rms(h_ours):.3f} m  ({rms(h_ours) / rms(h_fix):.2f}x raw)")
    print(f"  pyins feedback EKF horizontal RMS {rms(h_peer):.3f} m  "
          f"({rms(h_peer) / rms(h_fix):.2f}x raw)")
    for name, h in (("ours", h_ours), ("pyins", h_peer)):
        for row in outage_rows(h, outages):
            print(f"  {name} outage {row}")
    for row in rejected_after(inn, outages):
        print(f"  ours after outage {row}")
    print("  pyins settings: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else
                                           f"{k}={v}" for k, v in st.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
