"""The `harness` command."""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from harness import __version__


def _resolved_config(profile, aircraft, seed: int, rate: float,
                     truth_increments: str = "integrated", vibration: bool = False) -> dict:
    """The fully resolved inputs of a run (SI, seeds included) for config.toml."""
    return {
        "harness_version": __version__,
        "seed": seed,
        "truth_rate_hz": rate,
        "truth_increments": truth_increments,
        "vibration": bool(vibration or (aircraft.vibration is not None
                                        and aircraft.vibration.enabled)),
        "profile": {
            "name": profile.name, "path": profile.path, "settings": dict(profile.settings),
            "start": dict(profile.start), "environment": dict(profile.environment),
            "wind_ned_m_s": list(profile.wind_ned_m_s),
            "maneuver": [dict(type=m.type, **m.params) for m in profile.maneuvers],
        },
        "aircraft": aircraft.to_dict(),
    }


def cmd_fly(args) -> int:
    from harness.config import check_envelope, load_aircraft, load_profile
    from harness.io import RunFolder

    if not (args.truth_only or args.sensors_only or args.scheme):
        print("harness fly: choose --truth-only, --sensors-only or --scheme free|loose|tight|deep",
              file=sys.stderr)
        return 2
    if args.scheme:
        from harness.nav.schemes import check_scheme

        check_scheme(args.scheme)
        _filter_options(args)  # fail on bad filter options before flying
        args.sensors_only = True
    # Every input is checked here, before anything flies or is written.
    profile = load_profile(args.profile)
    aircraft = load_aircraft(args.aircraft or profile.aircraft)
    check_envelope(profile, aircraft)
    seed = int(args.seed if args.seed is not None else profile.settings["seed"])
    rate = float(args.truth_rate_hz if args.truth_rate_hz is not None
                 else profile.settings["truth_rate"])
    if args.vibration and (args.truth_increments != "integrated" or aircraft.vibration is None):
        raise ValueError(f"--vibration needs --truth-increments integrated and an aircraft "
                         f"with a [vibration] table ({aircraft.path})")
    gnss_cfg = None
    if args.sensors_only:
        from harness.sensors.presets import load_imu_spec

        gnss_cfg = _gnss_config(profile, args)
        if args.scheme:  # deep needs the tracking receiver
            from harness.pipeline import receiver_config

            gnss_cfg = receiver_config(args.scheme, gnss_cfg)
        load_imu_spec(args.imu)
        check_imu_rate(args.imu_rate_hz, rate, "--imu-rate-hz")
        check_windows(gnss_cfg, _longest_flight_s(profile, aircraft), "could last")
    out = Path(args.out or f"runs/{profile.name}-{aircraft.name}")
    folder = RunFolder(out, force=args.force)
    try:
        code, message = _fly_into(folder.path, profile, aircraft, seed, rate, gnss_cfg, args)
    except BaseException:
        folder.discard()  # the target keeps whatever it held before
        raise
    folder.commit()
    print(message.replace("{out}", str(out)), file=sys.stderr if code else sys.stdout)
    return code


