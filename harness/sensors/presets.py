"""IMU class specifications: TOML presets in datasheet units -> :class:`ImuSpec` in SI.

A spec is what a *class* of sensor promises (1-sigma values and noise densities); it is also
what the navigation filter believes. One actual sensor is drawn from it with
:func:`harness.sensors.imu.draw`.

File format (``harness/sensors/presets/*.toml`` or any user file): flat keys, each physical
quantity written exactly once with its unit in the key, e.g. ``gyro_bias_deg_h = 1.0`` or
``gyro_bias_rad_s = 5e-6``. Every quantity of :data:`QUANTITIES` is required (write 0 for
"none", ``inf`` for an unlimited range). Text keys: ``name``, ``description``, ``grade``,
``reference``. Unknown keys, negative values, a quantity given twice or missing raise
ValueError naming the file and the key.

Definitions (IEEE Std 952-1997 Annex C; Groves 2nd ed. §4.4):
- ``*_bias``: 1-sigma turn-on bias (bias repeatability), constant during a run.
- ``arw`` / ``vrw``: white rate / specific-force noise as a root-PSD (angle / velocity random
  walk), Allan deviation N / sqrt(tau).
- ``*_bias_instability``: the flat floor of the Allan deviation as datasheets quote it
  ("in-run bias stability"), the flicker floor of IEEE Std 952/1293: a flicker (1/f) rate
  noise of PSD S(f) = B^2 / (2 pi f) has the flat Allan deviation B sqrt(2 ln 2 / pi) =
  0.664 B, so the spec value is 0.664 B (B the flicker coefficient, :data:`FLICKER_FLOOR`).
  Emulated by :func:`bias_model` as a sum of Gauss-Markov processes whose Allan curve is flat
  at this value; the filter's bias Q and P0 come from the same function.
- ``*_bias_corr_time``: the shortest correlation time of that sum; the Allan floor holds
  (within 10 %) from about 2.6 to 120 times it (:func:`bias_model`).
- ``*_rrw``: bias random walk (gyro rate random walk K, Allan deviation K sqrt(tau / 3)).
- ``*_scale_factor``, ``*_misalignment``: 1-sigma of each diagonal / off-diagonal element
  of M - I. ``gyro_g_sensitivity``: 1-sigma of each element of G_g.
- ``*_range``: saturation limit of the rate / specific force on each axis.
- ``*_quant``: quantum (LSB) of the delta-angle / delta-velocity output.

Optional keys (:data:`OPTIONAL_QUANTITIES`, 0 = off, the default of every shipped class):
- ``*_bias_temp_coeff``: 1-sigma per axis of the residual (after calibration) bias
  temperature coefficient; the bias drifts by coeff x (T(t) - T(0)), T the sensor
  temperature: a warm-up ``temp_warmup_rise_degc`` (1 - exp(-t / ``temp_warmup_time``))
  plus the truth's air-temperature change if the truth has ``air_temperature_degc``.
- ``accel_vibration_rectification``: 1-sigma per axis of the vibration rectification
  coefficient (ug/g^2): a bias along the axis of k x the mean-square vibration on it.
  The scale factor, misalignment and gyro g-sensitivity are the required keys above.
- ``internal_rate_hz`` and a table ``[anti_alias]`` with ``kind`` ("butterworth" or
  "cic"), ``order`` and ``cutoff_hz``: the sensor's internal sampling rate and its
  anti-alias / decimation filter (harness/sensors/antialias.py, docs/sensors.md). Off
  when the table is absent (internal_rate_hz alone changes nothing: without a filter the
  output increments are the truth's integrals whatever the internal rate).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path

import numpy as np

from harness.conventions import DEG_TO_RAD, G0_M_S2

PRESET_DIR = Path(__file__).with_name("presets")
#: The paper's five classes, best first.
CLASS_NAMES = ("nautical", "aircraft", "intermediate", "tactical", "automotive")

_DEG_H = DEG_TO_RAD / 3600.0  # 1 deg/h in rad/s
_ARCSEC = DEG_TO_RAD / 3600.0
_UG = 1e-6 * G0_M_S2
_MG = 1e-3 * G0_M_S2
_ANG_RATE = {"rad_s": 1.0, "deg_s": DEG_TO_RAD, "deg_h": _DEG_H}
_ACCEL = {"m_s2": 1.0, "mg": _MG, "ug": _UG}
_TIME = {"s": 1.0, "min": 60.0, "h": 3600.0}
_RATIO = {"ppm": 1e-6, "percent": 1e-2}
_ANGLE = {"rad": 1.0, "mrad": 1e-3, "deg": DEG_TO_RAD, "arcsec": _ARCSEC}

#: quantity -> (ImuSpec field, {unit suffix: factor to SI})
QUANTITIES: dict[str, tuple[str, dict[str, float]]] = {
    "gyro_bias": ("gyro_bias_rad_s", _ANG_RATE),
    # 1 deg/sqrt(h) = (pi/180) / 60 rad/sqrt(s); 1 deg/s/sqrt(Hz) = pi/180 rad/s/sqrt(Hz)
    "arw": ("arw_rad_s_rt_hz", {"rad_s_rt_hz": 1.0, "deg_rt_h": DEG_TO_RAD / 60.0,
                                "deg_s_rt_hz": DEG_TO_RAD, "deg_h_rt_hz": _DEG_H}),
    "gyro_bias_instability": ("gyro_bias_instability_rad_s", _ANG_RATE),
    "gyro_bias_corr_time": ("gyro_bias_corr_time_s", _TIME),
    # 1 deg/h/sqrt(h) = (pi/180/3600) / 60 rad/s/sqrt(s)
    "gyro_rrw": ("gyro_rrw_rad_s_rt_s", {"rad_s_rt_s": 1.0, "deg_h_rt_h": _DEG_H / 60.0}),
    "gyro_scale_factor": ("gyro_scale_factor", _RATIO),
    "gyro_misalignment": ("gyro_misalignment_rad", _ANGLE),
    "gyro_g_sensitivity": ("gyro_g_sensitivity_rad_s_per_m_s2",
                           {"rad_s_m_s2": 1.0, "deg_h_g": _DEG_H / G0_M_S2,
                            "deg_s_g": DEG_TO_RAD / G0_M_S2}),
    "gyro_range": ("gyro_range_rad_s", {"rad_s": 1.0, "deg_s": DEG_TO_RAD}),
    "gyro_quant": ("gyro_quant_rad", {"rad": 1.0, "urad": 1e-6, "deg": DEG_TO_RAD}),
    "accel_bias": ("accel_bias_m_s2", _ACCEL),
    # 1 m/s/sqrt(h) = 1/60 m/s^2/sqrt(Hz); 1 ug/sqrt(Hz) = 9.80665e-6 m/s^2/sqrt(Hz)
    "vrw": ("vrw_m_s2_rt_hz", {"m_s2_rt_hz": 1.0, "m_s_rt_h": 1.0 / 60.0,
                               "ug_rt_hz": _UG, "mg_rt_hz": _MG}),
    "accel_bias_instability": ("accel_bias_instability_m_s2", _ACCEL),
    "accel_bias_corr_time": ("accel_bias_corr_time_s", _TIME),
    # 1 ug/sqrt(h) = 9.80665e-6 / 60 m/s^2/sqrt(s)
    "accel_rrw": ("accel_rrw_m_s2_rt_s", {"m_s2_rt_s": 1.0, "ug_rt_h": _UG / 60.0,
                                          "mg_rt_h": _MG / 60.0}),
    "accel_scale_factor": ("accel_scale_factor", _RATIO),
    "accel_misalignment": ("accel_misalignment_rad", _ANGLE),
    "accel_range": ("accel_range_m_s2", {"m_s2": 1.0, "g": G0_M_S2}),
    "accel_quant": ("accel_quant_m_s", {"m_s": 1.0, "mm_s": 1e-3}),
}
#: Optional quantities (default 0 = off): errors real sensors have that datasheets often
#: omit. quantity -> (ImuSpec field, {unit suffix: factor to SI}). 1 ug/g^2 =
#: 9.80665e-6 m/s^2 per (9.80665 m/s^2)^2 = 1e-6 / 9.80665 s^2/m.
OPTIONAL_QUANTITIES: dict[str, tuple[str, dict[str, float]]] = {
    "gyro_bias_temp_coeff": ("gyro_bias_temp_coeff_rad_s_per_degc",
                             {"rad_s_per_degc": 1.0, "deg_h_per_degc": _DEG_H,
                              "deg_s_per_degc": DEG_TO_RAD}),
    "accel_bias_temp_coeff": ("accel_bias_temp_coeff_m_s2_per_degc",
                              {"m_s2_per_degc": 1.0, "ug_per_degc": _UG, "mg_per_degc": _MG}),
    "temp_warmup_rise": ("temp_warmup_rise_degc", {"degc": 1.0}),
    "temp_warmup_time": ("temp_warmup_time_s", _TIME),
    "accel_vibration_rectification": ("accel_vibration_rectification_s2_m",
                                      {"s2_m": 1.0, "ug_g2": 1e-6 / G0_M_S2,
                                       "mg_g2": 1e-3 / G0_M_S2}),
    # 0 = the truth rate (used only with an [anti_alias] filter)
    "internal_rate": ("internal_rate_hz", {"hz": 1.0}),
}
QUANTITIES = {**QUANTITIES, **OPTIONAL_QUANTITIES}
TEXT_KEYS = ("name", "description", "grade", "reference")
#: the optional anti-alias filter table (harness/sensors/antialias.py)
ANTI_ALIAS_TABLE = "anti_alias"
_MUST_BE_POSITIVE = ("gyro_bias_corr_time", "accel_bias_corr_time",
                     "gyro_range", "accel_range", "temp_warmup_time")
_MAY_BE_INF = ("gyro_range", "accel_range")


@dataclass(frozen=True)
class ImuSpec:
    """An IMU class in SI: 1-sigma error values and noise densities (what the filter believes).

    All values are per axis and the same for the three axes. Units are in the field names:
    ``_rad_s_rt_hz`` is rad/s/sqrt(Hz) (= rad/sqrt(s)), ``_m_s2_rt_hz`` m/s^2/sqrt(Hz),
    ``_rt_s`` per sqrt(second). Ranges may be ``inf``; quanta 0 mean no quantization.
    """

    name: str
    gyro_bias_rad_s: float
    arw_rad_s_rt_hz: float
    gyro_bias_instability_rad_s: float
    gyro_bias_corr_time_s: float
    gyro_rrw_rad_s_rt_s: float
    gyro_scale_factor: float
    gyro_misalignment_rad: float
    gyro_g_sensitivity_rad_s_per_m_s2: float
    gyro_range_rad_s: float
    gyro_quant_rad: float
    accel_bias_m_s2: float
    vrw_m_s2_rt_hz: float
    accel_bias_instability_m_s2: float
    accel_bias_corr_time_s: float
    accel_rrw_m_s2_rt_s: float
    accel_scale_factor: float
    accel_misalignment_rad: float
    accel_range_m_s2: float
    accel_quant_m_s: float
    # optional (OPTIONAL_QUANTITIES; 0 = off): see the module docstring
    gyro_bias_temp_coeff_rad_s_per_degc: float = 0.0
    accel_bias_temp_coeff_m_s2_per_degc: float = 0.0
    temp_warmup_rise_degc: float = 0.0
    temp_warmup_time_s: float = 600.0
    accel_vibration_rectification_s2_m: float = 0.0
    #: internal sampling rate (0 = the truth rate) and the anti-alias filter applied
    #: there ("none" = off, the default; see harness/sensors/antialias.py)
    internal_rate_hz: float = 0.0
    anti_alias_kind: str = "none"
    anti_alias_order: int = 0
    anti_alias_cutoff_hz: float = 0.0
    description: str = ""
    grade: str = ""
    reference: str = ""
    source: str = ""

    def describe(self) -> dict[str, float | str]:
        """Key numbers in datasheet units (for ``harness list imu``)."""
        return {
            "name": self.name,
            "grade": self.grade,
            "gyro_bias_deg_h": self.gyro_bias_rad_s / _DEG_H,
            "arw_deg_rt_h": self.arw_rad_s_rt_hz / (DEG_TO_RAD / 60.0),
            "accel_bias_mg": self.accel_bias_m_s2 / _MG,
            "vrw_m_s_rt_h": self.vrw_m_s2_rt_hz * 60.0,
        }

    def summary(self) -> str:
        """One line: name, grade and the four key numbers."""
        d = self.describe()
        return (f"{self.name:<14s} {self.grade:<13s} gyro bias {d['gyro_bias_deg_h']:9.3g} deg/h"
                f"  ARW {d['arw_deg_rt_h']:8.3g} deg/rt(h)  accel bias {d['accel_bias_mg']:8.3g} mg"
                f"  VRW {d['vrw_m_s_rt_h']:8.3g} m/s/rt(h)")


def _allowed_keys() -> str:
    parts = [f"{q}_<{'|'.join(units)}>" for q, (_, units) in QUANTITIES.items()]
    return ", ".join(list(TEXT_KEYS) + parts + [f"[{ANTI_ALIAS_TABLE}] (kind, order, cutoff_hz)"])


def _split_key(key: str) -> tuple[str, str] | None:
    """'gyro_bias_deg_h' -> ('gyro_bias', 'deg_h'); None for an unknown key."""
    best = None
    for q, (_, units) in QUANTITIES.items():
        if key.startswith(q + "_") and key[len(q) + 1:] in units:
            if best is None or len(q) > len(best[0]):  # longest quantity name wins
                best = (q, key[len(q) + 1:])
    return best


def _number(where: str, key: str, value, quantity: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: key '{key}' must be a number, got {value!r}")
    x = float(value)
    if math.isnan(x) or x < 0.0:
        raise ValueError(f"{where}: key '{key}' = {value!r} must be >= 0 (a 1-sigma value, "
                         f"density or limit); write a non-negative number")
    if math.isinf(x) and quantity not in _MAY_BE_INF:
        raise ValueError(f"{where}: key '{key}' must be finite, got {value!r}")
    if x == 0.0 and quantity in _MUST_BE_POSITIVE:
        hint = "use inf for no limit" if quantity in _MAY_BE_INF else "use any positive time"
        raise ValueError(f"{where}: key '{key}' must be > 0 ({hint})")
    return x


def spec_from_table(table: dict, where: str, default_name: str = "") -> ImuSpec:
    """Build an :class:`ImuSpec` from a parsed TOML table; ``where`` names the file in errors."""
    values: dict[str, float] = {}
    given: dict[str, str] = {}
    text = {"name": default_name, "description": "", "grade": "", "reference": ""}
    for key, value in table.items():
        if key == ANTI_ALIAS_TABLE:
            from harness.sensors.antialias import parse_anti_alias

            values.update(parse_anti_alias(value, where))
            continue
        if key in TEXT_KEYS:
            if not isinstance(value, str):
                raise ValueError(f"{where}: key '{key}' must be a string, got {value!r}")
            text[key] = value
            continue
        split = _split_key(key)
        if split is None:
            raise ValueError(f"{where}: unknown key '{key}'; allowed keys: {_allowed_keys()}")
        quantity, unit = split
        if quantity in given:
            raise ValueError(f"{where}: '{quantity}' given twice ('{given[quantity]}' and "
                             f"'{key}'); keep one")
        given[quantity] = key
        field_name, units = QUANTITIES[quantity]
        values[field_name] = _number(where, key, value, quantity) * units[unit]
    missing = [q for q in QUANTITIES if q not in given and q not in OPTIONAL_QUANTITIES]
    if missing:
        spell = "; ".join(f"{q}_<{'|'.join(QUANTITIES[q][1])}>" for q in missing)
        raise ValueError(f"{where}: missing key(s) {missing} (write 0 for none, inf for an "
                         f"unlimited range); spellings: {spell}")
    if not text["name"]:
        raise ValueError(f"{where}: key 'name' is missing or empty")
    return ImuSpec(**values, **text, source=where)


def preset_names() -> list[str]:
    """Names of the shipped presets: the five classes, ``ideal``, then sensors A-Z."""
    stems = sorted(p.stem for p in PRESET_DIR.glob("*.toml"))
    head = [n for n in CLASS_NAMES + ("ideal",) if n in stems]
    return head + [s for s in stems if s not in head]


def load_imu_spec(name_or_path: str | Path) -> ImuSpec:
    """Load a shipped preset by name (``"tactical"``, ``"hg1700ag58"``) or a user TOML file.

    A string containing a path separator or ending in ``.toml`` is read as a file.
    """
    if isinstance(name_or_path, ImuSpec):
        return name_or_path
    text = str(name_or_path)
    is_path = isinstance(name_or_path, Path) or text.endswith(".toml") or "/" in text
    path = Path(text) if is_path else PRESET_DIR / f"{text.lower()}.toml"
    if not path.is_file():
        if is_path:
            raise ValueError(f"IMU spec file '{path}' does not exist")
        raise ValueError(f"unknown IMU class or preset '{text}'; choose one of "
                         f"{preset_names()} or give the path of a TOML file")
    try:
        with path.open("rb") as fh:
            table = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    return spec_from_table(table, str(path), default_name=path.stem)


def list_imu_specs() -> list[ImuSpec]:
    """All shipped presets, in :func:`preset_names` order."""
    return [load_imu_spec(n) for n in preset_names()]


def spec_field_names() -> tuple[str, ...]:
    """Names of the numeric SI fields of :class:`ImuSpec`."""
    return tuple(f.name for f in fields(ImuSpec) if f.type in ("float", float))


def imu_table() -> str:
    """Text table of every shipped preset's key numbers (for ``harness list imu``)."""
    lines = [f"{'name':<14s} {'grade':<13s} key numbers (1-sigma bias, white-noise density)"]
    lines += [spec.summary() for spec in list_imu_specs()]
    return "\n".join(lines)


