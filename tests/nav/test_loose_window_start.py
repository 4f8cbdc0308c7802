"""The window-mean velocity (harness.nav.coupling.loose, ``vel_window_s``) never reads the
INS before it starts. After a ground alignment the INS starts at sample k_start > 0; the
strapdown's output rows before it are never written (np.empty). The first fix after the
start, with its window reaching before k_start, read such a row: the walk_0827 run then
changed from one call to the next in the same process (and once ended in a NaN
covariance). The fix: before k_start the velocity at t_v itself is used (the best state
held). And the window mean itself: the INS's own mean over (t_v - T, t_v]."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from harness.nav.coupling.base import EpochState
from harness.nav.coupling.loose import LooseCoupling, window_mean


class _Filter:
    """What LooseCoupling._velocity reads of the filter (its IMU clock, INS start, the
    strapdown's velocity rows) and a state_at_validity that refuses samples before the
    start."""

    def __init__(self, t, k_start, v_of_t):
        self.t, self.k_start = t, k_start
        self.v_of_t = v_of_t
        self.ins = SimpleNamespace(v_out=np.array([v_of_t(x) for x in t]))

    def state_at_validity(self, k, dtv):
        assert k >= self.k_start, f"read INS sample {k} before its start {self.k_start}"
        return None, self.v_of_t(self.t[k] + dtv), None


def _epoch(t_v, v):
    z = np.zeros(3)
    return EpochState(t_v, 0, np.eye(3), np.asarray(v, float), z, z, z)


def test_window_velocity_before_the_ins_start_is_the_velocity_at_t_valid():
    t = np.arange(0.0, 5.0, 0.01)            # 100 Hz IMU clock
    cp = LooseCoupling()
    cp.vel_half_window = np.array([0.125])  # 4 Hz NAV-PVT: T = 0.25 s

    def ramp(x):
        return np.array([100.0 * x, 0.0, 0.0])

    filt = _Filter(t, 250, ramp)             # INS starts at 2.5 s (after a coarse alignment)
    v_tv = [1.0, 2.0, 3.0]
    # t_v = 2.55 s: the window starts at 2.30 s < 2.5 s -> no INS state there
    np.testing.assert_array_equal(cp._velocity(filt, _epoch(2.55, v_tv)), v_tv)
    # t_v = 2.75 s: window (2.5, 2.75] after the start; the mean of a linear ramp is its
    # value at mid-window, 100 x 2.625
    v = cp._velocity(filt, _epoch(2.75, ramp(2.75)))
    assert math.isclose(v[0], 262.5, rel_tol=1e-9)


def test_window_mean_of_a_bounce_is_attenuated_by_the_sinc():
    """A 2.2 Hz vertical bounce (a walker's step) averaged over T = 0.25 s: the exact mean
    of sin(w t) over (t1 - T, t1] is sin(w (t1 - T/2)) sinc(w T / 2) (sinc x = sin x / x),
    0.57 of the amplitude, where the mid-window value keeps all of it. The trapezoid on
    166 Hz samples errs by ~(w h)^2 / 12 = 7e-4 relative."""
    w, T, h = 2.0 * math.pi * 2.2, 0.25, 1.0 / 166.0
    t = np.arange(0.0, 3.0, h)
    v = np.stack([np.zeros_like(t), np.zeros_like(t), np.sin(w * t)], axis=1)
    for t1 in (1.0, 1.3, 2.77):
        t0 = t1 - T
        got = window_mean(t, v, t0, np.array([0, 0, math.sin(w * t0)]), t1,
                          np.array([0, 0, math.sin(w * t1)]))[2]
        x = w * T / 2
        exact = math.sin(w * (t1 - T / 2)) * math.sin(x) / x
        assert abs(got - exact) < 2e-3, (t1, got, exact)
    assert math.isclose(math.sin(x) / x, 0.572, abs_tol=1e-3)
