"""Bad input gets a clear error; same inputs give identical truth; no stray files."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness.config import load_aircraft, load_profile
from harness.flight.fly import FlightFailure, fly

PROFILES = Path(__file__).parent / "profiles"
HARNESS = [sys.executable, "-m", "harness.cli"]


def _write(tmp_path, text, name="p.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


BASE = """name = "t"
description = "test"
aircraft = "c172x"
[start]
mode = "airborne"
lat_deg = 45.0
lon_deg = 6.0
heading_deg = 90
"""


def test_unknown_aircraft_lists_available():
    with pytest.raises(ValueError) as e:
        load_aircraft("no_such_plane")
    assert "c172x" in str(e.value) and "global5000" in str(e.value) and "737" in str(e.value)


def test_unknown_maneuver_names_file_and_choices(tmp_path):
    p = _write(tmp_path, BASE + '[[maneuver]]\ntype = "loop_the_loop"\n')
    with pytest.raises(ValueError) as e:
        load_profile(str(p))
    msg = str(e.value)
    assert str(p) in msg and "loop_the_loop" in msg and "roller_coaster" in msg


def test_unknown_key_names_file_key_and_allowed(tmp_path):
    p = _write(tmp_path, BASE + '[[maneuver]]\ntype = "turn"\nbank_deg = 30\n'
               'heading_change_deg = 90\nbank_angle = 3\n')
    with pytest.raises(ValueError) as e:
        load_profile(str(p))
    msg = str(e.value)
    assert str(p) in msg and "'bank_angle'" in msg and "bank_<deg|rad>" in msg


def test_wrong_unit_and_type(tmp_path):
    p = _write(tmp_path, BASE + '[[maneuver]]\ntype = "level"\nduration_parsec = 3\n')
    with pytest.raises(ValueError, match="duration_parsec"):
        load_profile(str(p))
    p = _write(tmp_path, BASE + '[[maneuver]]\ntype = "level"\nduration_s = "long"\n')
    with pytest.raises(ValueError, match="'duration_s' must be a number"):
        load_profile(str(p))
    p = _write(tmp_path, BASE + '[[maneuver]]\ntype = "level"\nduration_s = 3\nduration_min = 1\n')
    with pytest.raises(ValueError, match="given twice"):
        load_profile(str(p))


def test_bank_beyond_envelope_rejected(tmp_path):
    p = _write(tmp_path, BASE + '[[maneuver]]\ntype = "turn"\nbank_deg = 70\n'
               'heading_change_deg = 90\n')
    with pytest.raises(ValueError, match="max_bank"):
        fly(load_profile(str(p)), load_aircraft("c172x"))


def test_bad_aircraft_file_names_key(tmp_path):
    src = (Path(__file__).parents[2] / "aircraft" / "c172x.toml").read_text()
    p = _write(tmp_path, src.replace("max_bank_deg", "max_bank_furlongs"), "a.toml")
    with pytest.raises(ValueError) as e:
        load_aircraft(str(p))
    assert str(p) in str(e.value) and "max_bank_furlongs" in str(e.value)


def test_stall_fails_keeps_partial_truth(tmp_path):
    """Commanding a climb far beyond what a C172 can do at low speed stalls it."""
    p = _write(tmp_path, BASE + 'cas_kt = 62\n[[maneuver]]\ntype = "level"\nduration_s = 5\n'
               '[[maneuver]]\ntype = "roller_coaster"\nnz_min_g = 0.9\nnz_max_g = 3.5\n'
               'cycles = 1\ngamma_limit_deg = 60\n')
    with pytest.raises(FlightFailure) as e:
        fly(load_profile(str(p)), load_aircraft("c172x"))
    assert "stall" in e.value.reason
    partial = e.value.partial.truth
    assert len(partial) > 5 * 200 and partial.index[-1] > 5.0


def test_cli_failure_writes_truth_and_reason(tmp_path):
    p = _write(tmp_path, BASE + 'cas_kt = 62\n[[maneuver]]\ntype = "level"\nduration_s = 5\n'
               '[[maneuver]]\ntype = "roller_coaster"\nnz_min_g = 0.9\nnz_max_g = 3.5\n'
               'cycles = 1\ngamma_limit_deg = 60\n')
    out = tmp_path / "run"
    r = subprocess.run(HARNESS + ["fly", str(p), "--truth-only", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 4, r.stderr
    assert "stall" in r.stderr
    assert (out / "truth.parquet").exists() and (out / "failure.json").exists()
    assert "stall" in (out / "failure.json").read_text()
    assert pd.read_parquet(out / "truth.parquet").index[-1] > 5.0


def test_cli_bad_input_exit_code(tmp_path):
    r = subprocess.run(HARNESS + ["fly", "acceptance", "--aircraft", "zeppelin", "--truth-only"],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "zeppelin" in r.stderr and "c172x" in r.stderr
    assert not any(tmp_path.iterdir()), "nothing written on bad input"


def test_same_seed_identical_and_no_interference():
    prof = load_profile(str(PROFILES / "level_short.toml"))
    turb = load_profile("roller_coaster")
    a = fly(prof, load_aircraft("c172x")).truth
    other = fly(turb, load_aircraft("global5000"))  # a different flight in between
    b = fly(prof, load_aircraft("c172x")).truth
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert len(other.truth) > 0


def test_turbulence_seeded(tmp_path):
    text = BASE + ('[environment]\nturbulence = "moderate"\n[[maneuver]]\ntype = "level"\n'
                   'duration_s = 20\n')
    prof = load_profile(str(_write(tmp_path, text)))
    ac = load_aircraft("c172x")
    a = fly(prof, ac, seed=5).truth
    b = fly(prof, ac, seed=5).truth
    c = fly(prof, ac, seed=6).truth
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert np.abs(a.wind_n_m_s - c.wind_n_m_s).max() > 0.01, "different seed, different gusts"
    assert a.wind_d_m_s.std() > 0.05, "moderate turbulence is felt"


def test_cli_writes_outputs_and_no_stray_files(tmp_path):
    work = tmp_path / "cwd"
    work.mkdir()
    out = tmp_path / "run"
    r = subprocess.run(HARNESS + ["fly", str(PROFILES / "level_short.toml"), "--truth-only",
                                  "--quiet", "--out", str(out)],
                       capture_output=True, text=True, cwd=work)
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(work)) == [], "JSBSim must not write into the working directory"
    assert {"truth.parquet", "config.toml", "truth.png", "maneuvers.json"} <= set(os.listdir(out))
    import tomllib

    cfg = tomllib.loads((out / "config.toml").read_text())
    assert cfg["seed"] == 1 and cfg["aircraft"]["jsbsim_model"] == "c172x"
    assert cfg["profile"]["maneuver"][0]["type"] == "level"
    tr = pd.read_parquet(out / "truth.parquet")
    assert tr.index.name == "t_s" and tr.index[-1] == pytest.approx(60.0, abs=0.05)


def test_cli_list():
    r = subprocess.run(HARNESS + ["list", "maneuvers"], capture_output=True, text=True)
    assert r.returncode == 0
    for name in ("hold_ground", "takeoff", "turn", "doublet", "3211", "sideslip",
                 "roller_coaster", "windup_turn", "waypoints", "accelerate"):
        assert name in r.stdout
    r = subprocess.run(HARNESS + ["list", "profiles"], capture_output=True, text=True)
    for name in ("acceptance", "ground_align_takeoff", "sysid", "turns", "roller_coaster",
                 "cruise_1h"):
        assert name in r.stdout


def test_models_open_no_sockets_and_write_no_files(tmp_path, monkeypatch):
    """c172x ships SOCKET and CSV <output>s (and <input> in some versions): the copy has none,
    and flying it writes nothing into the working directory (the raw model writes a CSV)."""
    import shutil
    import xml.etree.ElementTree as ET

    from harness.flight.jsbsim_model import JSBSIM_ROOT, JsbsimAircraft, _sanitise

    xml = tmp_path / "c172x.xml"
    shutil.copy(JSBSIM_ROOT / "aircraft" / "c172x" / "c172x.xml", xml)
    tags = lambda: [c.tag for c in ET.parse(xml).getroot()]  # noqa: E731
    assert "output" in tags()  # its <input port="1137"/> is commented out in JSBSim 1.3
    _sanitise(xml)
    assert "input" not in tags() and "output" not in tags()
    assert "flight_control" in tags(), "everything else is kept"
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    ac = JsbsimAircraft("c172x", 1 / 200)
    ac.fdm.run_ic()
    for _ in range(50):
        ac.step()
    assert list(work.iterdir()) == []


def test_trim_failure_is_reported(tmp_path, monkeypatch, capsys):
    import harness.flight.fly as fly_module
    from harness.cli import main
    from harness.flight.jsbsim_model import TrimError

    p = _write(tmp_path, BASE + 'cas_kt = 20\n[[maneuver]]\ntype = "level"\nduration_s = 5\n')
    with pytest.raises(TrimError, match="could not trim c172x") as e:
        fly(load_profile(str(p)), load_aircraft("c172x"))
    # The command line refuses 20 kt before flying (below the envelope's stall speed, issue
    # 15), so a trim failure reaches it only from an in-envelope request JSBSim cannot trim.
    out = tmp_path / "run"
    r = subprocess.run(HARNESS + ["fly", str(p), "--truth-only", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "stall_cas" in r.stderr and not out.exists()
    trim_error = e.value

    def untrimmable(*a, **k):
        raise trim_error

    monkeypatch.setattr(fly_module, "fly", untrimmable)
    ok = _write(tmp_path, BASE + 'cas_kt = 90\n[[maneuver]]\ntype = "level"\nduration_s = 5\n',
                name="ok.toml")
    assert main(["fly", str(ok), "--truth-only", "--quiet", "--out", str(out)]) == 3
    assert "trim" in capsys.readouterr().err
    assert "trim" in (out / "failure.json").read_text()


def test_ground_impact_detected(tmp_path):
    p = _write(tmp_path, BASE + 'alt_m = 300\n[[maneuver]]\ntype = "descend"\nalt_m = -100\n'
               'rate_fpm = 600\n')
    with pytest.raises(FlightFailure) as e:
        fly(load_profile(str(p)), load_aircraft("c172x"))
    assert "ground impact" in e.value.reason
    tr = e.value.partial.truth
    assert tr.alt_m.iloc[-1] < 5.0 and tr.alt_m.iloc[0] > 290.0
