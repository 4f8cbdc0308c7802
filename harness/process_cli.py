"""``harness process INPUT...``: a recorded log through the same navigation as ``harness fly``.

The run folder has the files of a simulated run (nav, nav_smoothed, sigma, innovations,
states, errors, metrics.json, plots, config.toml) plus imu/gnss/gnss_raw.parquet as imported
and reference.parquet when a reference was given. It is written into a temporary folder
beside ``--out`` and moved into place only when complete: a failed run leaves nothing.
"""
from __future__ import annotations

import math
import shutil
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
from harness.lazy_module import LazyModule

pd = LazyModule("pandas")  # imported at first use (the parser imports this module)

#: the GNSS-track heading reset needs a speed whose track is meaningful for the vehicle
#: (5 m/s in the filter's default is an aircraft taxiing); a walker moves at ~1.3 m/s
HEADING_RESET_SPEED_M_S = {"aircraft": 5.0, "car": 2.0, "drone": 2.0, "handheld": 0.8,
                           "other": 2.0}
#: vehicle kinds whose heading is not their course (a handheld logger points anywhere; on
#: walk_0827 it starts walking ~95 deg off its first course): the heading reset matches the
#: velocity changes instead (FilterOptions.heading_reset_mode, docs/real_data.md)
VELOCITY_MATCH_HEADING_KINDS = ("handheld",)
#: vehicle kinds processed with the stationary updates (ZUPT/ZARU whenever the detector
#: finds the IMU at rest, and the ZARU during a ground alignment that cannot gyrocompass):
#: a pedestrian stops (walk_0827: still 0-4 s and 115-135 s, gyro z -0.18 deg/s at both)
STATIONARY_UPDATE_KINDS = ("handheld",)


def register(sub) -> None:
    from harness.importers import FORMATS

    p = sub.add_parser("process", help="run a recorded IMU/GNSS log through the navigation "
                       "and score it against a reference")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="log files or a logger folder")
    p.add_argument("--format", default="auto", choices=FORMATS)
    p.add_argument("--vehicle", help="vehicle TOML (lever arms, IMU mounting) or a name in "
                   "vehicles/ or aircraft/; default: sensors at the origin, IMU axes = body")
    p.add_argument("--imu", default="automotive", help="IMU class, preset or spec TOML (what "
                   "the filter believes)")
    p.add_argument("--scheme", default="loose", choices=("free", "loose", "tight"))
    p.add_argument("--init", default="ground", choices=("gnss", "ground"))
    p.add_argument("--reference", help="reference track: RTKLIB .pos or a CSV/Parquet with "
                   "lat_deg/lon_deg/alt_m (docs/import.md)")
    p.add_argument("--gnss-outage", action="append", default=[], metavar="S:D",
                   help="drop the fixes from S s for D s (repeatable)")
    p.add_argument("--time-offset-s", type=float, default=0.0,
                   help="added to the IMU time stamps (logger clock vs GPS time)")
    p.add_argument("--accel-unit", default="auto", choices=("auto", "g", "m_s2"))
    p.add_argument("--gyro-unit", default="auto", choices=("auto", "deg_s", "rad_s"))
    p.add_argument("--out", help="run folder (default runs/process-<input name>)")
    p.add_argument("--fixes", default="receiver", choices=("receiver", "spp"),
                   help="the GNSS fixes the loose filter takes: the log's own (NAV-PVT, "
                   "GPS messages) or standalone single-point fixes the harness solves from "
                   "the raw pseudoranges and broadcast ephemerides (u-blox RAWX + SFRBX)")
    p.add_argument("--db", help="also record the run in this results history (SQLite, "
                   "e.g. runs/history.sqlite; `harness history METRIC --db PATH`)")
    from harness.cliargs import add_adaptive_flag

    add_adaptive_flag(p)
    p.set_defaults(func=cmd_process)


def cmd_process(args) -> int:
    from harness.history import HistoryError

    try:
        return _process(args)
    except HistoryError:  # --db unusable: the CLI's own exit code for the database
        raise
    except ValueError as exc:
        print(f"harness process: {exc}", file=sys.stderr)
        return 2