def _fly_into(out: Path, profile, aircraft, seed: int, rate: float, gnss_cfg, args):
    """Fly and write the whole run into ``out`` (the staging folder); (exit code, message
    with ``{out}`` for the final folder). A trim or flight failure keeps what was produced
    and adds failure.json."""
    from analysis.plots import truth_figure
    from harness.flight.fly import FlightFailure, fly
    from harness.flight.jsbsim_model import TrimError
    from harness.io import write_figure, write_json, write_parquet, write_toml

    config = _resolved_config(profile, aircraft, seed, rate, args.truth_increments,
                              args.vibration)
    write_toml(config, out / "config.toml")
    t0 = time.perf_counter()
    failure = None
    try:
        result = fly(profile, aircraft, truth_rate_hz=rate, seed=seed, progress=not args.quiet,
                     truth_increments=args.truth_increments,
                     vibration=True if args.vibration else None)
    except TrimError as exc:
        write_json({"status": "failed", "reason": str(exc), "stage": "trim"}, out / "failure.json")
        return 3, f"harness fly: {exc}"
    except FlightFailure as exc:
        failure, result = exc, exc.partial
    truth = result.truth
    write_parquet(truth, out / "truth.parquet")
    write_json(result.segments, out / "maneuvers.json")
    fig = truth_figure(truth, f"{profile.name} on {aircraft.name}"
                       + (" (FAILED)" if failure else ""))
    write_figure(fig, out / "truth.png")
    sim_s = float(truth.index[-1]) if len(truth) else 0.0
    wall = time.perf_counter() - t0
    from harness.flight.grading import report_text
    from harness.io import write_text

    write_text(report_text(result.segments), out / "maneuvers.txt")
    if failure is not None:
        write_json({"status": "failed", "reason": failure.kind, "detail": failure.reason,
                    "stage": "flight", "flown_s": sim_s}, out / "failure.json")
        return 4, (f"harness fly: FAILED after {sim_s:.1f} s: {failure.reason}\n"
                   "  the truth flown so far is in {out}/truth.parquet")
    if args.sensors_only:
        check_windows(gnss_cfg, sim_s, "lasted")
        sensors = _write_sensors(truth, aircraft, args, gnss_cfg, seed, out, config)
        if args.scheme:
            _run_scheme(truth, sensors, aircraft, args, out, seed, profile)
    if result.misses:  # a target missed (not advisory): recorded, and the run fails
        write_json({"status": "failed", "reason": "targets", "detail": result.misses,
                    "stage": "grading", "flown_s": sim_s}, out / "failure.json")
        return 4, ("harness fly: targets not met (see {out}/maneuvers.txt):\n  "
                   + "\n  ".join(result.misses))
    return 0, (f"flew {profile.name} on {aircraft.name}: {sim_s:.0f} s simulated in "
               f"{wall:.1f} s ({sim_s / max(wall, 1e-9):.0f}x real time) -> {{out}}")


def check_imu_rate(imu_rate_hz: float, truth_rate_hz: float, flag: str) -> None:
    """The IMU rate must be an integer divisor of the truth rate (it decimates the truth)."""
    ratio = truth_rate_hz / imu_rate_hz
    if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ValueError(f"{flag} {imu_rate_hz:g}: the IMU rate must divide the truth rate "
                         f"{truth_rate_hz:g} Hz (e.g. {truth_rate_hz:g}, "
                         f"{truth_rate_hz / 2:g} or {truth_rate_hz / 4:g} Hz)")


def _longest_flight_s(profile, aircraft) -> float:
    """The longest the profile can fly: every maneuver at its time limit."""
    from harness.flight.fly import build_maneuvers

    return sum(m.time_limit_s() for m in build_maneuvers(profile, aircraft))


def check_windows(gnss_cfg, end_s: float, verb: str) -> None:
    """GNSS outage / jamming / partial windows must start inside the flight."""
    for what, flag, windows in (("outage", "--gnss-outage", gnss_cfg.outages),
                                ("jamming", "--gnss-jamming", gnss_cfg.jamming),
                                ("partial", "--gnss-partial", gnss_cfg.partial)):
        for w in windows:
            if w[0] >= end_s:
                raise ValueError(f"{flag} (or [gnss] {what}) {':'.join(f'{x:g}' for x in w)}: "
                                 f"starts at {w[0]:g} s, after the end of the flight (which "
                                 f"{verb} {end_s:.0f} s); allowed start: 0 to {end_s:.0f} s")


def _gnss_config(profile, args):
    """The profile's [gnss] table with the command line's outages/jamming/rate on top."""
    from dataclasses import replace

    from harness.sensors.gnss_config import (
        gnss_config_from_table,
        parse_outage,
        parse_partial,
    )
    from harness.sensors.tracking_jamming import parse_jamming_windows

    cfg = gnss_config_from_table(profile.gnss, f"{profile.path} [gnss]")
    outages = cfg.outages + tuple(parse_outage(x) for x in args.gnss_outage)
    drops, js = parse_jamming_windows(args.gnss_jamming)  # DROP_DB or js=JS_DB windows
    partial = cfg.partial + tuple(parse_partial(x) for x in getattr(args, "gnss_partial", []))
    kw = {"outages": outages, "jamming": cfg.jamming + drops, "partial": partial,
          "jamming_js": cfg.jamming_js + js}
    if getattr(args, "gnss_model", None):
        kw["model"] = args.gnss_model
    if getattr(args, "gnss_rate_hz", None) is not None:
        kw["rate_hz"] = args.gnss_rate_hz
    return replace(cfg, **kw)


