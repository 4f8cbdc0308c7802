"""GNSS receiver configuration: :class:`GnssConfig`, outage / jamming windows, GPS time.

``gnss_config_from_table`` reads a TOML table (e.g. a profile's ``[gnss]``) where angles may
be written in degrees (``elevation_mask_deg``) and windows as lists
(``outages = [[300, 60]]``, ``jamming = [[600, 100, 20]]``); ``gnss_config_to_table`` gives
the resolved values back for the run's config.toml.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from harness.conventions import DEG_TO_RAD
from harness.field_ranges import check_fields
from harness.units import NON_NEGATIVE, POSITIVE, Range
from harness.sensors import clock
from harness.sensors.constellation import SECONDS_PER_WEEK

_ANGLE_FIELDS = ("elevation_mask_rad", "antenna_mask_rad")
#: allowed values of GnssConfig's numeric fields; any other float: finite and >= 0
_RANGES = {"rate_hz": Range(1.0, 20.0), "jamming_q": Range(0.5, 3.0),
           **{name: Range(-math.pi / 2, math.pi / 2) for name in _ANGLE_FIELDS},
           **{name: POSITIVE for name in (
               "corr_time_s", "multipath_corr_time_s", "sise_orbit_corr_time_s",
               "sise_clock_corr_time_s", "iono_corr_length_m", "iono_corr_time_s",
               "tropo_corr_time_s")}}
_NOTES = {"jamming_q": "the spectral separation coefficient: 1 narrowband, 1.5 white, "
                       "2 matched", "elevation_mask_rad": "an elevation angle",
          "antenna_mask_rad": "an elevation angle in body axes"}


@dataclass(frozen=True)
class GnssConfig:
    """GNSS receiver configuration (SI; 1-sigma values; angles in radians).

    Position / velocity sigmas are per axis (north and east each for "h"). Outages are
    (start_s, duration_s); jamming windows (start_s, duration_s, cn0_drop_db).
    """

    rate_hz: float = 1.0
    sigma_pos_h_m: float = 1.5
    sigma_pos_v_m: float = 3.0
    sigma_vel_h_m_s: float = 0.05
    sigma_vel_v_m_s: float = 0.1
    corr_sigma_pos_h_m: float = 1.0
    corr_sigma_pos_v_m: float = 2.0
    corr_time_s: float = 300.0
    latency_s: float = 0.1
    elevation_mask_rad: float = 10.0 * DEG_TO_RAD
    antenna_mask_rad: float = 0.0
    oscillator: str = "tcxo"
    iono: bool = True
    tropo: bool = True
    multipath: bool = True
    multipath_corr_time_s: float = 20.0
    sigma_pr_m: float = 0.5
    sigma_rr_m_s: float = 0.05
    cn0_ref_db_hz: float = 45.0
    cn0_zenith_db_hz: float = 48.0
    cn0_horizon_db_hz: float = 36.0
    sigma_cn0_db: float = 0.5
    cn0_track_db_hz: float = 28.0
    outages: tuple[tuple[float, float], ...] = ()
    jamming: tuple[tuple[float, float, float], ...] = ()
    #: partial visibility windows (start_s, duration_s, n_sats): only the n_sats highest
    #: satellites are tracked (urban canyon / terrain masking / interference on most PRNs)
    partial: tuple[tuple[float, float, float], ...] = ()
    #: how fixes are made: "lsq" = the receiver's weighted least-squares solution from its
    #: own pseudoranges and range rates (errors follow geometry, multipath and noise);
    #: "model" = truth plus white + Gauss-Markov noise with the sigma_pos / corr_* values
    fix_source: str = "lsq"
    #: receiver model: "measurement" (observables = truth + modelled errors) or "tracking"
    #: (observables out of simulated correlators and tracking loops, harness/sensors/tracking.py)
    model: str = "measurement"
    #: jammer windows (start_s, duration_s, js_db): C/N0 lowered through the effective C/N0
    #: formula with spectral separation coefficient jamming_q (harness/sensors/tracking_jamming.py)
    jamming_js: tuple[tuple[float, float, float], ...] = ()
    jamming_q: float = 1.5
    start_gps_week: int = 2300
    start_tow_s: float = 345600.0
    almanac_path: str = ""
    #: the world the pseudoranges are made from (harness/sensors/world.py): "honest" = truth
    #: orbits/clocks, ionosphere, troposphere and multipath differ from what the receiver
    #: corrects with (its raw columns carry the broadcast / model values); "known" = the
    #: receiver's models are exact (the behaviour before the honest world; with
    #: budget = "multipath" the receiver of before). Default "honest": loose and tight are
    #: consistent there with the standard budget (tests/nav/test_filter.py)
    world: str = "honest"
    #: what the receiver knows of its own range errors (harness/sensors/budget.py), apart
    #: from the world: "standard" = the standard user-range-error budget (signal in space,
    #: ionosphere and troposphere residuals, airborne multipath, code noise); "multipath" =
    #: a receiver that trusts its corrections (multipath and code noise only)
    budget: str = "standard"
    #: antenna environment of the truth multipath (world.MULTIPATH_ENVIRONMENTS); the
    #: receiver and the filter are not told it
    environment: str = "airborne"
    sise_radial_sigma_m: float = 0.3
    sise_along_sigma_m: float = 1.5
    sise_cross_sigma_m: float = 0.8
    sise_clock_sigma_m: float = 0.5
    sise_orbit_corr_time_s: float = 3600.0
    sise_clock_corr_time_s: float = 900.0
    iono_residual_fraction: float = 0.5
    iono_corr_length_m: float = 1.5e6
    iono_corr_time_s: float = 1800.0
    tropo_pressure_sigma_hpa: float = 10.0
    tropo_zwd_fraction: float = 0.5
    tropo_corr_time_s: float = 3600.0

    def __post_init__(self):
        check_fields(self, _RANGES, default=NON_NEGATIVE, notes=_NOTES)
        _check_world(self)
        clock.oscillator(self.oscillator)
        object.__setattr__(self, "outages", tuple(_window(w, 2, "outages") for w in self.outages))
        object.__setattr__(self, "jamming", tuple(_window(w, 3, "jamming") for w in self.jamming))
        object.__setattr__(self, "partial", tuple(_window(w, 3, "partial") for w in self.partial))
        if self.model not in ("measurement", "tracking"):
            raise ValueError(f"GnssConfig.model = {self.model!r}: expected 'measurement' or "
                             "'tracking' (--gnss-model)")
        from harness.sensors.tracking_jamming import check_js_windows

        object.__setattr__(self, "jamming_js", check_js_windows(self.jamming_js))
        if self.fix_source not in ("lsq", "model"):
            raise ValueError(f"GnssConfig.fix_source = {self.fix_source!r}: expected 'lsq' "
                             "(least squares from the raw observables) or 'model'")


def _check_world(cfg: GnssConfig) -> None:
    from harness.sensors.world import MULTIPATH_ENVIRONMENTS

    if cfg.world not in ("honest", "known"):
        raise ValueError(f"GnssConfig.world = {cfg.world!r}: expected 'honest' (the truth "
                         "differs from the receiver's models) or 'known' (models exact)")
    if cfg.budget not in ("standard", "multipath"):
        raise ValueError(f"GnssConfig.budget = {cfg.budget!r}: expected 'standard' (the "
                         "receiver's full range-error budget) or 'multipath' (multipath and "
                         "noise only: the receiver trusts its corrections)")
    if cfg.environment not in MULTIPATH_ENVIRONMENTS:
        raise ValueError(f"GnssConfig.environment = {cfg.environment!r}: expected one of "
                         f"{sorted(MULTIPATH_ENVIRONMENTS)}")


def _window(w, n: int, name: str) -> tuple[float, ...]:
    vals = tuple(float(x) for x in w)
    if len(vals) != n or vals[1] <= 0.0 or vals[0] < 0.0 or (n == 3 and vals[2] < 0.0):
        what = ("(start_s, duration_s)" if n == 2 else "(start_s, duration_s, n_sats)"
                if name == "partial" else "(start_s, duration_s, cn0_drop_db)")
        raise ValueError(f"GnssConfig.{name}: {w!r} must be {what} with start >= 0, "
                         f"duration > 0")
    return vals


def _parse_numbers(text: str, n: int, what: str) -> tuple[float, ...]:
    parts = str(text).split(":")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != n or not all(np.isfinite(vals)) or vals[0] < 0 or vals[1] <= 0:
        form = ":".join(["START_S", "DURATION_S", "DROP_DB"][:n])
        example = "300:60" if n == 2 else "300:60:25"
        raise ValueError(f"{what} {text!r}: expected {form} with START_S >= 0 and "
                         f"DURATION_S > 0, e.g. {example}")
    return vals


def parse_outage(text: str) -> tuple[float, float]:
    """'300:60' -> (300.0, 60.0): GNSS outage from 300 s for 60 s (``--gnss-outage``)."""
    return _parse_numbers(text, 2, "GNSS outage")


def parse_jamming(text: str) -> tuple[float, float, float]:
    """'300:60:25' -> (300.0, 60.0, 25.0): C/N0 lowered by 25 dB from 300 s for 60 s."""
    return _parse_numbers(text, 3, "GNSS jamming window")


def parse_partial(text: str) -> tuple[float, float, float]:
    """'300:60:3' -> (300.0, 60.0, 3.0): only the 3 highest satellites from 300 s for 60 s."""
    vals = _parse_numbers(text, 3, "GNSS partial-visibility window")
    if vals[2] != int(vals[2]) or vals[2] < 0:
        raise ValueError(f"GNSS partial-visibility window {text!r}: the satellite count must "
                         "be a whole number >= 0, e.g. 300:60:3")
    return vals


def in_windows(t: np.ndarray, windows) -> np.ndarray:
    """Boolean mask of times inside any [start, start + duration) window."""
    mask = np.zeros(t.shape, dtype=bool)
    for start, dur, *_ in windows:
        mask |= (t >= start) & (t < start + dur)
    return mask


def gps_time(cfg: GnssConfig, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(gps_week, gps_tow_s) of run times ``t_s`` (week rollover handled)."""
    tow = cfg.start_tow_s + np.asarray(t_s, dtype=float)
    weeks = np.floor(tow / SECONDS_PER_WEEK).astype(np.int64)
    return cfg.start_gps_week + weeks, tow - weeks * SECONDS_PER_WEEK


