"""A module imported at its first use, for modules that the command line imports at start.

``harness`` builds its whole parser (every sub-command's module) before it runs one, and
the live stream's sender must stay free of pandas until its first position (it forks the
live pipeline at once and imports only what it sends: docs/telemetry.md, "Limits"). A
sub-command module that uses pandas in its functions writes ``pd = LazyModule("pandas")``
instead of ``import pandas as pd``: nothing changes for its code, pandas is imported when
a function first reads an attribute of ``pd``.
"""
from __future__ import annotations

import importlib


class LazyModule:
    """Stands for the module ``name``; the first attribute read imports it."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attr: str):
        # only called for names not set on this object: every module attribute
        return getattr(importlib.import_module(self._name), attr)

    def __repr__(self) -> str:
        return f"LazyModule({self._name!r})"
