"""u-blox UBX stream (parsed by pyubx2): NAV-PVT as the receiver's own fixes, RXM-RAWX
observables and RXM-SFRBX navigation subframes kept for the raw (tight) path.

NAV-PVT mapping (u-blox interface description, UBX-NAV-PVT):
    iTOW [ms] GPS time of week of the navigation epoch -> gps_tow_s
    lat, lon [deg], height [mm above the ellipsoid] -> lat_rad, lon_rad, alt_m
    velN, velE, velD [mm/s] -> vn_m_s, ve_m_s, vd_m_s
    hAcc, vAcc [mm], sAcc [mm/s]: the receiver's accuracy estimates. hAcc is taken as the
        horizontal RMS radius, split evenly: sigma_n = sigma_e = hAcc / sqrt(2);
        sigma_d = vAcc; sAcc is the 3-D speed accuracy, split like the position (the same
        satellite geometry): sigma_v = k (hAcc/sqrt 2, hAcc/sqrt 2, vAcc), k = sAcc /
        sqrt(hAcc^2 + vAcc^2) (isotropic, sAcc / sqrt(3), without hAcc/vAcc)
    fixType (3 = 3-D, 4 = GNSS + dead reckoning) with gnssFixOk -> fix_type (3 or 0)
    numSV -> num_sats; pDOP -> pdop (NAV-PVT has no HDOP/VDOP: those stay NaN)
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from harness import conventions as c

_PVT_FIELDS = ("iTOW", "fixType", "gnssFixOk", "numSV", "lat", "lon", "height", "hMSL", "hAcc",
               "vAcc", "velN", "velE", "velD", "sAcc", "pDOP", "carrSoln")


def read_ubx(path: Path) -> dict:
    """{"pvt": {field: array}, "rawx": [messages], "sfrbx": [messages], "errors": n}."""
    from pyubx2 import UBX_PROTOCOL, UBXReader

    pvt = {k: [] for k in _PVT_FIELDS}
    rawx, sfrbx, errors = [], [], []
    with open(path, "rb") as fh:
        reader = UBXReader(fh, protfilter=UBX_PROTOCOL, quitonerror=0,
                           errorhandler=lambda e: errors.append(e))
        for _raw, msg in reader:
            if msg is None:
                continue
            ident = msg.identity
            if ident == "NAV-PVT":
                for k in _PVT_FIELDS:
                    pvt[k].append(getattr(msg, k))
            elif ident == "RXM-RAWX":
                rawx.append(msg)
            elif ident == "RXM-SFRBX":
                sfrbx.append(msg)
    if not pvt["iTOW"] and not rawx:
        raise ValueError(f"{path}: no UBX NAV-PVT or RXM-RAWX message found "
                         f"({len(errors)} unparsable frames): not a u-blox stream, or empty")
    return {"pvt": {k: np.asarray(v) for k, v in pvt.items()}, "rawx": rawx,
            "sfrbx": sfrbx, "errors": len(errors)}


def pvt_columns(pvt: dict, week: int) -> tuple[np.ndarray, dict]:
    """(GPS seconds, GnssFixes columns) of the NAV-PVT epochs (week: the GPS week of the
    log; a week rollover inside the log is handled by unwrapping iTOW)."""
    tow = pvt["iTOW"].astype(float) / 1000.0
    tow = tow + 604800.0 * np.cumsum(np.concatenate([[0], np.diff(tow) < -302400.0]))
    gps = week * 604800.0 + tow
    ok = (pvt["fixType"] >= 3) & (pvt["gnssFixOk"] == 1)
    h = pvt["hAcc"] / 1000.0 / math.sqrt(2.0)
    vacc = pvt["vAcc"] / 1000.0
    # sAcc split with the position's geometry (Doppler velocity and position share the
    # satellite geometry, so VDOP / HDOP shapes both): sigma_v = k (h, h, vAcc), k from
    # sAcc^2 = sum of the three variances; isotropic when the position sigmas are missing
    den = np.sqrt(2.0 * h**2 + vacc**2)
    k = np.where(den > 0.0, pvt["sAcc"] / 1000.0 / np.where(den > 0.0, den, 1.0), np.nan)
    s_h = np.where(den > 0.0, k * h, pvt["sAcc"] / 1000.0 / math.sqrt(3.0))
    s_v = np.where(den > 0.0, k * vacc, pvt["sAcc"] / 1000.0 / math.sqrt(3.0))
    cols = {"gps_week": np.full(tow.size, week) + (tow // 604800.0).astype(int),
            "gps_tow_s": tow % 604800.0,
            "lat_rad": pvt["lat"] * c.DEG_TO_RAD, "lon_rad": pvt["lon"] * c.DEG_TO_RAD,
            "alt_m": pvt["height"] / 1000.0,
            "vn_m_s": pvt["velN"] / 1000.0, "ve_m_s": pvt["velE"] / 1000.0,
            "vd_m_s": pvt["velD"] / 1000.0,
            "sigma_n_m": h, "sigma_e_m": h, "sigma_d_m": pvt["vAcc"] / 1000.0,
            "sigma_vn_m_s": s_h, "sigma_ve_m_s": s_h, "sigma_vd_m_s": s_v,
            "fix_type": np.where(ok, 3, 0), "num_sats": pvt["numSV"].astype(int),
            "pdop": pvt["pDOP"].astype(float)}
    return gps, cols
