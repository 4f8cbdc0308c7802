"""The JSBSim boundary: loading a model cleanly, setting inputs, reading the state in SI.

This is the only module of the harness that imports jsbsim or sees feet, slugs, pounds and
property strings. Everything it returns is SI in the frames of harness.conventions.

Some shipped JSBSim models write CSV files into the working directory and open UDP/TCP
sockets (``<output>`` and ``<input>`` elements in the aircraft file). The model is
therefore loaded from a sanitised copy in a private temporary folder with those elements
removed, and the folder is deleted as soon as the model is loaded.
"""
from __future__ import annotations

import contextlib
import io
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.conventions import FT_TO_M, PSF_TO_PA, SLUG_TO_KG, LBF_TO_N, KT_TO_M_S

import jsbsim  # noqa: E402  (the only import of jsbsim in the harness)

JSBSIM_ROOT = Path(jsbsim.__file__).parent
from harness.flight.jsbsim_models import available_models  # noqa: E402,F401  (re-exported)

_STRIPPED_TAGS = ("output", "input")


class TrimError(RuntimeError):
    """JSBSim could not trim the aircraft at the requested condition."""


def _sanitise(xml_path: Path) -> None:
    """Remove top-level <output>/<input> elements (files and sockets) in place."""
    tree = ET.parse(xml_path)
    root = tree.getroot()
    for child in list(root):
        if child.tag in _STRIPPED_TAGS:
            root.remove(child)
    tree.write(xml_path, encoding="utf-8", xml_declaration=True)


@contextlib.contextmanager
def _quiet_stdout():
    """Silence JSBSim's banner and load chatter (it prints through C++ stdout)."""
    try:
        fd = os.dup(1)
    except OSError:  # no real stdout (e.g. embedded); nothing to silence
        yield
        return
    with open(os.devnull, "w") as devnull:
        try:
            os.dup2(devnull.fileno(), 1)
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


def load_fdm(model: str, dt_s: float) -> "jsbsim.FGFDMExec":
    """Create an FGFDMExec with ``model`` loaded from a sanitised private copy."""
    if model not in available_models():
        raise ValueError(
            f"JSBSim model {model!r} not found; installed models: {', '.join(available_models())}"
        )
    with tempfile.TemporaryDirectory(prefix="harness-jsbsim-") as tmp:
        tmp_path = Path(tmp)
        shutil.copytree(JSBSIM_ROOT / "aircraft" / model, tmp_path / "aircraft" / model)
        _sanitise(tmp_path / "aircraft" / model / f"{model}.xml")
        with _quiet_stdout(), contextlib.redirect_stdout(io.StringIO()):
            fdm = jsbsim.FGFDMExec(str(tmp_path), None)
            fdm.set_debug_level(0)
            fdm.set_aircraft_path("aircraft")
            fdm.set_engine_path(str(JSBSIM_ROOT / "engine"))
            fdm.set_systems_path(str(JSBSIM_ROOT / "systems"))
            ok = fdm.load_model(model)
        if not ok:
            raise ValueError(f"JSBSim failed to load model {model!r}")
        fdm.set_dt(dt_s)
    return fdm


