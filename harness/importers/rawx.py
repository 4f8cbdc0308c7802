"""u-blox RXM-RAWX + RXM-SFRBX -> GnssRaw rows (GPS L1 C/A), with satellite positions and
clocks from the broadcast ephemerides the receiver logged.

LNAV decoding (IS-GPS-200, 20.3.2-20.3.3): u-blox delivers each 30-bit word in the low bits
of a 32-bit dword with the data bits already in true polarity, so the 24 data bits of word
n are ``dwrd >> 6``. A satellite is used only once subframes 1, 2 and 3 with one IODE
(subframe 1's IODC low byte) have been seen. Positions: IS-GPS-200 Table 20-IV; clock:
a_f0 + a_f1 dt + a_f2 dt^2 + relativistic F e sqrt(A) sin E - T_GD (20.3.3.3.3). The
ionosphere is Klobuchar when subframe 4 page 18 was logged, else 0 (said in the source
record); the troposphere is the harness's Saastamoinen (harness.sensors.propagation).
Elevation / azimuth use the receiver's own NAV-PVT position of the epoch.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from harness import frames
from harness.sensors.columns import GNSS_RAW_COLS
from harness.sensors.constellation import C_M_S

MU = 3.986005e14              # WGS-84 GM for GPS (IS-GPS-200 Table 20-IV)
OMEGA_E = 7.2921151467e-5     # WGS-84 Earth rate (IS-GPS-200)
F_REL = -4.442807633e-10      # s / sqrt(m)
L1_HZ = 1575.42e6
PI = 3.1415926535898          # the ICD's value of pi for semicircles


def _bits(words: list[int]):
    """Field reader over the 240 data bits of one subframe, addressed by the ICD's
    (word, first bit, length) with words and bits 1-based."""
    data = [(w >> 6) & 0xFFFFFF for w in words]

    def get(word: int, first: int, n: int) -> int:
        return (data[word - 1] >> (24 - first - n + 1)) & ((1 << n) - 1)
    return get


def _signed(v: int, n: int) -> int:
    return v - (1 << n) if v & (1 << (n - 1)) else v


def _join(get, parts, signed: bool) -> int:
    v, n = 0, 0
    for word, first, k in parts:
        v = (v << k) | get(word, first, k)
        n += k
    return _signed(v, n) if signed else v


def decode_subframe(words: list[int]) -> tuple[int, dict] | None:
    """(subframe id, fields in SI / semicircles converted to rad) or None."""
    if len(words) != 10:
        return None
    g = _bits(words)
    if g(1, 1, 8) != 0x8B:
        return None
    sf = g(2, 20, 3)
    sc = PI  # semicircles -> rad
    if sf == 1:
        return 1, {"week": g(3, 1, 10), "tgd": _signed(g(7, 17, 8), 8) * 2**-31,
                   "iodc": (g(3, 23, 2) << 8) | g(8, 1, 8), "toc": g(8, 9, 16) * 16.0,
                   "af2": _signed(g(9, 1, 8), 8) * 2**-55,
                   "af1": _signed(g(9, 9, 16), 16) * 2**-43,
                   "af0": _signed(g(10, 1, 22), 22) * 2**-31}
    if sf == 2:
        return 2, {"iode": g(3, 1, 8), "crs": _signed(g(3, 9, 16), 16) * 2**-5,
                   "dn": _signed(g(4, 1, 16), 16) * 2**-43 * sc,
                   "m0": _join(g, ((4, 17, 8), (5, 1, 24)), True) * 2**-31 * sc,
                   "cuc": _signed(g(6, 1, 16), 16) * 2**-29,
                   "e": _join(g, ((6, 17, 8), (7, 1, 24)), False) * 2**-33,
                   "cus": _signed(g(8, 1, 16), 16) * 2**-29,
                   "sqrta": _join(g, ((8, 17, 8), (9, 1, 24)), False) * 2**-19,
                   "toe": g(10, 1, 16) * 16.0}
    if sf == 3:
        return 3, {"cic": _signed(g(3, 1, 16), 16) * 2**-29,
                   "omega0": _join(g, ((3, 17, 8), (4, 1, 24)), True) * 2**-31 * sc,
                   "cis": _signed(g(5, 1, 16), 16) * 2**-29,
                   "i0": _join(g, ((5, 17, 8), (6, 1, 24)), True) * 2**-31 * sc,
                   "crc": _signed(g(7, 1, 16), 16) * 2**-5,
                   "omega": _join(g, ((7, 17, 8), (8, 1, 24)), True) * 2**-31 * sc,
                   "omegadot": _signed(g(9, 1, 24), 24) * 2**-43 * sc,
                   "iode": g(10, 1, 8), "idot": _signed(g(10, 9, 14), 14) * 2**-43 * sc}
    if sf == 4 and g(3, 3, 6) == 56:  # page 18: ionosphere (20.3.3.5.1.7)
        a = (_signed(g(3, 9, 8), 8) * 2**-30, _signed(g(3, 17, 8), 8) * 2**-27,
             _signed(g(4, 1, 8), 8) * 2**-24, _signed(g(4, 9, 8), 8) * 2**-24)
        b = (_signed(g(4, 17, 8), 8) * 2**11, _signed(g(5, 1, 8), 8) * 2**14,
             _signed(g(5, 9, 8), 8) * 2**16, _signed(g(5, 17, 8), 8) * 2**16)
        return 4, {"alpha": a, "beta": b}
    return sf, {}


def ephemerides(sfrbx) -> tuple[dict[int, dict], dict | None]:
    """{prn: ephemeris} (latest complete set per GPS satellite) and the Klobuchar table."""
    parts: dict[int, dict[int, dict]] = {}
    eph, iono = {}, None
    for m in sfrbx:
        if m.gnssId not in (0, "GPS") or m.sigId not in (0, "L1CA") or m.numWords != 10:
            continue
        got = decode_subframe([getattr(m, f"dwrd_{i:02d}") for i in range(1, 11)])
        if got is None:
            continue
        sf, fields = got
        if sf == 4 and fields:
            iono = fields
        elif sf in (1, 2, 3):
            p = parts.setdefault(int(m.svId), {})
            p[sf] = fields
            if {1, 2, 3} <= set(p) and p[2]["iode"] == p[3]["iode"] == (p[1]["iodc"] & 0xFF):
                eph[int(m.svId)] = {**p[1], **p[2], **p[3]}
    return eph, iono


def _dt_week(t: np.ndarray, ref: float) -> np.ndarray:
    d = t - ref
    return d - 604800.0 * np.round(d / 604800.0)


def sat_state(e: dict, t_tx: np.ndarray):
    """ECEF position (N,3) at transmit time and satellite clock offset (s) and drift (s/s)
    (IS-GPS-200 Table 20-IV and 20.3.3.3.3.1)."""
    A = e["sqrta"] ** 2
    n = math.sqrt(MU / A**3) + e["dn"]
    tk = _dt_week(t_tx, e["toe"])
    M = e["m0"] + n * tk
    E = M.copy()
    for _ in range(10):  # Kepler's equation by fixed-point iteration (e < 0.03)
        E = M + e["e"] * np.sin(E)
    nu = np.arctan2(math.sqrt(1 - e["e"] ** 2) * np.sin(E), np.cos(E) - e["e"])
    phi = nu + e["omega"]
    s2, c2 = np.sin(2 * phi), np.cos(2 * phi)
    u = phi + e["cus"] * s2 + e["cuc"] * c2
    r = A * (1 - e["e"] * np.cos(E)) + e["crs"] * s2 + e["crc"] * c2
    i = e["i0"] + e["idot"] * tk + e["cis"] * s2 + e["cic"] * c2
    x, y = r * np.cos(u), r * np.sin(u)
    om = e["omega0"] + (e["omegadot"] - OMEGA_E) * tk - OMEGA_E * e["toe"]
    pos = np.stack([x * np.cos(om) - y * np.cos(i) * np.sin(om),
                    x * np.sin(om) + y * np.cos(i) * np.cos(om), y * np.sin(i)], axis=-1)
    dtc = _dt_week(t_tx, e["toc"])
    rel = F_REL * e["e"] * e["sqrta"] * np.sin(E)
    clk = e["af0"] + e["af1"] * dtc + e["af2"] * dtc**2 + rel - e["tgd"]
    drift = e["af1"] + 2 * e["af2"] * dtc
    return pos, clk, drift


def _measurements(rawx) -> pd.DataFrame:
    """GPS L1 C/A measurements with a valid pseudorange, one row each."""
    rows = []
    for m in rawx:
        for i in range(1, m.numMeas + 1):
            s = f"_{i:02d}"
            if getattr(m, "gnssId" + s) != 0 or getattr(m, "sigId" + s) != 0:
                continue
            if not getattr(m, "prValid" + s):
                continue
            rows.append((m.week, m.rcvTow, getattr(m, "svId" + s), getattr(m, "prMes" + s),
                         getattr(m, "doMes" + s), getattr(m, "cno" + s),
                         getattr(m, "prStd" + s), getattr(m, "doStd" + s)))
    return pd.DataFrame(rows, columns=["week", "tow", "prn", "pr", "dop", "cno", "prstd",
                                       "dostd"])


SNAP_S = 0.010  # a RAWX epoch within 10 ms of a NAV-PVT epoch is that navigation epoch


def _on_fix_epochs(t_rx: np.ndarray, t_fix: np.ndarray) -> np.ndarray:
    """RAWX epochs carry the receiver's time (rcvTow = GPS time + its clock bias, a few ms
    at most on a steered u-blox clock); NAV-PVT epochs are the same instants in GPS time.
    Rows get the GPS time of their navigation epoch (the filter's epoch), which leaves the
    pseudoranges untouched: they carry c x clock bias, a filter state, and the transmit
    time t_rx - pr / c is GPS time either way."""
    if t_fix.size == 0:
        return t_rx
    k = np.clip(np.searchsorted(t_fix, t_rx), 1, max(t_fix.size - 1, 1))
    k = np.where(np.abs(t_fix[k - 1] - t_rx) < np.abs(t_fix[np.minimum(k, t_fix.size - 1)]
                                                       - t_rx), k - 1, k)
    near = t_fix[np.minimum(k, t_fix.size - 1)]
    return np.where(np.abs(near - t_rx) <= SNAP_S, near, t_rx)


def raw_frame(rawx, sfrbx, t0_gps_s: float, fixes: pd.DataFrame) -> tuple[pd.DataFrame, dict]:
    """GnssRaw rows (GNSS_RAW_COLS) of the GPS L1 C/A satellites with an ephemeris, and a
    summary (satellites with ephemeris, rows, ionosphere model)."""
    from harness.sensors import propagation

    eph, iono = ephemerides(sfrbx)
    meas = _measurements(rawx)
    meas = meas[meas.prn.isin(list(eph))].reset_index(drop=True)
    info = {"gps_l1_ephemerides": sorted(eph), "iono": "klobuchar" if iono else "none (no "
            "subframe 4 page 18 in the log)", "rows": int(len(meas))}
    if meas.empty:
        return pd.DataFrame({k: pd.Series(dtype=float) for k in GNSS_RAW_COLS}), info
    n = len(meas)
    pos, vel = np.zeros((n, 3)), np.zeros((n, 3))
    clk, drift = np.zeros(n), np.zeros(n)
    for prn, idx in meas.groupby("prn").groups.items():
        e = eph[int(prn)]
        k = np.asarray(idx)
        t_tx = meas.tow.to_numpy()[k] - meas.pr.to_numpy()[k] / C_M_S
        _, c0, _ = sat_state(e, t_tx)
        t_tx = t_tx - c0
        pos[k], clk[k], drift[k] = sat_state(e, t_tx)
        vel[k] = (sat_state(e, t_tx + 0.5)[0] - sat_state(e, t_tx - 0.5)[0])
    t = _on_fix_epochs(meas.week.to_numpy() * 604800.0 + meas.tow.to_numpy() - t0_gps_s,
                       fixes.index.to_numpy())
    ok = fixes[fixes.fix_type >= 3]
    lat = np.interp(t, ok.index, ok.lat_rad)
    lon = np.interp(t, ok.index, ok.lon_rad)
    alt = np.interp(t, ok.index, ok.alt_m)
    r_rx = frames.lla_to_ecef(lat, lon, alt)
    los = np.einsum("nij,nj->ni", frames.C_ne(lat, lon), pos - r_rx)
    el = np.arctan2(-los[:, 2], np.hypot(los[:, 0], los[:, 1]))
    az = np.arctan2(los[:, 1], los[:, 0])
    lam = C_M_S / L1_HZ
    iono_m = (propagation.klobuchar_delay_m(lat, lon, el, az, meas.tow.to_numpy(),
                                            iono["alpha"], iono["beta"])
              if iono else np.zeros(n))
    nan = np.full(n, np.nan)
    cols = {"t_s": t, "gps_week": meas.week.to_numpy(), "gps_tow_s": meas.tow.to_numpy(),
            "prn": meas.prn.to_numpy(), "sat_x_m": pos[:, 0], "sat_y_m": pos[:, 1],
            "sat_z_m": pos[:, 2], "sat_vx_m_s": vel[:, 0], "sat_vy_m_s": vel[:, 1],
            "sat_vz_m_s": vel[:, 2], "pseudorange_m": meas.pr.to_numpy(),
            "range_rate_m_s": -meas.dop.to_numpy() * lam, "doppler_hz": meas.dop.to_numpy(),
            "cn0_db_hz": meas.cno.to_numpy(float), "elevation_rad": el, "azimuth_rad": az,
            # u-blox RAWX: prStd 0.01 * 2^n m, doStd 0.002 * 2^n Hz (interface description)
            "sigma_pr_m": 0.01 * 2.0 ** meas.prstd.to_numpy(float),
            "sigma_rr_m_s": 0.002 * 2.0 ** meas.dostd.to_numpy(float) * lam,
            "iono_m": iono_m, "tropo_m": propagation.tropo_delay_m(lat, alt, np.maximum(el, 0.05)),
            "sat_clock_m": C_M_S * clk, "sat_clock_drift_m_s": C_M_S * drift}
    df = pd.DataFrame({k: cols.get(k, nan) for k in GNSS_RAW_COLS})
    df = df[df.elevation_rad > 0].sort_values(["t_s", "prn"], kind="stable")
    return df.reset_index(drop=True), info
