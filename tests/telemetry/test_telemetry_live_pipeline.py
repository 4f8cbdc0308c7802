"""Issue 15, "a live stream that starts at once": the pipeline advanced chunk by chunk
(harness/live.py) gives the batch run's rows exactly, the emulators are chunk-invariant,
`harness stream --out` writes the run folder as it goes (equal to `harness fly`'s), and a
stream stopped with Ctrl-C keeps a valid folder of what it produced and says why.

Equality is exact (numpy.array_equal, NaN = NaN): the live path runs the same kernels on
the same numbers in the same order, so there is no tolerance to derive."""
from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
from conftest import PROFILE
from mav_helpers import _die_with_parent

from harness.config import load_aircraft, load_profile
from harness.flight.analytic import stationary_truth
from harness.sensors.gnss import GnssStream, emulate_gnss
from harness.sensors.gnss_config import gnss_config_from_table
from harness.sensors.imu import ImuStream, emulate_imu
from harness.sensors.presets import load_imu_spec
from harness.sensors.streams import sensor_rngs

IMU_RATE = "200"  # the run_dir fixture's (harness fly's default)


def _assert_same(live: pd.DataFrame, batch: pd.DataFrame, what: str) -> None:
    assert len(live) == len(batch), (what, len(live), len(batch))
    assert np.array_equal(live.index.to_numpy(), batch.index.to_numpy()), what
    assert list(live.columns) == list(batch.columns), what
    for col in batch.columns:
        a, b = live[col].to_numpy(), batch[col].to_numpy()
        if a.dtype.kind in "fc":
            assert np.array_equal(a, b, equal_nan=True), (what, col)
        else:
            assert (a.astype(str) == b.astype(str)).all(), (what, col)


def _random_chunks(df: pd.DataFrame, seed: int, most: int):
    rng = np.random.default_rng(seed)
    i = 0
    while i < len(df):
        n = int(rng.integers(1, most))
        yield df.iloc[i:i + n]
        i += n


@pytest.mark.parametrize("preset", ["tactical", "icm20602"])
def test_imu_stream_is_chunk_invariant(preset):
    """Random chunk sizes (1..300 truth rows, so intervals straddle chunks) give
    emulate_imu's rows bit for bit, with every carried process on: in-run bias, random
    walk, quantization, temperature (warm-up and an air-temperature ramp through the lag)
    and vibration rectification (its 1 s window straddles chunks)."""
    truth = stationary_truth(0.7, 0.1, 100.0, 20.0, 200.0)
    t = truth.index.to_numpy()
    truth["air_temperature_degc"] = 15.0 - 0.05 * t
    # a 13 Hz, 0.5 m/s^2 vibration on x: the rectification's moving variance is not zero
    truth["dv_b_x_m_s"] = truth["dv_b_x_m_s"] + 0.5 * np.sin(2 * np.pi * 13.0 * t) / 200.0
    spec = load_imu_spec(preset)
    from dataclasses import replace
    spec = replace(spec, accel_vibration_rectification_s2_m=1e-4,
                   gyro_bias_temp_coeff_rad_s_per_degc=1e-6,
                   accel_bias_temp_coeff_m_s2_per_degc=1e-4, temp_warmup_rise_degc=5.0)
    batch, inst = emulate_imu(truth, spec, sensor_rngs(3)["imu"], rate_hz=50.0)
    assert np.any(inst.accel_vre) and np.any(inst.gyro_temp_coeff)
    stream = ImuStream(spec, sensor_rngs(3)["imu"], 50.0, 1.0 / 200.0)
    live = pd.concat([stream.push(ch) for ch in _random_chunks(truth, 1, 300)])
    _assert_same(live, batch, f"imu {preset}")