def _write_sensors(truth, aircraft, args, gnss_cfg, seed, out, config) -> None:
    from dataclasses import asdict

    from harness.io import write_parquet, write_toml
    from harness.pipeline import emulate_sensors, instance_table
    from harness.sensors.gnss_config import gnss_config_to_table

    s = emulate_sensors(truth, aircraft, args.imu, gnss_cfg, seed, imu_rate_hz=args.imu_rate_hz)
    write_parquet(s.imu, out / "imu.parquet")
    write_parquet(s.gnss, out / "gnss.parquet")
    write_parquet(s.gnss_raw, out / "gnss_raw.parquet")
    if s.tracking is not None:  # --gnss-model tracking: per channel and epoch
        write_parquet(s.tracking, out / "tracking.parquet")
    config["sensors"] = {
        "seed": seed, "imu_rate_hz": args.imu_rate_hz,
        "imu_spec": {k: (v.tolist() if hasattr(v, "tolist") else v)
                     for k, v in asdict(s.imu_spec).items()},
        "imu_instance": instance_table(s.imu_instance),
        "gnss": gnss_config_to_table(gnss_cfg),
    }
    write_toml(config, out / "config.toml")
    print(f"sensors: {args.imu} IMU at {args.imu_rate_hz:g} Hz ({len(s.imu)} samples), "
          f"GNSS {gnss_cfg.rate_hz:g} Hz ({len(s.gnss)} fixes, {len(s.gnss_raw)} raw rows)")
    return s


def _init_errors(args):
    from harness.nav.free import InitialErrors

    def three(text, scale, what):
        try:
            vals = [float(x) * scale for x in text.split(",")]
        except ValueError:
            vals = []
        if len(vals) != 3:
            raise ValueError(f"--{what}: expected three comma-separated numbers, got {text!r}")
        return tuple(vals)
    return InitialErrors(pos_n_m=three(args.init_pos_error_m, 1.0, "init-pos-error-m"),
                         vel_n_m_s=three(args.init_vel_error_m_s, 1.0, "init-vel-error-m-s"),
                         att_rad=three(args.init_att_error_deg, math.pi / 180, "init-att-error-deg"))


def _filter_options(args):
    """FilterOptions from the command line (filter schemes only)."""
    from harness.cliargs import adaptive_options
    from harness.nav.coupling import coupling_class
    from harness.nav.filter import FilterOptions

    if not coupling_class(args.scheme).filtered:
        return None
    if args.filter_states not in (15, 21):
        raise ValueError(f"--filter-states {args.filter_states}: expected 15 (biases) or 21 "
                         "(biases and scale factors)")
    if not 0.1 <= args.cov_rate_hz <= 1000.0:
        raise ValueError(f"--cov-rate-hz {args.cov_rate_hz}: expected 0.1 to 1000 Hz")
    if args.init == "ground" and args.align_s is None:
        raise ValueError("--init ground needs --align-s (the time stationary on the runway "
                         "from the start, e.g. 300 for ground_align_takeoff)")
    from harness.nav.constraints import ConstraintOptions

    return FilterOptions(scale_factors=args.filter_states == 21, cov_rate_hz=args.cov_rate_hz,
                         align_s=args.align_s or 0.0, use_doppler=not args.no_doppler,
                         adaptive=adaptive_options(args),
                         constraints=ConstraintOptions(stationary=args.stationary_updates))


def _run_scheme(truth, sensors, aircraft, args, out, seed, profile) -> None:
    from harness.pipeline import run_navigation, write_nav_outputs

    errors = _init_errors(args)
    from harness.nav.free import InitialErrors

    run = run_navigation(truth, aircraft, sensors.imu_spec, args.scheme, seed,
                         sensors.gnss_config, sensors=sensors, init=args.init,
                         errors=None if (errors == InitialErrors() and args.scheme != "free")
                         else errors, gravity=args.gravity, options=_filter_options(args))
    run.metrics.update(profile=profile.name, aircraft=aircraft.name, init=args.init,
                       imu=args.imu)
    title = f"{profile.name} / {aircraft.name} / {args.imu} / {args.scheme}"
    write_nav_outputs(out, run, truth, title)
    m = run.metrics
    print(f"{args.scheme}: horizontal RMS {m['position']['rms_h_m']:.2f} m, final "
          f"{m['position']['final_h_m']:.2f} m" + (
              f"; smoothed RMS {m['smoothed']['position']['rms_h_m']:.2f} m; NEES/9 "
              f"{m['consistency']['nees_norm']:.2f}; GNSS rejected {m['gnss']['rejected']}"
              if "smoothed" in m else f"; at 100 s {m['drift']['h_err_at_100s_m']}"))
    for o in m.get("outages", []):
        print(f"  outage {o['start_s']:.0f}+{o['duration_s']:.0f} s: max horizontal drift "
              f"{o['max_h_drift_m']} m")


