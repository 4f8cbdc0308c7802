"""Signal propagation delays at L1: ionosphere (Klobuchar) and troposphere (Saastamoinen).

Both return the slant delay in metres (positive: the pseudorange is longer than the range)
and broadcast over arrays of the same shape.
"""
from __future__ import annotations

import numpy as np

from harness.sensors.constellation import C_M_S


def klobuchar_delay_m(lat_rad, lon_rad, el_rad, az_rad, tow_s, alpha, beta):
    """Klobuchar single-frequency ionospheric delay at L1 (IS-GPS-200 §20.3.3.5.2.5).

    Angles enter the broadcast model in semicircles (sc): earth-centred angle
    psi = 0.0137 / (E + 0.11) - 0.022; ionospheric pierce point phi_i, lambda_i; geomagnetic
    latitude phi_m = phi_i + 0.064 cos(lambda_i - 1.617); local time t = 4.32e4 lambda_i + t_GPS;
    obliquity F = 1 + 16 (0.53 - E)^3; delay F [5e-9 + AMP (1 - x^2/2 + x^4/24)] for
    |x| < 1.57, x = 2 pi (t - 50400) / PER, else F 5e-9 seconds.
    """
    el = np.asarray(el_rad) / np.pi
    phi_i, lam_i = pierce_point_sc(lat_rad, lon_rad, el_rad, az_rad)
    phi_m = phi_i + 0.064 * np.cos((lam_i - 1.617) * np.pi)
    t = np.mod(4.32e4 * lam_i + np.asarray(tow_s), 86400.0)
    f = 1.0 + 16.0 * (0.53 - el) ** 3
    amp = np.maximum(sum(a * phi_m**k for k, a in enumerate(alpha)), 0.0)
    per = np.maximum(sum(b * phi_m**k for k, b in enumerate(beta)), 72000.0)
    x = 2.0 * np.pi * (t - 50400.0) / per
    day = 5e-9 + amp * (1.0 - x**2 / 2.0 + x**4 / 24.0)
    return C_M_S * f * np.where(np.abs(x) < 1.57, day, 5e-9)


def pierce_point_sc(lat_rad, lon_rad, el_rad, az_rad):
    """Klobuchar's ionospheric pierce point (phi_i, lambda_i) in semicircles:
    psi = 0.0137 / (E + 0.11) - 0.022, phi_i = phi_u + psi cos A (clipped at +-0.416),
    lambda_i = lambda_u + psi sin A / cos phi_i (IS-GPS-200 §20.3.3.5.2.5)."""
    el = np.asarray(el_rad) / np.pi
    psi = 0.0137 / (el + 0.11) - 0.022
    phi_i = np.clip(np.asarray(lat_rad) / np.pi + psi * np.cos(az_rad), -0.416, 0.416)
    lam_i = np.asarray(lon_rad) / np.pi + psi * np.sin(az_rad) / np.cos(phi_i * np.pi)
    return phi_i, lam_i


def isa_pressure_hpa(alt_m):
    """ISA pressure: 1013.25 (1 - 2.25577e-5 h)^5.25588 below 11 km, exponential above
    with a 6.34 km scale height (ICAO Doc 7488)."""
    h = np.asarray(alt_m, dtype=float)
    h_tp = np.minimum(h, 11000.0)
    p = 1013.25 * (1.0 - 2.25577e-5 * np.maximum(h_tp, -500.0)) ** 5.25588
    return p * np.exp(-np.maximum(h - 11000.0, 0.0) / 6340.0)


def saastamoinen_zhd_m(p_hpa, lat_rad, alt_m):
    """Hydrostatic zenith delay 0.0022768 P / (1 - 0.00266 cos 2 phi - 0.00028 h_km)
    (Saastamoinen 1972, Davis et al. 1985)."""
    h = np.asarray(alt_m, dtype=float)
    return 0.0022768 * p_hpa / (1.0 - 0.00266 * np.cos(2.0 * np.asarray(lat_rad))
                                - 0.00028e-3 * h)


def wet_zenith_delay_m(alt_m):
    """The receiver's wet zenith delay: 0.1 m exp(-h / 2 km) (a mid-latitude value)."""
    return 0.1 * np.exp(-np.maximum(np.asarray(alt_m, dtype=float), 0.0) / 2000.0)


def tropo_delay_m(lat_rad, alt_m, el_rad):
    """Slant tropospheric delay: zenith delay times an elevation mapping function.

    Hydrostatic zenith delay (Saastamoinen, Davis et al. 1985):
        ZHD = 0.0022768 P / (1 - 0.00266 cos 2 phi - 0.00028 h_km),  P in hPa
    with P from the ISA troposphere P = 1013.25 (1 - 2.25577e-5 h)^5.25588 (h < 11 km,
    exponential above with scale height 6.34 km); wet zenith delay 0.1 m exp(-h / 2 km) (a
    typical mid-latitude value). Mapping m(E) = 1.001 / sqrt(0.002001 + sin^2 E)
    (RTCA DO-229D §A.4.2.4).
    """
    zhd = saastamoinen_zhd_m(isa_pressure_hpa(alt_m), lat_rad, alt_m)
    zwd = wet_zenith_delay_m(alt_m)
    mapping = 1.001 / np.sqrt(0.002001 + np.sin(el_rad) ** 2)
    return (zhd + zwd) * mapping


def airborne_multipath_sigma_m(el_rad):
    """1-sigma airborne multipath error: 0.13 + 0.53 exp(-E / 10 deg) m (RTCA DO-229D J.2.4)."""
    return 0.13 + 0.53 * np.exp(-np.degrees(el_rad) / 10.0)
