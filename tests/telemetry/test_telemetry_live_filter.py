"""Issue 15, "a live stream that starts at once", for the loose filter: its forward pass
advanced chunk by chunk (harness/nav/forward_stream.py) gives the batch pass's rows, and
`harness stream --scheme loose` streams live, writing nav / sigma / states /
innovations.parquet equal to `harness fly --scheme loose`'s, with the same estimator
messages as a replay of the batch folder.

Equality is exact (numpy.array_equal, NaN = NaN): the live pass runs the batch pass's own
methods on the same numbers in the same order, so there is no tolerance to derive. The
profile uses modelled fixes (``fix_source = "model"``): the loose scheme's Gauss-Markov
fix-error sigma is the median of the receiver's reported correlated sigma over *all*
fixes in batch, which a live filter cannot know; modelled fixes report the configured
constant, so the median of the first fixes is the same number (least-squares fixes:
see docs/telemetry.md for the measured difference)."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from conftest import PROFILE
from test_telemetry_live_pipeline import _assert_same, _random_chunks, _receiver

IMU_RATE = "200"
TABLES = ("nav", "sigma", "states", "innovations")


@pytest.fixture(scope="module")
def model_profile(tmp_path_factory):
    """level_short (60 s, c172x) with modelled GNSS fixes."""
    text = PROFILE.read_text().replace('aircraft = "c172x"\n',
                                       'aircraft = "c172x"\n[gnss]\nfix_source = "model"\n', 1)
    assert "fix_source" in text
    path = tmp_path_factory.mktemp("profile") / "level_model.toml"
    path.write_text(text)
    return path


def _fly(profile, scheme: str, out):
    r = subprocess.run([sys.executable, "-m", "harness.cli", "fly", str(profile),
                        "--scheme", scheme, "--imu", "tactical", "--imu-rate-hz", IMU_RATE,
                        "--quiet", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def loose_dir(model_profile, tmp_path_factory):
    """`harness fly level_model --scheme loose --imu tactical` (the batch run)."""
    return _fly(model_profile, "loose", tmp_path_factory.mktemp("loose_batch") / "run")


@pytest.fixture(scope="module")
def tight_dir(tmp_path_factory):
    """`harness fly level_short --scheme tight --imu tactical` (pseudoranges: no fix
    sigma median, so the default least-squares world is exact too)."""
    return _fly(PROFILE, "tight", tmp_path_factory.mktemp("tight_batch") / "run")


def _read(folder, name) -> pd.DataFrame:
    df = pd.read_parquet(folder / f"{name}.parquet")
    return df.reset_index(drop=True) if name == "innovations" else df


@pytest.mark.parametrize("scheme", ["loose", pytest.param("tight", marks=pytest.mark.slow)])
def test_forward_stream_in_random_chunks_equals_the_batch_pass(scheme, request):
    """The batch run's IMU rows fed in random chunks (1..300 rows: epochs, deliveries and
    the window's rebasing fall anywhere), each fix and its raw observables once the IMU
    has reached its time of validity (as the live pipeline delivers them): the
    navigation, sigma, states and innovation rows equal the batch filter's bit for bit."""
    loose_dir = request.getfixturevalue(f"{scheme}_dir")
    from harness.config import load_aircraft
    from harness.live import FilterNavStream
    from harness.sensors.gnss_config import gnss_config_from_table
    from harness.telemetry.timeline import read_run_info

    import tomllib
    config = tomllib.loads((loose_dir / "config.toml").read_text())
    cfg = gnss_config_from_table(config["sensors"]["gnss"], "config.toml [sensors.gnss]")
    aircraft = load_aircraft(read_run_info(loose_dir).aircraft)
    truth, imu = _read(loose_dir, "truth"), _read(loose_dir, "imu")
    fixes, raw = _read(loose_dir, "gnss"), _read(loose_dir, "gnss_raw")
    stream = FilterNavStream(scheme, "tactical", cfg, int(config["sensors"]["seed"]), aircraft)
    out, sent = [], 0
    for part in _random_chunks(imu, 7, 300):
        t_end = float(part.index[-1])
        n_fix = int(np.searchsorted(fixes.index.to_numpy(), t_end, side="right"))
        new = fixes.iloc[sent:n_fix]
        raw_new = raw[raw["t_s"].isin(new.index)]
        tr = truth[truth.index <= t_end]
        out.append(stream.push(tr, part, new, raw_new))
        sent = n_fix
    out.append(stream.finish())
    assert stream.fs.off > 0  # the window was rebased (old samples dropped)
    for i, name in enumerate(("nav", "sigma", "innovations", "states")):  # push's order
        live = pd.concat([o[i] for o in out if o[i] is not None and len(o[i])])
        if name == "innovations":
            live = live.reset_index(drop=True)
        _assert_same(live, _read(loose_dir, name), name)


