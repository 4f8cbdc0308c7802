"""A closed-form truth for a car on a level road (tests only): speed and yaw-rate profiles,
with a stop in the middle.

Kinematics (level road, no slip: the body velocity is along body x at the IMU, so the
non-holonomic constraint holds there exactly): v_n = V (cos psi, sin psi, 0),
a_n = dV/dt (cos psi, sin psi, 0) + V r (-sin psi, cos psi, 0), r = d psi / dt;
w_ib_b = (0, 0, r) + C_bn (w_ie_n + w_en_n), f_n = a_n + (2 w_ie_n + w_en_n) x v_n - g_n
(Groves 2nd ed. 5.54). Everything is evaluated on a 10x finer grid and the increments are
trapezoidal sums of it (their error ~ h^2 / 12 of the second derivative: far below any
sensor noise for a car's smooth profile).
"""
from __future__ import annotations

import numpy as np

from harness import earth, frames
from harness.flight.analytic import _frame

LAT, LON, ALT = np.radians(48.0), np.radians(11.0), 500.0


def _smooth_step(t, t0, t1):
    x = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def speed_profile(t, stop=(60.0, 90.0), v_max=12.0):
    """0 -> v_max in 10 s, decelerate to a stop over 8 s before ``stop[0]``, stand still
    until ``stop[1]``, drive off again (10 s)."""
    up = _smooth_step(t, 0.0, 10.0) - _smooth_step(t, stop[0] - 8.0, stop[0])
    return v_max * (up + _smooth_step(t, stop[1], stop[1] + 10.0))


def yaw_rate(t):
    """Gentle S-turns while moving (rad/s; zero at rest because V is)."""
    return 0.15 * np.sin(2 * np.pi * t / 25.0)


def car_truth(duration_s: float = 150.0, rate_hz: float = 100.0, stop=(60.0, 90.0)):
    m = 10
    h = 1.0 / (rate_hz * m)
    tf = np.arange(int(round(duration_s * rate_hz)) * m + 1) * h
    V = speed_profile(tf, stop)
    dV = np.gradient(V, h)
    r = yaw_rate(tf) * (V > 1e-9)
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (r[1:] + r[:-1]) * h)])
    c, s = np.cos(psi), np.sin(psi)
    v_n = np.stack([V * c, V * s, np.zeros_like(V)], -1)
    a_n = np.stack([dV * c - V * r * s, dV * s + V * r * c, np.zeros_like(V)], -1)
    r_n, r_e = earth.radii(LAT)
    dlat = np.concatenate([[0.0], np.cumsum(0.5 * (v_n[1:, 0] + v_n[:-1, 0]) * h)]) / (r_n + ALT)
    lat = LAT + dlat
    dlon = np.concatenate([[0.0], np.cumsum(0.5 * (v_n[1:, 1] + v_n[:-1, 1]) * h)])
    lon = LON + dlon / ((r_e + ALT) * np.cos(LAT))
    w_ie_n = earth.earth_rate_n(lat)
    w_en_n = earth.transport_rate_n(lat, ALT, v_n[:, 0], v_n[:, 1])
    c_bn = np.swapaxes(frames.euler_to_dcm(0.0, 0.0, psi), -1, -2)
    w_b = np.einsum("nij,nj->ni", c_bn, w_ie_n + w_en_n)
    w_b[:, 2] += r
    f_n = a_n + np.cross(2.0 * w_ie_n + w_en_n, v_n) - earth.gravity_n(lat, ALT)
    f_b = np.einsum("nij,nj->ni", c_bn, f_n)
    k = np.arange(0, len(tf), m)
    dth, dv = np.zeros((len(k), 3)), np.zeros((len(k), 3))
    cw = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (w_b[1:] + w_b[:-1]) * h, 0)])
    cf = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (f_b[1:] + f_b[:-1]) * h, 0)])
    dth[1:], dv[1:] = np.diff(cw[k], axis=0), np.diff(cf[k], axis=0)
    return _frame(tf[k], lat[k], lon[k], ALT, v_n[k], (0.0, 0.0, frames.wrap_pi(psi[k])),
                  w_b[k], f_b[k], dth, dv)