# ------------------------------------------------------------------ bias process model
#: Allan floor of flicker rate noise per unit flicker coefficient B: sqrt(2 ln 2 / pi)
#: (IEEE Std 952-1997 Annex C, C.4: sigma(tau) = B sqrt(2 ln 2 / pi) = 0.664 B).
FLICKER_FLOOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
#: Gauss-Markov components of the in-run bias and their spacing in correlation time
#: (half a decade): tau_k = T_c 10^(k/2), k = 0 .. N-1.
N_BIAS_COMPONENTS = 5
BIAS_TAU_SPACING = math.sqrt(10.0)


def gm_avar_shape(u):
    """Allan variance of a unit-variance first-order Gauss-Markov process at tau = u T.

    AVAR(tau) = s^2 / u^2 (2u - 3 + 4 exp(-u) - exp(-2u)),  u = tau / T
    (from its autocorrelation s^2 exp(-|t| / T); IEEE Std 952-1997 C.6).
    """
    u = np.asarray(u, dtype=float)
    return (2.0 * u - 3.0 + 4.0 * np.exp(-u) - np.exp(-2.0 * u)) / u**2


@lru_cache(maxsize=1)
def _flicker_sum_peak() -> float:
    """Peak Allan deviation of the GM sum with unit component variance, tau_0 = 1."""
    taus = np.logspace(-1.0, 0.5 * N_BIAS_COMPONENTS + 1.0, 4001)
    avar = sum(gm_avar_shape(taus / BIAS_TAU_SPACING**k) for k in range(N_BIAS_COMPONENTS))
    return float(np.sqrt(avar.max()))


