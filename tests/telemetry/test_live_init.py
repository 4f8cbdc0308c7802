"""Issue 15, "a live stream that starts at once": the filter's non-truth starts (init
"gnss", init "ground" with its alignment) and adaptive noise (--adaptive) advance with the
stream (harness.live.FilterNavStream, harness/nav/forward_stream.py).

Each test runs the batch pipeline in-process (fly, emulate_sensors, navigate with the same
init and options, as `harness fly` does) and feeds the same IMU rows in random chunks
(1..300 rows: epochs, deliveries, the start and the window's rebasing fall anywhere), each
fix and its raw observables once the IMU has reached its time of validity (as the live
pipeline delivers them, a fix comes with the truth row it is valid at). The navigation,
sigma, states and innovation rows must equal the batch filter's bit for bit (NaN = NaN):
the live pass runs the batch pass's own methods on the same numbers in the same order,
so there is no tolerance to derive. Modelled fixes (``fix_source = "model"``): the loose
scheme's fix-error sigma is a median over the fixes, the same constant from the first
fix (least-squares fixes: docs/telemetry.md)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_telemetry_live_pipeline import _assert_same, _random_chunks

PROFILES = Path(__file__).parents[1] / "flight" / "profiles"
TRUTH_RATE_HZ = 200.0
IMU_RATE_HZ = 100.0


def _profile(tmp_path, name: str, edit=None):
    """A test profile with modelled fixes (and ``edit`` applied to its text)."""
    from harness.config import load_profile

    text = (PROFILES / f"{name}.toml").read_text()
    text = text.replace('aircraft = "c172x"\n',
                        'aircraft = "c172x"\n[gnss]\nfix_source = "model"\n', 1)
    if edit is not None:
        text = edit(text)
    assert "fix_source" in text
    path = tmp_path / f"{name}_live.toml"
    path.write_text(text)
    return load_profile(path)


def _cut(parts, cuts):
    """The chunks, each one that spans a time in ``cuts`` split there (a chunk ends at the
    last IMU row before it)."""
    for part in parts:
        t = part.index.to_numpy()
        at = sorted({int(np.searchsorted(t, x)) for x in cuts if t[0] < x <= t[-1]})
        for a, b in zip([0] + at, at + [len(part)]):
            yield part.iloc[a:b]


def _batch_and_live(profile, scheme, init, opts, gnss=None, seed=11, chunk_seed=3,
                    cuts=None):
    """(batch NavResult, live tables {name: frame}, the FilterNavStream). ``cuts(res)``:
    times where a chunk must end (besides the random ends)."""
    from harness.config import load_aircraft
    from harness.flight.fly import fly
    from harness.live import FilterNavStream
    from harness.nav.navigate import navigate
    from harness.pipeline import emulate_sensors
    from harness.sensors.gnss_config import gnss_config_from_table

    aircraft = load_aircraft(profile.aircraft)
    cfg = gnss_config_from_table(profile.gnss, "test [gnss]")
    if gnss:
        cfg = dataclasses.replace(cfg, **gnss)
    truth = fly(profile, aircraft, truth_rate_hz=TRUTH_RATE_HZ, seed=seed).truth
    s = emulate_sensors(truth, aircraft, "tactical", cfg, seed, imu_rate_hz=IMU_RATE_HZ)
    res = navigate(scheme, truth, s, aircraft, init=init, options=opts)
    stream = FilterNavStream(scheme, "tactical", cfg, seed, aircraft, opts, init)
    out, sent, t_fix = [], 0, s.gnss.index.to_numpy()
    chunks = _random_chunks(s.imu, chunk_seed, 300)
    for part in (_cut(chunks, cuts(res)) if cuts else chunks):
        t_end = float(part.index[-1])
        n_fix = int(np.searchsorted(t_fix, t_end, side="right"))
        new = s.gnss.iloc[sent:n_fix]
        raw = s.gnss_raw[s.gnss_raw["t_s"].isin(new.index)]
        out.append(stream.push(truth[truth.index <= t_end], part, new, raw))
        sent = n_fix
    out.append(stream.finish())
    live = {}
    for i, name in enumerate(("nav", "sigma", "innovations", "states")):  # push's order
        frames = [o[i] for o in out if o[i] is not None and len(o[i])]
        live[name] = pd.concat(frames, ignore_index=name == "innovations")
    return res, live, stream


def _assert_tables(res, live):
    for name in ("nav", "sigma", "innovations", "states"):
        batch = getattr(res, name)
        if name == "innovations":
            batch = batch.reset_index(drop=True)
        _assert_same(live[name], batch, name)


def test_live_init_gnss_equals_the_batch_pass(tmp_path):
    """init "gnss" (airborne start from the first valid fix, heading from its track)
    with the first 4.5 s of fixes lost: the filter starts at 4.5 s, on the first IMU
    sample at or after that fix, in the live pass as in the batch one."""
    profile = _profile(tmp_path, "level_20s")
    res, live, stream = _batch_and_live(profile, "loose", "gnss", None,
                                        gnss={"outages": ((0.0, 4.5),)})
    t0 = float(res.nav.index[0])
    assert 4.5 <= t0 < 5.6, t0  # the start is the first fix after the outage (1 Hz)
    assert res.info["alignment"]["mode"] == "gnss" and stream.align["mode"] == "gnss"
    assert stream.fs.off > 0  # the window was rebased (old samples dropped)
    _assert_tables(res, live)


@pytest.mark.parametrize("mode, stationary", [
    ("course", True), pytest.param("velocity_match", False, marks=pytest.mark.slow)])
def test_live_init_ground_with_heading_reset_equals_the_batch_pass(tmp_path, mode,
                                                                   stationary):
    """init "ground": coarse alignment over the first 20 s on the runway (from 5 s), fine
    alignment with zero-velocity updates to 28 s, take-off. The tactical IMU cannot
    gyrocompass, so its heading is reset once rolling (course: to the GNSS track;
    velocity_match: matched with the fixes' velocity changes); the reset rewrites the
    sample at its fix's time of validity, which the live pass holds back until its
    delivery: a chunk is made to end between the two (t_v + 50 ms, latency 100 ms).
    ``stationary``: the rest detector and, heading unknown, the alignment's ZARU over
    the samples since the last one (indices carried over the window's rebasing). The
    rows equal the batch pass's, the reset included."""
    from harness.nav.constraints import ConstraintOptions
    from harness.nav.filter import FilterOptions

    profile = _profile(tmp_path, "takeoff_short",
                       lambda s: s.replace("duration_s = 10\n", "duration_s = 30\n", 1))
    opts = FilterOptions(align_s=28.0, coarse_align_s=20.0, settle_s=5.0,
                         heading_reset_mode=mode,
                         constraints=ConstraintOptions(stationary=stationary))

    def cuts(res):
        return [r["t_s"] + 0.05 for r in res.info["filter"]["heading_resets"]]

    res, live, stream = _batch_and_live(profile, "loose", "ground", opts, cuts=cuts)
    if stationary:
        assert res.info["filter"]["constraints"]["zaru"] > 0  # the alignment ZARU ran
    assert res.info["alignment"]["mode"] == "ground"
    assert not res.info["alignment"]["gyrocompassed"]
    assert len(res.info["filter"]["heading_resets"]) == 1  # the held-back path is taken
    assert stream.fs.p.heading_known  # (the live pass reset it too)
    assert stream.align == res.info["alignment"]
    assert float(res.nav.index[0]) == pytest.approx(20.0, abs=0.011)
    _assert_tables(res, live)


def test_live_adaptive_equals_the_batch_pass(tmp_path):
    """--adaptive (innovation-based R and Q factors over a sliding window of past epochs:
    causal, nothing from the future) on the tight scheme: the innovations carry the
    factors they were processed with (r_factor, q_factor columns), equal to the batch
    pass's, and so does every other row."""
    from harness.nav.adaptive import AdaptiveOptions
    from harness.nav.filter import FilterOptions

    profile = _profile(tmp_path, "level_20s")
    opts = FilterOptions(adaptive=AdaptiveOptions(window=6, min_fill=3))
    res, live, _ = _batch_and_live(profile, "tight", "truth", opts, chunk_seed=5)
    assert {"r_factor", "q_factor"} <= set(res.innovations.columns)
    r = res.innovations["r_factor"].to_numpy()
    assert np.any(r != 1.0)  # the factors moved: the adaptive path is exercised
    _assert_tables(res, live)


def test_live_ground_start_needs_the_stationary_time():
    """Bad input is refused when the stream is built (before anything flies), with the
    batch run's message."""
    from harness.config import load_aircraft
    from harness.live import FilterNavStream
    from harness.nav.filter import FilterOptions
    from harness.sensors.gnss_config import GnssConfig

    ac = load_aircraft("c172x")
    with pytest.raises(ValueError, match="align_s"):
        FilterNavStream("loose", "tactical", GnssConfig(), 1, ac, FilterOptions(), "ground")
    with pytest.raises(ValueError, match="init 'sky' unknown"):
        FilterNavStream("loose", "tactical", GnssConfig(), 1, ac, None, "sky")


def test_stream_init_gnss_adaptive_is_live_and_equals_harness_fly(tmp_path):
    """`harness stream PROFILE --scheme loose --init gnss --adaptive --out DIR` streams live
    (no "computing the run before streaming"; summary mode "live") and writes nav, sigma,
    states and innovations.parquet equal bit for bit to `harness fly` with the same flags
    (the first 4.5 s of fixes lost: the filter starts on the first fix after them)."""
    import json
    import subprocess
    import sys

    from test_telemetry_live_pipeline import _receiver

    text = (PROFILES / "level_20s.toml").read_text().replace(
        'aircraft = "c172x"\n',
        'aircraft = "c172x"\n[gnss]\nfix_source = "model"\noutages = [[0.0, 4.5]]\n', 1)
    profile = tmp_path / "level_20s_gnss.toml"
    profile.write_text(text)
    flags = ["--scheme", "loose", "--init", "gnss", "--adaptive", "--imu", "tactical",
             "--imu-rate-hz", "100", "--quiet"]
    r = subprocess.run([sys.executable, "-m", "harness.cli", "fly", str(profile), *flags,
                        "--out", str(tmp_path / "batch")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    sock = _receiver()
    try:
        r = subprocess.run([sys.executable, "-m", "harness.cli", "stream", str(profile),
                            *flags, "--speed", "max", "--unthrottled", "--to",
                            f"udpout:127.0.0.1:{sock.getsockname()[1]}", "--out",
                            str(tmp_path / "live"), "--summary", str(tmp_path / "s.json")],
                           capture_output=True, text=True, timeout=600)
    finally:
        sock.close()
    assert r.returncode == 0, r.stderr[-2000:]
    assert "before streaming" not in r.stderr
    assert json.loads((tmp_path / "s.json").read_text())["mode"] == "live"
    for name in ("nav", "sigma", "states", "innovations"):
        live = pd.read_parquet(tmp_path / "live" / f"{name}.parquet")
        batch = pd.read_parquet(tmp_path / "batch" / f"{name}.parquet")
        if name == "innovations":
            live, batch = live.reset_index(drop=True), batch.reset_index(drop=True)
            assert "r_factor" in batch.columns  # --adaptive reached the filter
        _assert_same(live, batch, name)
    nav = pd.read_parquet(tmp_path / "live" / "nav.parquet")
    assert 4.5 <= float(nav.index[0]) < 5.6  # the live navigation starts at the start


def test_stream_filter_flags_are_checked_before_anything_flies(tmp_path):
    """--init ground without --align-s, or a filter flag on the free scheme: exit 2 with
    the flag named, nothing written."""
    import subprocess
    import sys

    for extra, word in ((["--scheme", "loose", "--init", "ground"], "--align-s"),
                        (["--adaptive"], "'free'")):
        r = subprocess.run([sys.executable, "-m", "harness.cli", "stream",
                            str(PROFILES / "level_20s.toml"), *extra, "--speed", "max",
                            "--quiet", "--out", str(tmp_path / "run"), "--tlog",
                            str(tmp_path / "x.tlog")], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 2, r.stderr[-2000:]
        assert word in r.stderr
        assert not (tmp_path / "run").exists() and not (tmp_path / "x.tlog").exists()
