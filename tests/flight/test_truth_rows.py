"""build_truth's numba pass (harness/flight/truth_rows.py) against the whole-array numpy
form it replaced (truth.build_truth_numpy), on a smooth synthetic flight.

The two evaluate the same formulas in the same order; they differ only where the C
library's sin/cos/atan2 and numpy's SIMD loops round differently (at most a few ulp) and
where BLAS sums a 3x3 product in another order. Each column's difference is therefore
bounded by a small multiple of eps times the magnitude S of the largest term its formula
adds or cancels (the ECEF radius for the height, the inertial speed for the inverted dv,
...); we allow 32 eps S. Columns that are copies or exact scalings must be identical.
"""
from __future__ import annotations

import numpy as np
import pytest

from harness import conventions as c
from harness import earth, frames
from harness.flight.jsbsim_model import REC, RECORD_PROPS
from harness.flight.truth import build_truth, build_truth_numpy

EPS = np.finfo(float).eps
LEVER = np.array([0.54, -0.12, 0.31])


def _flight(n: int = 3000, rate_hz: float = 200.0):
    """Recorded rows (SI) of a smooth made-up flight: a climbing, rolling, yawing path at
    61 N (yaw crossing pi, JSBSim's [0, 2 pi) range, so wrap_pi acts)."""
    rng = np.random.default_rng(14)
    t = np.arange(n) / rate_hz
    raw = np.zeros((n, len(RECORD_PROPS)))
    lat = np.radians(61.0) + 1e-6 * t
    lon = np.radians(-150.0) - 2e-6 * t
    r_e = frames.lla_to_ecef(lat, lon, 1000.0 + 5.0 * t)
    v_e = np.gradient(r_e, t, axis=0)
    roll, pitch = 0.6 * np.sin(0.7 * t), 0.2 * np.sin(0.3 * t + 1.0)
    yaw = np.mod(np.pi - 0.4 + 0.3 * t, 2 * np.pi)
    for j, name in enumerate(("position/ecef-x-ft", "position/ecef-y-ft", "position/ecef-z-ft")):
        raw[:, REC[name]] = r_e[:, j]
    for j, name in enumerate(("velocities/ecef-x-fps", "velocities/ecef-y-fps",
                              "velocities/ecef-z-fps")):
        raw[:, REC[name]] = v_e[:, j]
    for name, x in (("attitude/phi-rad", roll), ("attitude/theta-rad", pitch),
                    ("attitude/psi-rad", yaw)):
        raw[:, REC[name]] = x
    for j, ax in enumerate("pqr"):
        raw[:, REC[f"velocities/{ax}i-rad_sec"]] = 0.3 * np.sin((j + 1) * 0.5 * t)
        raw[:, REC[f"accelerations/{ax}idot-rad_sec2"]] = 0.15 * (j + 1) * np.cos(
            (j + 1) * 0.5 * t)
    for j, ax in enumerate("xyz"):
        raw[:, REC[f"forces/fb{ax}-total-lbs"]] = 1000.0 * rng.normal(size=n) - (
            11000.0 if ax == "z" else 0.0)
    raw[:, REC["inertia/mass-slugs"]] = 1100.0 - 1e-3 * t
    for name in RECORD_PROPS[REC["velocities/vtrue-fps"]:REC["gear/wow"]]:
        raw[:, REC[name]] = rng.normal(size=n)
    raw[:, REC["gear/wow"]] = (t > 10.0).astype(float)
    return t, raw


def _scales(t, raw, truth):
    """S per column: the magnitude of the largest term of its formula (see module doc)."""
    r = np.linalg.norm(raw[:, [REC["position/ecef-x-ft"], REC["position/ecef-y-ft"],
                               REC["position/ecef-z-ft"]]], axis=1).max()
    v = np.abs(truth[list(c.ECEF_VEL_COLS)].to_numpy()).max() * np.sqrt(3)
    w = np.abs(truth[list(c.RATE_COLS)].to_numpy()).max() * np.sqrt(3)
    wd = np.abs(truth[list(c.ANG_ACCEL_COLS)].to_numpy()).max() * np.sqrt(3)
    f = np.abs(truth[["nx_g", "ny_g", "nz_g"]].to_numpy()).max() * c.G0_M_S2 * np.sqrt(3)
    lev = np.linalg.norm(LEVER)
    s = {"lat_rad": np.pi, "lon_rad": np.pi, "roll_rad": np.pi, "pitch_rad": np.pi,
         "yaw_rad": np.pi, "alt_m": r, "vn_m_s": v, "ve_m_s": v, "vd_m_s": v}
    s.update({k: 1.0 for k in c.QUAT_COLS})
    s.update({k: f + wd * lev + w * w * lev for k in c.SPECIFIC_FORCE_COLS})
    s.update({k: 1.0 for k in c.DTHETA_COLS})  # rotation-matrix entries are <= 1
    v_i = v + earth.OMEGA_IE_RAD_S * r  # inertial speed: the inverted dv differences it
    s.update({k: v_i for k in c.DV_COLS})
    return s


@pytest.mark.parametrize("mode", ["inverted", "integrated"])
def test_numba_truth_equals_numpy_truth_to_rounding(mode):
    t, raw = _flight()
    man = (t > 7.0).astype(np.int32)
    integ = None
    if mode == "integrated":
        rng = np.random.default_rng(3)
        integ = tuple(np.vstack([np.zeros((1, 3)), 1e-3 * rng.normal(size=(len(t) - 1, 3))])
                      for _ in range(3))
    fast = build_truth(t, raw, man, ["a", "b"], LEVER, integ)
    ref = build_truth_numpy(t, raw, man, ["a", "b"], LEVER, integ)
    assert list(fast.columns) == list(ref.columns)
    assert fast.index.to_numpy().tobytes() == ref.index.to_numpy().tobytes()
    assert (fast[c.MANEUVER_COL] == ref[c.MANEUVER_COL]).all()
    assert (fast["on_ground"] == ref["on_ground"]).all()
    scales = _scales(t, raw, ref)
    for col in ref.columns:
        a, b = fast[col].to_numpy(), ref[col].to_numpy()
        if a.dtype.kind != "f":
            continue
        if col in scales:
            assert np.abs(a - b).max() <= 32 * EPS * scales[col], col
        else:  # copies of recorded values and exact scalings
            assert a.tobytes() == b.tobytes(), col