def _process(args) -> int:
    from harness.importers import ImportOptions, load_log
    from harness.sensors.gnss_config import parse_outage
    from harness.sensors.presets import load_imu_spec
    from harness.vehicle import default_vehicle, load_vehicle

    _check_db(args)
    vehicle = load_vehicle(args.vehicle) if args.vehicle else default_vehicle()
    spec = load_imu_spec(args.imu)
    outages = tuple(parse_outage(x) for x in args.gnss_outage)
    opts = ImportOptions(vehicle=vehicle, time_offset_s=args.time_offset_s,
                         accel_unit=args.accel_unit, gyro_unit=args.gyro_unit)
    log = load_log(args.inputs, args.format, opts)
    ref, ref_label = log.reference, log.reference_label
    if args.reference:  # (its height datum is judged against the receiver's own fixes)
        ref, ref_label = load_reference(Path(args.reference), log), f"reference {args.reference}"
    if getattr(args, "fixes", "receiver") == "spp":
        log = with_spp_fixes(log)
    out = Path(args.out or f"runs/process-{Path(args.inputs[0]).resolve().name}")
    from harness.cliargs import adaptive_options

    run = process_log(log, vehicle, spec, args.scheme, args.init, outages, ref, ref_label,
                      adaptive=adaptive_options(args))
    _write(out, run, log, args, vehicle)
    _print(run["metrics"], out)
    if getattr(args, "db", None):
        from harness.history import History

        with History(args.db) as h:
            record_history(h, out, run["metrics"], _config(args, vehicle, log, ""))
    return 0


def _check_db(args) -> None:
    """An unusable --db is refused before anything is read or written."""
    if getattr(args, "db", None):
        from harness.history import History

        History(args.db).close()