@dataclass(frozen=True)
class BiasModel:
    """One sensor triad's bias processes (SI, per axis), derived from the spec only.

    bias(t) = turn-on (constant, N(0, turn_on_sigma)) + sum_k GM(sigma_k, tau_k) + random
    walk (rrw). ``floor`` is the spec's Allan floor; ``flicker_coefficient`` = floor / 0.664.
    For the filter: ``p0_sigma`` (turn-on and the stationary in-run part) and
    ``rw_psd``, the random-walk PSD of a bias state that follows the in-run process.
    """

    turn_on_sigma: float
    components: tuple[tuple[float, float], ...]  # (sigma_k, tau_k_s)
    rrw: float
    floor: float
    flicker_coefficient: float

    @property
    def stationary_sigma(self) -> float:
        """Standard deviation of the in-run GM sum: sqrt(sum sigma_k^2)."""
        return math.sqrt(sum(s * s for s, _ in self.components))

    @property
    def p0_sigma(self) -> float:
        """Initial 1-sigma of the filter's bias state: turn-on and in-run part together."""
        return math.hypot(self.turn_on_sigma, self.stationary_sigma)

    @property
    def p0_var(self) -> float:
        """Initial variance of the filter's bias state (p0_sigma squared, without the
        rounding of the square root)."""
        return self.turn_on_sigma**2 + sum(s * s for s, _ in self.components)

    @property
    def rw_psd(self) -> float:
        """Random-walk PSD for a filter bias state: sum 2 sigma_k^2 / tau_k + K^2.

        The in-run sum changes over an interval T by a variance
        sum 2 sigma_k^2 (1 - exp(-T / tau_k)) + K^2 T <= (sum 2 sigma_k^2 / tau_k + K^2) T
        (1 - exp(-x) <= x), with equality as T -> 0: a random walk of this PSD matches the
        bias's short-term growth exactly and bounds it at every longer horizon.
        """
        return sum(2.0 * s * s / t for s, t in self.components) + self.rrw**2

    def avar(self, taus):
        """Allan variance of the bias part alone (GM sum + K^2 tau / 3) at ``taus`` (s)."""
        total = sum(s * s * gm_avar_shape(taus / t) for s, t in self.components)
        return total + self.rrw**2 * taus / 3.0


