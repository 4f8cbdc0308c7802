"""The project's own contract: IMU / GNSS / reference tables as CSV or Parquet, units in the
column names (docs/import.md). A simulated run folder (imu.parquet, gnss.parquet,
truth.parquet) is a valid input too.

Files are recognised by their stem: ``imu``, ``gnss``, and ``reference`` or ``truth``.
Time: every file has ``t_s`` (one shared clock; GPS time then comes from a GNSS file's
``gps_week`` / ``gps_tow_s``), or ``gps_week`` + ``gps_tow_s`` on every row.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from harness import conventions as c
from harness.importers import common as cm

AXES = ("x", "y", "z")
_ANGLE = {"rad": 1.0, "deg": c.DEG_TO_RAD}
_RATE = {"rad_s": 1.0, "deg_s": c.DEG_TO_RAD}
_ACC = {"m_s2": 1.0, "g": c.G0_M_S2}
_LEN = {"m": 1.0}
_SPEED = {"m_s": 1.0}
_SUFFIXES = (".csv", ".parquet", ".pq")
ROLES = {"imu": "imu", "gnss": "gnss", "reference": "reference", "truth": "reference"}


def read_table(path: Path) -> pd.DataFrame:
    """A CSV (comma separated, header row) or Parquet file as a DataFrame with plain
    columns (a ``t_s`` index becomes a column)."""
    try:
        if path.suffix == ".csv":
            df = _read_csv(path) if path.stat().st_size else pd.DataFrame()
        else:
            df = pd.read_parquet(path)
    except Exception as exc:  # the parsers raise many types; name the file
        raise ValueError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from exc
    if df.index.name == c.INDEX:
        df = df.reset_index()
    if df.empty:
        raise ValueError(f"{path}: no rows")
    return df


def _read_csv(path: Path) -> pd.DataFrame:
    """pyarrow's vectorised CSV reader (what pandas' engine="pyarrow" calls) on one thread:
    an hour of 200 Hz IMU rows (97 MB) parses in ~0.3 s of CPU; its thread pool adds CPU
    time on a busy machine and little wall time on two cores. Same NA strings as pandas."""
    import pyarrow.csv as pcsv

    try:
        from pandas._libs.parsers import STR_NA_VALUES
        nulls = sorted(STR_NA_VALUES)
    except ImportError:  # pragma: no cover  (pyarrow's own list, nearly the same)
        nulls = None
    return pcsv.read_csv(path, read_options=pcsv.ReadOptions(use_threads=False),
                         convert_options=pcsv.ConvertOptions(null_values=nulls,
                                                             strings_can_be_null=True)
                         ).to_pandas()


def pick(df: pd.DataFrame, base: str, units: dict, where: str) -> np.ndarray | None:
    """Column ``base_<unit>`` in SI, or None when no spelling is present."""
    found = [u for u in units if f"{base}_{u}" in df.columns]
    if len(found) > 1:
        raise ValueError(f"{where}: '{base}' given twice ({', '.join(found)}); keep one")
    if not found:
        return None
    return df[f"{base}_{found[0]}"].to_numpy(dtype=float) * units[found[0]]


def pick3(df, base: str, units: dict, where: str) -> np.ndarray | None:
    cols = [pick(df, base.format(a), units, where) for a in AXES]
    if all(x is None for x in cols):
        return None
    if any(x is None for x in cols):
        missing = base.format(AXES[[x is None for x in cols].index(True)])
        raise ValueError(f"{where}: missing column {missing}_<{'|'.join(units)}>")
    return np.stack(cols, axis=1)


def _unitless(df, where: str, opts) -> tuple[np.ndarray, np.ndarray] | None:
    """accel_x.., gyro_x.. without units: detect them (or take the declared ones)."""
    names = [f"{k}_{a}" for k in ("accel", "gyro") for a in AXES]
    if not all(n in df.columns for n in names):
        return None
    f = df[names[:3]].to_numpy(float)
    w = df[names[3:]].to_numpy(float)
    au = opts.accel_unit if opts.accel_unit != "auto" else cm.detect_accel_unit(f, where)
    gu = opts.gyro_unit if opts.gyro_unit != "auto" else cm.detect_gyro_unit(w)
    return (w * cm._scale(gu, cm.GYRO_UNITS, "gyro", where),
            f * cm._scale(au, cm.ACCEL_UNITS, "accel", where))


def _imu(df, path, t, opts) -> pd.DataFrame:
    where = str(path)
    C_bs = opts.vehicle.C_bs
    dth = pick3(df, "dtheta_b_{}", _ANGLE, where)
    dv = pick3(df, "dv_b_{}", _SPEED, where)
    if dth is not None and dv is not None:
        return cm.imu_frame(t, C_bs, dtheta=dth, dv=dv)
    w = pick3(df, "w_ib_b_{}", _RATE, where)
    f = pick3(df, "f_ib_b_{}", _ACC, where)
    if w is None or f is None:
        got = _unitless(df, where, opts)
        if got is None:
            raise ValueError(
                f"{where}: no IMU columns: expected dtheta_b_x_rad.. + dv_b_x_m_s.. "
                "(increments), w_ib_b_x_<rad_s|deg_s>.. + f_ib_b_x_<m_s2|g>.. (rates) or "
                f"accel_x.. + gyro_x..; found {', '.join(map(str, df.columns))}")
        w, f = got
    return cm.imu_frame(t, C_bs, w=w, f=f)


def _times(df, path) -> tuple[np.ndarray, tuple[int, float] | None]:
    """(time on the file's clock, (week, tow) of that clock's zero if known)."""
    if "t_s" in df.columns:
        t = df["t_s"].to_numpy(float)
        if {"gps_week", "gps_tow_s"} <= set(df.columns) and len(df):
            g = cm.gps_seconds(df["gps_week"].iloc[0], df["gps_tow_s"].iloc[0]) - t[0]
            return t, (int(g // cm.GPS_WEEK_S), float(g % cm.GPS_WEEK_S))
        return t, None
    if {"gps_week", "gps_tow_s"} <= set(df.columns):
        return cm.gps_seconds(df["gps_week"], df["gps_tow_s"]), (0, 0.0)
    raise ValueError(f"{path}: no time column: expected t_s, or gps_week and gps_tow_s")


def _gnss(df, path, t) -> pd.DataFrame:
    where = str(path)
    lat = pick(df, "lat", _ANGLE, where)
    lon = pick(df, "lon", _ANGLE, where)
    alt = pick(df, "alt", _LEN, where)
    if lat is None or lon is None or alt is None:
        raise ValueError(f"{where}: GNSS fixes need lat_<deg|rad>, lon_<deg|rad> and alt_m; "
                         f"found {', '.join(map(str, df.columns))}")
    cols = {"lat_rad": lat, "lon_rad": lon, "alt_m": alt}
    for k in c.VELOCITY_COLS + ("sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_vn_m_s",
                                "sigma_ve_m_s", "sigma_vd_m_s", "sigma_corr_n_m",
                                "sigma_corr_e_m", "sigma_corr_d_m", "hdop", "vdop", "pdop",
                                "num_sats", "fix_type", "t_deliver_s", "gps_week", "gps_tow_s",
                                "clock_bias_m", "clock_drift_m_s"):
        if k in df.columns:
            cols[k] = df[k].to_numpy()
    cols.setdefault("fix_type", np.full(len(t), 3))
    return cm.fixes_frame(t, cols)


def _reference(df, path, t) -> pd.DataFrame:
    g = _gnss(df, path, t)
    extra = {}
    for k in c.EULER_COLS:
        v = pick(df, k[:-4], _ANGLE, str(path))
        if v is not None:
            extra[k] = v
    for k in c.QUAT_COLS + c.RATE_COLS + c.SPECIFIC_FORCE_COLS:
        if k in df.columns:
            extra[k] = df[k].to_numpy(float)
    if all(k in extra for k in c.EULER_COLS) and not all(k in extra for k in c.QUAT_COLS):
        from harness import frames

        q = frames.euler_to_quat(*(extra[k] for k in c.EULER_COLS))
        extra.update({k: q[:, i] for i, k in enumerate(c.QUAT_COLS)})
    sig = {k: g[k].to_numpy() for k in ("sigma_n_m", "sigma_e_m", "sigma_d_m",
                                         "sigma_vn_m_s", "sigma_ve_m_s", "sigma_vd_m_s")
           if k in df.columns}
    return cm.reference_frame(t, g.lat_rad, g.lon_rad, g.alt_m,
                              g[list(c.VELOCITY_COLS)].to_numpy(), sig, extra)


def contract_files(paths: list[Path]) -> dict[str, Path]:
    """{role: file} from the given files and folders (by stem)."""
    files = []
    for p in paths:
        files += sorted(q for q in p.iterdir() if q.suffix in _SUFFIXES) if p.is_dir() else [p]
    out = {}
    for f in files:
        role = ROLES.get(f.stem.lower())
        if role and role not in out:
            out[role] = f
    return out


class ContractImporter:
    name = "csv"

    def detect(self, paths: list[Path]) -> bool:
        found = contract_files(paths)
        return "imu" in found and "gnss" in found

    def load(self, paths: list[Path], opts: cm.ImportOptions) -> cm.RecordedLog:
        files = contract_files(paths)
        for role in ("imu", "gnss"):
            if role not in files:
                raise ValueError(f"inputs {', '.join(map(str, paths))}: no {role}.csv or "
                                 f"{role}.parquet (the contract needs imu and gnss files)")
        frames, zero, timing = {}, None, {}
        for role, path in files.items():
            df = read_table(path)
            t, z = _times(df, path)
            zero = zero or z
            if role == "imu":
                t = t + opts.time_offset_s
            keep, dup, back = cm.monotonic(t)
            df, t = df.iloc[keep].reset_index(drop=True), t[keep]
            timing[role] = cm.timing_report(t, dup, back)
            frames[role] = (df, path, t)
        week0, tow0 = zero or (0, 0.0)
        shift = 0.0 if zero != (0, 0.0) else _first_second(frames)
        if shift:
            week0, tow0 = int(shift // cm.GPS_WEEK_S), float(shift % cm.GPS_WEEK_S)
        imu = _imu(frames["imu"][0], frames["imu"][1], frames["imu"][2] - shift, opts)
        gnss = _gnss(frames["gnss"][0], frames["gnss"][1], frames["gnss"][2] - shift)
        ref = None
        if "reference" in frames:
            d, p, t = frames["reference"]
            ref = _reference(d, p, t - shift)
        return cm.RecordedLog(imu, gnss, cm.empty_raw(), week0, tow0, ref,
                              "reference" if ref is not None else "", None, timing,
                              {"format": "csv", "files": {k: str(v) for k, v in files.items()}})


def _first_second(frames) -> float:
    """Absolute GPS-time files: the run clock starts at the IMU's first whole second."""
    return float(np.floor(frames["imu"][2][0]))


IMPORTER = ContractImporter()
