"""Campaign matrices: expansion, shared truths, stable run ids, errors naming file and key."""
from __future__ import annotations

from pathlib import Path

import pytest
from conftest import LEVEL_SHORT, ROOT, write_matrix

from harness.campaign import load_matrix
from harness.sensors.presets import CLASS_NAMES

NIGHTLY = ROOT / "trajectories" / "nightly.toml"


def test_shipped_nightly_matrix():
    m = load_matrix(NIGHTLY)
    assert m.name == "nightly"
    # acceptance: 5 classes x (free, loose) x 3 seeds x 2 outage scenarios, deep with 2
    # classes x 3 seeds x 2 outage scenarios; cruise_1h: 5 x 2.
    assert len(m.runs) == 5 * 2 * 3 * 2 + 2 * 3 * 2 + 5 * 2 and len(m.flights) == 2
    assert {r.imu for r in m.runs} == set(CLASS_NAMES)
    assert {r.scheme for r in m.runs} == {"free", "loose", "deep"}
    assert {r.imu for r in m.runs if r.scheme == "deep"} == {"tactical", "automotive"}
    assert len({r.run_id for r in m.runs}) == len(m.runs)
    # Each truth is flown once and shared by every run on it.
    per_flight = {f.flight_id: sum(r.flight_id == f.flight_id for r in m.runs) for f in m.flights}
    assert sorted(per_flight.values()) == [10, 72]
    gap = next(r for r in m.runs if r.outage == "gap_60s")
    assert gap.gnss.outages == ((300.0, 60.0),)
    assert load_matrix(NIGHTLY).fingerprint == m.fingerprint  # deterministic


def test_ci_tiny_matrix():
    m = load_matrix(ROOT / "tests" / "campaign" / "tiny.toml")  # used by nightly.yml
    assert len(m.flights) == 1 and len(m.runs) == 16 + 1  # + one deep run
    assert [r.scheme for r in m.runs].count("deep") == 1


def test_run_ids_survive_matrix_edits(tmp_path):
    """A run's id hashes its own inputs only: adding seeds keeps the ids of the others, so a
    resumed campaign with a larger matrix skips what it already has."""
    a = load_matrix(write_matrix(tmp_path / "a"))
    text = (tmp_path / "a" / "tiny.toml").read_text().replace("seeds = [1, 2]", "seeds = [1, 2, 3]")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "tiny.toml").write_text(text)
    b = load_matrix(tmp_path / "b" / "tiny.toml")
    assert {r.run_id for r in a.runs} < {r.run_id for r in b.runs}
    assert a.fingerprint != b.fingerprint
    assert len(a.runs) == 2 * 1 * 2 * 2 and len(b.runs) == 2 * 1 * 3 * 2


def _bad(tmp_path: Path, old: str, new: str) -> str:
    path = write_matrix(tmp_path)
    path.write_text(path.read_text().replace(old, new))
    with pytest.raises(ValueError) as exc:
        load_matrix(path)
    msg = str(exc.value)
    assert str(path) in msg, msg
    return msg


@pytest.mark.parametrize("old,new,words", [
    ('name = "tiny"', 'name = "tiny"\nprofile = ["x"]', ["unknown key 'profile'"]),
    ('schemes = ["free"]', 'schemes = ["kalman"]', ["schemes", "kalman", "free, loose, tight"]),
    ('imu = ["tactical", "aircraft"]', 'imu = ["tactikal"]', ["imu[0]", "tactikal"]),
    ('seeds = [1, 2]', 'seeds = "1"', ["seeds"]),
    ('seeds = [1, 2]', 'seeds = [1, 2]\noutages = ["gapp"]', ["outages", "gapp"]),
    ('gap = [[20, 20]]', 'gap = [[20, -1]]', ["outage_scenarios", "gap", "duration_s > 0"]),
    ('failed_runs = { abs = 0 }', 'failed_runs = { abs = -1 }',
     ["thresholds", "failed_runs", "abs"]),
    ('failed_runs = { abs = 0 }', 'failed_runs = { tol = 1 }', ["thresholds", "unknown key 'tol'"]),
    ('seeds = [1, 2]', 'seeds = [1, 2]\nimu_rate_hz = 70', ["imu_rate_hz", "divide"]),
])
def test_bad_matrix_names_file_and_key(tmp_path, old, new, words):
    msg = _bad(tmp_path, old, new)
    for w in words:
        assert w in msg, msg


def test_bad_profile_is_named(tmp_path):
    msg = _bad(tmp_path, str(LEVEL_SHORT), str(tmp_path / "missing.toml"))
    assert "profiles[0]" in msg and "missing.toml" in msg


def test_cli_bad_matrix_exit_2(tmp_path, capsys):
    from harness.cli import main

    path = write_matrix(tmp_path)
    path.write_text(path.read_text().replace('schemes = ["free"]', 'schemes = ["nope"]'))
    assert main(["campaign", str(path), "--quiet", "--db", str(tmp_path / "h.sqlite")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "schemes" in err
