"""One range validator for the numeric fields of a frozen config dataclass, built on
:func:`harness.units.check_range` (used by GnssConfig, TrackingConfig and DeepConfig).

The error names the class and field (a TOML loader prefixes its file and table), the value
in the field's unit (read from its name's suffix: ``_hz`` Hz, ``_s`` s, ``_db_hz``
dB-Hz, ...) and the allowed range, e.g.
``GnssConfig.rate_hz = 30 Hz is out of range; allowed: 1 to 20 Hz``.
"""
from __future__ import annotations

from dataclasses import fields
from typing import Mapping

from harness.units import Range, check_range

#: field-name suffix -> unit shown in messages (longest suffix first)
SUFFIX_UNITS = (("_db_hz", "dB-Hz"), ("_m_s", "m/s"), ("_hpa", "hPa"), ("_chips", "chips"),
                ("_rad", "rad"), ("_db", "dB"), ("_hz", "Hz"), ("_s", "s"), ("_m", "m"))
#: any finite number (check_range rejects NaN and infinities)
FINITE = Range()


def unit_of(name: str) -> str:
    """The unit a field's name says (``rate_hz`` -> Hz), '' when it says none."""
    for suffix, unit in SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def check_fields(obj, ranges: Mapping[str, Range], default: Range | None = None,
                 notes: Mapping[str, str] | None = None) -> None:
    """ValueError unless every field of the dataclass ``obj`` named in ``ranges`` lies in
    its Range, and every other ``float`` field in ``default`` (when given)."""
    cls = type(obj).__name__
    kinds = {f.name: f.type for f in fields(obj)}
    for name in kinds:
        rng = ranges.get(name, default if kinds[name] in ("float", float) else None)
        if rng is None:
            continue
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{cls}.{name} = {value!r}: expected a number "
                             f"({rng.text(1.0, unit_of(name))})")
        try:
            check_range(float(value), rng, f"{cls}.{name}", unit=unit_of(name))
        except ValueError as exc:
            note = (notes or {}).get(name)
            raise ValueError(f"{exc} ({note})" if note else str(exc)) from None