def cmd_compare(args) -> int:
    from harness.compare import CLASSES
    from harness.config import check_envelope, load_aircraft, load_profile
    from harness.io import RunFolder
    from harness.nav.schemes import check_scheme
    from harness.sensors.gnss_config import gnss_config_to_table
    from harness.sensors.presets import load_imu_spec

    profile = load_profile(args.profile)
    aircraft = load_aircraft(args.aircraft or profile.aircraft)
    check_envelope(profile, aircraft)
    imus = list(CLASSES) if args.imu == "all" else [x.strip() for x in args.imu.split(",")]
    for imu in imus:
        load_imu_spec(imu)
    schemes = [check_scheme(x.strip()) for x in args.scheme.split(",")]
    gnss_cfg = _gnss_config(profile, args)
    check_imu_rate(args.imu_rate_hz, float(profile.settings["truth_rate"]), "--imu-rate-hz")
    check_windows(gnss_cfg, _longest_flight_s(profile, aircraft), "could last")
    out = Path(args.out or f"runs/compare-{profile.name}-{aircraft.name}")
    folder = RunFolder(out, force=args.force)
    try:
        code = _compare_into(folder.path, profile, aircraft, imus, schemes,
                             gnss_config_to_table(gnss_cfg), args)
    except BaseException:
        folder.discard()
        raise
    folder.commit()
    if code == 0 or code == 1:
        print(f"report: {out / 'compare.html'}")
    return code


def _compare_into(stage: Path, profile, aircraft, imus, schemes, gnss_table, args) -> int:
    from analysis.compare_report import growth_figure, html_page, markdown
    from harness.compare import RunSpec, run_matrix, summarize
    from harness.flight.fly import FlightFailure, fly
    from harness.flight.jsbsim_model import TrimError
    from harness.io import write_figure, write_json, write_parquet, write_text

    seed0 = int(profile.settings["seed"] if args.seed is None else args.seed)
    try:
        res = fly(profile, aircraft, seed=seed0, progress=not args.quiet)
    except TrimError as exc:
        write_json({"status": "failed", "reason": str(exc), "stage": "trim"},
                   stage / "failure.json")
        print(f"harness compare: {exc}", file=sys.stderr)
        return 3
    except FlightFailure as exc:
        write_json({"status": "failed", "reason": exc.reason, "stage": "flight"},
                   stage / "failure.json")
        print(f"harness compare: the flight failed: {exc.reason}", file=sys.stderr)
        return 4
    write_parquet(res.truth, stage / "truth.parquet")
    specs = [RunSpec(imu, seed0 + k, sch) for sch in schemes for imu in imus
             for k in range(args.runs)]
    results = run_matrix(str(stage / "truth.parquet"), aircraft.name, gnss_table, specs,
                         workers=args.workers, progress=not args.quiet,
                         imu_rate_hz=args.imu_rate_hz)
    summary = summarize(results)
    failed = [r for r in results if r["status"] != "ok"]
    meta = {"profile": profile.name, "aircraft": aircraft.name, "runs": args.runs,
            "schemes": schemes, "imus": imus, "seed0": seed0,
            "duration_s": float(res.truth.index[-1])}
    write_json({"meta": meta, "summary": summary,
                "runs": [{k: v for k, v in r.items() if k != "curve"} for r in results]},
               stage / "compare.json")
    write_text(markdown(summary, meta, failed), stage / "compare.md")
    fig = growth_figure(results, f"{profile.name} on {aircraft.name}: horizontal error")
    write_figure(fig, stage / "error_growth.png")
    write_text(html_page(summary, meta, failed, fig), stage / "compare.html")
    print(markdown(summary, meta, failed))
    _jamming_outputs(stage, results, f"{profile.name} on {aircraft.name}")
    return 1 if failed and len(failed) == len(results) else 0