# Properties recorded every truth sample, in this order. Units are converted in `read`.
RECORD_PROPS = (
    "position/ecef-x-ft", "position/ecef-y-ft", "position/ecef-z-ft",
    "velocities/ecef-x-fps", "velocities/ecef-y-fps", "velocities/ecef-z-fps",
    "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
    "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
    "velocities/pi-rad_sec", "velocities/qi-rad_sec", "velocities/ri-rad_sec",
    "accelerations/pidot-rad_sec2", "accelerations/qidot-rad_sec2", "accelerations/ridot-rad_sec2",
    "forces/fbx-total-lbs", "forces/fby-total-lbs", "forces/fbz-total-lbs",
    "inertia/mass-slugs",
    "velocities/vtrue-fps", "velocities/vc-fps", "aero/alpha-rad", "aero/beta-rad",
    "atmosphere/P-psf", "atmosphere/pressure-altitude", "velocities/mach",
    "atmosphere/total-wind-north-fps", "atmosphere/total-wind-east-fps",
    "atmosphere/total-wind-down-fps",
    "fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm",
    "fcs/throttle-cmd-norm", "fcs/elevator-pos-rad", "fcs/left-aileron-pos-rad",
    "fcs/rudder-pos-rad", "gear/wow", "position/h-agl-ft",
    "position/lat-geod-rad", "position/long-gc-rad", "position/geod-alt-ft",
)
# Multiplier taking each recorded property to SI.
RECORD_SCALE = np.array(
    [FT_TO_M] * 9 + [1.0] * 3 + [1.0] * 3 + [1.0] * 3 + [LBF_TO_N] * 3 + [SLUG_TO_KG]
    + [FT_TO_M, FT_TO_M, 1.0, 1.0, PSF_TO_PA, FT_TO_M, 1.0]
    + [FT_TO_M] * 3 + [1.0] * 7 + [1.0, FT_TO_M]
    + [1.0, 1.0, FT_TO_M]
)
if RECORD_SCALE.size != len(RECORD_PROPS):  # a programming error, caught at import
    raise RuntimeError("RECORD_SCALE and RECORD_PROPS disagree")
REC = {name: i for i, name in enumerate(RECORD_PROPS)}

# Properties read at every JSBSim step (the high internal rate) in the "integrated" truth
# mode: inertial body rate and total non-gravitational force, from which the IMU increments
# are integrated (harness.flight.truth.HighRateIntegrator). Only these six are read per step
# so the cost stays JSBSim's own.
HIGH_RATE_PROPS = (
    "velocities/pi-rad_sec", "velocities/qi-rad_sec", "velocities/ri-rad_sec",
    "forces/fbx-total-lbs", "forces/fby-total-lbs", "forces/fbz-total-lbs",
)
HIGH_RATE_SCALE = np.array([1.0] * 3 + [LBF_TO_N] * 3)


# JSBSim integrators (FGPropagate: 1 rectangular Euler, 2 trapezoidal, 3 Adams-Bashforth 2,
# 4 AB3, 5 AB4, ...). Second-order attitude integration: JSBSim's default for rotation is
# rectangular Euler, which makes the attitude lag the recorded body rate by half a step.
INTEGRATORS = {
    "simulation/integrator/rate/rotational": 3,
    "simulation/integrator/position/rotational": 3,
}
# For the "integrated" truth (JSBSim at >= 1 kHz, increments integrated from its rates):
# the attitude by Buss's augmented second-order quaternion method (7), rates by AB2 (3) as
# in the inverted mode, position by AB3 (4). Measured on the acceptance flight (c172x,
# 1 kHz, 200 Hz ideal IMU): with the AB2 attitude JSBSim's attitude drifts 3.6e-7 rad in
# 600 s from its integrated body rate, with Buss2 about 1e-7 rad. AB3 on the rates was
# tried and rejected: it makes the gear contact chatter at 1 kHz (0.05 m/s on the runway
# against 0.003 m/s with AB2).
INTEGRATORS_HIGH_ORDER = {
    "simulation/integrator/rate/rotational": 3,
    "simulation/integrator/position/rotational": 7,
    "simulation/integrator/rate/translational": 3,
    "simulation/integrator/position/translational": 4,
}


@dataclass
class StartCondition:
    """Initial condition in SI. ``on_ground`` starts at rest on a runway."""

    lat_rad: float
    lon_rad: float
    alt_m: float
    heading_rad: float
    cas_m_s: float
    on_ground: bool
    terrain_alt_m: float = 0.0
    flaps_norm: float = 0.0


