"""Vehicles for recorded data: where the sensors sit and how the IMU is mounted.

A vehicle TOML is not tied to a JSBSim model (a car, a handheld logger, a drone). It needs
only the sensor geometry::

    name = "handheld"
    kind = "handheld"                        # car | handheld | drone | aircraft | other
    description = "..."                      # optional
    [sensors]
    imu_lever_arm_b_m = [0.0, 0.0, 0.0]      # IMU from the body origin, body axes (x fwd, y right, z down)
    gnss_antenna_b_m = [0.0, 0.0, -0.10]     # antenna from the body origin
    imu_mounting_rpy_deg = [180.0, 0.0, -90.0]   # optional: sensor-to-body rotation
    [constraints]                            # optional; kind "car" only (harness.nav.constraints)
    nhc_sigma_m_s = 0.1                      # non-holonomic constraint noise (lateral, vertical)
    wheel_contact_b_m = [-1.2, 0.0, 0.5]     # where it holds (rear axle on the road), body axes

``imu_mounting_rpy_*`` are the 3-2-1 Euler angles (roll, pitch, yaw) of the sensor axes s
relative to the body axes b, so that ``v_b = C_bs @ v_s`` with ``C_bs = euler_to_dcm(roll,
pitch, yaw)`` (the same convention as ``C_nb`` from the body Euler angles). The importers
apply it once, so ImuSamples are always in body axes.

Every aircraft/*.toml is a valid vehicle (kind "aircraft", identity mounting): its
[sensors] table is read here and every other table is left to ``harness.config``.
The :class:`Vehicle` carries ``imu_lever_arm_b_m`` and ``gnss_antenna_b_m`` under the same
names as ``AircraftConfig``, so the navigation takes either.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.units import Param, Range, parse_params

KINDS = ("car", "handheld", "drone", "aircraft", "other")
#: the kinds that roll on wheels: the non-holonomic constraint applies to them
WHEELED_KINDS = ("car",)
REPO_ROOT = Path(__file__).resolve().parents[1]
VEHICLE_DIRS = (REPO_ROOT / "vehicles", REPO_ROOT / "aircraft")
_SENSORS = [
    Param("imu_lever_arm_b", "vector_length", default=[0.0, 0.0, 0.0],
          doc="IMU location from the body origin in body axes"),
    Param("gnss_antenna_b", "vector_length", default=[0.0, 0.0, 0.0],
          doc="GNSS antenna location from the body origin in body axes"),
]
_MOUNT_KEYS = {"imu_mounting_rpy_deg": math.pi / 180.0, "imu_mounting_rpy_rad": 1.0}


@dataclass(frozen=True)
class Vehicle:
    """The sensor geometry the navigation needs (SI)."""

    name: str
    kind: str
    path: str
    imu_lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gnss_antenna_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    imu_mounting_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    description: str = ""
    #: non-holonomic constraint (harness.nav.constraints): its 1-sigma and the point where
    #: the lateral and vertical velocity vanish (default: the body origin); None: no NHC
    nhc_sigma_m_s: float | None = None
    wheel_contact_b_m: tuple[float, float, float] | None = None

    @property
    def C_bs(self) -> np.ndarray:
        """Sensor-to-body rotation: v_b = C_bs @ v_s."""
        from harness.frames import euler_to_dcm

        return np.asarray(euler_to_dcm(*self.imu_mounting_rpy_rad), dtype=float)

    def to_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "path": self.path,
                "description": self.description,
                "imu_lever_arm_b_m": list(self.imu_lever_arm_b_m),
                "gnss_antenna_b_m": list(self.gnss_antenna_b_m),
                "imu_mounting_rpy_deg": [math.degrees(a) for a in self.imu_mounting_rpy_rad]}


def default_vehicle() -> Vehicle:
    """Sensors at the body origin, IMU axes = body axes (what a bare CSV implies)."""
    return Vehicle("default", "other", "")


def _resolve(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ValueError(f"--vehicle: file {p} does not exist")
        return p
    for d in VEHICLE_DIRS:
        if (d / f"{name_or_path}.toml").is_file():
            return d / f"{name_or_path}.toml"
    names = sorted({q.stem for d in VEHICLE_DIRS for q in d.glob("*.toml")})
    raise ValueError(f"--vehicle: unknown vehicle {name_or_path!r}; available: {', '.join(names)}")


def _mounting(table: dict, where: str) -> tuple[float, float, float]:
    keys = [k for k in _MOUNT_KEYS if k in table]
    if len(keys) > 1:
        raise ValueError(f"{where}: give only one of {', '.join(keys)}")
    if not keys:
        return (0.0, 0.0, 0.0)
    v = table[keys[0]]
    if not (isinstance(v, list) and len(v) == 3 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
        raise ValueError(f"{where}: key '{keys[0]}' must be a list of 3 numbers "
                         f"(roll, pitch, yaw), got {v!r}")
    return tuple(float(x) * _MOUNT_KEYS[keys[0]] for x in v)


def load_vehicle(name_or_path: str) -> Vehicle:
    """A vehicle TOML (or an aircraft TOML) by path or by name in vehicles/ or aircraft/."""
    path = _resolve(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from exc
    where = str(path)
    name = data.get("name", path.stem)
    if not isinstance(name, str):
        raise ValueError(f"{where}: key 'name' must be a string, got {name!r}")
    kind = data.get("kind", "aircraft" if "jsbsim_model" in data else None)
    if kind not in KINDS:
        raise ValueError(f"{where}: key 'kind' = {kind!r}; expected one of {', '.join(KINDS)}")
    sensors = data.get("sensors", {})
    if not isinstance(sensors, dict):
        raise ValueError(f"{where}: 'sensors' must be a table")
    mount = _mounting(sensors, f"{where} [sensors]")
    rest = {k: v for k, v in sensors.items() if k not in _MOUNT_KEYS}
    vals = parse_params(rest, _SENSORS, f"{where} [sensors]")
    nhc = _constraints(data, kind, where)
    return Vehicle(name=name, kind=kind, path=where,
                   imu_lever_arm_b_m=tuple(vals["imu_lever_arm_b"]),
                   gnss_antenna_b_m=tuple(vals["gnss_antenna_b"]),
                   imu_mounting_rpy_rad=mount, description=str(data.get("description", "")),
                   **nhc)


_CONSTRAINTS = [
    Param("nhc_sigma", "speed", range=Range(1e-4, 10.0),
          doc="non-holonomic constraint 1-sigma (lateral and vertical velocity)"),
    Param("wheel_contact_b", "vector_length", doc="point where the NHC holds, body axes"),
]


def _constraints(data: dict, kind: str, where: str) -> dict:
    """The optional [constraints] table: NHC noise and point (wheeled kinds only)."""
    table = data.get("constraints")
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise ValueError(f"{where}: 'constraints' must be a table")
    if kind not in WHEELED_KINDS:
        raise ValueError(f"{where} [constraints]: the non-holonomic constraint applies to "
                         f"kind {' or '.join(WHEELED_KINDS)}, not {kind!r}")
    vals = parse_params(table, _CONSTRAINTS, f"{where} [constraints]")
    contact = vals["wheel_contact_b"]
    return {"nhc_sigma_m_s": vals["nhc_sigma"],
            "wheel_contact_b_m": None if contact is None else tuple(contact)}
