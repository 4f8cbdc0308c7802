"""Issue 15, tracebacks: disk, file-system, database and interrupt errors end as one line
and a documented exit code (README "Exit codes"); earlier files stay as they were."""
from __future__ import annotations

import errno
import sqlite3
import subprocess
from pathlib import Path

import pytest

from harness import cli
from hardening.helpers import LEVEL_SHORT, harness, leftovers, one_line_error


def _earlier_run(folder: Path) -> dict:
    folder.mkdir(parents=True)
    (folder / "truth.parquet").write_text("the earlier run's truth")
    (folder / "config.toml").write_text("seed = 7\n")
    return {p.name: p.read_text() for p in folder.iterdir()}


def _main(capsys, *argv) -> tuple[int, str]:
    code = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def test_disk_full_during_a_run_is_exit_5_and_the_earlier_run_is_intact(tmp_path, capsys,
                                                                         monkeypatch):
    import pandas as pd

    out = tmp_path / "run"
    before = _earlier_run(out)

    def full(self, path, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(pd.DataFrame, "to_parquet", full)
    code, err = _main(capsys, "fly", LEVEL_SHORT, "--truth-only", "--quiet", "--out", out,
                      "--force")
    assert code == cli.EXIT_FILE_SYSTEM == 5
    assert "No space left on device" in err and "disk is full" in err
    assert len(err.strip().splitlines()) == 1
    assert {p.name: p.read_text() for p in out.iterdir()} == before
    assert leftovers(tmp_path) == []


def _mount_tmpfs(path: Path, options: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                       capture_output=True)
    return r.returncode == 0


@pytest.fixture
def small_disk(tmp_path):
    mnt = tmp_path / "disk"
    if not _mount_tmpfs(mnt, "size=256k"):
        pytest.skip("cannot mount a tmpfs here (needs root)")
    yield mnt
    subprocess.run(["umount", str(mnt)], check=False)


def test_a_really_full_disk_is_exit_5_without_traceback(small_disk):
    # 256 kB holds the config but not the 60 s truth at 200 Hz (~1 MB of parquet).
    r = harness("fly", LEVEL_SHORT, "--truth-only", "--quiet", "--out", small_disk / "run")
    assert r.returncode == 5, r.stderr
    assert "No space left on device" in one_line_error(r)
    assert list(small_disk.iterdir()) == []  # the half-written run was removed


def test_a_read_only_file_system_is_exit_5(tmp_path):
    mnt = tmp_path / "ro"
    if not _mount_tmpfs(mnt, "ro,size=64k"):
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        r = harness("fly", LEVEL_SHORT, "--truth-only", "--quiet", "--out", mnt / "run")
        assert r.returncode == 5, r.stderr
        assert "read-only" in one_line_error(r).lower()
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_ctrl_c_during_fly_is_exit_130_and_the_earlier_run_is_intact(tmp_path, capsys,
                                                                      monkeypatch):
    import harness.flight.fly as fly_module

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(fly_module, "fly", interrupted)
    out = tmp_path / "run"
    before = _earlier_run(out)
    code, err = _main(capsys, "fly", LEVEL_SHORT, "--truth-only", "--quiet", "--out", out,
                      "--force")
    assert code == cli.EXIT_INTERRUPTED == 130
    assert "interrupted" in err
    assert {p.name: p.read_text() for p in out.iterdir()} == before
    assert leftovers(tmp_path) == []


# --------------------------------------------------------------------- history database
def _corrupt(p: Path) -> None:
    p.write_bytes(b"this is not an sqlite database at all\n" * 200)


def _directory(p: Path) -> None:
    p.mkdir()


def _empty(p: Path) -> None:
    p.write_bytes(b"")


@pytest.mark.parametrize("make,words", [(_corrupt, "not an SQLite history database"),
                                        (_directory, "is a directory"),
                                        (_empty, "empty (0 bytes)")],
                         ids=["corrupt", "directory", "empty"])
def test_history_on_a_bad_database_is_exit_6_with_a_clear_message(tmp_path, make, words):
    db = tmp_path / "history.sqlite"
    make(db)
    for argv in (["history"], ["history", "position.rms_h_m"], ["history", "--metrics"]):
        r = harness(*argv, "--db", db)
        assert r.returncode == 6, r.stderr
        msg = one_line_error(r)
        assert words in msg and str(db) in msg
        assert "--list" not in r.stderr
    if make is _empty:
        assert db.stat().st_size == 0, "a read-only call re-created the database"


def test_a_locked_history_database_is_exit_6(tmp_path, capsys, monkeypatch):
    import harness.history as history

    db = tmp_path / "history.sqlite"
    history.History(db).close()  # a valid, empty history
    monkeypatch.setattr(history, "READ_TIMEOUT_S", 0.2)
    holder = sqlite3.connect(db)
    holder.execute("BEGIN EXCLUSIVE")
    try:
        code, err = _main(capsys, "history", "--db", db)
    finally:
        holder.rollback()
        holder.close()
    assert code == 6 and "locked" in err


@pytest.mark.parametrize("command", ["campaign", "nightly"])
def test_campaign_and_nightly_on_a_corrupt_database_are_exit_6(tmp_path, command):
    from hardening.helpers import ROOT

    db = tmp_path / "history.sqlite"
    _corrupt(db)
    r = harness(command, ROOT / "tests" / "campaign" / "tiny.toml", "--db", db, "--quiet",
                "--out", tmp_path / "out")
    assert r.returncode == 6, r.stderr
    assert "not an SQLite history database" in one_line_error(r)
    assert "--list" not in r.stderr


def test_pin_of_an_unknown_campaign_does_not_suggest_a_missing_flag(tmp_path):
    import harness.history as history

    db = tmp_path / "history.sqlite"
    history.History(db).close()
    r = harness("history", "--db", db, "--pin", "99")
    assert r.returncode == 2
    assert "--list" not in r.stderr and "no campaign with id 99" in one_line_error(r)


def test_every_exit_code_is_documented_in_the_readme():
    from hardening.helpers import ROOT

    text = (ROOT / "README.md").read_text()
    table = text[text.index("## Exit codes"):]
    for code in (cli.EXIT_OK, cli.EXIT_FAILED_RUNS, cli.EXIT_BAD_INPUT, cli.EXIT_TRIM,
                 cli.EXIT_FLIGHT, cli.EXIT_FILE_SYSTEM, cli.EXIT_DATABASE,
                 cli.EXIT_INTERRUPTED):
        assert f"| {code} |" in table, code
