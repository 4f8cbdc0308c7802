"""The live stream's start-up (harness/telemetry/producer.py): the pipeline process is forked
at launch and the sender plays plain column arrays, so the sender imports none of pandas,
numba, scipy, pyarrow, JSBSim, filterpy before its first position; what it plays from the
plain arrays equals what it played from the DataFrames. No timing is asserted (the speed is
the bench's: `harness bench --stage stream`)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mav_helpers import free_udp_port

PROFILES = Path(__file__).parents[1] / "flight" / "profiles"


def _stream_summary(tmp_path, *extra) -> dict:
    summary = tmp_path / "s.json"
    r = subprocess.run([sys.executable, "-m", "harness.cli", "stream",
                        str(PROFILES / "level_short.toml"), "--speed", "max", "--duration-s",
                        "1", "--quiet", "--to", f"udpout:127.0.0.1:{free_udp_port()}",
                        "--summary", str(summary), *extra],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(summary.read_text())


@pytest.mark.parametrize("extra", [(), ("--scheme", "loose", "--init", "gnss")],
                         ids=["free", "loose-init-gnss"])
def test_sender_imports_no_heavy_module_before_its_first_position(tmp_path, extra):
    """A fresh `harness stream` (its own interpreter): at the first position the sender's
    sys.modules holds none of the pipeline's libraries (they are in the pipeline process),
    and the stream is live with positions sent."""
    s = _stream_summary(tmp_path, *extra)
    assert s["mode"] == "live"
    assert s["first_position"]["sender_heavy_modules"] == []
    assert s["sent"]["GLOBAL_POSITION_INT"] > 0
    assert s["first_position"]["pipeline_cpu_s"] > 0  # the pipeline's own CPU, reported


def _innovations_by_pandas(df: pd.DataFrame):
    """The per-update aggregation as pandas computes it (the implementation the numpy one
    replaced): an independent reference."""
    kind, chan = df["kind"].astype(str), df["channel"].astype(str)
    r = df["ratio"].abs().astype(float)
    groups = {"vel": kind.isin(["vel", "rr", "zupt"]),
              "pos_h": ((kind == "pos") & chan.isin(["n", "e"])) | (kind == "pr"),
              "pos_v": ((kind == "pos") & (chan == "d")) | (kind == "pr")}
    key = df["t_update_s"].astype(float)
    frame = pd.DataFrame({g: r.where(mask, 0.0) for g, mask in groups.items()})
    frame["rejected"] = ~df["accepted"].astype(bool)
    agg = frame.groupby(key.to_numpy()).max().sort_index()
    aiding = (kind.isin(["pos", "pr"]) & df["accepted"].astype(bool)).to_numpy()
    return agg, np.sort(key.to_numpy()[aiding])


def _innovation_table(seed: int, n: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    kinds = np.array(["pos", "vel", "pr", "rr", "zupt"])
    chans = np.array(["n", "e", "d", "G07", "G12"])
    ratio = rng.normal(0.0, 2.0, n)
    ratio[rng.random(n) < 0.1] = np.nan  # a ratio may be missing
    df = pd.DataFrame({
        "t_s": rng.integers(0, 30, n) * 0.5,
        "t_update_s": rng.integers(0, 30, n) * 0.5,  # several rows per update, unsorted
        "kind": pd.Categorical(kinds[rng.integers(0, 5, n)]),
        "channel": pd.Categorical(chans[rng.integers(0, 5, n)]),
        "innovation": rng.normal(size=n), "sigma": rng.random(n) + 0.1, "ratio": ratio,
        "accepted": rng.random(n) > 0.2, "weight": rng.random(n), "inflated": False})
    nan_update = rng.random(n) < 0.03
    df.loc[nan_update, "t_update_s"] = np.nan  # (an update without a time is left out)
    return df


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_innovations_from_plain_columns_equal_the_pandas_aggregation(seed):
    """The numpy aggregation (from a DataFrame or from its plain columns, as the live sender
    gets them) equals pandas' groupby-max element for element (NaN where pandas has NaN)."""
    from harness.telemetry.timeline import _Innovations, frame_columns

    df = _innovation_table(seed, 400)
    agg, t_aided = _innovations_by_pandas(df)
    for source in (df, frame_columns(df, index=False)):
        got = _Innovations(source)
        np.testing.assert_array_equal(got.t, agg.index.to_numpy(dtype=float))
        for g in ("vel", "pos_h", "pos_v"):
            np.testing.assert_array_equal(getattr(got, g), agg[g].to_numpy(float))
        np.testing.assert_array_equal(got.rejected, agg["rejected"].to_numpy(bool))
        np.testing.assert_array_equal(got.t_aided, t_aided)