def gnss_config_from_table(table: dict, where: str = "[gnss]") -> GnssConfig:
    """Build a :class:`GnssConfig` from a TOML table; unknown keys or bad values raise
    ValueError naming ``where`` (file and table) and the key. ``*_deg`` spellings of the two
    mask angles are accepted and converted."""
    names = {f.name: f for f in fields(GnssConfig)}
    kwargs = {}
    for key, value in table.items():
        name, factor = key, 1.0
        if key.endswith("_deg") and key[:-4] + "_rad" in _ANGLE_FIELDS:
            name, factor = key[:-4] + "_rad", DEG_TO_RAD
        if name not in names:
            raise ValueError(f"{where}: unknown key '{key}'; allowed: {sorted(names)} "
                             f"(or elevation_mask_deg / antenna_mask_deg)")
        if name in kwargs:
            raise ValueError(f"{where}: '{name}' given twice")
        kwargs[name] = _coerce(names[name].type, value, factor, where, key)
    try:
        return GnssConfig(**kwargs)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _coerce(kind: str, value, factor: float, where: str, key: str):
    ok = {"float": (int, float), "int": (int,), "bool": (bool,), "str": (str,)}
    if kind in ok:
        if not isinstance(value, ok[kind]) or (kind != "bool" and isinstance(value, bool)):
            raise ValueError(f"{where}: key '{key}' must be of type {kind}, got {value!r}")
        return float(value) * factor if kind == "float" else value
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"{where}: key '{key}' must be a list of windows, got {value!r}")
    return tuple(tuple(w) if isinstance(w, (list, tuple)) else (w,) for w in value)


def gnss_config_to_table(cfg: GnssConfig) -> dict:
    """Plain dict of the resolved configuration (tuples as lists), for config.toml."""
    d = asdict(cfg)
    d["outages"] = [list(w) for w in cfg.outages]
    d["jamming"] = [list(w) for w in cfg.jamming]
    d["partial"] = [list(w) for w in cfg.partial]
    d["jamming_js"] = [list(w) for w in cfg.jamming_js]
    return d