def bias_model(spec: ImuSpec, sensor: str) -> BiasModel:
    """The spec -> bias-process mapping, the one place emulator and filter share.

    ``sensor`` is "gyro" or "accel". Flicker noise of coefficient B = floor / 0.664 has,
    in a band of frequencies [f, r f], the variance (B^2 / 2 pi) ln r (the integral of
    B^2 / (2 pi f)); N = 5 GM processes half a decade apart (r = sqrt(10)) each carry that
    variance (equal shares), then all are scaled by one factor so that the peak of their
    summed Allan deviation equals the floor exactly: five bands alone reach 0.68 of the
    floor, the rest being flicker power outside them, so each component carries
    (floor / peak_unit)^2 with peak_unit = 1.049 the summed peak of unit variances
    (computed here, not fitted). The summed curve stays within 10 % of the floor for tau
    from 2.6 to 120 T_c (T_c = ``*_bias_corr_time``); with white noise and the random
    walk added it is within 16 % of the datasheet curve N^2/tau + floor^2 + K^2 tau/3 for
    every shipped class from 1.7 T_c on. Consequences for the filter: the stationary in-run
    sigma is 2.13 x the floor and ``rw_psd`` is 2.69 floor^2 / T_c (+ K^2).
    """
    if sensor not in ("gyro", "accel"):
        raise ValueError(f"bias_model: sensor = {sensor!r}; expected 'gyro' or 'accel'")
    if sensor == "gyro":
        turn_on, floor = spec.gyro_bias_rad_s, spec.gyro_bias_instability_rad_s
        t_c, rrw = spec.gyro_bias_corr_time_s, spec.gyro_rrw_rad_s_rt_s
    else:
        turn_on, floor = spec.accel_bias_m_s2, spec.accel_bias_instability_m_s2
        t_c, rrw = spec.accel_bias_corr_time_s, spec.accel_rrw_m_s2_rt_s
    b_flicker = floor / FLICKER_FLOOR
    # equal variances; the summed Allan peak sqrt(var_k) * peak_unit equals the floor
    var_k = (floor / _flicker_sum_peak()) ** 2 if floor > 0.0 else 0.0
    components = tuple((math.sqrt(var_k), t_c * BIAS_TAU_SPACING**k)
                       for k in range(N_BIAS_COMPONENTS))
    return BiasModel(turn_on, components, rrw, floor, b_flicker)