def test_live_loose_stream_equals_the_batch_run(model_profile, loose_dir, tmp_path):
    """`harness stream level_model --scheme loose --out DIR` is live (no "computing the run
    before streaming") and writes truth/imu/gnss and the forward filter's tables equal to
    `harness fly --scheme loose`'s bit for bit; its ESTIMATOR_STATUS / EKF_STATUS_REPORT
    (from the live sigma and innovations) equal those of a replay of the batch folder."""
    from pymavlink import mavutil

    tlogs = {}
    for mode, src in (("live", [str(model_profile), "--scheme", "loose", "--imu", "tactical",
                                "--imu-rate-hz", IMU_RATE, "--out", str(tmp_path / "live")]),
                      ("replay", ["--from", str(loose_dir)])):
        sock = _receiver()
        tlogs[mode] = tmp_path / f"{mode}.tlog"
        try:
            r = subprocess.run([sys.executable, "-m", "harness.cli", "stream", *src, "--quiet",
                                "--speed", "max", "--unthrottled", "--to",
                                f"udpout:127.0.0.1:{sock.getsockname()[1]}", "--tlog",
                                str(tlogs[mode]), "--summary", str(tmp_path / f"{mode}.json")],
                               capture_output=True, text=True, timeout=600)
        finally:
            sock.close()
        assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads((tmp_path / "live.json").read_text())["mode"] == "live"
    live = tmp_path / "live"
    for name in ("truth", "imu", "gnss") + TABLES:
        _assert_same(_read(live, name), _read(loose_dir, name), name)
    assert not (live / "nav_smoothed.parquet").exists()  # the smoother is a post-run step

    def estimator(path):
        log, rows = mavutil.mavlink_connection(str(path)), []
        while (m := log.recv_match(type=["ESTIMATOR_STATUS", "EKF_STATUS_REPORT"])) is not None:
            d = m.to_dict()
            rows.append((d.pop("mavpackettype"), tuple(sorted(d.items()))))
        return rows

    got, want = estimator(tlogs["live"]), estimator(tlogs["replay"])
    assert len(got) == len(want) > 100
    assert got == want
    # the real filter's accuracy is there (not the free-inertial zeros)
    acc = [dict(r[1])["pos_horiz_accuracy"] for r in got if r[0] == "ESTIMATOR_STATUS"]
    assert min(acc) > 0.0


def test_run_writer_joins_small_chunk_frames(tmp_path):
    """The run-folder writer keeps at most COMPACT_PARTS frames per table however many
    small chunks come (a few rows each: an hour is 1800 chunks), and what it writes is the
    rows in order with the categorical columns still categorical, as the batch tables."""
    from types import SimpleNamespace

    from harness.telemetry.livefeed import LiveRunWriter

    w = LiveRunWriter(tmp_path / "run", {"scheme": "loose"})
    parts = []
    for k in range(3 * w.COMPACT_PARTS + 7):
        innov = pd.DataFrame({"t_s": [float(k)] * 2, "kind": pd.Categorical(["pos", f"k{k % 3}"]),
                              "ratio": [0.5 * k, -1.0]})
        sigma = pd.DataFrame({"sigma_n_m": [1.0 / (k + 1)]},
                             index=pd.Index([float(k)], name="t_s"))
        parts.append((innov, sigma))
        empty = sigma.iloc[:0]
        w.write(SimpleNamespace(truth=empty, imu=empty, gnss=empty, gnss_raw=empty.reset_index(),
                                nav=empty, sigma=sigma, innovations=innov, states=None))
        assert all(len(b) <= w.COMPACT_PARTS for b in w._buffer.values())
    w.close("complete")
    innov = pd.read_parquet(tmp_path / "run" / "innovations.parquet")
    want = pd.concat([p[0] for p in parts], ignore_index=True)
    assert isinstance(innov["kind"].dtype, pd.CategoricalDtype)
    assert (innov["kind"].astype(str) == want["kind"].astype(str)).all()
    assert np.array_equal(innov["ratio"].to_numpy(), want["ratio"].to_numpy())
    sigma = pd.read_parquet(tmp_path / "run" / "sigma.parquet")
    _assert_same(sigma, pd.concat([p[1] for p in parts]), "sigma")
    assert json.loads((tmp_path / "run" / "stream.json").read_text())["rows"]["sigma"] == len(parts)
