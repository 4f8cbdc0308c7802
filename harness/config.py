"""Loading aircraft/*.toml and trajectories/*.toml into validated, SI, frozen configs.

Every error names the file, the table and the key, says what was expected and lists the
allowed choices. Nothing is silently defaulted that the user wrote wrongly.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harness.units import Param, parse_params

REPO_ROOT = Path(__file__).resolve().parents[1]
AIRCRAFT_DIR = REPO_ROOT / "aircraft"
PROFILE_DIR = REPO_ROOT / "trajectories"


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from exc


def _resolve(name_or_path: str, folder: Path, what: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ValueError(f"{what} file {p} does not exist")
        return p
    candidate = folder / f"{name_or_path}.toml"
    if not candidate.is_file():
        names = ", ".join(sorted(x.stem for x in folder.glob("*.toml")))
        raise ValueError(f"unknown {what} {name_or_path!r}; available: {names}")
    return candidate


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
AIRCRAFT_ENVELOPE = [
    Param("cruise_cas", "speed", required=True),
    Param("stall_cas", "speed", required=True, doc="clean stall speed (CAS)"),
    Param("rotate_cas", "speed", required=True, doc="rotation speed on takeoff"),
    Param("climb_cas", "speed", required=True, doc="climb-out speed"),
    Param("max_bank", "angle", required=True),
    Param("ceiling", "length", required=True),
    Param("alpha_max", "angle", required=True, doc="angle of attack beyond which the flight "
          "is declared stalled"),
    Param("nz_max", "load_factor", required=True),
    Param("nz_min", "load_factor", required=True),
    Param("max_climb_rate", "speed", required=True),
    Param("max_beta", "angle", required=True, doc="largest sideslip the rudder can hold"),
    Param("vne_cas", "speed", required=True, doc="never-exceed / max operating speed (CAS); "
          "the envelope guard ends a flight beyond it"),
]
AIRCRAFT_START = [
    Param("alt", "length", required=True, doc="default start altitude (ellipsoid)"),
    Param("cas", "speed", required=True, doc="default start airspeed"),
    Param("ground_cg_height", "length", required=True,
          doc="CG height above the runway with the aircraft at rest on its gear"),
    Param("takeoff_flaps", "norm", default=0.0),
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

    def to_dict(self) -> dict:
        return {
            "name": self.name, "description": self.description,
            "jsbsim_model": self.jsbsim_model, "path": self.path,
            "imu_lever_arm_b_m": list(self.imu_lever_arm_b_m),
            "gnss_antenna_b_m": list(self.gnss_antenna_b_m),
            "envelope": dict(self.envelope), "start": dict(self.start),
            "autopilot": dict(self.gains),
        }


def list_aircraft() -> list[str]:
    return sorted(p.stem for p in AIRCRAFT_DIR.glob("*.toml"))


def load_aircraft(name_or_path: str) -> AircraftConfig:
    """Load aircraft/NAME.toml (or a path) and validate every key."""
    path = _resolve(name_or_path, AIRCRAFT_DIR, "aircraft")
    data = _read_toml(path)
    where = str(path)
    _check_top(data, {"name", "description", "jsbsim_model", "sensors", "envelope", "start",
                      "autopilot"}, where)
    for key in ("name", "description", "jsbsim_model"):
        if not isinstance(data.get(key), str):
            raise ValueError(f"{where}: key '{key}' is required and must be a string")
    from harness.flight.jsbsim_model import available_models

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
    unknown = sorted(set(gains_raw) - set(_GAIN_NAMES))
    if unknown:
        raise ValueError(f"{where} [autopilot]: unknown key '{unknown[0]}'; allowed: "
                         f"{', '.join(_GAIN_NAMES)}")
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
    )


# ------------------------------------------------------------------------------- profiles
PROFILE_SETTINGS = [
    Param("truth_rate", "frequency", default=200.0, doc="truth sample rate"),
    Param("sim_substeps", "count", default=1, doc="JSBSim steps per truth sample"),
    Param("control_rate", "frequency", default=50.0, doc="autopilot rate"),
    Param("seed", "count", default=1, doc="environment (turbulence) seed"),
]
PROFILE_START = [
    Param("mode", "text", required=True, choices=("runway", "airborne")),
    Param("lat", "angle", required=True), Param("lon", "angle", required=True),
    Param("alt", "length", doc="airborne: altitude (ellipsoid); runway: runway elevation"),
    Param("heading", "angle", required=True), Param("cas", "speed", doc="airborne airspeed"),
]
TURBULENCE_SEVERITY = {"none": 0, "light": 3, "moderate": 4, "severe": 6}
PROFILE_ENVIRONMENT = [
    Param("wind_ned", "vector_speed", doc="steady wind blowing towards N, E, D"),
    Param("wind_speed", "speed", doc="steady wind speed (with wind_from)"),
    Param("wind_from", "angle", doc="direction the wind blows from (true)"),
    Param("turbulence", "text", default="none", choices=tuple(TURBULENCE_SEVERITY)),
    Param("turbulence_wind", "speed", default=15 * 0.514444,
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
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml") if p.stem != "nightly")


ADVISORY_PARAM = Param("advisory", "flag", default=False,
                       doc="a target missed is reported but does not fail the run")


def load_profile(name_or_path: str) -> Profile:
    """Load trajectories/NAME.toml (or a path), validating every table and maneuver."""
    from harness.flight.maneuvers import MANEUVERS

    path = _resolve(name_or_path, PROFILE_DIR, "profile")
    data = _read_toml(path)
    where = str(path)
    _check_top(data, {"name", "description", "aircraft", "settings", "start", "environment",
                      "gnss", "maneuver"}, where)
    for key in ("name", "description", "aircraft"):
        if not isinstance(data.get(key), str):
            raise ValueError(f"{where}: key '{key}' is required and must be a string")
    settings = parse_params(_table(data, "settings", where, required=False), PROFILE_SETTINGS,
                            f"{where} [settings]")
    if settings["truth_rate"] <= 0 or settings["sim_substeps"] < 1:
        raise ValueError(f"{where} [settings]: truth_rate_hz must be > 0 and sim_substeps >= 1")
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
