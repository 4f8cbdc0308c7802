"""A zero-noise (ideal) IMU runs every scheme and init mode without a numerical failure,
and a numerical failure is never reported as bad input (exit code 2)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.scoring import nav_errors
from harness.config import load_aircraft
from harness.nav import navigate as navigate_mod
from harness.nav.coupling import COUPLINGS
from harness.nav.filter import FilterOptions, NumericalFailure
from harness.nav.navigate import navigate
from harness.pipeline import emulate_sensors, receiver_config
from harness.sensors.gnss_config import GnssConfig

sys.path.insert(0, str(Path(__file__).parent))
import reference_outputs as ref  # noqa: E402

AC = load_aircraft("c172x")
#: (profile, init): level flight for truth / gnss, the parked-then-takeoff one for ground
CASES = [("level_short", "truth"), ("level_short", "gnss"), ("ground", "ground")]


def _sensors(profile, scheme="loose"):
    """The truth and the sensors the scheme needs (deep: the tracking receiver)."""
    tr = ref._truth(profile)
    return tr, emulate_sensors(tr, AC, "ideal", receiver_config(scheme, GnssConfig()), 1, 100.0)


@pytest.mark.parametrize("scheme", [n for n, k in COUPLINGS.items() if k.filtered])
@pytest.mark.parametrize("profile,init", CASES)
@pytest.mark.parametrize("scale_factors", [False, True])
def test_ideal_imu_runs_every_filter_scheme_and_init(scheme, profile, init, scale_factors):
    tr, s = _sensors(profile, scheme)
    opts = FilterOptions(align_s=75.0 if init == "ground" else 0.0, scale_factors=scale_factors)
    res = navigate(scheme, tr, s, AC, init=init, options=opts)
    assert res.info["divergence"]["non_pd_events"] == 0
    # a perfect IMU aided by fixes: once the initial errors (truth init: drawn, 3 m
    # 1-sigma) have converged, the horizontal error is the fix noise filtered, at most its
    # per-axis 1-sigma; 5 sigma on the radius is a bound a healthy run never reaches
    bound = 5.0 * float(s.gnss["sigma_n_m"].median())
    for nav in (res.nav, res.nav_smoothed):
        e = nav_errors(nav, tr)
        assert np.isfinite(e.to_numpy(dtype=float)).all()
        assert float(np.max(np.abs(e["h_m"][e.index >= e.index[0] + 10.0]))) < bound
    assert np.isfinite(res.sigma.to_numpy()).all()


def test_ideal_free_runs_from_truth_and_gnss():
    tr, s = _sensors("level_short")
    for init in ("truth", "gnss"):
        res = navigate("free", tr, s, AC, init=init)
        assert np.isfinite(res.nav["lat_rad"]).all()


def test_a_numerical_failure_is_not_bad_input(monkeypatch):
    """A LinAlgError (a ValueError subclass in numpy) inside the filter or smoother comes
    out as NumericalFailure, which the CLI's bad-input handler (ValueError) does not take."""
    tr, s = _sensors("level_short")

    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError("9-th leading minor of the array is not positive definite")

    monkeypatch.setattr(navigate_mod.smoother, "rts", broken)
    with pytest.raises(NumericalFailure) as info:
        navigate("loose", tr, s, AC)
    assert not isinstance(info.value, ValueError)
    assert "not an input error" in str(info.value)


@pytest.mark.slow
def test_cli_ideal_loose_ground_runs(tmp_path):
    prof = tmp_path / "ground_short.toml"
    prof.write_text(ref.GROUND_PROFILE)
    r = subprocess.run([sys.executable, "-m", "harness.cli", "fly", str(prof), "--imu", "ideal",
                        "--scheme", "loose", "--init", "ground", "--align-s", "75", "--quiet",
                        "--out", str(tmp_path / "out")], capture_output=True, text=True)
    # exit 4 with reason "targets" is the flight grading of this short profile (its level
    # segment's airspeed after the climb-out), decided after the navigation ran; the
    # navigation's own failures would be 7 (numerical) and never 2 (bad input)
    import json

    assert r.returncode in (0, 4), r.stderr
    out = tmp_path / "out"
    if r.returncode == 4:
        assert json.loads((out / "failure.json").read_text())["reason"] == "targets", r.stderr
    assert (out / "nav.parquet").is_file()
    m = json.loads((out / "metrics.json").read_text())
    assert not m["divergence"]["non_pd_events"]