def _jamming_outputs(stage: Path, results, title: str) -> None:
    """With jammers: jamming.md and jamming.png, horizontal error against J/S per scheme."""
    from analysis.jamming_report import js_figure, js_markdown
    from harness.io import write_figure, write_text

    table = js_markdown(results)
    if table:
        write_text(table, stage / "jamming.md")
        write_figure(js_figure(results, f"{title}: horizontal error against J/S"),
                     stage / "jamming.png")
        print(table)


def cmd_list(args) -> int:
    from harness.config import list_aircraft, list_profiles, load_aircraft, load_profile

    if args.what == "aircraft":
        for name in list_aircraft():
            a = load_aircraft(name)
            print(f"{name:12s} {a.description} (cruise {a.envelope['cruise_cas'] / 0.514444:.0f} kt,"
                  f" max bank {math.degrees(a.envelope['max_bank']):.0f} deg,"
                  f" ceiling {a.envelope['ceiling']:.0f} m)")
    elif args.what == "profiles":
        for name in list_profiles():
            p = load_profile(name)
            print(f"{name:22s} {p.description} [{len(p.maneuvers)} maneuvers, {p.aircraft}]")
    elif args.what == "imu":
        from harness.sensors.presets import imu_table

        print(imu_table())
    elif args.what == "maneuvers":
        from harness.flight.maneuvers import MANEUVERS

        for name, cls in MANEUVERS.items():
            keys = ", ".join(p.si_key() + ("" if not p.required else "*") for p in cls.PARAMS)
            print(f"{name:15s} {cls.DESCRIPTION}\n{'':15s}   keys: {keys}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from harness.cliargs import (AT_LEAST_ONE, add_adaptive_flag, add_init_flags,
                                 add_stationary_flag, number)
    from harness.config import SEED_RANGE, TRUTH_RATE_HZ
    from harness.units import Range

    IMU_RATE_HZ, GNSS_RATE_HZ = Range(1.0, 2000.0), Range(1.0, 20.0)
    ap = argparse.ArgumentParser(prog="harness", description="Flight-test navigation harness")
    ap.add_argument("--version", action="version", version=f"harness {__version__}")
    ap.add_argument("--aircraft-dir", action="append", default=[], metavar="DIR",
                    help="a folder of your own aircraft TOMLs, searched by name before the "
                    "shipped ones (repeatable; give it before the sub-command)")
    ap.add_argument("--profile-dir", action="append", default=[], metavar="DIR",
                    help="a folder of your own profile TOMLs, searched by name before the "
                    "shipped trajectories (repeatable; before the sub-command)")
    sub = ap.add_subparsers(dest="command", required=True)
    fly = sub.add_parser("fly", help="fly a profile with JSBSim and write its truth")
    fly.add_argument("profile", help="profile name (trajectories/NAME.toml) or path to a TOML")
    fly.add_argument("--aircraft", help="aircraft name (default: the profile's own)")
    fly.add_argument("--out", help="output folder (default runs/PROFILE-AIRCRAFT)")
    fly.add_argument("--truth-only", action="store_true", help="fly and write the truth only")
    fly.add_argument("--sensors-only", action="store_true",
                     help="fly, then emulate the IMU and GNSS and write imu/gnss/gnss_raw.parquet")
    fly.add_argument("--imu", default="tactical",
                     help="IMU class or preset name, or a TOML path (see `harness list imu`)")
    fly.add_argument("--imu-rate-hz", type=number(float, IMU_RATE_HZ, "Hz"), default=200.0,
                     help="IMU output rate, an integer divisor of the truth rate")
    fly.add_argument("--gnss-rate-hz", type=number(float, GNSS_RATE_HZ, "Hz"),
                     help="GNSS fix rate, 1 to 20 Hz")
    fly.add_argument("--gnss-outage", action="append", default=[], metavar="START:DURATION",
                     help="GNSS outage from START s for DURATION s; repeatable")
    fly.add_argument("--gnss-jamming", action="append", default=[],
                     metavar="START:DURATION:DROP_DB|js=JS_DB",
                     help="jammed window: C/N0 reduced by DROP_DB on all satellites, or a "
                          "jammer at J/S = JS_DB dB (effective C/N0, docs/deep.md); repeatable")
    fly.add_argument("--gnss-model", choices=("measurement", "tracking"),
                     help="GNSS receiver model (default: the profile's, else measurement); "
                          "tracking = correlators + tracking loops, writes tracking.parquet")
    fly.add_argument("--gnss-partial", action="append", default=[], metavar="START:DURATION:N",
                     help="only the N highest satellites tracked in the window; repeatable")
    fly.add_argument("--scheme", help="navigation scheme: free, loose, tight or deep (deep: vector tracking on "
                     "the tracking receiver, implies --gnss-model tracking)")
    add_init_flags(fly, "truth (plus --init-*-error, or errors drawn from the filter's "
                        "initial sigmas), gnss (airborne start from the first fix, heading "
                        "from the track) or ground (stationary alignment, needs --align-s)")
    fly.add_argument("--filter-states", type=int, default=15,
                     help="15 (position, velocity, attitude, biases) or 21 (+ scale factors)")
    fly.add_argument("--cov-rate-hz", type=float, default=10.0,
                     help="covariance propagation sub-step rate (default 10 Hz)")
    fly.add_argument("--no-doppler", action="store_true",
                     help="tight: pseudoranges only (no range-rate measurements)")
    add_adaptive_flag(fly)
    add_stationary_flag(fly)
    fly.add_argument("--init-pos-error-m", default="0,0,0", help="N,E,D initial position error")
    fly.add_argument("--init-vel-error-m-s", default="0,0,0", help="N,E,D initial velocity error")
    fly.add_argument("--init-att-error-deg", default="0,0,0",
                     help="roll,pitch,yaw initial attitude error")
    fly.add_argument("--gravity", default="jsbsim", choices=("jsbsim", "j2"),
                     help="strapdown gravity model (jsbsim: the one the truth was flown in)")
    fly.add_argument("--seed", type=number(int, SEED_RANGE),
                     help="run seed (default: the profile's)")
    fly.add_argument("--truth-rate-hz", type=number(float, TRUTH_RATE_HZ, "Hz"),
                     help="truth sample rate, 10 to 2000 Hz (default: the profile's, 200)")
    fly.add_argument("--force", action="store_true",
                     help="replace a non-empty --out folder (its old files are removed)")
    fly.add_argument("--truth-increments", choices=("integrated", "inverted"),
                     default="integrated",
                     help="IMU increments integrated from JSBSim at >= 1 kHz (default) or "
                          "solved from the truth samples (JSBSim at the truth rate, faster)")
    fly.add_argument("--vibration", action="store_true",
                     help="apply the aircraft's [vibration] table at the IMU mount even if "
                          "it says enabled = false (integrated truth only)")
    fly.add_argument("--quiet", action="store_true", help="no progress bar")
    fly.set_defaults(func=cmd_fly)
    cmp_ = sub.add_parser("compare", help="fly once, compare IMU classes over seeds")
    cmp_.add_argument("profile")
    cmp_.add_argument("--aircraft")
    cmp_.add_argument("--imu", default="all", help="comma list of classes/presets, or all")
    cmp_.add_argument("--scheme", default="free",
                      help="comma list of schemes: free, loose, tight, deep (e.g. loose,tight,deep)")
    cmp_.add_argument("--gnss-outage", action="append", default=[], metavar="START:DURATION",
                      help="GNSS outage window for every run; repeatable (outage table)")
    cmp_.add_argument("--gnss-partial", action="append", default=[], metavar="START:DURATION:N",
                      help="only the N highest satellites in the window; repeatable")
    cmp_.add_argument("--gnss-jamming", action="append", default=[],
                      metavar="START:DURATION:DROP_DB|js=JS_DB", help="jammed window; repeatable")
    cmp_.add_argument("--gnss-model", choices=("measurement", "tracking"),
                      help="GNSS receiver model for every run (default measurement)")
    cmp_.add_argument("--imu-rate-hz", type=number(float, IMU_RATE_HZ, "Hz"), default=100.0,
                      help="IMU rate (default 100)")
    cmp_.add_argument("--runs", type=number(int, AT_LEAST_ONE), default=3,
                      help="seeds per class")
    cmp_.add_argument("--seed", type=number(int, SEED_RANGE),
                      help="first seed (default: the profile's)")
    cmp_.add_argument("--workers", type=number(int, AT_LEAST_ONE),
                      help="parallel processes (default: all cores)")
    cmp_.add_argument("--out", help="output folder")
    cmp_.add_argument("--force", action="store_true",
                      help="replace a non-empty --out folder (its old files are removed)")
    cmp_.add_argument("--quiet", action="store_true")
    cmp_.set_defaults(func=cmd_compare)
    ls = sub.add_parser("list", help="list aircraft, profiles, maneuvers or IMU classes")
    ls.add_argument("what", choices=("aircraft", "profiles", "maneuvers", "imu"))
    ls.set_defaults(func=cmd_list)
    from harness import campaign_cli
    from harness.telemetry import cli as telemetry_cli

    telemetry_cli.register(sub)
    campaign_cli.register(sub)
    from harness import allan_cli, export_cli, process_cli
    process_cli.register(sub)
    export_cli.register(sub)
    allan_cli.register(sub)
    return ap


