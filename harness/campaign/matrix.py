"""Campaign matrices: profiles x aircraft x IMU classes x schemes x seeds x outage scenarios.

A matrix TOML (see ``trajectories/nightly.toml`` and docs/campaigns.md)::

    name = "nightly"                     # campaigns of the same name form one history
    description = "one line"
    notes = "free text shown in the report"
    profiles = ["acceptance"]            # names in trajectories/ or TOML paths (relative to
                                         # this file)
    aircraft = ["c172x"]                 # optional; default: each profile's own aircraft
    imu = ["tactical", "automotive"]     # classes, presets or IMU TOML paths
    schemes = ["free", "loose"]
    seeds = [1, 2, 3]                    # sensor seeds (Monte Carlo); or N for 1..N
    environment_seeds = [1]              # optional turbulence seeds; default the profile's
    imu_rate_hz = 100                    # optional, default 100
    truth_rate_hz = 200                  # optional, default the profile's
    outages = ["none", "gap_60s"]        # optional; default every scenario below
    [outage_scenarios]                   # GNSS outages added to each profile's [gnss]
    none = []
    gap_60s = [[300, 60]]                # [[start_s, duration_s], ...]
    [thresholds]                         # regression gates, see harness.campaign.summary
    "drift.h_err_at_100s_m" = { rel = 0.10, abs = 0.5 }
    [report]
    trend_nights = 14
    baseline = "baseline/summary.json"   # optional pinned baseline (relative to this file)
    [[block]]                            # optional extra blocks overriding the axis keys
    profiles = ["cruise_1h"]
    schemes = ["free"]

The truth is flown once per (profile, aircraft, environment seed) and shared by every run
that uses it. Every run carries a content hash of its fully resolved inputs, so a campaign
run again in the same folder recognises (and skips) the runs it already finished.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from harness.config import (
    TRUTH_RATE_HZ,
    AircraftConfig,
    Profile,
    check_envelope,
    load_aircraft,
    load_profile,
)
from harness.units import check_range
from harness.sensors.gnss_config import GnssConfig, gnss_config_from_table, gnss_config_to_table
from harness.sensors.presets import ImuSpec, load_imu_spec

AXIS_KEYS = ("profiles", "aircraft", "imu", "schemes", "seeds", "environment_seeds", "outages",
             "imu_rate_hz", "truth_rate_hz")
TOP_KEYS = {"name", "description", "notes", "outage_scenarios", "thresholds", "report",
            "block"} | set(AXIS_KEYS)
REPORT_KEYS = {"trend_nights", "baseline"}
THRESHOLD_KEYS = {"rel", "abs", "better"}
_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")
_METRIC_RE = re.compile(r"^[a-z0-9_]+(\.[a-z0-9_]+)*$")


@dataclass(frozen=True)
class Threshold:
    """A metric regresses when its Monte Carlo mean worsens (in the ``better`` direction) by
    more than ``rel`` x |reference| and by more than ``abs`` (in the metric's own unit)."""

    metric: str
    rel: float = 0.0
    abs: float = 0.0
    better: str = "lower"


@dataclass(frozen=True)
class FlightSpec:
    """One truth: a profile flown on an aircraft with one environment (turbulence) seed."""

    flight_id: str
    profile: Profile
    aircraft: AircraftConfig
    env_seed: int
    truth_rate_hz: float

    def key(self) -> dict:
        return {"profile": self.profile.name, "aircraft": self.aircraft.name,
                "env_seed": self.env_seed}


@dataclass(frozen=True)
class RunSpec:
    """One run on a shared truth: sensors (one seed) -> one scheme -> scoring."""

    run_id: str
    flight_id: str
    profile: str
    aircraft: str
    env_seed: int
    imu: str
    imu_spec: ImuSpec
    scheme: str
    seed: int
    outage: str
    gnss: GnssConfig
    imu_rate_hz: float
    config_hash: str
    config: dict
    aircraft_config: AircraftConfig

    def key(self) -> dict:
        return {"profile": self.profile, "aircraft": self.aircraft, "env_seed": self.env_seed,
                "imu": self.imu, "scheme": self.scheme, "seed": self.seed,
                "outage": self.outage}


@dataclass(frozen=True)
class Matrix:
    name: str
    description: str
    notes: str
    path: str
    flights: tuple[FlightSpec, ...]
    runs: tuple[RunSpec, ...]
    thresholds: tuple[Threshold, ...]
    trend_nights: int = 14
    baseline: str | None = None

    @property
    def fingerprint(self) -> str:
        """Hash of the planned runs (their ids carry the hash of each run's inputs)."""
        return _hash("\n".join(sorted(r.run_id for r in self.runs)))

    def to_dict(self) -> dict:
        axes = {k: sorted({str(r.key()[k]) for r in self.runs})
                for k in ("profile", "aircraft", "imu", "scheme", "outage")}
        return {"name": self.name, "description": self.description, "notes": self.notes,
                "path": self.path, "fingerprint": self.fingerprint,
                "n_flights": len(self.flights), "n_runs": len(self.runs), "axes": axes,
                "seeds": sorted({r.seed for r in self.runs}),
                "environment_seeds": sorted({r.env_seed for r in self.runs}),
                "thresholds": [asdict(t) for t in self.thresholds],
                "trend_nights": self.trend_nights, "baseline": self.baseline}


def load_matrix(path: str | Path) -> Matrix:
    """Read and validate a matrix TOML; errors name the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"campaign matrix {path} does not exist")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    return matrix_from_table(data, str(path), path.parent)


def matrix_from_table(data: dict, where: str, base_dir: Path) -> Matrix:
    unknown = sorted(set(data) - TOP_KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown key '{unknown[0]}'; allowed: "
                         f"{', '.join(sorted(TOP_KEYS))}")
    name = _text(data, "name", where, required=True)
    if not _NAME_RE.match(name):
        raise ValueError(f"{where}: key 'name' = {name!r} may contain only letters, digits, "
                         "'_', '-' and '.'")
    scenarios = _scenarios(data.get("outage_scenarios", {}), where)
    blocks = data.get("block", [])
    if not isinstance(blocks, list) or not all(isinstance(b, dict) for b in blocks):
        raise ValueError(f"{where}: 'block' must be an array of tables ([[block]])")
    top = {k: data[k] for k in AXIS_KEYS if k in data}
    cache: dict = {}
    flights: dict[str, FlightSpec] = {}
    runs: dict[str, RunSpec] = {}
    for i, block in enumerate(blocks or [{}]):
        bwhere = where if not blocks else f"{where} [[block]] #{i + 1}"
        bad = sorted(set(block) - set(AXIS_KEYS))
        if bad:
            raise ValueError(f"{bwhere}: unknown key '{bad[0]}'; a block may set "
                             f"{', '.join(AXIS_KEYS)}")
        _expand({**top, **block}, bwhere, base_dir, scenarios, cache, flights, runs)
    report = data.get("report", {})
    if not isinstance(report, dict):
        raise ValueError(f"{where}: 'report' must be a table")
    bad = sorted(set(report) - REPORT_KEYS)
    if bad:
        raise ValueError(f"{where} [report]: unknown key '{bad[0]}'; allowed: "
                         f"{', '.join(sorted(REPORT_KEYS))}")
    nights = report.get("trend_nights", 14)
    if isinstance(nights, bool) or not isinstance(nights, int) or nights < 1:
        raise ValueError(f"{where} [report]: key 'trend_nights' must be an integer >= 1, "
                         f"got {nights!r}")
    baseline = report.get("baseline")
    if baseline is not None:
        if not isinstance(baseline, str):
            raise ValueError(f"{where} [report]: key 'baseline' must be a path string")
        baseline = str(_relative(baseline, base_dir))
    return Matrix(name=name, description=_text(data, "description", where),
                  notes=_text(data, "notes", where), path=where,
                  flights=tuple(flights.values()), runs=tuple(runs.values()),
                  thresholds=_thresholds(data.get("thresholds", {}), where),
                  trend_nights=nights, baseline=baseline)


def _expand(axes: dict, where: str, base_dir: Path, scenarios: dict, cache: dict,
            flights: dict, runs: dict) -> None:
    from harness.nav.schemes import SCHEMES

    for key in ("profiles", "imu", "schemes", "seeds"):
        if key not in axes:
            raise ValueError(f"{where}: missing required key '{key}'")
    profiles = [_profile(p, f"{where}: profiles[{j}]", base_dir, cache)
                for j, p in enumerate(_list(axes, "profiles", where, str))]
    aircraft_names = _list(axes, "aircraft", where, str) if "aircraft" in axes else None
    imus = [_imu(x, f"{where}: imu[{j}]", base_dir, cache)
            for j, x in enumerate(_list(axes, "imu", where, str))]
    schemes = _list(axes, "schemes", where, str)
    for s in schemes:
        if s not in SCHEMES:
            raise ValueError(f"{where}: key 'schemes' has {s!r}; choose from {', '.join(SCHEMES)}")
    seeds = _seeds(axes, "seeds", where)
    env_seeds = _seeds(axes, "environment_seeds", where) if "environment_seeds" in axes else None
    outage_names = _list(axes, "outages", where, str) if "outages" in axes else list(scenarios)
    for o in outage_names:
        if o not in scenarios:
            raise ValueError(f"{where}: key 'outages' names {o!r}, which is not in "
                             f"[outage_scenarios] ({', '.join(scenarios) or 'empty'})")
    imu_rate = _rate(axes, "imu_rate_hz", where, 100.0)
    truth_rate_given = _rate(axes, "truth_rate_hz", where, None)
    for prof in profiles:
        for ac_name in aircraft_names or [prof.aircraft]:
            ac = _aircraft(ac_name, f"{where}: aircraft", cache)
            try:
                check_envelope(prof, ac)
            except ValueError as exc:
                raise ValueError(f"{where}: profile {prof.name!r} on {ac.name}: {exc}") from None
            truth_rate = float(truth_rate_given or prof.settings["truth_rate"])
            check_range(truth_rate, TRUTH_RATE_HZ, f"{where}: key 'truth_rate_hz'", unit="Hz")
            if abs(truth_rate / imu_rate - round(truth_rate / imu_rate)) > 1e-9:
                raise ValueError(f"{where}: key 'imu_rate_hz' = {imu_rate:g} must divide the "
                                 f"truth rate {truth_rate:g} Hz of profile {prof.name!r}")
            for env in env_seeds or [int(prof.settings["seed"])]:
                fl = _flight(prof, ac, env, truth_rate)
                flights.setdefault(fl.flight_id, fl)
                for scen in outage_names:
                    gnss = _gnss(prof, scenarios[scen], where, scen)
                    for spec in imus:
                        for scheme in schemes:
                            for seed in seeds:
                                r = _run(fl, spec, scheme, seed, scen, gnss, imu_rate)
                                runs.setdefault(r.run_id, r)


def _flight(prof: Profile, ac: AircraftConfig, env: int, truth_rate: float) -> FlightSpec:
    cfg = {"profile": prof.raw, "aircraft": _aircraft_table(ac), "env_seed": env,
           "truth_rate_hz": truth_rate}
    fid = _safe(f"{prof.name}-{ac.name}-e{env}") + "-" + _hash(_canon(cfg))[:8]
    return FlightSpec(fid, prof, ac, env, truth_rate)


def _run(fl: FlightSpec, spec: ImuSpec, scheme: str, seed: int, outage: str,
         gnss: GnssConfig, imu_rate: float) -> RunSpec:
    cfg = {"flight_id": fl.flight_id, "imu": _imu_table(spec), "imu_rate_hz": imu_rate,
           "scheme": scheme, "seed": seed, "outage": outage,
           "gnss": gnss_config_to_table(gnss)}
    h = _hash(_canon(cfg))
    rid = _safe(f"{fl.profile.name}-{fl.aircraft.name}-e{fl.env_seed}-{spec.name}-{scheme}"
                f"-s{seed}-{outage}") + "-" + h[:8]
    return RunSpec(rid, fl.flight_id, fl.profile.name, fl.aircraft.name, fl.env_seed,
                   spec.name, spec, scheme, seed, outage, gnss, imu_rate, h, cfg, fl.aircraft)


def _cached(kind: str, entry: str, where: str, cache: dict, load):
    """Load ``entry`` once per matrix; a bad entry names the matrix key it came from."""
    k = (kind, entry)
    if k not in cache:
        try:
            cache[k] = load(entry)
        except ValueError as exc:
            raise ValueError(f"{where} = {entry!r}: {exc}") from None
    return cache[k]


def _by_name_or_path(entry: str, base_dir: Path) -> str:
    return str(_relative(entry, base_dir)) if entry.endswith(".toml") else entry


def _profile(entry: str, where: str, base_dir: Path, cache: dict) -> Profile:
    return _cached("profile", entry, where, cache,
                   lambda e: load_profile(_by_name_or_path(e, base_dir)))


def _aircraft(name: str, where: str, cache: dict) -> AircraftConfig:
    return _cached("aircraft", name, where, cache, load_aircraft)


def _imu(entry: str, where: str, base_dir: Path, cache: dict) -> ImuSpec:
    return _cached("imu", entry, where, cache,
                   lambda e: load_imu_spec(_by_name_or_path(e, base_dir)))


def _gnss(prof: Profile, windows: tuple, where: str, scen: str) -> GnssConfig:
    cfg = gnss_config_from_table(prof.gnss, f"{prof.path} [gnss]")
    try:
        return replace(cfg, outages=cfg.outages + tuple(windows))
    except ValueError as exc:
        raise ValueError(f"{where} [outage_scenarios] {scen}: {exc}") from None


def _relative(entry: str, base_dir: Path) -> Path:
    p = Path(entry)
    if not p.is_absolute() and (base_dir / p).is_file():
        return base_dir / p
    return p


def _scenarios(table, where: str) -> dict[str, tuple]:
    if not isinstance(table, dict):
        raise ValueError(f"{where}: 'outage_scenarios' must be a table of name = [[start_s, "
                         "duration_s], ...]")
    out = {}
    for name, windows in table.items():
        w = f"{where} [outage_scenarios]: key '{name}'"
        if not _NAME_RE.match(name):
            raise ValueError(f"{w}: a scenario name may contain only letters, digits, '_-.'")
        if not isinstance(windows, list):
            raise ValueError(f"{w} must be a list of [start_s, duration_s] pairs")
        wins = []
        for x in windows:
            ok = (isinstance(x, list) and len(x) == 2
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x))
            if not ok or x[0] < 0 or x[1] <= 0 or not all(math.isfinite(v) for v in x):
                raise ValueError(f"{w}: {x!r} must be [start_s, duration_s] with start_s >= 0 "
                                 "and duration_s > 0")
            wins.append((float(x[0]), float(x[1])))
        out[name] = tuple(wins)
    return out or {"none": ()}


def _thresholds(table, where: str) -> tuple[Threshold, ...]:
    from harness.campaign.summary import default_better

    if not isinstance(table, dict):
        raise ValueError(f"{where}: 'thresholds' must be a table of metric = {{ rel, abs }}")
    out = []
    for metric, spec in table.items():
        w = f"{where} [thresholds]: key '{metric}'"
        if not _METRIC_RE.match(metric):
            raise ValueError(f"{w}: a metric is a dotted metrics.json name such as "
                             "\"position.rms_h_m\"")
        if not isinstance(spec, dict):
            raise ValueError(f"{w} must be a table such as {{ rel = 0.1, abs = 0.5 }}")
        bad = sorted(set(spec) - THRESHOLD_KEYS)
        if bad:
            raise ValueError(f"{w}: unknown key '{bad[0]}'; allowed: rel, abs, better")
        vals = {}
        for k in ("rel", "abs"):
            v = spec.get(k, 0.0)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
                raise ValueError(f"{w}: '{k}' must be a number >= 0, got {v!r}")
            vals[k] = float(v)
        better = spec.get("better", default_better(metric))
        if better not in ("lower", "higher"):
            raise ValueError(f"{w}: 'better' must be \"lower\" or \"higher\", got {better!r}")
        out.append(Threshold(metric, vals["rel"], vals["abs"], better))
    return tuple(out)


def _text(data: dict, key: str, where: str, required: bool = False) -> str:
    v = data.get(key)
    if v is None and not required:
        return ""
    if not isinstance(v, str):
        raise ValueError(f"{where}: key '{key}' is required and must be a string"
                         if required else f"{where}: key '{key}' must be a string")
    return v


def _list(axes: dict, key: str, where: str, kind) -> list:
    v = axes[key]
    if not isinstance(v, list) or not v or not all(isinstance(x, kind) for x in v):
        raise ValueError(f"{where}: key '{key}' must be a non-empty list of "
                         f"{kind.__name__}s, got {v!r}")
    if len(set(v)) != len(v):
        raise ValueError(f"{where}: key '{key}' lists a value twice: {v!r}")
    return v


def _seeds(axes: dict, key: str, where: str) -> list[int]:
    v = axes[key]
    if isinstance(v, int) and not isinstance(v, bool):
        if v < 1:
            raise ValueError(f"{where}: key '{key}' = {v}: a count must be >= 1")
        return list(range(1, v + 1))
    seeds = _list(axes, key, where, int)
    if any(isinstance(s, bool) or s < 0 for s in seeds):
        raise ValueError(f"{where}: key '{key}': seeds must be integers >= 0, got {seeds!r}")
    return seeds


def _rate(axes: dict, key: str, where: str, default):
    if key not in axes:
        return default
    v = axes[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
        raise ValueError(f"{where}: key '{key}' must be a rate > 0 in Hz, got {v!r}")
    return float(v)


def _aircraft_table(ac: AircraftConfig) -> dict:
    d = ac.to_dict()
    d.pop("path", None)
    return d


def _imu_table(spec: ImuSpec) -> dict:
    d = asdict(spec)
    d.pop("source", None)
    return d


def _canon(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def _hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _safe(text: str) -> str:
    """A file-name-safe version of user text (profile names may contain anything)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._") or "x"
