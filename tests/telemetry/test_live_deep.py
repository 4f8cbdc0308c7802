"""Issue 15, "a live stream that starts at once", for the tracking receiver and the deep
scheme: the receiver (harness/sensors/tracking_stream.py) is causal and runs chunk by chunk
with the flight, so `--gnss-model tracking` and `--scheme deep` go live, the batch run
being the same code fed the whole record.

Equality is exact (numpy.array_equal, NaN = NaN): every quantity is elementwise or a
sequential carry, every random number is drawn in epoch order from its own generator, so
there is no tolerance to derive. Truth: the analytic banked turn (no JSBSim: seconds)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from test_telemetry_live_pipeline import _assert_same, _random_chunks

from harness.config import load_aircraft
from harness.flight.analytic import circular_turn_truth
from harness.sensors.gnss_config import GnssConfig
from harness.sensors.tracking import emulate_gnss_tracking, lock_events
from harness.sensors.tracking_config import TrackingConfig
from harness.sensors.tracking_stream import TrackingStream, assign_channels

AC = load_aircraft("c172x")
LEVER = np.array([0.5, 0.0, -1.0])
DT = 0.005  # the truth step (200 Hz)


@pytest.fixture(scope="module")
def turn():
    """30 s of a 20 deg banked turn at 60 m/s, 200 Hz."""
    return circular_turn_truth(np.radians(45.0), 0.2, 1000.0, 60.0, np.radians(20.0), 30.0,
                               1.0 / DT)


def _streamed(truth, cfg, seed: int, chunk_seed: int, tcfg=None, most: int = 700,
              window_banks=None):
    """The receiver fed random truth chunks (1..most rows): (fixes, raw, frame, stream)."""
    rx = TrackingStream(cfg, LEVER, np.random.default_rng(seed), DT, tcfg, window_banks)
    fixes, raws = [], []
    for part in _random_chunks(truth, chunk_seed, most):
        f, r = rx.push(part)
        fixes.append(f)
        raws.append(r)
    f, r = rx.finish()
    fixes.append(f)
    raws.append(r)
    return (pd.concat([x for x in fixes if len(x)]),
            pd.concat([x for x in raws if len(x)], ignore_index=True), rx.pop_frame(), rx)


def _crossing_mask(truth, cfg, seed, sign: float = -1.0):
    """An elevation mask that a satellite crosses mid-record: halfway between its
    elevations at the start and at the end, for the satellite above 10 deg whose elevation
    falls (sign -1: it sets, its channel is handed over) or rises (sign +1: a free channel
    is handed to it) the most. Returns (mask_rad, its PRN)."""
    rx = emulate_gnss_tracking(truth, cfg, LEVER, np.random.default_rng(seed)).receiver
    el = rx.sky.col("elevation_rad")
    change = np.where(el[0] > np.radians(10.0), sign * (el[-1] - el[0]), -np.inf)
    s = int(np.argmax(change))
    assert change[s] > 0.0
    return 0.5 * (el[0, s] + el[-1, s]), int(rx.alm.prn[s])


def test_assignment_keeps_channels_and_hands_over_setting_satellites():
    mask = np.radians(5.0)
    el = np.radians([30.0, 60.0, 4.0, 45.0, 10.0, 80.0])
    start = assign_channels(el, mask, np.full(3, -1))
    np.testing.assert_array_equal(start, [1, 3, 5])  # the three highest, satellite order
    el2 = el.copy()
    el2[3] = np.radians(3.0)  # satellite 3 sets; 0 (30 deg) is the highest free one
    np.testing.assert_array_equal(assign_channels(el2, mask, start), [1, 0, 5])
    # fewer satellites than channels: the rest are empty (-1) until one rises
    few = assign_channels(np.radians([20.0, 2.0]), mask, np.full(3, -1))
    np.testing.assert_array_equal(few, [0, -1, -1])
    np.testing.assert_array_equal(assign_channels(np.radians([20.0, 7.0]), mask, few),
                                  [0, 1, -1])


@pytest.mark.parametrize("chunk_seed,window", [(3, None), (11, 1)])
def test_tracking_stream_in_random_chunks_equals_the_batch_receiver(turn, chunk_seed, window,
                                                                    monkeypatch):
    """Random chunk sizes (1..700 truth rows: output epochs, half-epoch grid points and
    20 ms bits straddle chunks) give emulate_gnss_tracking's fixes, raw observables and
    tracking frame bit for bit, through a jammer (losses, searches, reacquisitions) and a
    satellite setting below the mask (a hand-over): the results do not depend on the
    chunk size; nor on the live window (old epochs dropped every 50 here)."""
    from harness.sensors import tracking_stream

    monkeypatch.setattr(tracking_stream, "TRIM_EPOCHS", 50)
    base = GnssConfig(model="tracking", jamming_js=((10.0, 6.0, 48.0),))
    mask, _ = _crossing_mask(turn, base, 2)
    cfg = dataclasses.replace(base, elevation_mask_rad=mask)
    tcfg = TrackingConfig(n_channels=6)
    ref = emulate_gnss_tracking(turn, cfg, LEVER, np.random.default_rng(2), tcfg)
    fixes, raw, frame, rx = _streamed(turn, cfg, 2, chunk_seed, tcfg, window_banks=window)
    assert (rx.signal.base > 0) == (window is not None)
    _assert_same(fixes, ref.fixes, "fixes")
    _assert_same(raw, ref.raw, "raw")
    _assert_same(frame, ref.frame, "tracking frame")
    np.testing.assert_array_equal(rx.sky.sat, ref.receiver.sky.sat)
    # the scenario exercised what it should: a jammer loss and reacquisition, a hand-over
    assert len(lock_events(ref.frame)) > 0
    assert (np.diff(ref.receiver.sky.sat, axis=0) != 0).any()


@pytest.mark.parametrize("sign", [-1.0, 1.0], ids=["setting", "rising"])
def test_receiver_is_causal_and_hands_channels_over(turn, sign):
    """Nothing the receiver outputs up to t depends on the record after t: the run on the
    first 20 s gives the full run's rows up to 20 s (the fix and observables at 20 s, its
    end, included). Channels follow what the receiver knows at each output epoch: a
    satellite that sets below the mask leaves its channel at the first epoch it is below
    (the channel goes to the highest satellite above the mask not on a channel, or is left
    empty), a satellite that rises above it is given a free channel at the first epoch it
    is above; the channel's search restarts there (no lock) and it tracks the new
    satellite after the search time (reacq_delay_s, 1 s) and the first C/N0 block."""
    base = GnssConfig(model="tracking")
    mask, prn_x = _crossing_mask(turn, base, 4, sign)
    cfg = dataclasses.replace(base, elevation_mask_rad=mask)
    tcfg = TrackingConfig(n_channels=8)
    full = emulate_gnss_tracking(turn, cfg, LEVER, np.random.default_rng(4), tcfg)
    part = emulate_gnss_tracking(turn.loc[:20.0], cfg, LEVER, np.random.default_rng(4), tcfg)
    _assert_same(part.fixes, full.fixes.loc[:20.0], "fixes")
    _assert_same(part.raw, full.raw[full.raw.t_s <= 20.0].reset_index(drop=True), "raw")
    # the tracking frame up to the short record's end (its final boundary row is the end's:
    # the NCO state there, where the full run logs that epoch's correlation)
    head = part.frame[part.frame.t_s < 20.0]
    _assert_same(head, full.frame.iloc[:len(head)], "frame")
    rx = full.receiver
    sky, prn = rx.sky, full.prn
    el = sky.col("elevation_rad")
    s_x = int(np.searchsorted(rx.alm.prn, prn_x))
    on = (prn == prn_x).any(axis=1)  # the crossing satellite is on a channel
    o = int(np.flatnonzero(on != on[0])[0])  # the epoch it left / got a channel
    assert on[0] == (sign < 0)
    assert (el[o, s_x] >= mask) == (sign > 0) and (el[o - 1, s_x] >= mask) == (sign < 0)
    ch = int(np.flatnonzero(sky.sat[o] != sky.sat[o - 1])[0])
    new = int(sky.sat[o, ch])
    if sign < 0:  # the highest free satellite above the mask, or none
        free = np.setdiff1d(np.flatnonzero(el[o] >= mask), sky.sat[o - 1])
        assert new == (free[np.argmax(el[o, free])] if len(free) else -1)
    else:
        assert new == s_x and sky.sat[o - 1, ch] == -1  # an empty channel took it
    f = full.frame[full.frame.channel == ch]
    t_hand = float(sky.t_s[o])
    assert not f[(f.t_s >= t_hand) & (f.t_s < t_hand + 0.9)].code_lock.any()
    if new >= 0:
        assert f[f.t_s >= t_hand + 1.5].code_lock.all()
        assert (f[f.t_s >= t_hand].prn == rx.alm.prn[new]).all()
    else:  # an empty channel has no rows
        assert f[f.t_s >= t_hand].empty


def _live_nav(truth, scheme: str, chunk_seed: int):
    """The live pipeline's stages fed random truth chunks (1..400 rows): the IMU and
    tracking receiver streams and the filter's forward pass (FilterNavStream; deep steps
    the receiver's own clone of the channel bank on the growing signal)."""
    from harness.live import FilterNavStream
    from harness.pipeline import receiver_config
    from harness.sensors.imu import ImuStream
    from harness.sensors.streams import sensor_rngs

    cfg = receiver_config(scheme, GnssConfig(model="tracking"))
    rngs = sensor_rngs(1)
    imu = ImuStream("tactical", rngs["imu"], 100.0, DT)
    rx = TrackingStream(cfg, AC.gnss_antenna_b_m, rngs["gnss"], DT,
                        window_banks=2 if scheme == "deep" else 1)  # (as live_chunks)
    nav = FilterNavStream(scheme, "tactical", cfg, 1, AC,
                          receiver=rx if scheme == "deep" else None)
    out, fixes = [], []
    for part in _random_chunks(truth, chunk_seed, 400):
        im = imu.push(part)
        f, r = rx.push(part)
        fixes.append(f)
        out.append(nav.push(part, im, f, r))
    f, _ = rx.finish()
    assert len(f) == 0  # (only a record shorter than the first interval ends with outputs)
    out.append(nav.finish())
    assert rx.signal.base > 0  # the window dropped the epochs every bank was past
    tables = {}
    for i, name in enumerate(("nav", "sigma", "innovations", "states")):
        tables[name] = pd.concat([o[i] for o in out if o[i] is not None and len(o[i])])
    return tables, pd.concat([x for x in fixes if len(x)])