def record_history(h, out: Path, metrics: dict, config: dict) -> int:
    """One processed run as a one-run campaign named ``process`` in the results history
    (the database of `harness campaign` / `nightly`): its key is the recording's name (as
    profile), the vehicle (as aircraft), the IMU class, the scheme and the outages; the same
    folder and inputs again replace the run (a campaign is identified by folder and
    fingerprint). Returns the campaign id."""
    import hashlib
    import json as _json

    from harness.campaign.provenance import git_commit, package_versions
    from harness.campaign.work import utc_now

    fp = hashlib.sha256(_json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()
    now = utc_now()
    key = {"profile": Path(config["inputs"][0]).name, "aircraft": metrics["vehicle"],
           "env_seed": 0, "imu": metrics["imu"], "scheme": metrics["scheme"], "seed": 0,
           "outage": ",".join(config["gnss_outage"]) or "none"}
    cid = h.start_campaign("process", fp, str(out.resolve()), {"command": "process"},
                           git_commit(), package_versions(), "local", now, 1)
    h.record_run(cid, {"run_id": "run-0000", "flight_id": key["profile"], "key": key,
                       "status": "ok", "config_hash": fp[:16], "metrics": metrics,
                       "started_utc": now, "finished_utc": utc_now()}, config)
    h.finish_campaign(cid, "complete", utc_now(), 0.0, 1, 0, 0)
    return cid


def with_spp_fixes(log):
    """The log with its fixes replaced by the harness's own single-point solutions
    (harness.importers.spp); the receiver's fixes are kept in ``source`` as a count."""
    from harness.importers.common import timing_report
    from harness.importers.spp import IONO_VERTICAL_M, spp_fixes

    g = spp_fixes(log)
    ok = g[g.fix_type >= 3]
    src = {**log.source, "fixes": {"kind": "spp", "epochs": int(len(g)), "solved": int(len(ok)),
                                   "receiver_fixes": int(len(log.gnss)),
                                   "unmodelled_iono_vertical_sigma_m": IONO_VERTICAL_M}}
    timing = {**log.timing, "gnss": timing_report(ok.index.to_numpy())}
    return replace(log, gnss=g, source=src, timing=timing)


# ------------------------------------------------------------------------------ reference
def load_reference(path: Path, log) -> pd.DataFrame:
    """A .pos or contract table as a reference on the log's clock, with its height put on
    the ellipsoid when it is evidently above mean sea level (see :func:`_height_datum`);
    it must overlap the log in time."""
    from harness.importers import pos
    from harness.importers.common import gps_seconds

    t0 = float(gps_seconds(log.gps_week0, log.gps_tow0_s))
    if not path.is_file():
        raise ValueError(f"--reference {path}: no such file")
    if path.suffix == ".pos":
        ref = pos.to_reference(pos.read_pos(path), t0)
    else:
        from harness.importers.contract import _reference, _times, read_table

        df = read_table(path)
        t, zero = _times(df, path)
        shift = t0 if zero == (0, 0.0) else 0.0
        ref = _reference(df, path, t - shift)
    t_imu = log.imu.index.to_numpy()
    inside = (ref.index >= t_imu[0]) & (ref.index <= t_imu[-1])
    if not inside.any():
        raise ValueError(f"--reference {path}: no epoch inside the log's time span "
                         f"(reference {ref.index[0]:.1f} to {ref.index[-1]:.1f} s, log "
                         f"{t_imu[0]:.1f} to {t_imu[-1]:.1f} s from GPS week {log.gps_week0} "
                         f"tow {log.gps_tow0_s:.1f})")
    return _height_datum(ref[inside], log)


def _height_datum(ref: pd.DataFrame, log) -> pd.DataFrame:
    """RTKLIB writes geodetic (MSL) heights when asked to; the log's receiver reports its
    geoid separation N (NAV-PVT height - hMSL). When the reference sits N below the fixes
    (within a quarter of N), its heights are MSL and N is added to put them on the ellipsoid."""
    N = log.source.get("geoid_separation_m")
    if N is None or abs(N) < 1.0:
        return ref
    g = log.gnss[log.gnss.fix_type >= 3]
    dz = float(np.nanmedian(ref.alt_m.to_numpy()) - np.nanmedian(g.alt_m.to_numpy()))
    if abs(dz + N) < 0.25 * abs(N):
        ref = ref.copy()
        ref["alt_m"] = ref["alt_m"] + N
        ref.attrs["height_datum"] = f"MSL in the file; {N:+.3f} m geoid separation added"
    return ref


# ------------------------------------------------------------------------------ navigation
def _drop_outages(gnss: pd.DataFrame, raw: pd.DataFrame, outages):
    g = gnss.copy()
    t = g.index.to_numpy()
    for start, dur in outages:
        g.loc[(t >= start) & (t < start + dur), "fix_type"] = 0
    if len(raw):
        tr = raw["t_s"].to_numpy()
        drop = np.zeros(tr.size, bool)
        for start, dur in outages:
            drop |= (tr >= start) & (tr < start + dur)
        raw = raw[~drop].reset_index(drop=True)
    return g, raw


#: fix sources whose velocity is the mean over the measurement interval ending at the fix
#: time (valid half an interval earlier): u-blox NAV-PVT (walk_0827: the 4 Hz fixes' and the
#: .pos reference's velocity lag the IMU by 0.1-0.15 s; docs/real_data.md)
WINDOW_MEAN_VELOCITY_SOURCES = ("UBX-NAV-PVT",)


def velocity_window_s(log) -> float:
    """The fixes' velocity averaging window T (0: instantaneous): one fix interval for the
    sources in WINDOW_MEAN_VELOCITY_SOURCES."""
    if log.source.get("fixes") not in WINDOW_MEAN_VELOCITY_SOURCES or len(log.gnss) < 2:
        return 0.0
    return float(np.median(np.diff(log.gnss.index.to_numpy(dtype=float))))


def retime_reference_velocity(ref: pd.DataFrame, log) -> pd.DataFrame:
    """A reference that is the receiver's own solution (its positions equal the fixes to
    within 5 mm, as walk_0827's .pos equals NAV-PVT) carries the same window-mean velocity:
    each reported velocity is put at t - T/2 and interpolated back to the reference epochs."""
    T = velocity_window_s(log)
    if T <= 0.0 or ref is None or len(ref) < 2:
        return ref
    g = log.gnss[log.gnss.fix_type >= 3]
    t, tg = ref.index.to_numpy(float), g.index.to_numpy(float)
    dn = (np.interp(t, tg, g.lat_rad.to_numpy()) - ref.lat_rad.to_numpy()) * 6.37e6
    de = (np.interp(t, tg, g.lon_rad.to_numpy()) - ref.lon_rad.to_numpy()) * 6.37e6 * np.cos(
        ref.lat_rad.to_numpy())
    if not np.nanmedian(np.hypot(dn, de)) < 5e-3:
        return ref
    ref = ref.copy()
    for col in ("vn_m_s", "ve_m_s", "vd_m_s"):
        ref[col] = np.interp(t, t - 0.5 * T, ref[col].to_numpy(float))
    ref.attrs["velocity"] = f"window mean over {T:.3f} s re-timed to the epochs (as the fixes)"
    return ref


def sensors_of(log, spec, outages):
    """SensorOutputs of a recorded log (seed 0: nothing is drawn)."""
    from harness.pipeline import SensorOutputs
    from harness.sensors.gnss_config import GnssConfig

    gnss, raw = _drop_outages(log.gnss, log.gnss_raw, outages)
    gnss["vel_window_s"] = velocity_window_s(log)
    rate = log.timing.get("gnss", {}).get("rate_hz") or 1.0
    cfg = GnssConfig(rate_hz=float(min(max(rate, 1.0), 20.0)), outages=tuple(outages),
                     start_gps_week=int(log.gps_week0), start_tow_s=float(log.gps_tow0_s))
    return SensorOutputs(log.imu, gnss, raw, spec, None, cfg, 0)


def check_fix_sigmas(gnss: pd.DataFrame, log) -> None:
    """A filter weighs each fix by its sigmas: they must be there."""
    sig = [k for k in ("sigma_n_m", "sigma_e_m", "sigma_d_m", "sigma_vn_m_s", "sigma_ve_m_s",
                       "sigma_vd_m_s") if not np.isfinite(gnss.loc[gnss.fix_type >= 3, k]).all()]
    if sig:
        raise ValueError(f"{log.source.get('files')}: the GNSS fixes have no accuracy "
                         f"({', '.join(sig)} missing or not finite): the filter cannot weigh "
                         "them; add the sigma columns (docs/import.md)")


def filter_options(scheme, init, imu, spec, vehicle, adaptive=None):
    """FilterOptions for a real log: the ground start-up windows from the data."""
    from harness.importers.motion import stationary_start
    from harness.nav.filter import FilterOptions

    if scheme == "free":
        return None, {}
    kw = {"heading_reset_speed_m_s": HEADING_RESET_SPEED_M_S[vehicle.kind], "adaptive": adaptive,
          "heading_reset_mode": ("velocity_match" if vehicle.kind in
                                 VELOCITY_MATCH_HEADING_KINDS else "course")}
    if vehicle.kind in STATIONARY_UPDATE_KINDS:
        from harness.nav.constraints import ConstraintOptions

        kw["constraints"] = ConstraintOptions(stationary=True)
    info = {}
    if init == "ground":
        st = stationary_start(imu, spec)
        if st.still_s < 2.0:
            raise ValueError(f"--init ground: the log starts moving after {st.still_s:.1f} s "
                             "(motion detection on |f| and |w|); it needs at least 2 s still; "
                             "use --init gnss")
        # coarse levelling on the first half of the still time (after a settle of a tenth),
        # ZUPTs with GNSS over the second half
        kw.update(align_s=st.still_s, coarse_align_s=0.5 * st.still_s,
                  settle_s=0.1 * st.still_s)
        info = {"stationary_start_s": st.still_s, "threshold_f_m_s2": st.threshold_f_m_s2,
                "threshold_w_rad_s": st.threshold_w_rad_s}
    return FilterOptions(**kw), info


def _check_gravity(imu, spec) -> None:
    """A still start must read |f| = g (catches a wrong or undeclared accelerometer unit)."""
    from harness import conventions as c
    from harness.importers.common import check_stationary_gravity
    from harness.importers.motion import stationary_start

    st = stationary_start(imu, spec)
    t = imu.index.to_numpy()
    still = t < t[0] + st.still_s
    where = "IMU specific force (" + ", ".join(c.SPECIFIC_FORCE_COLS) + ")"
    check_stationary_gravity(c.vec(imu, c.SPECIFIC_FORCE_COLS), still, where)


def process_log(log, vehicle, spec, scheme, init, outages, ref, ref_label,
                adaptive=None) -> dict:
    from harness.nav.navigate import navigate
    from harness.pipeline import RunOutputs

    sensors = sensors_of(log, spec, outages)
    ref = retime_reference_velocity(ref, log)
    _check_gravity(log.imu, spec)
    if scheme == "loose":
        check_fix_sigmas(sensors.gnss, log)
    if scheme == "tight" and sensors.gnss_raw.empty:
        raise ValueError(f"--scheme tight: {log.source.get('files')} holds no raw GNSS "
                         "observables with satellite positions (RXM-RAWX + RXM-SFRBX in a "
                         "u-blox stream); use --scheme loose")
    options, motion = filter_options(scheme, init, log.imu, spec, vehicle, adaptive)
    if scheme == "free":
        res = navigate("free", None, sensors, vehicle, init="gnss")
    else:
        res = navigate(scheme, None, sensors, vehicle, init=init, options=options)
    m, err, err_s = score(res, sensors, ref, outages)
    if log.onboard is not None:
        m["vs_onboard"] = onboard_comparison(res.nav, log.onboard)
    m.update(scheme=scheme, init=init, imu=spec.name, vehicle=vehicle.name, recorded=True,
             source=log.source, timing=log.timing, reference=ref_label or None,
             motion=motion, **{k: v for k, v in res.info.items()})
    return {"run": RunOutputs(sensors, res, err, err_s, m), "metrics": m, "reference": ref}


def score(res, sensors, ref, outages):
    """metrics.json keys of a simulated run, computed against the reference (if any)."""
    from analysis.reference import error_metrics, outage_table, pos_vel_nees, track_errors

    m = {"duration_s": float(res.nav.index[-1] - res.nav.index[0])}
    if ref is None:
        empty = pd.DataFrame(columns=["north_m", "east_m", "down_m", "h_m", "vn_m_s", "ve_m_s",
                                      "vd_m_s", "roll_rad", "pitch_rad", "yaw_rad"],
                             index=pd.Index([], name="t_s"), dtype=float)
        return m, empty, (empty if res.nav_smoothed is not None else None)
    err = track_errors(res.nav, ref)
    if err.empty:
        raise ValueError("--reference: no reference epoch falls inside the navigation output")
    m.update(error_metrics(err))
    m["outages"] = outage_table(err, outages)
    fix_err = track_errors(sensors.gnss[sensors.gnss.fix_type >= 3], ref, max_gap_s=0.6)
    m["gnss_fixes"] = error_metrics(fix_err)
    err_s = None
    if res.nav_smoothed is not None:
        err_s = track_errors(res.nav_smoothed, ref)
        m["smoothed"] = {**error_metrics(err_s), "outages": outage_table(err_s, outages)}
    if res.covariance is not None:
        m["consistency"] = pos_vel_nees(res.nav, ref, res.covariance, "filtered")
        if err_s is not None:
            m["smoothed"]["consistency"] = pos_vel_nees(res.nav_smoothed, ref, res.covariance,
                                                        "smoothed")
    return m, err, err_s


ONBOARD_LABEL = "onboard estimate, not truth"


def onboard_comparison(nav: pd.DataFrame, onboard: pd.DataFrame) -> dict:
    """The harness's navigation minus the logger's own estimate at the estimate's epochs:
    a comparison between two estimates, never an error against truth."""
    from analysis.reference import error_metrics, track_errors

    e = track_errors(nav, onboard)
    if e.empty:
        return {"label": ONBOARD_LABEL, "epochs": 0}
    return {"label": ONBOARD_LABEL, **error_metrics(e)}


# ------------------------------------------------------------------------------ outputs
def _write(out: Path, run: dict, log, args, vehicle) -> None:
    """Everything into a temporary folder, then moved into ``out`` (nothing half-written)."""
    from harness import __version__
    from harness.io import write_parquet, write_toml
    from harness.pipeline import write_nav_outputs

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        r = run["run"]
        ref = run["reference"]
        track = ref if ref is not None else log.gnss[log.gnss.fix_type >= 3]
        title = f"{Path(args.inputs[0]).name} / {vehicle.name} / {args.imu} / {args.scheme}"
        if ref is None and log.onboard is not None:
            track, title = log.onboard, title + f" (vs the {ONBOARD_LABEL})"
        if ref is None and r.result.nav_smoothed is not None:
            _no_reference_outputs(tmp, r, track, title)
        else:
            write_nav_outputs(tmp, r, track, title)
        write_parquet(log.imu, tmp / "imu.parquet")
        write_parquet(r.sensors.gnss, tmp / "gnss.parquet")
        write_parquet(r.sensors.gnss_raw, tmp / "gnss_raw.parquet")
        if ref is not None:
            write_parquet(ref, tmp / "reference.parquet")
        if log.onboard is not None:
            write_parquet(log.onboard, tmp / "onboard.parquet")
        write_toml(_config(args, vehicle, log, __version__), tmp / "config.toml")
        out.mkdir(parents=True, exist_ok=True)
        for f in tmp.iterdir():
            f.replace(out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _no_reference_outputs(tmp, r, track, title) -> None:
    from analysis.plots import track_figure
    from harness.io import write_figure, write_json, write_parquet

    res = r.result
    for name in ("nav", "nav_smoothed", "sigma", "sigma_smoothed", "innovations", "states"):
        write_parquet(getattr(res, name), tmp / f"{name}.parquet")
    write_json(r.metrics, tmp / "metrics.json")
    first = ONBOARD_LABEL if "onboard" in title else "GNSS fixes, not truth"
    write_figure(track_figure(track, res.nav, title, labels=(first, "harness navigation")),
                 tmp / "track.png")


def _config(args, vehicle, log, version) -> dict:
    return {"harness_version": version, "command": "process",
            "inputs": [str(Path(p).resolve()) for p in args.inputs], "format": args.format,
            "imu": args.imu, "scheme": args.scheme, "init": args.init,
            "reference": str(args.reference or ""), "gnss_outage": list(args.gnss_outage),
            "fixes": getattr(args, "fixes", "receiver"),
            "time_offset_s": args.time_offset_s, "vehicle": vehicle.to_dict(),
            "adaptive": bool(getattr(args, "adaptive", False)),
            "gps_week0": int(log.gps_week0), "gps_tow0_s": float(log.gps_tow0_s)}


def _fmt(x) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def _print(m: dict, out: Path) -> None:
    lines = [f"processed {m['duration_s']:.0f} s ({m['scheme']}, init {m['init']}) -> {out}"]
    if "position" in m:
        lines.append(f"  filtered horizontal RMS {_fmt(m['position']['rms_h_m'])} m vs "
                     f"reference ({m['epochs']} epochs)")
        if "smoothed" in m:
            lines.append(f"  smoothed horizontal RMS {_fmt(m['smoothed']['position']['rms_h_m'])} m")
        lines.append(f"  GNSS fixes' horizontal RMS {_fmt(m['gnss_fixes']['position']['rms_h_m'])}"
                     " m vs the same reference")
        if "consistency" in m and m["consistency"].get("epochs"):
            lines.append(f"  position/velocity NEES/6 {_fmt(m['consistency']['nees_norm'])}")
        for o in m.get("outages", []):
            lines.append(f"  outage {o['start_s']:.0f}+{o['duration_s']:.0f} s: drift "
                         f"{_fmt(o['max_h_drift_m'])} m, recovery peak "
                         f"{_fmt(o['recovery_peak_h_m'])} m")
    if "vs_onboard" in m and m["vs_onboard"].get("epochs"):
        lines.append(f"  vs {m['vs_onboard']['label']}: horizontal RMS difference "
                     f"{_fmt(m['vs_onboard']['position']['rms_h_m'])} m")
    print("\n".join(lines))
