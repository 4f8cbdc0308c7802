"""The memory-saving paths of the flight (docs/physics.md, "Third pass") give the bytes of
the paths they replace: the recorder's single block handed out without a copy, the
integrator's one-pass numba reduction into arrays sized for the flight, and build_truth's
integrated dv written in place. No tolerance: the same operations in the same order."""
from __future__ import annotations

import numpy as np
import pytest

import harness.flight.fly as fly_mod
from harness.flight.jsbsim_model import HIGH_RATE_SCALE, RECORD_SCALE
from harness.flight.truth import HighRateIntegrator, _cross, trapezoid_intervals


def _numpy_reduce(buf, sub, h, lever):
    """HighRateIntegrator._reduce's numpy form (without vibration), the reference."""
    x = buf * HIGH_RATE_SCALE
    w, force = x[:, :3], x[:, 3:]
    lev = np.broadcast_to(np.asarray(lever, float), w.shape)
    lev_rate = _cross(w, _cross(w, lev))
    dw = w[sub::sub] - w[: len(buf) - 1:sub]
    return (trapezoid_intervals(w, sub, h), trapezoid_intervals(force, sub, h),
            trapezoid_intervals(lev_rate, sub, h) + _cross(dw, lev[: len(dw)]))


@pytest.mark.parametrize("sub", [3, 5, 10])
def test_numba_reduction_is_the_numpy_reduction(sub):
    rng = np.random.default_rng(sub)
    # rates ~0.3 rad/s, forces ~1e3 lbf, as in flight (magnitudes spread over decades)
    buf = rng.normal(size=(sub * 50 + 1, 6)) * np.array([0.3] * 3 + [1e3] * 3) \
        * 10.0 ** rng.uniform(-2, 1, size=(sub * 50 + 1, 6))
    hri = HighRateIntegrator(sub, 1e-3, [0.54, -0.1, 0.2], block=50)
    hri.buf[:] = buf
    hri.j = len(buf)
    hri._reduce(len(buf))
    got = (hri.out_th[0], hri.out_f[0], hri.out_lev[0])
    for a, b in zip(got, _numpy_reduce(buf, sub, 1e-3, [0.54, -0.1, 0.2])):
        assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("expected", [0, 13, 500])  # lists; overflow after 13; all in place
def test_integrator_with_reserved_intervals_gives_the_same_bytes(expected):
    rng = np.random.default_rng(7)
    sub, n = 5, 5 * 40
    x = rng.normal(size=(n + 1, 6))
    ref = HighRateIntegrator(sub, 1e-3, [0.3, -0.1, 0.2], block=7)
    new = HighRateIntegrator(sub, 1e-3, [0.3, -0.1, 0.2], block=7,
                             expected_intervals=expected)
    for hri in (ref, new):
        hri.row()[:] = x[0]
        for k in range(1, n + 1, 20):
            hri.write(x[k:k + 20])
    for u, v in zip(ref.finish(), new.finish()):
        assert u.shape == (41, 3) and u.tobytes() == v.tobytes()
        assert not u[0].any()


@pytest.mark.parametrize("first", [7, 60, 1000])  # overflow into 10-row blocks; exact; spare
def test_recorder_single_block_equals_the_concatenated_blocks(first):
    rng = np.random.default_rng(1)
    rows = rng.normal(size=(60, len(RECORD_SCALE)))
    man = np.repeat(np.arange(6, dtype=np.int32), 10)
    ref = fly_mod._Recorder(len(RECORD_SCALE), chunk=10)
    new = fly_mod._Recorder(len(RECORD_SCALE), chunk=10, first_chunk=first)
    for rec in (ref, new):
        for k in range(0, 60, 8):
            rec.write_rows(rows[k:k + 8], man[k:k + 8])
    raw_a, man_a = ref.arrays()
    raw_b, man_b = new.arrays(final=True)
    assert raw_a.tobytes() == raw_b.tobytes() and man_a.tobytes() == man_b.tobytes()
    assert raw_a.tobytes() == (rows * RECORD_SCALE).tobytes()

