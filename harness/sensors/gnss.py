"""GNSS receiver emulator: PVT fixes at the antenna and raw GPS L1 observables.

Antenna state from the CG truth and the lever arm l (body axes, m):
    r_ant = r_cg + C_eb l,   v_ant = v_cg + C_eb (w_eb_b x l),   w_eb_b = w_ib_b - C_be w_ie_e
(rigid-body kinematics in e; the lever-arm corrections of Groves 2nd ed. ch. 14).

Fixes: antenna position / velocity plus white noise and a first-order Gauss-Markov error
(per NED axis, horizontal / vertical sigmas); number of satellites and DOP from the
constellation geometry seen by the antenna; no fix (fix_type 0, NaN values) with fewer than
four tracked satellites or inside an outage. ``t_s`` is the time of validity,
``t_deliver_s = t_s + latency_s`` the time the fix reaches the navigation computer.

Raw observables (one row per tracked satellite and epoch):
    pseudorange = rho + b_r - c dt_s + I + T + MP + eps_rho
    range_rate  = rho_dot + d_r - c ddt_s + eps_rhodot,   doppler_hz = -range_rate / lambda_L1
rho including the Sagnac effect (constellation.geometry), b_r / d_r the receiver clock,
I Klobuchar, T Saastamoinen with DO-229 mapping, MP a Gauss-Markov multipath with the DO-229
airborne sigma, eps white with sigma growing as C/N0 falls (sigma_ref 10^((C/N0_ref - C/N0)/20),
code-tracking jitter ~ 1/sqrt(C/N0)). A satellite is tracked when above the elevation mask,
above the antenna mask in body axes (airframe shading in banks), with C/N0 above the tracking
threshold (jamming lowers it) and outside outages. Times are true GPS times (the receiver
clock error is in the observables, not in the time tags).

World (``GnssConfig.world``, :mod:`harness.sensors.world`): in the default "honest" world the
pseudorange carries a signal-in-space error and the truth ionosphere, troposphere and
environment multipath, which differ from the broadcast / model values the raw columns
(``sat_*``, ``sat_clock_m``, ``iono_m``, ``tropo_m``) and the receiver's fixes use; in the
"known" world they are the same (I, T above, MP with ``multipath_corr_time_s``).
The receiver reports what it knows of those residuals as a standard range-error budget
(:mod:`harness.sensors.budget`, ``GnssConfig.budget``, independent of the world):
``sigma_corr_pr_m`` per satellite (its signal-in-space
and multipath sigma; the common ionosphere and troposphere terms follow from ``iono_m``
and the elevation), and its least-squares fixes' sigmas carry the whole budget through
the geometry.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from harness import earth, frames
from harness.conventions import (
    ECEF_POS_COLS,
    ECEF_VEL_COLS,
    INDEX,
    POSITION_COLS,
    QUAT_COLS,
    RATE_COLS,
    VELOCITY_COLS,
    vec,
)
from harness.sensors import budget, clock, constellation, propagation, world
from harness.sensors.columns import FIX_3D, FIX_NONE, GNSS_FIX_COLS, GNSS_RAW_COLS
from harness.sensors.gnss_config import (  # noqa: F401  (re-exported API)
    GnssConfig,
    gnss_config_from_table,
    gnss_config_to_table,
    gps_time,
    in_windows,
    parse_jamming,
    parse_outage,
)
from harness.sensors.imu import gauss_markov

__all__ = [
    "GNSS_STREAMS", "GnssConfig", "AntennaState", "antenna_state", "emulate_gnss",
    "gnss_config_from_table", "gnss_config_to_table", "gps_time", "in_windows",
    "parse_jamming", "parse_outage", "tracked_mask", "valid_fixes",
]

#: sub-streams of the "gnss" generator, in spawn order (append only)
GNSS_STREAMS = ("fix", "clock", "raw", "multipath", "cn0", "world")


# ------------------------------------------------------------------------------ antenna
@dataclass(frozen=True)
class AntennaState:
    """Truth at GNSS epochs: antenna ECEF position / velocity, its geodetic position, C_be."""

    t_s: np.ndarray
    r_e: np.ndarray
    v_e: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    c_be: np.ndarray = field(repr=False)


def _gnss_epochs(truth: pd.DataFrame, rate_hz: float) -> np.ndarray:
    t = np.asarray(truth.index, dtype=float)
    dt = (t[-1] - t[0]) / (len(t) - 1)
    ratio = 1.0 / (dt * rate_hz)
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-6 * n:
        raise ValueError(f"GnssConfig.rate_hz = {rate_hz!r}: must be the truth rate "
                         f"{1.0 / dt:.6g} Hz divided by an integer")
    return np.arange(0, len(t), n)


def antenna_state(truth: pd.DataFrame, lever_arm_b_m, rows: np.ndarray) -> AntennaState:
    """Antenna position / velocity at truth rows ``rows`` (see module docstring)."""
    sub = truth.iloc[rows]
    lat, lon, alt = (sub[c].to_numpy(dtype=float) for c in POSITION_COLS)
    if all(c in sub.columns for c in ECEF_POS_COLS + ECEF_VEL_COLS):
        r_cg, v_cg = vec(sub, ECEF_POS_COLS), vec(sub, ECEF_VEL_COLS)
    else:
        r_cg = frames.lla_to_ecef(lat, lon, alt)
        v_cg = frames.ned_to_ecef_vel(lat, lon, vec(sub, VELOCITY_COLS))
    c_eb = frames.C_en(lat, lon) @ frames.quat_to_dcm(vec(sub, QUAT_COLS))
    c_be = np.swapaxes(c_eb, -1, -2)
    r_ant, v_ant = frames.lever_arm_point(c_eb, r_cg, v_cg, vec(sub, RATE_COLS), lever_arm_b_m)
    lat_a, lon_a, alt_a = frames.ecef_to_lla(r_ant)
    t = np.asarray(sub.index, dtype=float)
    return AntennaState(t, r_ant, v_ant, lat_a, lon_a, alt_a, c_be)


# ------------------------------------------------------------------------------ tracking
def _cn0(cfg: GnssConfig, geo, t, rng) -> np.ndarray:
    """C/N0 (dB-Hz): horizon + (zenith - horizon) sin(el) + noise - jamming drop."""
    sin_el = np.clip(np.sin(geo.elevation_rad), 0.0, 1.0)
    cn0 = cfg.cn0_horizon_db_hz + (cfg.cn0_zenith_db_hz - cfg.cn0_horizon_db_hz) * sin_el
    cn0 = cn0 + cfg.sigma_cn0_db * rng.standard_normal(cn0.shape)
    for start, dur, drop in cfg.jamming:
        cn0 = cn0 - drop * ((t >= start) & (t < start + dur))[:, None]
    return cn0


def tracked_mask(cfg: GnssConfig, geo, ant: AntennaState, cn0: np.ndarray) -> np.ndarray:
    """Satellites tracked (N, S): elevation mask, body-axes antenna mask, C/N0, outages."""
    los_b = np.einsum("nij,nsj->nsi", ant.c_be, geo.los_e)
    el_body = np.arcsin(np.clip(-los_b[..., 2], -1.0, 1.0))  # body z is down
    ok = (geo.elevation_rad >= cfg.elevation_mask_rad) & (el_body >= cfg.antenna_mask_rad)
    ok &= cn0 >= cfg.cn0_track_db_hz
    ok &= ~in_windows(ant.t_s, cfg.outages)[:, None]
    for start, dur, n_sats in cfg.partial:  # keep the n highest tracked satellites
        rows = np.flatnonzero((ant.t_s >= start) & (ant.t_s < start + dur))
        el = np.where(ok[rows], geo.elevation_rad[rows], -np.inf)
        rank = np.argsort(-el, axis=1).argsort(axis=1)
        ok[rows] &= rank < int(n_sats)
    return ok


# ------------------------------------------------------------------------------ fixes
def _fix_errors(cfg: GnssConfig, n: int, dt: float, rng,
                carry: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """NED position error (white + GM) and velocity error (white), (n, 3) each. The normals
    are drawn epoch by epoch (n, 3 kinds, 3 axes) and the GM value is kept in ``carry``,
    so that chunks of epochs give the one-call errors."""
    xi = rng.standard_normal((n, 3, 3))
    h_v = np.array([1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    white = np.array([cfg.sigma_pos_h_m] * 2 + [cfg.sigma_pos_v_m])
    corr = np.array([cfg.corr_sigma_pos_h_m] * 2 + [cfg.corr_sigma_pos_v_m])
    unit = gauss_markov(xi[:, 1], 1.0, cfg.corr_time_s, dt,
                        None if carry is None else carry.get("fix"))
    if carry is not None and n:
        carry["fix"] = unit[-1].copy()
    vel = xi[:, 2] * (cfg.sigma_vel_h_m_s * h_v[0] + cfg.sigma_vel_v_m_s * h_v[1])
    return xi[:, 0] * white + unit * corr, vel


def _fixes(cfg, ant, geo, used, clk, rng, dt, raw_full=None, carry=None) -> pd.DataFrame:
    n = len(ant.t_s)
    dpos, dvel = _fix_errors(cfg, n, dt, rng, carry)  # drawn in both modes: streams aligned
    num = used.sum(axis=1)
    has_fix = num >= 4
    if cfg.fix_source == "lsq":
        from harness.sensors.pvt import least_squares_fixes

        sol = least_squares_fixes(raw_full, used, ant.r_e, ant.v_e, cfg.multipath,
                                  honest=budget.full(cfg))
        has_fix &= sol.ok
        lat, lon, alt = sol.lat, sol.lon, sol.alt
        v_n = sol.v_n
        sig = {"sigma_n_m": sol.sigma_ned[:, 0], "sigma_e_m": sol.sigma_ned[:, 1],
               "sigma_d_m": sol.sigma_ned[:, 2], "sigma_corr_n_m": sol.sigma_mp_ned[:, 0],
               "sigma_corr_e_m": sol.sigma_mp_ned[:, 1], "sigma_corr_d_m": sol.sigma_mp_ned[:, 2],
               "sigma_vn_m_s": sol.sigma_v_ned[:, 0],
               "sigma_ve_m_s": sol.sigma_v_ned[:, 1], "sigma_vd_m_s": sol.sigma_v_ned[:, 2]}
    else:
        r_n, r_e = earth.radii(ant.lat)
        lat = ant.lat + dpos[:, 0] / (r_n + ant.alt)
        lon = ant.lon + dpos[:, 1] / ((r_e + ant.alt) * np.cos(ant.lat))
        alt = ant.alt - dpos[:, 2]
        v_n = frames.ecef_to_ned_vel(ant.lat, ant.lon, ant.v_e) + dvel
        s_h = np.hypot(cfg.sigma_pos_h_m, cfg.corr_sigma_pos_h_m)
        s_v = np.hypot(cfg.sigma_pos_v_m, cfg.corr_sigma_pos_v_m)
        sig = {"sigma_n_m": s_h, "sigma_e_m": s_h, "sigma_d_m": s_v,
               "sigma_corr_n_m": cfg.corr_sigma_pos_h_m, "sigma_corr_e_m": cfg.corr_sigma_pos_h_m,
               "sigma_corr_d_m": cfg.corr_sigma_pos_v_m,
               "sigma_vn_m_s": cfg.sigma_vel_h_m_s, "sigma_ve_m_s": cfg.sigma_vel_h_m_s,
               "sigma_vd_m_s": cfg.sigma_vel_v_m_s}
    d = constellation.dop(geo.los_n, used)
    week, tow = gps_time(cfg, ant.t_s)
    cols = {"t_deliver_s": ant.t_s + cfg.latency_s, "gps_week": week, "gps_tow_s": tow,
            "lat_rad": lat, "lon_rad": lon, "alt_m": alt,
            "vn_m_s": v_n[:, 0], "ve_m_s": v_n[:, 1], "vd_m_s": v_n[:, 2],
            **sig,
            "fix_type": np.where(has_fix, FIX_3D, FIX_NONE), "num_sats": num,
            "hdop": d["hdop"], "vdop": d["vdop"], "pdop": d["pdop"],
            "clock_bias_m": clk[0], "clock_drift_m_s": clk[1]}
    df = pd.DataFrame({k: np.broadcast_to(v, (n,)) for k, v in cols.items()},
                      index=pd.Index(ant.t_s, name=INDEX))
    nan_cols = list(POSITION_COLS + VELOCITY_COLS) + [c for c in df if c.startswith("sigma_")]
    df.loc[~has_fix, nan_cols] = np.nan
    return df[list(GNSS_FIX_COLS)]


def valid_fixes(fixes: pd.DataFrame) -> pd.DataFrame:
    """Only the rows with a 3-D fix (no NaN), e.g. before ``conventions.validate``."""
    return fixes[fixes["fix_type"] >= FIX_3D]


# ------------------------------------------------------------------------------ raw
def _truth_delays(cfg, ant, geo, iono, tropo, rngs, dt, carry=None) -> np.ndarray:
    """SISE + truth ionosphere + truth troposphere (N, S) the pseudoranges carry; in the
    known world exactly the receiver's iono + tropo. ``rngs``: the SISE, iono and tropo
    generators (children of the "world" stream); ``carry`` continues their processes."""
    if cfg.world == "known":
        return iono + tropo
    r_sise, r_iono, r_tropo = rngs
    sise = world.sise_m(cfg, geo.sat_pos_e, geo.sat_vel_e, geo.los_e, dt, r_sise, carry)
    g = world.iono_field(cfg, ant.lat, ant.lon, geo.elevation_rad, geo.azimuth_rad, dt, r_iono,
                         carry)
    tropo_true = world.tropo_truth_m(cfg, ant.lat, ant.alt, geo.elevation_rad, dt, r_tropo,
                                     carry)
    return (sise + (world.iono_truth_m(cfg, iono, g) if cfg.iono else 0.0)
            + (tropo_true if cfg.tropo else 0.0))


def _raw(cfg, alm, ant, geo, used, cn0, clk, streams, dt, carry=None) -> pd.DataFrame:
    """Long-format raw observables of the tracked satellites."""
    week, tow = gps_time(cfg, ant.t_s)
    shape = geo.range_m.shape
    zeros = np.zeros(shape)
    tow_tx = (cfg.start_tow_s + ant.t_s)[:, None] - geo.transit_s
    dts, ddts = constellation.sat_clock_s(alm, cfg.start_gps_week, tow_tx)
    iono = (propagation.klobuchar_delay_m(ant.lat[:, None], ant.lon[:, None], geo.elevation_rad,
                                          geo.azimuth_rad, tow[:, None], alm.klobuchar_alpha,
                                          alm.klobuchar_beta) if cfg.iono else zeros)
    tropo = (propagation.tropo_delay_m(ant.lat[:, None], ant.alt[:, None], geo.elevation_rad)
             if cfg.tropo else zeros)
    mp = (world.multipath_m(cfg, geo.elevation_rad, shape, dt, streams["multipath"], carry)
          if cfg.multipath else zeros)
    scale = 10.0 ** ((cfg.cn0_ref_db_hz - cn0) / 20.0)
    sig_pr, sig_rr = cfg.sigma_pr_m * scale, cfg.sigma_rr_m_s * scale
    eps = np.moveaxis(streams["raw"].standard_normal(shape + (2,)), -1, 0)  # epoch by epoch
    b, d = clk[0][:, None], clk[1][:, None]
    if "world_parts" not in streams:  # the honest world's SISE, iono and tropo: one child
        # generator each, so every one draws epoch by epoch whatever the chunking
        streams["world_parts"] = tuple(streams["world"].spawn(3))
    truth_delay = _truth_delays(cfg, ant, geo, iono, tropo, streams["world_parts"], dt, carry)
    pr = (geo.range_m + b - constellation.C_M_S * dts + truth_delay + mp
          + eps[0] * sig_pr)
    rr = geo.range_rate_m_s + d - constellation.C_M_S * ddts + eps[1] * sig_rr
    cols = {
        "t_s": ant.t_s[:, None], "gps_week": week[:, None], "gps_tow_s": tow[:, None],
        "prn": alm.prn[None, :],
        "sat_x_m": geo.sat_pos_e[..., 0], "sat_y_m": geo.sat_pos_e[..., 1],
        "sat_z_m": geo.sat_pos_e[..., 2], "sat_vx_m_s": geo.sat_vel_e[..., 0],
        "sat_vy_m_s": geo.sat_vel_e[..., 1], "sat_vz_m_s": geo.sat_vel_e[..., 2],
        "pseudorange_m": pr, "range_rate_m_s": rr,
        "doppler_hz": -rr / constellation.L1_WAVELENGTH_M, "cn0_db_hz": cn0,
        "elevation_rad": geo.elevation_rad, "azimuth_rad": geo.azimuth_rad,
        "sigma_pr_m": sig_pr, "sigma_rr_m_s": sig_rr,
        "sigma_corr_pr_m": np.sqrt(budget.correlated_variance_m2(
            geo.elevation_rad, budget.full(cfg), cfg.multipath)),
        "iono_m": iono, "tropo_m": tropo,
        "sat_clock_m": constellation.C_M_S * dts,
        "sat_clock_drift_m_s": constellation.C_M_S * ddts, "multipath_m": mp,
        "transit_time_s": geo.transit_s, "range_m": geo.range_m,
        "range_rate_geom_m_s": geo.range_rate_m_s, "clock_bias_m": b, "clock_drift_m_s": d,
        "ant_x_m": ant.r_e[:, 0:1], "ant_y_m": ant.r_e[:, 1:2], "ant_z_m": ant.r_e[:, 2:3],
    }
    full = {k: np.broadcast_to(v, shape) for k, v in cols.items()}
    return pd.DataFrame({k: v[used] for k, v in full.items()})[list(GNSS_RAW_COLS)], full


def emulate_gnss(truth: pd.DataFrame, cfg: GnssConfig, lever_arm_b_m,
                 rng: np.random.Generator) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Emulate the receiver on a Truth DataFrame; returns (fixes_df, raw_df).

    GNSS epochs are every n-th truth epoch (``cfg.rate_hz`` must divide the truth rate).
    ``rng`` is split with ``rng.spawn`` into :data:`GNSS_STREAMS`; every stream draws for
    every epoch and satellite whatever is tracked, so an outage does not shift the noise.
    One :class:`GnssStream` chunk (the tracking model excepted).
    """
    if cfg.model == "tracking":  # correlators + tracking loops (harness/sensors/tracking.py)
        from harness.sensors.tracking import emulate_gnss_tracking

        out = emulate_gnss_tracking(truth, cfg, lever_arm_b_m, rng)
        return out.fixes, out.raw
    rows = _gnss_epochs(truth, cfg.rate_hz)
    t = np.asarray(truth.index, dtype=float)
    stream = GnssStream(cfg, lever_arm_b_m, rng, (t[-1] - t[0]) / (len(t) - 1),
                        n=int(rows[1] - rows[0]) if len(rows) > 1 else None)
    return stream.push(truth)


