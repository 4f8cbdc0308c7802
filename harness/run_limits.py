"""Limits shared by the command line and the stages, in a module that imports nothing:
``harness`` builds its whole parser before any sub-command runs, and the live stream's
sender process must stay free of pandas and numba until its first position
(docs/telemetry.md, "Limits")."""
from __future__ import annotations

#: the default per-run (and per-flight) wall-clock limit of the campaign's local pool, s
DEFAULT_TIMEOUT_S = 3600.0
