"""What every importer shares: the RecordedLog it returns, time-stamp checks, units and
the sensor-to-body mounting.

Time stamps of real logs are jittery, have gaps, duplicates and the odd step backwards.
They are kept as recorded (never resampled onto a grid); exact duplicates and samples that
step backwards are dropped and counted, and :func:`timing_report` describes each stream
(rate, gaps, largest gap, jitter) for metrics.json.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from harness.lazy_module import LazyModule

pd = LazyModule("pandas")  # imported at first use (the parser imports this module)

from harness import conventions as c
from harness.sensors.columns import GNSS_FIX_COLS, GNSS_RAW_COLS, IMU_COLS
from harness.vehicle import Vehicle, default_vehicle

GPS_WEEK_S = 604800.0
#: a step between samples longer than this many median periods counts as a gap (by more
#: than 0.1 %, so that a step of exactly 1.5 periods on a clock a few ppm off is not one)
GAP_FACTOR = 1.5
GAP_TOL = 1e-3
#: |f| of a stationary accelerometer must lie within this fraction of g (a 1 % scale-factor
#: error and a 0.1 g bias are far inside it; a g vs m/s^2 mix-up is 9.8x outside it)
STATIONARY_G_TOL = 0.15

REFERENCE_COLS = c.POSITION_COLS + c.VELOCITY_COLS


@dataclass(frozen=True)
class ImportOptions:
    vehicle: Vehicle = field(default_factory=default_vehicle)
    time_offset_s: float = 0.0        # added to the IMU time stamps (logger vs GPS time)
    accel_unit: str = "auto"          # "auto" | "g" | "m_s2"
    gyro_unit: str = "auto"           # "auto" | "deg_s" | "rad_s"


@dataclass(frozen=True)
class RecordedLog:
    """A recorded log in the harness's frames. ``t_s`` counts from GPS time
    (``gps_week0``, ``gps_tow0_s``)."""

    imu: pd.DataFrame
    gnss: pd.DataFrame
    gnss_raw: pd.DataFrame
    gps_week0: int
    gps_tow0_s: float
    reference: pd.DataFrame | None = None
    reference_label: str = ""
    onboard: pd.DataFrame | None = None   # the logger's own estimate: not truth
    timing: dict = field(default_factory=dict)
    source: dict = field(default_factory=dict)


def gps_seconds(week, tow_s) -> np.ndarray:
    return np.asarray(week, dtype=float) * GPS_WEEK_S + np.asarray(tow_s, dtype=float)


def timing_report(t_s: np.ndarray, dropped_duplicates: int = 0,
                  dropped_backwards: int = 0) -> dict:
    """Rate, span, gaps (steps > GAP_FACTOR median periods), largest gap and jitter (std of
    the steps that are not gaps) of one stream's accepted time stamps."""
    t = np.asarray(t_s, dtype=float)
    rep = {"samples": int(t.size), "dropped_duplicates": int(dropped_duplicates),
           "dropped_backwards": int(dropped_backwards)}
    if t.size < 2:
        return {**rep, "span_s": 0.0, "rate_hz": None, "gaps": 0, "max_gap_s": None}
    d = np.diff(t)
    med = float(np.median(d))
    gap = d > GAP_FACTOR * med * (1.0 + GAP_TOL)
    return {**rep, "t_first_s": float(t[0]), "t_last_s": float(t[-1]),
            "span_s": float(t[-1] - t[0]), "rate_hz": 1.0 / med,
            "mean_rate_hz": float((t.size - 1) / (t[-1] - t[0])),
            "gaps": int(gap.sum()), "max_gap_s": float(d.max()),
            "jitter_s": float(np.std(d[~gap])) if (~gap).any() else 0.0}


