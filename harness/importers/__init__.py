"""Recorded logs in, the harness's own data frames out.

One module per format, each with an object satisfying :class:`Importer`: ``detect(paths)``
says whether the inputs look like its format, ``load(paths, opts)`` returns a
:class:`RecordedLog` holding the same ImuSamples / GnssFixes / GnssRaw frames the emulators
produce (columns of :mod:`harness.sensors.columns`, body axes, SI, ``t_s`` from the run's
GPS epoch), plus an optional reference track and the onboard estimate. Everything
downstream (navigation, scoring, run folder) is shared with simulated runs.

To add a format: write one module with an object having ``name``, ``detect`` and ``load``,
and list it in :data:`FORMATS` below.
"""
from __future__ import annotations

from pathlib import Path
from typing import Protocol

from harness.importers.common import ImportOptions, RecordedLog


class Importer(Protocol):
    name: str

    def detect(self, paths: list[Path]) -> bool:
        """True when ``paths`` look like this format (cheap: names and magic bytes)."""

    def load(self, paths: list[Path], opts: ImportOptions) -> RecordedLog:
        """Read the log; raise ValueError naming the file and what is missing."""


def _formats() -> dict[str, Importer]:
    import importlib

    table = {}
    for fmt, (mod, obj) in _MODULES.items():
        try:
            table[fmt] = getattr(importlib.import_module(f"harness.importers.{mod}"), obj)
        except ModuleNotFoundError as exc:
            if exc.name != f"harness.importers.{mod}":
                raise
    return table


#: format name -> (module, importer object); a new format is one module and one line here
_MODULES = {"csv": ("contract", "IMPORTER"), "rtklib": ("rtklib", "IMPORTER"),
            "ulog": ("ulog", "IMPORTER"), "dataflash": ("mavlink", "DATAFLASH"),
            "tlog": ("mavlink", "TLOG")}


FORMATS = ("auto", "csv", "rtklib", "ulog", "dataflash", "tlog")


def load_log(paths, fmt: str = "auto", opts: ImportOptions | None = None) -> RecordedLog:
    """Read recorded inputs with the named importer (or the first whose detect() agrees)."""
    paths = [Path(p) for p in paths]
    for p in paths:
        if not p.exists():
            raise ValueError(f"input {p}: no such file or folder")
    table = _formats()
    if fmt != "auto":
        if fmt not in table:
            if fmt in FORMATS:
                raise ValueError(f"--format {fmt!r} is not implemented yet")
            raise ValueError(f"--format {fmt!r} unknown; choose one of {', '.join(FORMATS)}")
        return table[fmt].load(paths, opts or ImportOptions())
    for imp in table.values():
        if imp.detect(paths):
            return imp.load(paths, opts or ImportOptions())
    raise ValueError(f"inputs {', '.join(map(str, paths))}: format not recognised; give "
                     f"--format ({', '.join(FORMATS[1:])})")


__all__ = ["FORMATS", "Importer", "ImportOptions", "RecordedLog", "load_log"]