# ------------------------------------------------------------ margins for unmodelled terms
#: max over x of (1 - exp(-x))^2 / x (at x = 1.2564): bounds a warm-up drift by a walk
WARMUP_WALK_FACTOR = 0.40727


@dataclass(frozen=True)
class Dynamics:
    """A representative motion for the margins (SI, per body axis, about the run's mean).

    ``accel_rms_m_s2``: rms of the specific force about its mean (manoeuvres and gravity
    re-projected by attitude changes); ``rate_rms_rad_s``: rms angular rate;
    ``corr_time_s``: correlation time of both; ``vibration_ms_m2_s4``: mean-square
    vibration (the emulator's 1 s moving variance of f); ``temp_rate_degc_s``: the largest
    rate of the air-temperature change (e.g. lapse rate x climb rate) and
    ``temp_span_degc`` the largest excursion of the air temperature from its start.
    """

    accel_rms_m_s2: float = 1.0
    rate_rms_rad_s: float = 0.05
    corr_time_s: float = 10.0
    vibration_ms_m2_s4: float = 0.0
    temp_rate_degc_s: float = 0.0
    temp_span_degc: float = 0.0


@dataclass(frozen=True)
class UnmodelledNoise:
    """Margins for the errors the 15-state filter does not estimate (see unmodelled_noise).

    ``*_white_psd``: added to VRW^2 / ARW^2 ((m/s^2)^2/Hz, (rad/s)^2/Hz); ``*_bias_rw_psd``:
    added to the bias states' random-walk PSD; ``*_var``: the per-axis variance of each
    signal-proportional term (what the emulator generates, for checking).
    """

    accel_white_psd: float
    gyro_white_psd: float
    accel_bias_rw_psd: float
    gyro_bias_rw_psd: float
    accel_sf_var: float
    gyro_sf_var: float
    gyro_g_var: float
    accel_vre_var: float
    #: the temperature part of the bias random-walk margins (in *_bias_rw_psd too)
    accel_temp_rw_psd: float = 0.0
    gyro_temp_rw_psd: float = 0.0


