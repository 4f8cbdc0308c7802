"""A `harness process` run folder is a run folder like `harness fly`'s: the results history
takes it (`harness process ... --db`, read back by `harness history`), and `harness stream
--from` replays it."""
from __future__ import annotations

import json
import math
import sqlite3

import numpy as np
import pandas as pd
import pytest

from harness.cli import main
from harness.flight.analytic import circular_turn_truth
from harness.io import write_parquet
from harness.pipeline import emulate_sensors
from harness.sensors.gnss_config import GnssConfig
from harness.vehicle import Vehicle


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    """30 s of a level turn (tactical IMU 100 Hz, 1 Hz fixes) exported as contract CSV and
    processed back with --db."""
    root = tmp_path_factory.mktemp("consumers")
    truth = circular_turn_truth(math.radians(47.0), math.radians(8.0), 500.0, 30.0,
                                math.radians(10.0), 30.0, 100.0)
    veh = Vehicle("test", "aircraft", "", gnss_antenna_b_m=(0.0, 0.0, 0.0))
    s = emulate_sensors(truth, veh, "tactical", GnssConfig(), seed=5, imu_rate_hz=100.0)
    sim = root / "sim"
    sim.mkdir()
    write_parquet(s.imu, sim / "imu.parquet")
    write_parquet(s.gnss, sim / "gnss.parquet")
    write_parquet(truth, sim / "truth.parquet")
    assert main(["export", str(sim), "--csv", "--out", str(root / "csv")]) == 0
    out, db = root / "proc", root / "history.sqlite"
    assert main(["process", str(root / "csv"), "--format", "csv", "--imu", "tactical",
                 "--init", "gnss", "--out", str(out), "--db", str(db)]) == 0
    return out, db, json.loads((out / "metrics.json").read_text())


def test_the_history_records_the_processed_run(processed, capsys):
    out, db, m = processed
    with sqlite3.connect(db) as con:
        camp = con.execute("SELECT name, status, work_dir, n_ok FROM campaigns").fetchall()
        run = con.execute("SELECT profile, imu, scheme, outage, status FROM runs").fetchall()
        val = con.execute("SELECT value FROM metrics WHERE name = 'position.rms_h_m'"
                          ).fetchone()[0]
    assert camp == [("process", "complete", str(out.resolve()), 1)]
    assert run == [("csv", "tactical", "loose", "none", "ok")]
    assert val == m["position"]["rms_h_m"]  # the metrics.json number, stored as is
    capsys.readouterr()
    assert main(["history", "position.rms_h_m", "--db", str(db)]) == 0
    text = capsys.readouterr().out
    assert "csv/default/none/loose/tactical" in text  # profile/vehicle/outage/scheme/class
    assert main(["history", "--db", str(db)]) == 0
    assert "process" in capsys.readouterr().out


def test_the_same_folder_again_is_the_same_campaign(processed, tmp_path):
    """A campaign is its folder + fingerprint: processing the same inputs into the same
    folder again replaces the run instead of adding a campaign."""
    import tomllib

    from harness.history import History
    from harness.process_cli import record_history

    out, db, metrics = processed
    # the run's inputs as `harness process` fingerprinted them (it records with an empty
    # version field; config.toml carries the real one)
    config = {**tomllib.loads((out / "config.toml").read_text()), "harness_version": ""}
    with History(db) as h:
        n0 = len(h.campaigns())
        record_history(h, out, metrics, config)
        assert len(h.campaigns()) == n0
        assert len(h.run_records(h.campaigns()[-1]["id"])) == 1


def test_stream_from_replays_the_processed_folder(processed, tmp_path):
    out, _, _ = processed
    tlog = tmp_path / "replay.tlog"
    rc = main(["stream", "--from", str(out), "--speed", "max", "--duration-s", "3",
               "--unthrottled", "--to", "udpout:127.0.0.1:14599", "--tlog", str(tlog),
               "--quiet"])
    assert rc == 0
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog))
    pos = []
    while (msg := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        pos.append(msg)
    assert len(pos) >= 3  # a few seconds of the estimate went out
    nav = pd.read_parquet(out / "nav.parquet")
    lat = np.degrees(nav["lat_rad"].to_numpy())
    assert min(m.lat for m in pos) * 1e-7 >= lat.min() - 1e-6  # the estimate, not made up
    assert max(m.lat for m in pos) * 1e-7 <= lat.max() + 1e-6


def test_an_unusable_history_is_refused_before_processing(tmp_path, capsys):
    """--db that is not an SQLite history: exit 6 (the CLI's database code), no run folder."""
    bad = tmp_path / "history.sqlite"
    bad.write_text("not a database")
    out = tmp_path / "run"
    assert main(["process", str(tmp_path), "--format", "csv", "--db", str(bad),
                 "--out", str(out)]) == 6
    assert "history.sqlite" in capsys.readouterr().err
    assert not out.exists()
