"""Unit-suffixed keys at the edges: ``alt_ft = 5000`` becomes ``alt -> 1524.0`` (metres).

A parameter is declared by its base name and physical kind; the user may write it with any
unit suffix of that kind (``alt_m``, ``alt_ft``, ``alt_km``). Values come back in SI. Load
factors are kept in g (a dimensionless ratio) and control inputs in normalised units.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from harness.conventions import DEG_TO_RAD, FPM_TO_M_S, FT_TO_M, KT_TO_M_S

#: kind -> {suffix: factor to SI}
UNITS: dict[str, dict[str, float]] = {
    "length": {"m": 1.0, "ft": FT_TO_M, "km": 1000.0, "nm": 1852.0},
    "angle": {"deg": DEG_TO_RAD, "rad": 1.0},
    "speed": {"m_s": 1.0, "kt": KT_TO_M_S, "fpm": FPM_TO_M_S, "km_h": 1.0 / 3.6},
    "time": {"s": 1.0, "min": 60.0, "h": 3600.0},
    "load_factor": {"g": 1.0},
    "norm": {"norm": 1.0},
    "frequency": {"hz": 1.0},
    "count": {"": 1.0},
    "text": {"": 1.0},
    "points": {"": 1.0},
    "vector_length": {"m": 1.0, "ft": FT_TO_M},
    "vector_speed": {"m_s": 1.0, "kt": KT_TO_M_S},
    "flag": {"": 1.0},
}


@dataclass(frozen=True)
class Range:
    """Allowed values of a number, in SI: ``lo``/``hi`` (None = unbounded), each bound
    inclusive unless ``lo_open``/``hi_open``."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def contains(self, x: float) -> bool:
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            return False
        return not (self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi))

    def text(self, factor: float = 1.0, unit: str = "") -> str:
        """The range in the user's unit, e.g. '> 0 s' or '-90 to 90 deg'."""
        u = f" {unit}" if unit else ""
        lo = None if self.lo is None else self.lo / factor
        hi = None if self.hi is None else self.hi / factor
        if lo is not None and hi is not None and not (self.lo_open or self.hi_open):
            return f"{lo:g} to {hi:g}{u}"
        parts = []
        if lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {lo:g}{u}")
        if hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {hi:g}{u}")
        return " and ".join(parts) or "any finite number"


_UNIT_TEXT = {"hz": "Hz", "m_s": "m/s", "km_h": "km/h", "norm": ""}
POSITIVE = Range(0.0, None, lo_open=True)
NON_NEGATIVE = Range(0.0, None)
#: the range of a parameter that declares none: durations and rates are > 0, normalised
#: control inputs within +-1 (full deflection)
KIND_RANGE = {"time": POSITIVE, "frequency": POSITIVE, "norm": Range(-1.0, 1.0)}


def check_range(value: float, rng: Range, what: str, factor: float = 1.0,
                unit: str = "") -> float:
    """``value`` (SI) if finite and inside ``rng``, else ValueError naming ``what`` (file
    and key, or the flag), the value in the user's unit and the allowed range."""
    if not math.isfinite(value) or not rng.contains(value):
        shown = value / factor
        raise ValueError(f"{what} = {shown:g}{' ' + unit if unit else ''} is out of range; "
                         f"allowed: {rng.text(factor, unit)}")
    return value


@dataclass(frozen=True)
class Param:
    """One declared parameter: base name, kind, default (None = required) and a description."""

    name: str
    kind: str
    default: Any = None
    doc: str = ""
    required: bool = False
    choices: tuple = ()
    range: Range | None = None  # allowed values (SI); every number must be finite anyway

    def keys(self) -> list[str]:
        """All spellings the user may write for this parameter."""
        return [self.name + (f"_{s}" if s else "") for s in UNITS[self.kind]]

    def si_key(self) -> str:
        """The canonical spelling (first unit of the kind)."""
        return self.keys()[0]


def _check_value(p: Param, key: str, value: Any, where: str) -> Any:
    if p.kind == "text":
        if not isinstance(value, str):
            raise ValueError(f"{where}: key '{key}' must be a string, got {value!r}")
        if p.choices and value not in p.choices:
            raise ValueError(
                f"{where}: key '{key}' = {value!r} is not allowed; choose one of {list(p.choices)}")
        return value
    if p.kind == "flag":
        if not isinstance(value, bool):
            raise ValueError(f"{where}: key '{key}' must be true or false, got {value!r}")
        return value
    if p.kind == "count":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: key '{key}' must be an integer, got {value!r}")
        if p.range is not None:
            check_range(float(value), p.range, f"{where}: key '{key}'")
        return value
    if p.kind == "points":
        ok = isinstance(value, list) and value and all(
            isinstance(v, list) and len(v) == 3
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
            for v in value)
        if not ok:
            raise ValueError(
                f"{where}: key '{key}' must be a list of [lat_deg, lon_deg, alt_m] triples, "
                f"got {value!r}")
        if not all(math.isfinite(x) for v in value for x in v):
            raise ValueError(f"{where}: key '{key}' must hold finite numbers, got {value!r}")
        return [[float(x) for x in v] for v in value]
    factor = UNITS[p.kind][key[len(p.name) + 1:]]
    if p.kind.startswith("vector_"):
        if not (isinstance(value, list) and len(value) == 3 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)):
            raise ValueError(f"{where}: key '{key}' must be a list of 3 numbers, got {value!r}")
        if not all(math.isfinite(x) for x in value):
            raise ValueError(f"{where}: key '{key}' must hold finite numbers, got {value!r}")
        return [float(x) * factor for x in value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: key '{key}' must be a number, got {value!r}")
    unit = _UNIT_TEXT.get(key[len(p.name) + 1:], key[len(p.name) + 1:])
    rng = p.range or KIND_RANGE.get(p.kind, Range())
    return check_range(float(value) * factor, rng, f"{where}: key '{key}'",
                       factor, unit)


def parse_params(table: dict, params: list[Param], where: str,
                 ignore: tuple[str, ...] = ()) -> dict[str, Any]:
    """Validate ``table`` against ``params`` and return {base name: SI value}.

    Unknown keys, a parameter given twice in different units, a missing required parameter
    or a value of the wrong type raise ValueError naming ``where`` (file and table) and key.
    """
    by_key: dict[str, Param] = {}
    for p in params:
        for k in p.keys():
            by_key[k] = p
    out: dict[str, Any] = {}
    seen: dict[str, str] = {}
    for key, value in table.items():
        if key in ignore:
            continue
        p = by_key.get(key)
        if p is None:
            allowed = ", ".join(p.keys()[0] if len(p.keys()) == 1 else
                                f"{p.name}_<{'|'.join(UNITS[p.kind])}>" for p in params)
            raise ValueError(f"{where}: unknown key '{key}'; allowed keys: {allowed}")
        if p.name in seen:
            raise ValueError(
                f"{where}: '{p.name}' given twice ('{seen[p.name]}' and '{key}'); keep one")
        seen[p.name] = key
        out[p.name] = _check_value(p, key, value, where)
    for p in params:
        if p.name not in out:
            if p.required:
                raise ValueError(
                    f"{where}: missing required key '{p.si_key()}' ({p.doc or p.kind}); "
                    f"accepted spellings: {', '.join(p.keys())}")
            out[p.name] = p.default
    return out
