"""RTKLIB solution file (.pos): a reference track, or fixes.

Format (RTKLIB rtkpost / rnx2rtkp output, "lat/lon/height" with velocities): comment lines
start with '%'; the last comment line names the columns; the time is GPST as
``YYYY/MM/DD hh:mm:ss.sss`` (or GPS week and seconds); then latitude, longitude [deg], height [m],
Q (1 fix, 2 float, 5 single ...), ns, sdn, sde, sdu, sdne, sdeu, sdun [m], age, ratio and,
when written, vn, ve, vu [m/s] with their sigmas.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from harness import conventions as c

GPS_EPOCH = pd.Timestamp("1980-01-06")
Q_NAMES = {1: "fix", 2: "float", 3: "sbas", 4: "dgps", 5: "single", 6: "ppp"}


def _header(path: Path) -> list[str]:
    head = None
    with open(path, "r", errors="replace") as fh:
        for line in fh:
            if not line.startswith("%"):
                break
            head = line
    if head is None or "latitude" not in head:
        raise ValueError(f"{path}: no RTKLIB column header ('%  GPST  latitude(deg) ...'): only "
                         "lat/lon/height solutions are supported")
    return head[1:].split()


def read_pos(path: Path) -> pd.DataFrame:
    """Columns: gps_s (GPS seconds since 1980-01-06), lat_deg, lon_deg, height_m, Q, ns,
    sdn_m, sde_m, sdu_m and, when present, vn_m_s, ve_m_s, vu_m_s, sdvn, sdve, sdvu."""
    names = _header(path)
    date_time = names[0] == "GPST" and "latitude(deg)" in names
    df = pd.read_csv(path, comment="%", sep=r"\s+", header=None, engine="c")
    if df.empty:
        raise ValueError(f"{path}: no solution rows")
    if date_time:
        ts = pd.to_datetime(df[0] + " " + df[1], format="%Y/%m/%d %H:%M:%S.%f", errors="coerce")
        if ts.isna().any():
            raise ValueError(f"{path}: unparsable GPST time at row {int(ts.isna().argmax())}")
        gps = (ts - GPS_EPOCH).dt.total_seconds().to_numpy()
        body = df.iloc[:, 2:]
    else:  # GPS week, seconds of week
        gps = df[0].to_numpy(float) * 604800.0 + df[1].to_numpy(float)
        body = df.iloc[:, 2:]
    cols = [n.split("(")[0] for n in names[1:]]
    body = body.iloc[:, :len(cols)]
    body.columns = cols[:body.shape[1]]
    out = pd.DataFrame({"gps_s": gps, "lat_deg": body["latitude"], "lon_deg": body["longitude"],
                        "height_m": body["height"], "Q": body["Q"].astype(int),
                        "ns": body["ns"].astype(int)})
    for k in ("sdn", "sde", "sdu", "vn", "ve", "vu", "sdvn", "sdve", "sdvu"):
        if k in body:
            out[k] = body[k].to_numpy(float)
    return out


def header_summary(path: Path) -> dict:
    """What the .pos file says about itself: epochs, span, rate, Q counts."""
    p = read_pos(path)
    d = np.diff(p.gps_s.to_numpy())
    return {"epochs": len(p), "span_s": float(p.gps_s.iloc[-1] - p.gps_s.iloc[0]),
            "rate_hz": float(1.0 / np.median(d)) if d.size else None,
            "q_counts": {Q_NAMES.get(int(q), str(q)): int(n) for q, n in
                         p.Q.value_counts().sort_index().items()}}


def to_reference(p: pd.DataFrame, t0_gps_s: float, quality: int = 2) -> pd.DataFrame:
    """Rows with Q <= ``quality`` (fix and float by default) as a reference frame: NED
    velocity from (vn, ve, -vu), per-axis sigmas from sdn/sde/sdu."""
    q = p[(p.Q >= 1) & (p.Q <= quality)]
    t = q.gps_s.to_numpy() - t0_gps_s
    v = (np.stack([q.vn, q.ve, -q.vu], axis=1) if "vu" in q else np.full((len(q), 3), np.nan))
    df = pd.DataFrame({"lat_rad": q.lat_deg.to_numpy() * c.DEG_TO_RAD,
                       "lon_rad": q.lon_deg.to_numpy() * c.DEG_TO_RAD,
                       "alt_m": q.height_m.to_numpy(float),
                       "vn_m_s": v[:, 0], "ve_m_s": v[:, 1], "vd_m_s": v[:, 2]},
                      index=pd.Index(t, name=c.INDEX))
    for a, b in (("sdn", "sigma_n_m"), ("sde", "sigma_e_m"), ("sdu", "sigma_d_m"),
                 ("sdvn", "sigma_vn_m_s"), ("sdve", "sigma_ve_m_s"), ("sdvu", "sigma_vd_m_s")):
        if a in q:
            df[b] = q[a].to_numpy(float)
    df["Q"] = q.Q.to_numpy()
    return df