@pytest.mark.parametrize("kind, order, cutoff_hz", [("butterworth", 4, 20.0), ("cic", 3, 50.0)])
def test_imu_stream_with_anti_alias_filter_is_chunk_invariant(kind, order, cutoff_hz):
    """The spec's internal sampling and anti-alias filter carry their state between chunks:
    random chunkings give emulate_imu's rows bit for bit (a 37 Hz tone on the gyro, above
    the 25 Hz output Nyquist, keeps the filter busy)."""
    from dataclasses import replace

    truth = stationary_truth(0.7, 0.1, 100.0, 20.0, 200.0)
    t = truth.index.to_numpy()
    truth["dtheta_b_y_rad"] = truth["dtheta_b_y_rad"] + 0.01 * np.sin(2 * np.pi * 37.0 * t) / 200
    spec = replace(load_imu_spec("tactical"), anti_alias_kind=kind, anti_alias_order=order,
                   anti_alias_cutoff_hz=cutoff_hz, internal_rate_hz=200.0)
    batch, _ = emulate_imu(truth, spec, sensor_rngs(4)["imu"], rate_hz=50.0)
    plain, _ = emulate_imu(truth, load_imu_spec("tactical"), sensor_rngs(4)["imu"], rate_hz=50.0)
    assert not np.array_equal(batch["dtheta_b_y_rad"].to_numpy(), plain["dtheta_b_y_rad"].to_numpy())
    stream = ImuStream(spec, sensor_rngs(4)["imu"], 50.0, 1.0 / 200.0)
    live = pd.concat([stream.push(ch) for ch in _random_chunks(truth, 2, 300)])
    _assert_same(live, batch, f"imu anti-alias {kind}")


@pytest.mark.parametrize("world", ["known", "honest"])
def test_gnss_stream_is_chunk_invariant(run_frames, world):
    """The fixes and raw observables of the 60 s flight fed in random chunks (1..700 truth
    rows, so 1 Hz epochs fall anywhere in them) equal emulate_gnss's: clock, multipath and
    fix-error processes carried, noise drawn epoch by epoch; in the honest world also the
    signal-in-space, ionosphere and troposphere processes."""
    from dataclasses import replace

    truth = run_frames["truth"]
    profile = load_profile(PROFILE)
    aircraft = load_aircraft(profile.aircraft)
    cfg = replace(gnss_config_from_table(profile.gnss, "level_short [gnss]"), world=world)
    assert cfg.multipath and cfg.iono and cfg.tropo  # the carried processes are exercised
    fixes, raw = emulate_gnss(truth, cfg, aircraft.gnss_antenna_b_m, sensor_rngs(5)["gnss"])
    stream = GnssStream(cfg, aircraft.gnss_antenna_b_m, sensor_rngs(5)["gnss"], 1 / 200.0)
    parts = [stream.push(ch) for ch in _random_chunks(truth, 2, 700)]
    _assert_same(pd.concat([p[0] for p in parts]), fixes, "gnss fixes")
    _assert_same(pd.concat([p[1] for p in parts], ignore_index=True), raw, "gnss raw")


def _receiver():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    return sock


def _stream_cmd(port: int, out, *extra) -> list[str]:
    return [sys.executable, "-m", "harness.cli", "stream", str(PROFILE), "--imu", "tactical",
            "--imu-rate-hz", IMU_RATE, "--quiet", "--to", f"udpout:127.0.0.1:{port}",
            "--out", str(out), *extra]


def test_live_stream_folder_equals_the_batch_run(run_dir, tmp_path):
    """`harness stream level_short --out DIR` (live: flight, sensors and navigation in lock
    step with the stream) writes truth/imu/gnss/gnss_raw/nav.parquet equal, row for row
    and bit for bit, to `harness fly level_short --scheme free` (the batch run, same seed);
    the folder replays with `--from` (its config.toml is complete)."""
    sock = _receiver()
    out = tmp_path / "live"
    try:
        r = subprocess.run(_stream_cmd(sock.getsockname()[1], out, "--speed", "max",
                                       "--unthrottled", "--summary", str(tmp_path / "s.json")),
                           capture_output=True, text=True, timeout=600)
    finally:
        sock.close()
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["mode"] == "live"
    assert summary["sent"]["GLOBAL_POSITION_INT"] == 601  # 60 s at 10 Hz, both ends
    # every fix delivered within the timeline went out once (GPS_RAW_INT at each fix),
    # though the sender never waits for a fix to be produced, only for the run up to its
    # next event
    nav, fixes = (pd.read_parquet(run_dir / f"{k}.parquet") for k in ("nav", "gnss"))
    t_del = fixes["t_deliver_s"].to_numpy()
    due = (t_del >= nav.index[0] - 1e-9) & (t_del <= nav.index[-1] + 1e-9)
    assert summary["sent"]["GPS_RAW_INT"] == int(due.sum()) > 50
    for name in ("truth", "imu", "gnss", "gnss_raw", "nav"):
        _assert_same(pd.read_parquet(out / f"{name}.parquet"),
                     pd.read_parquet(run_dir / f"{name}.parquet"), name)
    info = json.loads((out / "stream.json").read_text())
    assert info["status"] == "complete" and not (out / "failure.json").exists()
    # the sender's waits for the pipeline: recorded in both (how many: machine speed)
    assert info["producer_waits"] == summary["producer_waits"]
    assert summary["producer_waits"]["longest_s"] <= summary["producer_waits"]["total_s"]
    from harness.telemetry.timeline import read_run_info
    ri = read_run_info(out)
    assert (ri.scheme, ri.imu_rate_hz, ri.truth_rate_hz) == ("free", 200.0, 200.0)


