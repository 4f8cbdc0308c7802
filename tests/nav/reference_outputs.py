"""Short reference runs of every scheme and the hashes of their outputs.

Run as a script (``.venv/bin/python tests/nav/reference_outputs.py``) to print the hashes;
tests/nav/test_reference_outputs.py asserts them. The expected values there were computed
from the code before the Coupling refactor (branch point b5cff46), so a refactor that
changes any number of nav, sigma, innovations or states output fails the test.

The runs: level_short (60 s cruise, calm air) with the tactical IMU for free, loose (15 and
21 states, truth and gnss init), tight; and a short ground-hold-then-takeoff profile with
the automotive IMU (cannot gyrocompass: heading reset from the GNSS track) and loose / tight
``init="ground"`` (ZUPT fine alignment, clock initialisation).
"""
from __future__ import annotations

import hashlib
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
from flight_cache import flown  # noqa: E402

from harness.config import load_aircraft  # noqa: E402
from harness.nav.filter import FilterOptions  # noqa: E402
from harness.nav.navigate import navigate  # noqa: E402
from harness.pipeline import emulate_sensors  # noqa: E402
from harness.sensors.gnss_config import GnssConfig  # noqa: E402

GROUND_PROFILE = """name = "ground_short"
description = "test: 80 s parked, takeoff, climb"
aircraft = "c172x"
[start]
mode = "runway"
lat_deg = 45.0
lon_deg = 6.0
alt_m = 300
heading_deg = 45
[[maneuver]]
type = "hold_ground"
duration_s = 80
[[maneuver]]
type = "takeoff"
climb_to_agl_m = 100
[[maneuver]]
type = "level"
duration_s = 10
"""

#: the integrity of b5cff46 (hard chi-square gate, inflation after 10 rejected epochs)
B5 = {"robust": "none", "max_rejected_run": 10}

#: (name, profile, imu, scheme, init, FilterOptions kwargs)
CASES = (
    ("free", "level_short", "tactical", "free", "truth", B5),
    ("loose", "level_short", "tactical", "loose", "truth", B5),
    ("loose21_gnss", "level_short", "tactical", "loose", "gnss", {"scale_factors": True, **B5}),
    ("tight", "level_short", "tactical", "tight", "truth", B5),
    ("tight_nodoppler", "level_short", "tactical", "tight", "truth", {"use_doppler": False, **B5}),
    ("loose_ground", "ground", "automotive", "loose", "ground", {"align_s": 75.0, **B5}),
    ("tight_ground", "ground", "automotive", "tight", "ground", {"align_s": 75.0, **B5}),
)


@lru_cache(maxsize=None)
def _truth(profile: str):
    if profile == "ground":
        d = Path(tempfile.mkdtemp(prefix="ground_short_"))
        (d / "ground_short.toml").write_text(GROUND_PROFILE)
        return flown(str(d / "ground_short.toml"), "c172x").truth
    return flown(profile, "c172x").truth


def digest(df: pd.DataFrame | None) -> str:
    """sha256 over the column names, the index and every column's values (bytes)."""
    if df is None:
        return "none"
    h = hashlib.sha256()
    h.update(repr(list(df.columns)).encode())
    h.update(np.ascontiguousarray(df.index.to_numpy(dtype=float)).tobytes())
    for col in df.columns:
        v = df[col]
        if isinstance(v.dtype, pd.CategoricalDtype) or v.dtype == object:
            h.update("|".join(map(str, v.astype(str))).encode())
        else:
            h.update(np.ascontiguousarray(v.to_numpy()).tobytes())
    return h.hexdigest()[:16]


def run_case(name: str):
    _, profile, imu, scheme, init, kw = next(c for c in CASES if c[0] == name)
    truth = _truth(profile)
    ac = load_aircraft("c172x")
    s = emulate_sensors(truth, ac, imu, GnssConfig(), 1, 100.0)
    return navigate(scheme, truth, s, ac, init=init, options=FilterOptions(**kw))


#: the innovations columns of the reference code (later columns are not hashed)
INNOVATION_COLS_B5CFF46 = ["t_s", "t_update_s", "kind", "channel", "innovation", "sigma",
                           "ratio", "accepted"]


def case_hashes(name: str) -> dict[str, str]:
    res = run_case(name)
    out = {k: digest(getattr(res, k)) for k in ("nav", "nav_smoothed", "sigma",
                                                 "sigma_smoothed", "states")}
    inn = res.innovations
    out["innovations"] = digest(None if inn is None else inn[INNOVATION_COLS_B5CFF46])
    return out


if __name__ == "__main__":
    import json

    print(json.dumps({name: case_hashes(name) for name, *_ in CASES}, indent=1))