@pytest.mark.parametrize("scheme,chunk_seed", [("deep", 5), ("deep", 9), ("tight", 5)])
def test_live_filter_on_the_tracking_receiver_equals_the_batch_run(turn, scheme, chunk_seed,
                                                                   monkeypatch):
    """deep (its vector loops driven by the filter, epoch by epoch, on the signal as it
    grows) and tight on the tracking receiver's observables: the live forward pass's
    navigation, sigma, innovations and states rows equal the batch run's bit for bit, for
    two different chunkings (deep), with the live window dropping old signal epochs every
    50 (instead of 4096: the 30 s record has 1500)."""
    from harness.nav.navigate import navigate
    from harness.pipeline import emulate_sensors, receiver_config
    from harness.sensors import tracking_stream

    monkeypatch.setattr(tracking_stream, "TRIM_EPOCHS", 50)

    cfg = receiver_config(scheme, GnssConfig(model="tracking"))
    s = emulate_sensors(turn, AC, "tactical", cfg, 1, imu_rate_hz=100.0)
    ref = navigate(scheme, turn, s, AC)
    live, fixes = _live_nav(turn, scheme, chunk_seed)
    _assert_same(fixes, s.gnss, "fixes")
    for name, df in live.items():
        want = getattr(ref, name)
        if name == "innovations":
            df, want = df.reset_index(drop=True), want.reset_index(drop=True)
        _assert_same(df, want, name)
    assert (live["innovations"].kind == "pr").sum() > 100  # the receiver's rows were used


def test_live_supported_lets_deep_and_tracking_through():
    from harness.live import LIVE_SCHEMES, live_supported

    assert "deep" in LIVE_SCHEMES
    for scheme in ("free", "loose", "tight", "deep"):
        assert live_supported(scheme, GnssConfig(model="tracking")) is None
    assert live_supported("deep", GnssConfig()) is None  # (receiver_config adds tracking)
    assert "not run live" in live_supported("nonsense", GnssConfig())
