"""Shared fixtures of the telemetry tests: one finished run folder per session, and the
60 s live stream (MAVProxy + receiver) that plays in the background while the other
telemetry tests run; its tests (marked `gcs`) are ordered last and wait for it."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from mav_helpers import LiveRun

PROFILE = Path(__file__).parents[1] / "flight" / "profiles" / "level_short.toml"
HERE = Path(__file__).parent


def _is_live(item) -> bool:
    return item.get_closest_marker("gcs") is not None and HERE in Path(item.path).parents


def pytest_collection_modifyitems(config, items):
    """Within this folder, run the live (gcs) tests after the others, so that the stream
    they check (started with the first telemetry test) plays while the others run."""
    pos = [i for i, it in enumerate(items) if HERE in Path(it.path).parents]
    mine = [items[i] for i in pos]
    ordered = [it for it in mine if not _is_live(it)] + [it for it in mine if _is_live(it)]
    for i, it in zip(pos, ordered):
        items[i] = it


@pytest.fixture(scope="session", autouse=True)
def live_run(request, tmp_path_factory):
    """Started with the first telemetry test if any live test is selected; stopped (our
    own processes only) at the end of the session."""
    if not any(_is_live(it) for it in request.session.items):
        yield None
        return
    run = LiveRun(tmp_path_factory.mktemp("live"), PROFILE).start()
    try:
        yield run
    finally:
        run.stop()


@pytest.fixture(scope="session")
def run_dir(tmp_path_factory) -> Path:
    """`harness fly level_short --scheme free --imu tactical` (60 s, c172x, 200 Hz IMU)."""
    out = tmp_path_factory.mktemp("telemetry_run") / "run"
    r = subprocess.run([sys.executable, "-m", "harness.cli", "fly", str(PROFILE), "--scheme",
                        "free", "--imu", "tactical", "--quiet", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="session")
def run_frames(run_dir) -> dict[str, pd.DataFrame]:
    return {k: pd.read_parquet(run_dir / f"{k}.parquet") for k in ("nav", "truth", "imu",
                                                                   "gnss")}