class JsbsimAircraft:
    """One JSBSim flight: inputs in normalised control units, state out in SI."""

    def __init__(self, model: str, dt_s: float, integrators: dict | None = None):
        self.model = model
        self.dt_s = dt_s
        self.integrators = dict(INTEGRATORS if integrators is None else integrators)
        self.fdm = load_fdm(model, dt_s)
        pm = self.fdm.get_property_manager()
        nodes = []
        for name in RECORD_PROPS:
            node = pm.get_node(name, False)
            if node is None:
                raise ValueError(f"JSBSim model {model!r} has no property {name!r}")
            nodes.append(node)
        self._getters = [n.get_double_value for n in nodes]
        self.high_rate_getters = [pm.get_node(name, False).get_double_value
                                  for name in HIGH_RATE_PROPS]
        self._setters = {}
        for name in ("fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm",
                     "fcs/throttle-cmd-norm"):
            self._setters[name] = pm.get_node(name, False).set_double_value
        # JSBSim has no "propulsion/num-engines" property: count the engine nodes (a default of
        # one left the second engine of the twins at idle, a thrust asymmetry on the runway).
        self._n_engines = 0
        while pm.get_node(f"propulsion/engine[{self._n_engines}]/thrust-lbs", False) is not None:
            self._n_engines += 1
        self._n_engines = max(self._n_engines, 1)
        steer = pm.get_node("fcs/steer-cmd-norm", False)
        self._steer = steer.set_double_value if steer is not None else None
        # Per-tick inputs and reads through cached nodes, not a property path lookup each
        # control tick (fdm[name] = v creates a missing node, so create=True here as well).
        self._throttles = [pm.get_node(f"fcs/throttle-cmd-norm[{i}]", True).set_double_value
                           for i in range(self._n_engines)]
        self._qbar = pm.get_node("aero/qbar-psf", False).get_double_value

    def _prop(self, name: str, default: float | None = None) -> float:
        try:
            return float(self.fdm[name])
        except KeyError:
            if default is None:
                raise
            return default

    # ---------------------------------------------------------------- set-up
    def set_environment(self, wind_n_m_s: float, wind_e_m_s: float, wind_d_m_s: float,
                        turbulence_severity: int, turbulence_seed: int,
                        turbulence_wind_m_s: float) -> None:
        """Steady NED wind and JSBSim's Milspec/Tustin Dryden turbulence (severity 0 = off)."""
        f = self.fdm
        f["atmosphere/wind-north-fps"] = wind_n_m_s / FT_TO_M
        f["atmosphere/wind-east-fps"] = wind_e_m_s / FT_TO_M
        f["atmosphere/wind-down-fps"] = wind_d_m_s / FT_TO_M
        f["atmosphere/randomseed"] = int(turbulence_seed)
        if turbulence_severity > 0:
            f["atmosphere/turb-type"] = 4  # Tustin (Dryden with Tustin discretisation)
            f["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = (
                turbulence_wind_m_s / FT_TO_M)
            f["atmosphere/turbulence/milspec/severity"] = int(turbulence_severity)
        else:
            f["atmosphere/turb-type"] = 0

    def initialise(self, start: StartCondition) -> None:
        """Apply the initial condition, start the engines and (airborne) trim."""
        f = self.fdm
        # Second-order attitude integration (JSBSim's default for rotation is rectangular
        # Euler, which makes the attitude lag the recorded body rate by half a step).
        for prop, value in self.integrators.items():
            f[prop] = value
        f["ic/lat-geod-rad"] = start.lat_rad
        f["ic/long-gc-rad"] = start.lon_rad
        f["ic/psi-true-rad"] = start.heading_rad
        f["ic/terrain-elevation-ft"] = start.terrain_alt_m / FT_TO_M
        if start.on_ground:
            f["ic/vc-kts"] = 0.0
            f["ic/h-agl-ft"] = 0.0
        else:
            f["ic/h-sl-ft"] = start.alt_m / FT_TO_M
            f["ic/vc-kts"] = start.cas_m_s / KT_TO_M_S
            f["ic/gamma-deg"] = 0.0
        with _quiet_stdout():
            if not f.run_ic():
                raise ValueError(f"JSBSim rejected the initial condition {start}")
        f["fcs/flap-cmd-norm"] = start.flaps_norm
        # Piston engines need mixture and magnetos; jets have neither property.
        for name, value in [(f"fcs/mixture-cmd-norm[{i}]", 1.0) for i in range(self._n_engines)] \
                + [("propulsion/magneto_cmd", 3.0)]:
            with contextlib.suppress(KeyError):
                f[name] = value
        f["propulsion/set-running"] = -1
        f["gear/gear-cmd-norm"] = 1.0 if start.on_ground else self._prop("gear/gear-cmd-norm", 0.0)
        if start.on_ground:
            f["fcs/throttle-cmd-norm"] = 0.0
            self.set_brakes(1.0)
        else:
            f["fcs/throttle-cmd-norm"] = 0.6
            self.trim()

    def trim(self) -> None:
        """JSBSim's steady-level trim; raises TrimError naming the condition on failure."""
        f = self.fdm
        for _ in range(2):
            f.run()
        try:
            with _quiet_stdout():
                f["simulation/do_simple_trim"] = 1
        except Exception as exc:  # jsbsim raises its own TrimFailureError (a RuntimeError)
            raise TrimError(
                f"JSBSim could not trim {self.model} at {self._prop('position/h-sl-ft') * FT_TO_M:.0f} m, "
                f"{self._prop('velocities/vc-kts'):.0f} kt CAS: {exc}") from exc

    def set_brakes(self, value: float) -> None:
        if value == getattr(self, "_brakes", None):
            return
        self._brakes = value
        for name in ("fcs/left-brake-cmd-norm", "fcs/right-brake-cmd-norm",
                     "fcs/center-brake-cmd-norm"):
            with contextlib.suppress(KeyError):
                self.fdm[name] = value

    def set_brakes_lr(self, left: float, right: float) -> None:
        """Differential braking (steering on the runway before the rudder bites)."""
        self._brakes = None
        for name, v in (("fcs/left-brake-cmd-norm", left), ("fcs/right-brake-cmd-norm", right)):
            with contextlib.suppress(KeyError):
                self.fdm[name] = v

    def set_gear(self, down: bool) -> None:
        self.fdm["gear/gear-cmd-norm"] = 1.0 if down else 0.0

    def set_flaps(self, value: float) -> None:
        self.fdm["fcs/flap-cmd-norm"] = value

    # ---------------------------------------------------------------- stepping
    def set_controls(self, elevator: float, aileron: float, rudder: float, throttle: float) -> None:
        s = self._setters
        s["fcs/elevator-cmd-norm"](elevator)
        s["fcs/aileron-cmd-norm"](aileron)
        s["fcs/rudder-cmd-norm"](rudder)
        if self._steer is not None:
            # Nose-wheel steering follows the pedals: JSBSim's positive steer-cmd turns right,
            # its positive rudder-cmd yaws left (measured on the 737 at 9 kt: +0.2 steer gives
            # +3 deg/s yaw rate), hence the minus sign.
            self._steer(-rudder)
        for set_throttle in self._throttles:
            set_throttle(throttle)

    def step(self) -> None:
        self.fdm.run()

    def read_raw(self, out: np.ndarray) -> None:
        """Fill ``out`` (len(RECORD_PROPS),) with the current state in JSBSim's units;
        multiply by RECORD_SCALE to get SI (done once per array, not per sample)."""
        out[:] = [g() for g in self._getters]

    def engine_rpm(self) -> float:
        """Shaft speed of engine 0 in rev/min (piston: engine-rpm; turbine: the propeller or
        N2 spool is not one property, so 0 for models without engine-rpm)."""
        return self._prop("propulsion/engine[0]/engine-rpm", 0.0)

    def pitch_trim(self) -> float:
        return self._prop("fcs/pitch-trim-cmd-norm", 0.0)

    def roll_trim(self) -> float:
        return self._prop("fcs/roll-trim-cmd-norm", 0.0)

    def yaw_trim(self) -> float:
        return self._prop("fcs/yaw-trim-cmd-norm", 0.0)

    def throttle(self) -> float:
        return self._prop("fcs/throttle-cmd-norm", 0.0)

    def qbar_pa(self) -> float:
        return self._qbar() * PSF_TO_PA