#: exit codes of `harness` (README "Exit codes")
EXIT_OK, EXIT_FAILED_RUNS, EXIT_BAD_INPUT, EXIT_TRIM, EXIT_FLIGHT = 0, 1, 2, 3, 4
EXIT_FILE_SYSTEM, EXIT_DATABASE, EXIT_NUMERICAL, EXIT_INTERRUPTED = 5, 6, 7, 130


def main(argv: list[str] | None = None) -> int:
    """Run one sub-command; every expected failure ends as one line on stderr and a
    documented exit code, never a traceback (earlier files are left as they were)."""
    import sqlite3

    if argv is None:  # the command line: a live stream forks its pipeline at once
        from harness.telemetry.producer import prefork_stream

        prefork_stream(sys.argv[1:])
    from harness.history import HistoryError

    args = build_parser().parse_args(argv)
    try:
        from harness.config import use_user_folders

        use_user_folders(args.aircraft_dir, args.profile_dir)
        return args.func(args)
    except HistoryError as exc:  # a ValueError too, but its own exit code
        print(f"harness: error: {exc}", file=sys.stderr)
        return EXIT_DATABASE
    except ValueError as exc:
        print(f"harness: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # e.g. `harness history ... | head`: the reader left
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:
        print(f"harness: error: {describe_os_error(exc)}", file=sys.stderr)
        return EXIT_FILE_SYSTEM
    except sqlite3.Error as exc:
        print(f"harness: error: history database: {exc}", file=sys.stderr)
        return EXIT_DATABASE
    except RuntimeError as exc:
        from harness.nav.filter import NumericalFailure

        if not isinstance(exc, NumericalFailure):
            raise
        print(f"harness: error: numerical failure in the navigation filter (a bug, not bad "
              f"input; please report it with the run's config.toml): {exc}", file=sys.stderr)
        return EXIT_NUMERICAL
    except KeyboardInterrupt:
        kept = (" (the --out folder is as it was before)" if args.command in ("fly", "compare")
                else "")
        print(f"harness {args.command}: interrupted{kept}", file=sys.stderr)
        return EXIT_INTERRUPTED


def describe_os_error(exc: OSError) -> str:
    """One line for a file-system error: what, where, and what to do."""
    import errno

    where = exc.filename if exc.filename is not None else ""
    where = f"{where} -> {exc.filename2}" if exc.filename2 is not None else where
    hint = {errno.ENOSPC: "the disk is full; free space or write elsewhere with --out",
            errno.EDQUOT: "the disk quota is exceeded; free space or write elsewhere",
            errno.EROFS: "the file system is read-only; write elsewhere with --out",
            errno.EACCES: "permission denied; write elsewhere with --out",
            errno.EPERM: "operation not permitted; write elsewhere with --out",
            errno.ENOTDIR: "a part of the path is a file, not a folder",
            errno.EISDIR: "a folder is in the way of a file",
            errno.ENOENT: "no such file or folder"}.get(exc.errno, "")
    text = exc.strerror or str(exc)
    return f"{where}: {text}" + (f" ({hint})" if hint else "") if where else \
        text + (f" ({hint})" if hint else "")


if __name__ == "__main__":
    sys.exit(main())