def unmodelled_noise(spec: ImuSpec, dyn: Dynamics = Dynamics(),
                     scale_factors_estimated: bool = False) -> UnmodelledNoise:
    """Process-noise margins derived from the spec for the errors the filter leaves out.

    Signal-proportional errors (per axis, expected over sensors drawn from the spec):
    - scale factor + misalignment: e = (M - I) x; each row has one scale-factor and two
      misalignment elements, so Var e_i = (sigma_sf^2 + 2 sigma_mis^2) x_rms^2
      (only the misalignment when the filter estimates scale factors);
    - gyro g-sensitivity: e = G_g f, three elements a row: Var = 3 sigma_G^2 f_rms^2;
    - vibration rectification: b = k v, Var = sigma_k^2 v^2 (v the mean-square vibration).
    Each varies with the motion, i.e. with its correlation time T_d; a process of variance
    s^2 and correlation time T_d has the low-frequency PSD 2 s^2 T_d, so white noise of
    that PSD gives the same velocity / attitude error growth for horizons >> T_d
    (Brown & Hwang 4th ed. §2.9). The vibration rectification is a bias while the
    vibration level holds, so it goes to the bias random walk instead: 2 s^2 / T_d (the
    short-term growth of a GM bias, as in BiasModel.rw_psd).
    Temperature drift b = k_T dT: a warm-up dT_w (1 - exp(-t / tau_w)) has a variance
    sigma_kT^2 dT_w^2 (1 - exp(-t/tau_w))^2 <= q t for every t when
    q = 0.407 sigma_kT^2 dT_w^2 / tau_w (max of (1 - e^-x)^2 / x); an air-temperature
    change of rate at most r and excursion at most D (seen through the sensor's thermal lag,
    which only slows it) has a variance sigma_kT^2 min(r t, D)^2 <= q t for every t when
    q = sigma_kT^2 D r (equality at t = D / r). Both together: Var(X + Y) <= (sqrt(a) +
    sqrt(b))^2 t when Var X <= a t and Var Y <= b t (Cauchy-Schwarz).
    """
    sf_a = 0.0 if scale_factors_estimated else spec.accel_scale_factor**2
    sf_g = 0.0 if scale_factors_estimated else spec.gyro_scale_factor**2
    var_a = (sf_a + 2.0 * spec.accel_misalignment_rad**2) * dyn.accel_rms_m_s2**2
    var_g = (sf_g + 2.0 * spec.gyro_misalignment_rad**2) * dyn.rate_rms_rad_s**2
    var_gg = 3.0 * spec.gyro_g_sensitivity_rad_s_per_m_s2**2 * dyn.accel_rms_m_s2**2
    var_vre = (spec.accel_vibration_rectification_s2_m * dyn.vibration_ms_m2_s4) ** 2
    t_d = dyn.corr_time_s
    warm = WARMUP_WALK_FACTOR * spec.temp_warmup_rise_degc**2 / spec.temp_warmup_time_s
    ramp = dyn.temp_span_degc * dyn.temp_rate_degc_s
    temp = (math.sqrt(warm) + math.sqrt(ramp)) ** 2  # degC^2 / s
    q_ta = spec.accel_bias_temp_coeff_m_s2_per_degc**2 * temp
    q_tg = spec.gyro_bias_temp_coeff_rad_s_per_degc**2 * temp
    return UnmodelledNoise(
        accel_white_psd=2.0 * var_a * t_d,
        gyro_white_psd=2.0 * (var_g + var_gg) * t_d,
        accel_bias_rw_psd=2.0 * var_vre / t_d + q_ta, gyro_bias_rw_psd=q_tg,
        accel_sf_var=var_a, gyro_sf_var=var_g, gyro_g_var=var_gg, accel_vre_var=var_vre,
        accel_temp_rw_psd=q_ta, gyro_temp_rw_psd=q_tg)
