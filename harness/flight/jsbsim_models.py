"""The aircraft models shipped with the installed JSBSim, listed without importing it: the
aircraft loader checks a model name, and the live stream's sender loads the aircraft
before its first position without JSBSim (docs/telemetry.md, "Limits")."""
from __future__ import annotations

import importlib.util
from pathlib import Path


def jsbsim_root() -> Path:
    """The installed jsbsim package's folder (its aircraft/, engine/, systems/)."""
    spec = importlib.util.find_spec("jsbsim")
    if spec is None or spec.origin is None:
        raise ImportError("the jsbsim package is not installed (pip install jsbsim)")
    return Path(spec.origin).parent


def available_models() -> list[str]:
    """Names of the aircraft models shipped with the installed JSBSim."""
    root = jsbsim_root() / "aircraft"
    return sorted(p.name for p in root.iterdir() if (p / f"{p.name}.xml").is_file())
