"""``harness export RUN_DIR --kml --gpx --csv``: a run folder's tracks for other tools.

Tracks: nav (forward filter / free inertial), nav_smoothed, the truth (simulated runs) or
reference (recorded runs), the onboard estimate (labelled "not truth") and the GNSS fixes.
KML via simplekml (Google Earth), GPX via gpxpy (GIS tools; one <trk> per track, times in
UTC = GPS time - 18 s, the leap-second count since 2017-01-01), CSV in the project's import
contract (docs/import.md): imu.csv, gnss.csv and reference.csv can be read back by
``harness process``, plus one <track>.csv per navigation track.
"""
from __future__ import annotations

import sys
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
from harness.lazy_module import LazyModule

pd = LazyModule("pandas")  # imported at first use (the parser imports this module)

from harness import conventions as c

GPS_EPOCH = datetime(1980, 1, 6, tzinfo=timezone.utc)
GPS_UTC_LEAP_S = 18  # GPS - UTC since 2017-01-01 (IERS Bulletin C)
TRACKS = (("nav", "navigation"), ("nav_smoothed", "smoothed navigation"),
          ("truth", "truth"), ("reference", "reference"),
          ("onboard", "onboard estimate, not truth"), ("gnss", "GNSS fixes"))
_KML_COLORS = {"nav": "ff0000ff", "nav_smoothed": "ff00ff00", "truth": "ffffffff",
               "reference": "ffffffff", "onboard": "ff00ffff", "gnss": "ffff0000"}


def register(sub) -> None:
    p = sub.add_parser("export", help="export a run folder's tracks as KML, GPX or CSV")
    p.add_argument("run_dir")
    p.add_argument("--kml", action="store_true")
    p.add_argument("--gpx", action="store_true")
    p.add_argument("--csv", action="store_true")
    p.add_argument("--out", help="output folder (default RUN_DIR/export)")
    p.add_argument("--max-points", type=int, default=20000,
                   help="decimate each KML/GPX track to at most this many points")
    p.set_defaults(func=cmd_export)


def cmd_export(args) -> int:
    try:
        paths = export(Path(args.run_dir), Path(args.out) if args.out else None,
                       args.kml, args.gpx, args.csv, args.max_points)
    except ValueError as exc:
        print(f"harness export: {exc}", file=sys.stderr)
        return 2
    print("\n".join(f"wrote {p}" for p in paths))
    return 0


def load_tracks(run: Path) -> dict[str, pd.DataFrame]:
    if not run.is_dir():
        raise ValueError(f"run folder {run} does not exist")
    out = {}
    for name, _ in TRACKS:
        f = run / f"{name}.parquet"
        if f.is_file():
            df = pd.read_parquet(f)
            if name == "gnss" and "fix_type" in df:
                df = df[df.fix_type >= 3]
            if len(df):
                out[name] = df
    if not out:
        raise ValueError(f"{run}: no track (nav/truth/reference/gnss .parquet) to export")
    return out


def _gps_week_tow0(run: Path, tracks) -> tuple[int, float] | None:
    for df in tracks.values():
        if {"gps_week", "gps_tow_s"} <= set(df.columns):
            g = df.gps_week.iloc[0] * 604800.0 + df.gps_tow_s.iloc[0] - df.index[0]
            return int(g // 604800), float(g % 604800)
    return None


def _decimate(df: pd.DataFrame, n: int) -> pd.DataFrame:
    step = max(1, int(np.ceil(len(df) / max(n, 2))))
    return df.iloc[::step]


def export(run: Path, out: Path | None, kml: bool, gpx: bool, csv: bool,
           max_points: int = 20000) -> list[Path]:
    if not (kml or gpx or csv):
        raise ValueError("choose at least one of --kml, --gpx, --csv")
    tracks = load_tracks(run)
    out = out or run / "export"
    zero = _gps_week_tow0(run, tracks)
    paths = []
    if kml:
        paths.append(_kml(tracks, out / "tracks.kml", max_points))
    if gpx:
        paths.append(_gpx(tracks, out / "tracks.gpx", zero, max_points))
    if csv:
        paths += _csv(run, tracks, out)
    return paths


def _kml(tracks, path: Path, n: int) -> Path:
    import simplekml

    from harness.io import write_text

    doc = simplekml.Kml(name=path.parent.parent.name)
    for name, label in TRACKS:
        if name not in tracks:
            continue
        df = _decimate(tracks[name], n)
        pts = list(zip(np.degrees(df.lon_rad), np.degrees(df.lat_rad), df.alt_m))
        ls = doc.newlinestring(name=label, coords=pts)
        ls.altitudemode = simplekml.AltitudeMode.absolute
        ls.style.linestyle.color = _KML_COLORS[name]
        ls.style.linestyle.width = 2
    return write_text(doc.kml(), path)


def _gpx(tracks, path: Path, zero, n: int) -> Path:
    import gpxpy.gpx

    from harness.io import write_text

    g = gpxpy.gpx.GPX()
    t_base = None
    if zero is not None:
        t_base = GPS_EPOCH + timedelta(weeks=zero[0], seconds=zero[1] - GPS_UTC_LEAP_S)
    for name, label in TRACKS:
        if name not in tracks:
            continue
        trk = gpxpy.gpx.GPXTrack(name=label)
        seg = gpxpy.gpx.GPXTrackSegment()
        df = _decimate(tracks[name], n)
        for t, lat, lon, alt in zip(df.index, np.degrees(df.lat_rad), np.degrees(df.lon_rad),
                                    df.alt_m):
            when = None if t_base is None else t_base + timedelta(seconds=float(t))
            seg.points.append(gpxpy.gpx.GPXTrackPoint(float(lat), float(lon), float(alt), when))
        trk.segments.append(seg)
        g.tracks.append(trk)
    return write_text(g.to_xml(), path)


def _deg(df: pd.DataFrame, cols) -> pd.DataFrame:
    out = df.copy()
    for k in cols:
        if k in out:
            out[k.replace("_rad", "_deg")] = np.degrees(out.pop(k))
    return out


def _csv(run: Path, tracks, out: Path) -> list[Path]:
    """The import contract's files (imu, gnss, reference) and one CSV per nav track."""
    from harness.io import write_text

    paths = []
    ang = ("lat_rad", "lon_rad") + c.EULER_COLS
    imu = run / "imu.parquet"
    if imu.is_file():
        df = pd.read_parquet(imu)
        cols = list(c.DTHETA_COLS + c.DV_COLS)
        paths.append(write_text(df[cols].to_csv(float_format="%.17g"), out / "imu.csv"))
    if "gnss" in tracks:
        df = _deg(tracks["gnss"], ("lat_rad", "lon_rad"))
        paths.append(write_text(df.to_csv(float_format="%.17g"), out / "gnss.csv"))
    for name in ("truth", "reference"):
        if name in tracks:
            df = tracks[name]
            keep = [k for k in c.POSITION_COLS + c.VELOCITY_COLS + c.EULER_COLS + c.QUAT_COLS
                    if k in df] + [k for k in df if k.startswith("sigma_")]
            paths.append(write_text(_deg(df[keep], ang).to_csv(float_format="%.17g"),
                                    out / "reference.csv"))
            break
    for name in ("nav", "nav_smoothed", "onboard"):
        if name in tracks:
            paths.append(write_text(_deg(tracks[name], ang).to_csv(float_format="%.17g"),
                                    out / f"{name}.csv"))
    return paths