def test_ctrl_c_keeps_a_valid_folder_of_what_was_streamed(run_dir, tmp_path):
    """SIGINT a real-time live stream after its first positions: exit 130, the folder is in
    place (not left in staging) with valid Parquet tables that are a prefix of the batch
    run's, and stream.json / failure.json say it was interrupted."""
    sock = _receiver()
    out = tmp_path / "cut"
    proc = subprocess.Popen(_stream_cmd(sock.getsockname()[1], out, "--speed", "1"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=_die_with_parent)
    try:
        from pymavlink.dialects.v20 import ardupilotmega as mav
        parser = mav.MAVLink(None)
        parser.robust_parsing = True
        positions, t_end = 0, time.monotonic() + 300
        while positions < 20 and time.monotonic() < t_end and proc.poll() is None:
            try:
                msgs = parser.parse_buffer(sock.recv(65535)) or []
            except socket.timeout:
                continue
            positions += sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs)
        assert positions >= 20, proc.stderr.read().decode()[-2000:] if proc.poll() else ""
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(60)
    finally:
        sock.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    err = proc.stderr.read().decode()
    assert rc == 130, err[-2000:]
    assert "interrupted" in err
    info = json.loads((out / "stream.json").read_text())
    failure = json.loads((out / "failure.json").read_text())
    assert info["status"] == "interrupted" and failure["reason"] == "interrupted"
    assert not list(tmp_path.glob(".cut.*"))  # the staging folder was moved into place
    for name in ("truth", "imu", "nav"):
        part = pd.read_parquet(out / f"{name}.parquet")
        full = pd.read_parquet(run_dir / f"{name}.parquet")
        # what the pipeline had produced when the signal came: the producer runs ahead of
        # the real-time sender (bounded queue), so on a fast machine it may be the whole run
        assert 0 < len(part) <= len(full), name
        assert len(part) == info["rows"][name]
        _assert_same(part, full.iloc[:len(part)], name)


def test_out_is_checked_before_anything_flies(tmp_path, run_dir, capsys):
    """A non-empty --out is refused (exit 2 naming it and --force) before flying or
    sending, and leaves the folder as it was; --out with a replay (--from) is bad input."""
    from mav_helpers import free_udp_port

    from harness.cli import main

    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("an earlier run")
    to = ["--to", f"udpout:127.0.0.1:{free_udp_port()}", "--quiet"]
    assert main(["stream", str(PROFILE), "--out", str(out), *to]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "--force" in err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert not list(tmp_path.glob(".o.*"))  # no staging folder left behind
    assert main(["stream", "--from", str(run_dir), "--out", str(tmp_path / "r"), *to]) == 2
    assert "--out" in capsys.readouterr().err


def test_producer_waits_record_the_stalls():
    """The sender's waits for the pipeline: count, total, the longest and when, and every
    wait of STALL_S or more (at most MAX_LISTED of them) as [run time, seconds]."""
    from harness.telemetry.livefeed import ProducerWaits

    w = ProducerWaits()
    for t, s in [(0.5, 0.05), (12.0, 1.5), (14.0, 0.2), (30.0, 52.0)]:
        w.add(t, s)
    d = w.as_dict()
    assert (d["count"], d["total_s"], d["longest_s"], d["longest_at_run_s"]) == (
        4, 53.75, 52.0, 30.0)
    assert d["stalls_over_1_s"] == [[12.0, 1.5], [30.0, 52.0]]
    for k in range(3 * w.MAX_LISTED):
        w.add(40.0 + k, 2.0)
    assert len(w.as_dict()["stalls_over_1_s"]) == w.MAX_LISTED