def monotonic(t_s: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Indices of the samples to keep (strictly increasing time), and how many exact
    duplicates and backward steps were dropped. A sample is kept only if it is later than
    every sample kept before it."""
    t = np.asarray(t_s, dtype=float)
    if t.size == 0:
        return np.arange(0), 0, 0
    prev_max = np.maximum.accumulate(np.concatenate([[-np.inf], t[:-1]]))
    keep = t > prev_max
    dup = int(np.sum(t == prev_max))
    return np.flatnonzero(keep), dup, int((~keep).sum() - dup)


def _scale(unit: str, table: dict, what: str, where: str) -> float:
    if unit not in table:
        raise ValueError(f"{where}: {what} unit {unit!r} unknown; expected one of "
                         f"{', '.join(table)}")
    return table[unit]


ACCEL_UNITS = {"m_s2": 1.0, "g": c.G0_M_S2}
GYRO_UNITS = {"rad_s": 1.0, "deg_s": c.DEG_TO_RAD}


def detect_accel_unit(f: np.ndarray, where: str) -> str:
    """'g' or 'm_s2' from the median |f| (a vehicle on the Earth's surface spends most of a
    log within a few tenths of g of 1 g); anything else is an error."""
    m = float(np.median(np.linalg.norm(f, axis=1)))
    if abs(m - 1.0) < 0.5:
        return "g"
    if abs(m - c.G0_M_S2) < 0.5 * c.G0_M_S2:
        return "m_s2"
    raise ValueError(f"{where}: median |specific force| = {m:.4g} is neither about 1 (g) nor "
                     "about 9.8 (m/s^2); declare the unit in the column name")


def detect_gyro_unit(w: np.ndarray) -> str:
    """'deg_s' when the 99th percentile of |w| exceeds 10 (10 rad/s = 570 deg/s is beyond
    what hands, cars and most aircraft do; ordinary deg/s motion exceeds 10 deg/s)."""
    return "deg_s" if float(np.percentile(np.linalg.norm(w, axis=1), 99)) > 10.0 else "rad_s"


def check_stationary_gravity(f_m_s2: np.ndarray, still: np.ndarray, where: str) -> None:
    """The stationary samples' mean |f| must be g within STATIONARY_G_TOL."""
    if not still.any():
        return
    m = float(np.linalg.norm(f_m_s2[still].mean(axis=0)))
    if abs(m / c.G0_M_S2 - 1.0) > STATIONARY_G_TOL:
        raise ValueError(f"{where}: stationary |specific force| = {m:.3f} m/s^2, expected "
                         f"{c.G0_M_S2:.2f} +- {STATIONARY_G_TOL:.0%}: wrong accelerometer unit "
                         "or scale (declare it: g or m/s^2)")


def _rotate(v_s, C_bs, out: np.ndarray) -> None:
    """out = rows of v_b = C_bs v_s (N, 3), as three column products summed (no BLAS call:
    an (N, 3) x (3, 3) product sends OpenBLAS into its thread pool, whose spinning threads
    cost more CPU than the product itself); the identity mounting is a copy."""
    v = np.asarray(v_s, dtype=float)
    C = np.asarray(C_bs, dtype=float)
    if np.array_equal(C, np.eye(3)):
        out[:] = v
    else:
        out[:] = v[:, 0:1] * C[:, 0] + v[:, 1:2] * C[:, 1] + v[:, 2:3] * C[:, 2]


def imu_frame(t_s: np.ndarray, C_bs: np.ndarray, *, w=None, f=None, dtheta=None,
              dv=None) -> pd.DataFrame:
    """ImuSamples from sensor-axis rates (rad/s, m/s^2) or increments (rad, m/s), rotated
    into body axes (v_b = C_bs v_s). Rates are taken as the mean over the interval ending
    at their time stamp (what a filtered MEMS output approximates), so the increment over
    (t_{k-1}, t_k] is rate_k * (t_k - t_{k-1}); increments give the rates the same way.
    The four 3-column blocks are written into one array in IMU_COLS order (no copies)."""
    t = np.asarray(t_s, dtype=float)
    dt = np.diff(t, prepend=np.nan)[:, None]
    data = np.empty((t.size, 12))
    dth, dvv, w_b, f_b = data[:, 0:3], data[:, 3:6], data[:, 6:9], data[:, 9:12]
    if w is not None:
        _rotate(w, C_bs, w_b)
        _rotate(f, C_bs, f_b)
        np.multiply(w_b, dt, out=dth)
        np.multiply(f_b, dt, out=dvv)
        dth[0], dvv[0] = 0.0, 0.0
    else:
        _rotate(dtheta, C_bs, dth)
        _rotate(dv, C_bs, dvv)
        dth[0], dvv[0] = 0.0, 0.0
        dt0 = dt.copy()
        dt0[0] = dt[1] if t.size > 1 else 1.0
        np.divide(dth, dt0, out=w_b)
        np.divide(dvv, dt0, out=f_b)
        w_b[0], f_b[0] = w_b[1], f_b[1]
    df = pd.DataFrame(data, columns=list(IMU_COLS[:12]), index=pd.Index(t, name=c.INDEX),
                      copy=False)
    df["gyro_saturated"] = False
    df["accel_saturated"] = False
    return df


def fixes_frame(t_s: np.ndarray, cols: dict) -> pd.DataFrame:
    """GnssFixes with every GNSS_FIX_COLS column: those not in ``cols`` are NaN (not
    recorded), except t_deliver_s (= t_s when the log has no delivery time) and the
    correlated sigmas (0: the log says nothing about them)."""
    t = np.asarray(t_s, dtype=float)
    n = t.size
    out = {}
    for k in GNSS_FIX_COLS:
        if k in cols:
            out[k] = np.asarray(cols[k])
        elif k == "t_deliver_s":
            out[k] = t
        elif k.startswith("sigma_corr_"):
            out[k] = np.zeros(n)
        else:
            out[k] = np.full(n, np.nan)
    df = pd.DataFrame(out, index=pd.Index(t, name=c.INDEX))
    df["fix_type"] = df["fix_type"].fillna(0).astype(np.int64)
    df["num_sats"] = df["num_sats"].fillna(0).astype(np.int64)
    df["gps_week"] = df["gps_week"].fillna(0).astype(np.int64)
    return df


def empty_raw() -> pd.DataFrame:
    return pd.DataFrame({k: pd.Series(dtype=float) for k in GNSS_RAW_COLS})


def reference_frame(t_s, lat_rad, lon_rad, alt_m, vel_ned=None, sigmas: dict | None = None,
                    extra: dict | None = None) -> pd.DataFrame:
    """A reference (or onboard) track: POSITION_COLS, VELOCITY_COLS (NaN if absent) and
    optional sigma_* columns, indexed by t_s."""
    t = np.asarray(t_s, dtype=float)
    v = np.full((t.size, 3), np.nan) if vel_ned is None else np.asarray(vel_ned, float)
    df = pd.DataFrame({"lat_rad": lat_rad, "lon_rad": lon_rad, "alt_m": alt_m,
                       "vn_m_s": v[:, 0], "ve_m_s": v[:, 1], "vd_m_s": v[:, 2],
                       **(sigmas or {}), **(extra or {})}, index=pd.Index(t, name=c.INDEX))
    return df


def require_columns(df: pd.DataFrame, cols, where: str) -> None:
    missing = [k for k in cols if k not in df.columns]
    if missing:
        raise ValueError(f"{where}: missing column(s) {', '.join(missing)}; "
                         f"found {', '.join(map(str, df.columns))}")
