"""Issue 15, silent data loss: a run never mixes its files with an earlier run's."""
from __future__ import annotations

import json

import pandas as pd
import pytest

from hardening.helpers import CRASH, LEVEL_SHORT, harness, leftovers, one_line_error

STALE = ("sigma.parquet", "innovations.parquet", "nav_smoothed.parquet", "states.parquet",
         "metrics.json")


def _stale_run(folder):
    folder.mkdir(parents=True)
    for name in STALE:
        (folder / name).write_text("an earlier loose run")
    return {p.name: p.read_text() for p in folder.iterdir()}


def test_an_earlier_run_folder_is_refused_without_force(tmp_path):
    out = tmp_path / "run"
    before = _stale_run(out)
    r = harness("fly", LEVEL_SHORT, "--truth-only", "--quiet", "--out", out)
    assert r.returncode == 2
    assert "--force" in one_line_error(r) and str(out) in r.stderr
    assert {p.name: p.read_text() for p in out.iterdir()} == before
    assert leftovers(tmp_path) == []


def test_force_replaces_the_earlier_run_entirely(tmp_path):
    out = tmp_path / "run"
    _stale_run(out)
    r = harness("fly", LEVEL_SHORT, "--truth-only", "--quiet", "--out", out, "--force")
    assert r.returncode == 0, r.stderr
    names = {p.name for p in out.iterdir()}
    assert not names & set(STALE), "files of the earlier run survived beside the new one"
    assert {"truth.parquet", "config.toml", "maneuvers.json", "truth.png"} <= names
    assert leftovers(tmp_path) == []


def test_a_failed_flight_keeps_its_own_files_and_no_earlier_ones(tmp_path):
    prof = tmp_path / "crash.toml"
    prof.write_text(CRASH)
    out = tmp_path / "run"
    _stale_run(out)
    (out / "truth.parquet").write_text("the truth of an earlier run")
    r = harness("fly", prof, "--truth-only", "--quiet", "--out", out, "--force")
    assert r.returncode == 4, r.stderr
    names = {p.name for p in out.iterdir()}
    assert "failure.json" in names and not names & set(STALE)
    assert json.loads((out / "failure.json").read_text())["stage"] == "flight"
    assert len(pd.read_parquet(out / "truth.parquet")) > 0  # this run's partial truth
    assert leftovers(tmp_path) == []


def test_bad_input_found_after_the_flight_leaves_the_earlier_run_as_it_was(tmp_path):
    # level_short flies 60 s; 100 s is within its maneuvers' time limits (so not refused
    # before flying) but after the actual end, found once the flight is known.
    out = tmp_path / "run"
    before = _stale_run(out)
    r = harness("fly", LEVEL_SHORT, "--sensors-only", "--quiet", "--out", out, "--force",
                "--gnss-outage", "100:10")
    assert r.returncode == 2
    assert "after the end of the flight" in one_line_error(r)
    assert {p.name: p.read_text() for p in out.iterdir()} == before
    assert leftovers(tmp_path) == []


def test_run_folder_commit_swaps_and_discard_keeps(tmp_path):
    from harness.io import RunFolder

    target = tmp_path / "t"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(ValueError, match="not empty"):
        RunFolder(target)
    rf = RunFolder(target, force=True)
    (rf.path / "new.txt").write_text("new")
    assert (target / "old.txt").is_file()  # nothing changes before the commit
    rf.commit()
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]
    rf2 = RunFolder(target, force=True)
    (rf2.path / "other.txt").write_text("x")
    rf2.discard()
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]
    assert leftovers(tmp_path) == []


def test_out_that_is_a_file_or_under_a_file_is_bad_input(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    for out in (f, f / "run"):
        r = harness("fly", LEVEL_SHORT, "--truth-only", "--quiet", "--out", out)
        assert r.returncode == 2
        assert "is a file, not a folder" in one_line_error(r)
    assert f.read_text() == "x"
