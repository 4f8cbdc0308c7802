"""Tiny campaigns shared by the campaign tests (each flown and run once per session)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LEVEL_SHORT = ROOT / "tests" / "flight" / "profiles" / "level_short.toml"

# A profile that flies into the ground: a real physical failure, reported by the flight.
CRASH_PROFILE = ROOT / "tests" / "flight" / "profiles" / "crash.toml"

TINY = """name = "{name}"
description = "test matrix"
notes = "{notes}"
profiles = {profiles}
imu = ["tactical", "aircraft"]
schemes = {schemes}
seeds = [1, 2]
[outage_scenarios]
none = []
gap = [[20, 20]]
[thresholds]
"position.rms_h_m" = {{ rel = 0.10, abs = 0.01 }}
"drift.time_to_100m_s" = {{ rel = 0.10 }}
failed_runs = {{ abs = 0 }}
"""


def write_matrix(folder: Path, name: str = "tiny", profiles=None, schemes=("free",),
                 notes: str = "plain notes") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    profiles = profiles or [str(LEVEL_SHORT)]
    text = TINY.format(name=name, notes=notes, profiles=_toml_list(profiles),
                       schemes=_toml_list(schemes))
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def _toml_list(items) -> str:
    return "[" + ", ".join(f'"{x}"' for x in items) + "]"


def harness(*args, timeout=600, check_rc=None):
    r = subprocess.run([sys.executable, "-m", "harness.cli", *map(str, args)],
                       capture_output=True, text=True, timeout=timeout)
    if check_rc is not None:
        assert r.returncode == check_rc, (r.returncode, r.stdout[-3000:], r.stderr[-3000:])
    return r


@pytest.fixture(scope="session")
def crash_profile(tmp_path_factory) -> Path:
    return CRASH_PROFILE


@pytest.fixture(scope="session")
def pool_campaign(tmp_path_factory, crash_profile):
    """level_short (ok) and crash (the flight fails) x tactical, aircraft x free x 2 seeds x
    2 outage scenarios, on the local pool, recorded in a history database."""
    from harness.campaign import load_matrix, run_campaign
    from harness.history import History

    d = tmp_path_factory.mktemp("pool")
    m = load_matrix(write_matrix(d, profiles=[str(LEVEL_SHORT), str(crash_profile)]))
    with History(d / "history.sqlite") as h:
        outcome = run_campaign(m, d / "out", history=h, workers=2, progress=False)
    return {"dir": d, "matrix": m, "outcome": outcome, "db": d / "history.sqlite"}


WEIRD_NAME = 'lvl <u>"x"</u> & co'
WEIRD_NOTES = "<script>alert('n')</script> & notes"


@pytest.fixture(scope="session")
def nights(tmp_path_factory):
    """Three nights of `harness nightly` on a tiny matrix in one history database:
    night 1 and 2 identical (deterministic); before night 3 the history's night-2 RMS values
    are halved and a baseline summary.json with a halved time to 100 m is given, so night 3
    regresses against both the previous night and the pinned baseline."""
    import json
    import sqlite3

    d = tmp_path_factory.mktemp("nightly")
    prof = d / "weird.toml"
    prof.write_text(LEVEL_SHORT.read_text().replace('name = "level_short"',
                                                    f"name = '{WEIRD_NAME}'"))
    matrix = write_matrix(d, name="tiny_nightly", profiles=[str(prof)], schemes=("free",),
                          notes=WEIRD_NOTES.replace('"', "'"))
    db = d / "history.sqlite"
    res = {"dir": d, "matrix": matrix, "db": db}
    for night in (1, 2):
        res[night] = harness("nightly", matrix, "--out", d / f"n{night}", "--db", db, "--quiet")
    con = sqlite3.connect(db)
    with con:  # what night 2 would have been with a filter twice as good
        con.execute("UPDATE metrics SET value = value * 0.5 WHERE name = 'position.rms_h_m' "
                    "AND run_pk IN (SELECT id FROM runs WHERE campaign_id = 2)")
        con.execute("UPDATE runs SET metrics_json = json_set(metrics_json, '$.position.rms_h_m',"
                    " json_extract(metrics_json, '$.position.rms_h_m') * 0.5) "
                    "WHERE campaign_id = 2 AND status = 'ok'")
    con.close()
    base = json.loads((d / "n1" / "summary.json").read_text())
    for g in base["groups"].values():
        s = g["metrics"].get("drift.time_to_100m_s")
        if s and s["n"]:
            s["mean"] *= 2.0  # the baseline reached 100 m twice as late
    (d / "baseline.json").write_text(json.dumps(base))
    res[3] = harness("nightly", matrix, "--out", d / "n3", "--db", db, "--quiet",
                     "--baseline", d / "baseline.json")
    return res
