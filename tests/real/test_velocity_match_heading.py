"""alignment.velocity_match_heading: the heading from velocity changes (issue 12, real data).

A body walking in a circle at 1.2 m/s whose x axis points 95 deg off its course (the
walk_0827 start): the specific force is built exactly from the motion, the INS attitude
is given with a known heading error, the fix velocities carry white noise of a stated
sigma. The estimate must recover the heading error within 3.5 of its own sigma (a two-sided
bound of probability 5e-4 for a Gaussian estimate), and the sigma must be honest over
seeds: the RMS of the normalised errors within the chi-square 99.9 % band.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.stats import chi2

from harness import frames
from harness.nav.alignment import velocity_match_heading

G = 9.80665


def _circle(seed: int, heading_err_rad: float, sigma_v: float = 0.1):
    """(C_nb0 believed, dth, dv, k_fix, v_fix_ned) over 4 s at 100 Hz, fixes at 4 Hz."""
    dt, n = 0.01, 401
    t = np.arange(n) * dt
    w, speed, off = -0.8, 1.2, math.radians(95.0)   # yaw rate, speed, heading - course
    course = 0.3 + w * t
    v = speed * np.stack([np.cos(course), np.sin(course), 0 * t], axis=1)
    yaw = course + off
    dth, dv = np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(1, n):
        tm = 0.5 * (t[k] + t[k - 1])
        ym = 0.3 + off + w * tm
        am = speed * w * np.array([-math.sin(ym - off), math.cos(ym - off), 0.0])
        f_n = am - np.array([0.0, 0.0, G])
        C_nb = frames.euler_to_dcm(0.0, 0.0, ym)
        dv[k] = C_nb.T @ f_n * dt
        dth[k] = np.array([0.0, 0.0, w * dt])
    C_bel = frames.euler_to_dcm(0.0, 0.0, yaw[0] - heading_err_rad)
    k_fix = np.arange(0, n, 25)
    rng = np.random.default_rng(seed)
    v_fix = v[k_fix] + sigma_v * rng.standard_normal((len(k_fix), 3))
    return C_bel, dth, dv, k_fix, v_fix


def test_recovers_a_95_deg_heading_error_within_its_sigma():
    err = math.radians(95.0)
    m = velocity_match_heading(*_circle(1, err), 0.1)
    assert m is not None and m.fixes == 17
    assert abs(m.correction_rad - err) <= 3.5 * m.sigma_rad, (m.correction_rad, m.sigma_rad)
    assert m.sigma_rad < math.radians(5.0)  # sharp enough to be taken (the filter's bound)


def test_sigma_is_honest_over_seeds():
    err = math.radians(-40.0)
    z = []
    for seed in range(40):
        m = velocity_match_heading(*_circle(seed, err), 0.1)
        d = math.atan2(math.sin(m.correction_rad - err), math.cos(m.correction_rad - err))
        z.append(d / m.sigma_rad)
    s = float(np.sum(np.square(z)))
    # the sigma is a bound (the residual scatter or the fixes' sigma, whichever is larger),
    # so the sum may fall below the band's centre but not above its 99.9 % upper end
    assert s <= chi2.ppf(0.999, len(z)), s


def test_too_few_fixes_gives_none():
    C, dth, dv, k, v = _circle(1, 0.0)
    assert velocity_match_heading(C, dth, dv, k[:3], v[:3], 0.1) is None


def test_a_tilt_error_in_the_carried_attitude_does_not_bias_the_heading():
    """The INS attitude the fit starts from has a 3 deg roll error (a filter that ran
    without a heading pulls its tilt so): g x tilt leaks 0.51 m/s^2 into the horizontal,
    2 m/s over the 4 s window, more than the walker's own velocity changes. The fit's
    velocity-ramp term takes it; the heading comes out within 3.5 sigma (the bound of the
    tests above) over 20 seeds. Without that term (the earlier fit) the same case missed by
    tens of degrees with a sigma of a few (checked on walk_0827: successive epochs gave
    -20 / 148 / 23 deg at 7 deg sigma)."""
    err = math.radians(95.0)
    worst = 0.0
    for seed in range(20):
        C, dth, dv, k, v = _circle(seed, err)
        C_tilted = frames.euler_to_dcm(math.radians(3.0), 0.0, 0.0) @ C
        m = velocity_match_heading(C_tilted, dth, dv, k, v, 0.1)
        d = math.atan2(math.sin(m.correction_rad - err), math.cos(m.correction_rad - err))
        worst = max(worst, abs(d) / m.sigma_rad)
    assert worst <= 3.5, worst
