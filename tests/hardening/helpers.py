"""Shared helpers of the hardening tests: the CLI as a subprocess and small profiles."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LEVEL_SHORT = ROOT / "tests" / "flight" / "profiles" / "level_short.toml"
HARNESS = [sys.executable, "-m", "harness.cli"]

# An airborne profile template: {start}, {settings} and {maneuver} are filled per test.
AIRBORNE = """name = "{name}"
description = "hardening test profile"
aircraft = "c172x"
[settings]
{settings}
[start]
mode = "airborne"
lat_deg = {lat}
lon_deg = 6.0
alt_m = {alt}
heading_deg = 90
cas_kt = {cas}
[[maneuver]]
{maneuver}
"""

# A profile that flies into the ground: a real physical failure (exit 4).
CRASH = (ROOT / "tests" / "flight" / "profiles" / "crash.toml").read_text()


def profile(tmp: Path, name="p", settings="", lat=45.0, alt=1000.0, cas=100.0,
            maneuver='type = "level"\nduration_s = 5') -> Path:
    path = tmp / f"{name}.toml"
    path.write_text(AIRBORNE.format(name=name, settings=settings, lat=lat, alt=alt, cas=cas,
                                    maneuver=maneuver))
    return path


def harness(*args, cwd=None, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(HARNESS + [str(a) for a in args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=600)


def one_line_error(r: subprocess.CompletedProcess) -> str:
    """The error a failed command printed: one line, no traceback."""
    assert "Traceback" not in r.stderr, r.stderr
    lines = [x for x in r.stderr.strip().splitlines() if x.strip()]
    assert lines, "no message on stderr"
    return lines[-1]


def leftovers(folder: Path) -> list[str]:
    """Hidden staging folders / temporary files a run left beside its target."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))
