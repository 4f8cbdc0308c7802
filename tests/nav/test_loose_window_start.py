"""The window-mean velocity (harness.nav.coupling.loose, ``vel_window_s``) never reads the
INS before it starts. After a ground alignment the INS starts at sample k_start > 0; the
strapdown's output rows before it are never written (np.empty). The first fix after the
start, with t_v - T/2 before k_start, read such a row: the walk_0827 run then changed from
one call to the next in the same process (and once ended in a NaN covariance). The fix:
before k_start the velocity at t_v itself is used (the best state held)."""
from __future__ import annotations

import numpy as np

from harness.nav.coupling.base import EpochState
from harness.nav.coupling.loose import LooseCoupling


class _Filter:
    """The two things LooseCoupling._velocity reads of the filter, and a state_at_validity
    that refuses samples before the start."""

    def __init__(self, t, k_start):
        self.t, self.k_start = t, k_start

    def state_at_validity(self, k, dtv):
        assert k >= self.k_start, f"read INS sample {k} before its start {self.k_start}"
        return None, np.array([float(k), 0.0, 0.0]), None


def _epoch(t_v, v):
    z = np.zeros(3)
    return EpochState(t_v, 0, np.eye(3), np.asarray(v, float), z, z, z)


def test_window_velocity_before_the_ins_start_is_the_velocity_at_t_valid():
    t = np.arange(0.0, 5.0, 0.01)            # 100 Hz IMU clock
    cp = LooseCoupling()
    cp.vel_half_window = np.array([0.125])  # 4 Hz NAV-PVT: T/2 = 0.125 s
    filt = _Filter(t, k_start=250)           # INS starts at 2.5 s (after a coarse alignment)
    v_tv = [1.0, 2.0, 3.0]
    # t_v = 2.55 s: t_v - T/2 = 2.425 s < 2.5 s -> no INS state there
    np.testing.assert_array_equal(cp._velocity(filt, _epoch(2.55, v_tv)), v_tv)
    # t_v = 2.75 s: t_v - T/2 = 2.625 s -> sample 262 (after the start) is used
    v = cp._velocity(filt, _epoch(2.75, v_tv))
    assert v[0] == 262.0