class GnssStream:
    """The receiver fed with consecutive truth chunks (uniform ``truth_dt_s``): GNSS epochs
    are every n-th truth row counted from the first row of the first chunk. The clock,
    multipath and fix-error processes carry their state and every stream draws epoch by
    epoch, so any chunking gives :func:`emulate_gnss`'s rows; so do the honest world's
    signal-in-space, ionosphere and troposphere processes (harness/sensors/world.py: each
    from its own child generator, drawn epoch by epoch, carried in ``carry``)."""

    def __init__(self, cfg: GnssConfig, lever_arm_b_m, rng: np.random.Generator,
                 truth_dt_s: float, n: int | None = None):
        if cfg.model == "tracking":
            raise ValueError("GnssStream: the tracking receiver model streams through "
                             "harness.sensors.tracking_stream.TrackingStream")
        if n is None:
            ratio = 1.0 / (truth_dt_s * cfg.rate_hz)
            n = int(round(ratio))
            if n < 1 or abs(ratio - n) > 1e-6 * n:
                raise ValueError(f"GnssConfig.rate_hz = {cfg.rate_hz!r}: must be the truth "
                                 f"rate {1.0 / truth_dt_s:.6g} Hz divided by an integer")
        self.cfg, self.lever, self.n = cfg, lever_arm_b_m, n
        self.dt = 1.0 / cfg.rate_hz
        self.streams = dict(zip(GNSS_STREAMS, rng.spawn(len(GNSS_STREAMS))))
        self.alm = constellation.load_almanac(cfg.almanac_path or None)
        self.clock = clock.ClockProcess(clock.oscillator(cfg.oscillator), self.dt,
                                        self.streams["clock"])
        self.carry: dict = {}
        self.k_truth = 0  # truth rows seen

    def push(self, truth: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
        """(fixes, raw) of the GNSS epochs inside this truth chunk (maybe none)."""
        first = (-self.k_truth) % self.n
        rows = np.arange(first, len(truth), self.n)
        self.k_truth += len(truth)
        cfg, dt, streams = self.cfg, self.dt, self.streams
        ant = antenna_state(truth, self.lever, rows)
        tow_run = cfg.start_tow_s + ant.t_s  # seconds of the start week (may pass 604800)
        geo = constellation.geometry(self.alm, cfg.start_gps_week, tow_run, ant.r_e, ant.v_e,
                                     ant.lat, ant.lon)
        clk = self.clock.step(len(rows))
        cn0 = _cn0(cfg, geo, ant.t_s, streams["cn0"])
        if cfg.jamming_js:  # J/S jammers (harness/sensors/tracking_jamming.py)
            from harness.sensors.tracking_jamming import apply_js

            cn0 = apply_js(cn0, ant.t_s, cfg.jamming_js, cfg.jamming_q)
        used = tracked_mask(cfg, geo, ant, cn0)
        raw, raw_full = _raw(cfg, self.alm, ant, geo, used, cn0, clk, streams, dt, self.carry)
        fixes = _fixes(cfg, ant, geo, used, clk, streams["fix"], dt, raw_full, self.carry)
        return fixes, raw
