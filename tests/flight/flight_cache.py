"""Shared flights: each is flown once per test session (JSBSim is deterministic)."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from harness.config import load_aircraft, load_profile
from harness.flight.fly import fly

PROFILES = Path(__file__).parent / "profiles"


@lru_cache(maxsize=None)
def flown(profile: str, aircraft: str, truth_rate_hz: float | None = None,
          truth_increments: str = "integrated"):
    path = PROFILES / f"{profile}.toml"
    prof = load_profile(str(path) if path.exists() else profile)
    return fly(prof, load_aircraft(aircraft), truth_rate_hz=truth_rate_hz,
               truth_increments=truth_increments)