def test_all_nan_group_and_empty_table():
    """A group whose every ratio is NaN stays NaN (pandas' max of nothing); no rows: no
    updates."""
    from harness.telemetry.timeline import _Innovations

    df = pd.DataFrame({"t_update_s": [1.0, 1.0, 2.0], "kind": ["vel", "vel", "pos"],
                       "channel": ["n", "e", "d"], "ratio": [np.nan, np.nan, -3.0],
                       "accepted": [True, True, False]})
    got = _Innovations(df)
    assert np.isnan(got.vel[0]) and got.vel[1] == 0.0 and got.pos_v[1] == 3.0
    assert got.rejected.tolist() == [False, True]
    empty = _Innovations(df.iloc[:0])
    assert empty.t.size == 0 and empty.vel.size == 0 and empty.t_aided.size == 0


def test_table_from_plain_columns_equals_the_table_from_the_frame():
    """Every row a Table answers is the same from the DataFrame and from its frame_columns
    (values and types: Row turns numpy scalars into Python ones either way)."""
    from harness.telemetry.timeline import Table, frame_columns, n_rows

    t = np.arange(5) * 0.01
    df = pd.DataFrame({"a": np.linspace(0, 1, 5), "on_ground": [True, False, True, True, False],
                       "maneuver": pd.Categorical(["x", "x", "y", "y", "y"])},
                      index=pd.Index(t, name="t_s"))
    cols = frame_columns(df)
    assert n_rows(cols) == n_rows(df) == 5
    a, b = Table(df, "x", ("a",)), Table(cols, "x", ("a",))
    for q in (-1.0, 0.0, 0.015, 0.04, 1.0):
        ra, rb = a.at(q), b.at(q)
        assert (ra is None) == (rb is None)
        if ra is not None:
            assert dict(ra) == dict(rb)
            assert [type(v) for v in ra.values()] == [type(v) for v in rb.values()]
    with pytest.raises(ValueError, match="missing columns"):
        Table(cols, "x", ("nope",))


def test_a_ctrl_c_during_a_queue_read_is_raised_after_the_item_is_read():
    """The sender's reads of the pipeline's queue are whole: a SIGINT that arrives while an
    item is being read is raised (KeyboardInterrupt) only once it is read, and the next
    read gets the next item intact."""
    import multiprocessing as mp
    import signal
    import threading

    from harness.telemetry.livefeed import _get_whole

    q = mp.get_context("fork").Queue()
    q.put(("first", np.arange(200_000)))
    q.put(("second", 2))
    real_get = q.get

    def get_with_signal(*a, **k):  # the signal lands in the middle of the read
        signal.raise_signal(signal.SIGINT)
        return real_get(*a, **k)

    q.get = get_with_signal
    got = []
    with pytest.raises(KeyboardInterrupt):
        got.append(_get_whole(q, 5.0))
    q.get = real_get
    assert _get_whole(q, 5.0) == ("second", 2)  # the stream is not left mid-message
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert threading.current_thread() is threading.main_thread()


@pytest.mark.parametrize("argv, expected", [
    (["stream", "acceptance"], True),
    (["--profile-dir", "stream", "fly", "x"], False),  # an option's value is not the command
    (["--aircraft-dir", "d", "--profile-dir", "p", "stream", "x", "--scheme", "loose"], True),
    (["stream", "--from", "runs/x"], False), (["stream", "--from=runs/x"], False),
    (["stream", "x", "--batch"], False), (["stream", "--help"], False),
    (["fly", "stream"], False), ([], False), (["--version"], False)])
def test_the_pipeline_is_forked_at_launch_only_for_a_stream_that_may_go_live(argv, expected):
    """harness.cli.main forks before its parser exists, from the raw command line: a
    `stream` sub-command (after harness's own options and their values) that is not a
    replay, --batch or --help."""
    from harness.telemetry.producer import _may_go_live

    assert _may_go_live(argv) is expected
