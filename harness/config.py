"""Loading aircraft/*.toml and trajectories/*.toml into validated, SI, frozen configs.

Every error names the file, the table and the key, says what was expected and lists the
allowed choices. Nothing is silently defaulted that the user wrote wrongly.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harness.conventions import DEG_TO_RAD
from harness.units import NON_NEGATIVE, POSITIVE, Param, Range, parse_params

REPO_ROOT = Path(__file__).resolve().parents[1]
#: In an installed package the shipped aircraft/ and trajectories/ are package data under
#: harness/shipped/ (copied there by the build, see setup.py); in a source checkout they are
#: the repository's top-level folders.
_SHIPPED = Path(__file__).resolve().parent / "shipped"
AIRCRAFT_DIR = (_SHIPPED if (_SHIPPED / "aircraft").is_dir() else REPO_ROOT) / "aircraft"
PROFILE_DIR = (_SHIPPED if (_SHIPPED / "trajectories").is_dir() else REPO_ROOT) / "trajectories"
#: Folders searched before the shipped ones (``harness --aircraft-dir/--profile-dir``).
_USER_DIRS: dict[str, list[Path]] = {"aircraft": [], "profile": []}


def use_user_folders(aircraft: list[str] | tuple = (), profiles: list[str] | tuple = ()) -> None:
    """Search these folders for aircraft / profile TOMLs by name, before the shipped ones
    (set once by the command line's --aircraft-dir / --profile-dir)."""
    for kind, dirs, flag in (("aircraft", aircraft, "--aircraft-dir"),
                             ("profile", profiles, "--profile-dir")):
        for d in dirs:
            if not Path(d).is_dir():
                raise ValueError(f"{flag} {d}: no such folder")
        _USER_DIRS[kind] = [Path(d) for d in dirs]


def search_folders(kind: str) -> list[Path]:
    """Where ``kind`` ("aircraft" or "profile") TOMLs are looked up by name, first first."""
    return _USER_DIRS[kind] + [AIRCRAFT_DIR if kind == "aircraft" else PROFILE_DIR]


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from exc


def _resolve(name_or_path: str, what: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ValueError(f"{what} file {p} does not exist")
        return p
    for folder in search_folders(what):
        candidate = folder / f"{name_or_path}.toml"
        if candidate.is_file():
            return candidate
    names = ", ".join(_names(what))
    flag = "--aircraft-dir" if what == "aircraft" else "--profile-dir"
    raise ValueError(f"unknown {what} {name_or_path!r}; available: {names} (add a folder of "
                     f"your own with `harness {flag} DIR ...`)")


def _names(what: str) -> list[str]:
    return sorted({x.stem for folder in search_folders(what) for x in folder.glob("*.toml")})


def _table(data: dict, key: str, where: str, required: bool = True) -> dict:
    value = data.get(key)
    if value is None:
        if required:
            raise ValueError(f"{where}: missing table [{key}]")
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"{where}: '{key}' must be a table, got {type(value).__name__}")
    return value


def _check_top(data: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(f"{where}: unknown key '{unknown[0]}'; allowed: {', '.join(sorted(allowed))}")


# ------------------------------------------------------------------------------- aircraft
AIRCRAFT_SENSORS = [
    Param("imu_lever_arm_b", "vector_length", required=True,
          doc="IMU location from the CG in body axes (x fwd, y right, z down)"),
    Param("gnss_antenna_b", "vector_length", required=True,
          doc="GNSS antenna location from the CG in body axes"),
]
_ACUTE = Range(0.0, 90 * DEG_TO_RAD, lo_open=True, hi_open=True)
AIRCRAFT_ENVELOPE = [
    Param("cruise_cas", "speed", required=True, range=POSITIVE),
    Param("stall_cas", "speed", required=True, doc="clean stall speed (CAS)", range=POSITIVE),
    Param("rotate_cas", "speed", required=True, doc="rotation speed on takeoff", range=POSITIVE),
    Param("climb_cas", "speed", required=True, doc="climb-out speed", range=POSITIVE),
    Param("max_bank", "angle", required=True, range=_ACUTE),
    Param("ceiling", "length", required=True, range=POSITIVE),
    Param("alpha_max", "angle", required=True, doc="angle of attack beyond which the flight "
          "is declared stalled", range=_ACUTE),
    Param("nz_max", "load_factor", required=True, range=POSITIVE),
    Param("nz_min", "load_factor", required=True),
    Param("max_climb_rate", "speed", required=True, range=POSITIVE),
    Param("max_beta", "angle", required=True, doc="largest sideslip the rudder can hold",
          range=_ACUTE),
    Param("vne_cas", "speed", required=True, range=POSITIVE,
          doc="never-exceed / max operating speed (CAS): the envelope limit of a profile "
          "at load, and the envelope guard ends a flight beyond it"),
]
AIRCRAFT_START = [
    Param("alt", "length", required=True, doc="default start altitude (ellipsoid)"),
    Param("cas", "speed", required=True, doc="default start airspeed"),
    Param("ground_cg_height", "length", required=True,
          doc="CG height above the runway with the aircraft at rest on its gear"),
    Param("takeoff_flaps", "norm", default=0.0, range=Range(0.0, 1.0)),
    Param("takeoff_pitch", "angle", required=True, doc="pitch attitude held after rotation"),
    Param("retractable_gear", "flag", default=False),
]
_GAIN_NAMES = (
    "roll_kp", "roll_ki", "roll_kd", "pitch_kp", "pitch_ki", "pitch_kd",
    "heading_kp", "heading_ki", "vs_kp", "vs_ki", "alt_kp",
    "nz_kp", "nz_ki", "nz_kd", "speed_kp", "speed_ki", "beta_kp", "beta_ki", "yaw_damper",
    "qbar_ref_pa", "steer_kp", "bank_rate_deg_s",
    "windup_gamma_kp", "windup_gamma_ki", "windup_gamma_rate",
)
# Feedforwards, 0 = off: load-factor ramp (harness/flight/autopilot.py), wind-up airspeed
# hold (harness/flight/maneuvers.py WindupTurn); windup_throttle_max_norm: the wind-up's
# throttle rises on the airspeed error up to this (0 = held at the entry's); roll_turn_ff:
# the aileron of a steady turn (harness/flight/autopilot.py).
_OPTIONAL_GAINS = {"nz_ff": 0.0, "windup_gamma_ff": 0.0, "windup_throttle_max_norm": 0.0,
                   "roll_turn_ff": 0.0}


@dataclass(frozen=True)
class AircraftConfig:
    """One aircraft TOML, validated and in SI."""

    name: str
    description: str
    jsbsim_model: str
    path: str
    imu_lever_arm_b_m: tuple[float, float, float]
    gnss_antenna_b_m: tuple[float, float, float]
    envelope: dict[str, float]
    start: dict[str, Any]
    gains: dict[str, float]
    vibration: Any = None  # harness.flight.vibration.VibrationSpec from [vibration], or None

    def to_dict(self) -> dict:
        return {
            "name": self.name, "description": self.description,
            "jsbsim_model": self.jsbsim_model, "path": self.path,
            "imu_lever_arm_b_m": list(self.imu_lever_arm_b_m),
            "gnss_antenna_b_m": list(self.gnss_antenna_b_m),
            "envelope": dict(self.envelope), "start": dict(self.start),
            "autopilot": dict(self.gains),
            **({"vibration": _vibration_dict(self.vibration)} if self.vibration else {}),
        }


def _require_strings(data: dict, keys, where: str) -> None:
    for key in keys:
        if not isinstance(data.get(key), str):
            raise ValueError(f"{where}: key '{key}' is required and must be a string")


def list_aircraft() -> list[str]:
    return _names("aircraft")


def load_aircraft(name_or_path: str) -> AircraftConfig:
    """Load aircraft/NAME.toml (or a path) and validate every key."""
    path = _resolve(name_or_path, "aircraft")
    data = _read_toml(path)
    where = str(path)
    _check_top(data, {"name", "description", "jsbsim_model", "sensors", "envelope", "start",
                      "autopilot", "vibration"}, where)
    _require_strings(data, ("name", "description", "jsbsim_model"), where)
    from harness.flight.jsbsim_models import available_models  # (no jsbsim import)

    if data["jsbsim_model"] not in available_models():
        raise ValueError(
            f"{where}: key 'jsbsim_model' = {data['jsbsim_model']!r} is not a JSBSim model; "
            f"installed: {', '.join(available_models())}")
    sensors = parse_params(_table(data, "sensors", where), AIRCRAFT_SENSORS, f"{where} [sensors]")
    envelope = parse_params(_table(data, "envelope", where), AIRCRAFT_ENVELOPE,
                            f"{where} [envelope]")
    start = parse_params(_table(data, "start", where), AIRCRAFT_START, f"{where} [start]")
    gains_raw = _table(data, "autopilot", where)
    gains: dict[str, float] = {}
    unknown = sorted(set(gains_raw) - set(_GAIN_NAMES) - set(_OPTIONAL_GAINS))
    if unknown:
        raise ValueError(f"{where} [autopilot]: unknown key '{unknown[0]}'; allowed: "
                         f"{', '.join(_GAIN_NAMES + tuple(_OPTIONAL_GAINS))}")
    gains_raw = {**_OPTIONAL_GAINS, **gains_raw}
    missing = [g for g in _GAIN_NAMES if g not in gains_raw]
    if missing:
        raise ValueError(f"{where} [autopilot]: missing key '{missing[0]}'")
    for k, v in gains_raw.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{where} [autopilot]: key '{k}' must be a number, got {v!r}")
        gains[k] = float(v)
    return AircraftConfig(
        name=data["name"], description=data["description"], jsbsim_model=data["jsbsim_model"],
        path=str(path),
        imu_lever_arm_b_m=tuple(sensors["imu_lever_arm_b"]),
        gnss_antenna_b_m=tuple(sensors["gnss_antenna_b"]),
        envelope=envelope, start=start, gains=gains,
        vibration=_vibration(data, where),
    )


def _vibration_dict(spec) -> dict:
    """The resolved [vibration] table (SI, phases in radians) for config.toml."""
    import dataclasses

    return {k: [list(r) for r in v] if isinstance(v, tuple) and v and isinstance(v[0], tuple)
            else (list(v) if isinstance(v, tuple) else v)
            for k, v in dataclasses.asdict(spec).items()}


def _vibration(data: dict, where: str):
    from harness.flight.vibration import parse_vibration

    return parse_vibration(_table(data, "vibration", where, required=False),
                           f"{where} [vibration]")


# ------------------------------------------------------------------------------- profiles
#: Truth sample rates a run may ask for. Below 10 Hz the truth cannot carry a 10 Hz GNSS or
#: a 10 Hz autopilot; 2 kHz is the fastest IMU rate of the presets' class (navigation grade
#: units output at most 2 kHz), and a faster truth only costs time (1 MHz runs for hours).
TRUTH_RATE_HZ = Range(10.0, 2000.0)
#: Autopilot loop rate: the gains are tuned at 50 Hz; under 10 Hz the discrete loops lag
#: by more than the short-period time constant, over 1 kHz buys nothing.
CONTROL_RATE_HZ = Range(10.0, 1000.0)
SEED_RANGE = Range(0, None)  # numpy SeedSequence entropy: a non-negative integer
PROFILE_SETTINGS = [
    Param("truth_rate", "frequency", default=200.0, doc="truth sample rate",
          range=TRUTH_RATE_HZ),
    Param("sim_substeps", "count", default=1, doc="JSBSim steps per truth sample",
          range=Range(1, 100)),
    Param("control_rate", "frequency", default=50.0, doc="autopilot rate",
          range=CONTROL_RATE_HZ),
    Param("seed", "count", default=1, doc="environment (turbulence) seed", range=SEED_RANGE),
]
#: Heights above the ellipsoid a start may have: the lowest dry land is ~430 m below sea
#: level and the geoid departs from the ellipsoid by at most ~110 m; the top is set by the
#: aircraft's ceiling (checked with the aircraft, see check_envelope).
START_ALT_M = Range(-600.0, 30_000.0)
PROFILE_START = [
    Param("mode", "text", required=True, choices=("runway", "airborne")),
    Param("lat", "angle", required=True, range=Range(-90 * DEG_TO_RAD, 90 * DEG_TO_RAD)),
    Param("lon", "angle", required=True, range=Range(-180 * DEG_TO_RAD, 360 * DEG_TO_RAD)),
    Param("alt", "length", doc="airborne: altitude (ellipsoid); runway: runway elevation",
          range=START_ALT_M),
    Param("heading", "angle", required=True, range=Range(-360 * DEG_TO_RAD, 360 * DEG_TO_RAD)),
    Param("cas", "speed", doc="airborne airspeed", range=POSITIVE),
]
TURBULENCE_SEVERITY = {"none": 0, "light": 3, "moderate": 4, "severe": 6}
PROFILE_ENVIRONMENT = [
    Param("wind_ned", "vector_speed", doc="steady wind blowing towards N, E, D"),
    Param("wind_speed", "speed", doc="steady wind speed (with wind_from)", range=NON_NEGATIVE),
    Param("wind_from", "angle", doc="direction the wind blows from (true)"),
    Param("turbulence", "text", default="none", choices=tuple(TURBULENCE_SEVERITY)),
    Param("turbulence_wind", "speed", default=15 * 0.514444, range=NON_NEGATIVE,
          doc="Milspec wind speed at 20 ft AGL setting the turbulence intensity"),
]


@dataclass(frozen=True)
class ManeuverSpec:
    type: str
    params: dict[str, Any]
    index: int
    where: str


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    path: str
    aircraft: str
    settings: dict[str, Any]
    start: dict[str, Any]
    environment: dict[str, Any]
    maneuvers: tuple[ManeuverSpec, ...]
    gnss: dict = field(default_factory=dict)
    raw: dict = field(repr=False, default_factory=dict)

    @property
    def wind_ned_m_s(self) -> tuple[float, float, float]:
        env = self.environment
        if env["wind_ned"] is not None:
            return tuple(env["wind_ned"])
        if env["wind_speed"] is None:
            return (0.0, 0.0, 0.0)
        import math
        # Wind *from* direction d blows towards d + 180 deg.
        return (-env["wind_speed"] * math.cos(env["wind_from"]),
                -env["wind_speed"] * math.sin(env["wind_from"]), 0.0)


def list_profiles() -> list[str]:
    return [n for n in _names("profile") if n != "nightly"]


ADVISORY_PARAM = Param("advisory", "flag", default=False,
                       doc="a target missed is reported but does not fail the run")


def load_profile(name_or_path: str) -> Profile:
    """Load trajectories/NAME.toml (or a path), validating every table and maneuver."""
    from harness.flight.maneuvers import MANEUVERS

    path = _resolve(name_or_path, "profile")
    data = _read_toml(path)
    where = str(path)
    _check_top(data, {"name", "description", "aircraft", "settings", "start", "environment",
                      "gnss", "maneuver"}, where)
    _require_strings(data, ("name", "description", "aircraft"), where)
    settings = parse_params(_table(data, "settings", where, required=False), PROFILE_SETTINGS,
                            f"{where} [settings]")
    start = parse_params(_table(data, "start", where), PROFILE_START, f"{where} [start]")
    if start["mode"] == "runway" and start["alt"] is None:
        start["alt"] = 0.0
    env = parse_params(_table(data, "environment", where, required=False), PROFILE_ENVIRONMENT,
                       f"{where} [environment]")
    if env["wind_ned"] is not None and env["wind_speed"] is not None:
        raise ValueError(f"{where} [environment]: give either wind_ned_<unit> or "
                         "wind_speed_<unit> with wind_from_<unit>, not both")
    if (env["wind_speed"] is None) != (env["wind_from"] is None):
        raise ValueError(f"{where} [environment]: wind_speed and wind_from go together")
    items = data.get("maneuver")
    if not isinstance(items, list) or not items:
        raise ValueError(f"{where}: needs at least one [[maneuver]] table")
    specs = []
    for i, item in enumerate(items):
        mwhere = f"{where} [[maneuver]] #{i + 1}"
        if not isinstance(item, dict) or "type" not in item:
            raise ValueError(f"{mwhere}: each maneuver needs a 'type'; one of "
                             f"{', '.join(MANEUVERS)}")
        cls = MANEUVERS.get(item["type"])
        if cls is None:
            raise ValueError(f"{mwhere}: unknown maneuver type {item['type']!r}; available: "
                             f"{', '.join(MANEUVERS)}")
        params = parse_params(item, cls.PARAMS + [ADVISORY_PARAM], f"{mwhere} ({item['type']})",
                              ignore=("type",))
        specs.append(ManeuverSpec(item["type"], params, i, mwhere))
    if start["mode"] == "airborne" and any(MANEUVERS[s.type].GROUND for s in specs):
        bad = next(s for s in specs if MANEUVERS[s.type].GROUND)
        raise ValueError(f"{bad.where}: '{bad.type}' needs a runway start ([start] mode = "
                         "\"runway\")")
    gnss = _table(data, "gnss", where, required=False)
    from harness.sensors.gnss_config import gnss_config_from_table

    gnss_config_from_table(gnss, f"{where} [gnss]")  # validate now, build at run time
    return Profile(name=data["name"], description=data["description"], path=str(path),
                   aircraft=data["aircraft"], settings=settings, start=start,
                   environment=env, maneuvers=tuple(specs), gnss=dict(gnss), raw=data)


# ------------------------------------------------------------------------------- envelope
def check_envelope(profile: Profile, aircraft: AircraftConfig) -> None:
    """Refuse (ValueError) a profile that asks ``aircraft`` for more than its envelope: an
    airspeed outside stall..vne_cas, an altitude above the ceiling, a bank beyond max_bank,
    a sideslip beyond max_beta or a load factor outside nz_min..nz_max. Called before
    anything flies, so an impossible request is bad input, not a trim or flight failure."""
    from harness.conventions import M_S_TO_KT

    env, name = aircraft.envelope, f"{aircraft.name} ({aircraft.path})"
    vmax = env["vne_cas"]

    def speed(v, what):
        if v is not None and not env["stall_cas"] <= v <= vmax:
            raise ValueError(f"{what} = {v * M_S_TO_KT:.1f} kt is outside the envelope of "
                             f"{name}: allowed {env['stall_cas'] * M_S_TO_KT:.1f} (stall_cas) "
                             f"to {vmax * M_S_TO_KT:.1f} kt (vne_cas)")

    def alt(v, what):
        if v is not None and v > env["ceiling"]:
            raise ValueError(f"{what} = {v:.0f} m is above the ceiling of {name}: allowed up "
                             f"to {env['ceiling']:.0f} m")

    def limit(v, lim, what, key):
        if v is not None and abs(v) > lim:
            raise ValueError(f"{what} = {v / DEG_TO_RAD:.1f} deg is beyond {key} of {name}: "
                             f"allowed -{lim / DEG_TO_RAD:.1f} to {lim / DEG_TO_RAD:.1f} deg")

    where = f"{profile.path} [start]"
    if profile.start["mode"] == "airborne":
        speed(profile.start["cas"], f"{where}: cas")
    alt(profile.start["alt"], f"{where}: alt")
    for m in profile.maneuvers:
        p = m.params
        for k in ("cas", "rotate_cas", "climb_cas"):
            speed(p.get(k), f"{m.where}: {k}")
        alt(p.get("alt"), f"{m.where}: alt")
        for pt in p.get("points") or []:
            alt(pt[2], f"{m.where}: points altitude")
        limit(p.get("bank"), env["max_bank"], f"{m.where}: bank", "max_bank")
        limit(p.get("beta"), env["max_beta"], f"{m.where}: beta", "max_beta")
        for k in ("nz_max", "nz_min", "nz_start", "nz_end"):
            v = p.get(k)
            if v is not None and not env["nz_min"] <= v <= env["nz_max"]:
                raise ValueError(f"{m.where}: {k} = {v:g} g is outside the load factor "
                                 f"envelope of {name}: allowed {env['nz_min']:g} to "
                                 f"{env['nz_max']:g} g")
