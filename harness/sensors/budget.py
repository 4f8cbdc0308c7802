"""The receiver's user-range-error budget: what it knows about the errors of its corrections.

A receiver that corrects its pseudoranges with the broadcast orbits / clocks, the Klobuchar
ionosphere and a troposphere model cannot know the residuals of those corrections; it can
only quote their standard 1-sigma sizes (the UERE budget of Misra & Enge 2nd ed. table 7.4,
Kaplan & Hegarty 3rd ed. 7.2). Per satellite, at elevation E (all 1-sigma, metres):

- signal in space (broadcast ephemeris and clock): ``SIS_URE_SIGMA_M`` = 0.7 m, the typical
  constellation-average SIS RMS URE of the GPS monitoring reports (ARL:UT's annual "Analysis
  of GPS SPS Performance", Renfro et al., e.g. TR-SGL-17-04 for 2015: block IIR/IIF
  satellites about 0.5-0.8 m). The GPS SPS Performance Standard (5th ed., 2020, §3.4.1)
  bound, 2.0 m at 95 % (1.02 m 1-sigma), is a worst-case commitment, and the broadcast URA
  index an upper bound of the same quantity (the emulated almanac carries none).
- ionosphere after Klobuchar: 0.5 x the model's slant delay I_K(E). The broadcast model is
  designed to remove about 50 % (RMS) of the delay (IS-GPS-200 §20.3.3.5.2.5; Klobuchar
  1987, IEEE TAES 23(3)), so the residual is of the size of half the correction. (RTCA
  DO-229D J.2.3's max((I_K / 5)^2, (F tau_vert)^2) with tau_vert = 4.5-9 m is an integrity
  overbound for protection levels, not an accuracy figure: not used here.)
- troposphere after the model: 0.12 m x m(E), m(E) = 1.001 / sqrt(0.002001 + sin^2 E)
  (RTCA DO-229D §A.4.2.4).
- multipath of an airborne antenna: 0.13 + 0.53 exp(-E / 10 deg) m (RTCA DO-229D J.2.4),
  the receiver's antenna class.
- thermal noise: the tracking-loop code sigma at the satellite's C/N0 (``sigma_pr_m``), white.

Between satellites the ionospheric residual is partially correlated: the Klobuchar error
is the day's departure of the vertical electron content from the model's large-scale
shape, which decorrelates over 1000-2000 km in quiet mid-latitude conditions (Klobuchar
1987; Misra & Enge 2nd ed. §5.3.1), comparable with the spread of one receiver's pierce
points (up to 1283 km from it at 10 deg elevation). The receiver takes a field of
correlation exp(-d^2 / (2 L^2)), L = ``IONO_CORR_LENGTH_M`` = 1500 km (the middle of that
range; the same number as world.py's default ``iono_corr_length_m``, chosen from the same
range: a world with another length is a configuration away, and a budget of L = 1000 km
was measured 1.7 x conservative in horizontal variance, tests/sensors/test_world_budget.py),
and represents it by its first-order expansion about the receiver, the value and the two
horizontal gradients (uncorrelated for a stationary field, the gradients of variance
1 / L^2: minus the kernel's second derivative at 0), normalised so that each satellite
keeps the variance (0.5 I_K,s)^2:
    residual_s = 0.5 I_K,s (d_0 + d_N y_s / L + d_E x_s / L) / sqrt(1 + (x_s^2 + y_s^2) / L^2)
with (y_s, x_s) the pierce point's north / east offset on the 350 km shell and d_0, d_N,
d_E common unit variables. The implied correlation between two satellites is the cosine of
the angle between (1, p_s / L) and (1, p_s' / L), a rank-3 approximation of the kernel:
zenith and a 10 deg satellite 0.76 (kernel 0.70), two 10 deg satellites 90 deg apart in
azimuth 0.58 (0.48), opposite 0.16 (0.23). (A single common term, the fully correlated
model, leaves the gradients out: its horizontal share was 20 x too small.)

The troposphere residual is one error of the zenith delay mapped to each satellite: residual_s = 0.12 m
m(E_s) x d_T, d_T common (the model's zenith delay is wrong for the whole sky at once:
pressure and humidity at the antenna; DO-229D's 0.12 m is a zenith figure). The other
terms (signal in space, multipath) are independent per satellite. A least-squares fix
carries the common terms through its gain (pvt.least_squares_fixes); most of the
ionospheric one goes into the clock bias.

All but the thermal noise are correlated in time (ephemeris and ionosphere residuals over
tens of minutes, multipath over seconds to a minute); the slow ones (SIS, ionosphere,
troposphere: the fixes' ``sigma_corr_*``) are for a filter a Gauss-Markov process of time
constant ``CORRELATED_TIME_S`` = 1800 s, a
documented typical value (the ionosphere's and the broadcast orbit's residuals decorrelate
over 0.5-1 h: Misra & Enge 2nd ed. §5.3, §10.2; Kaplan & Hegarty 3rd ed. §10.3). The
multipath decorrelates in seconds: the fixes report it with the white part; a per-satellite
filter state may carry it with the slow terms (it is the smallest term).

The budget is what the receiver knows about itself, not about the world it flies in: it is
chosen by ``GnssConfig.budget`` whatever ``GnssConfig.world`` is. "standard" (the default)
is the budget above; "multipath" is a receiver that trusts its corrections (multipath and
noise alone: the behaviour before the honest world, right only in the "known" world whose
models are exact by construction). A standard budget in the known world is conservative.
"""
from __future__ import annotations

import numpy as np

from harness.sensors.propagation import airborne_multipath_sigma_m

SIS_URE_SIGMA_M = 0.7
IONO_RESIDUAL_FRACTION = 0.5
TROPO_ZENITH_SIGMA_M = 0.12
CORRELATED_TIME_S = 1800.0
IONO_CORR_LENGTH_M = 1.5e6
#: IS-GPS-200's ionospheric shell: 350 km above a 6371 km sphere
IONO_SHELL_RADIUS_M = 6371e3 + 350e3
#: the common unit variables: ionosphere value, north and east gradient, troposphere
COMMON_TERMS = ("iono", "iono_grad_n", "iono_grad_e", "tropo")


def tropo_sigma_m(el_rad):
    """DO-229D §A.4.2.4: 0.12 m x 1.001 / sqrt(0.002001 + sin^2 E)."""
    return TROPO_ZENITH_SIGMA_M * 1.001 / np.sqrt(0.002001 + np.sin(el_rad) ** 2)


def iono_sigma_m(iono_m, honest: bool = True):
    """The common ionospheric residual per satellite: 0.5 x the Klobuchar slant delay."""
    return IONO_RESIDUAL_FRACTION * np.asarray(iono_m, dtype=float) * float(honest)


def correlated_variance_m2(el_rad, honest: bool = True, multipath: bool = True):
    """Variance (m^2) of the correlated range error of each satellite that is independent
    between satellites: SIS residual (``honest``) + airborne multipath (``multipath``);
    same shape as ``el_rad``. The common ionospheric and tropospheric residuals are apart
    (:func:`common_sigmas_m`)."""
    el = np.maximum(np.asarray(el_rad, dtype=float), 0.0)
    var = (airborne_multipath_sigma_m(el) ** 2 if multipath else np.zeros_like(el))
    if honest:
        var = var + SIS_URE_SIGMA_M**2
    return var


def pierce_offset_m(el_rad, az_rad) -> tuple[np.ndarray, np.ndarray]:
    """North / east offset (m, on the shell) of a satellite's ionospheric pierce point from
    the receiver's zenith: psi = 0.0137 / (E + 0.11) - 0.022 semicircles (IS-GPS-200
    §20.3.3.5.2.5), distance R_shell psi pi along the azimuth."""
    el = np.maximum(np.asarray(el_rad, dtype=float), 0.0)
    d = IONO_SHELL_RADIUS_M * np.pi * (0.0137 / (el / np.pi + 0.11) - 0.022)
    return d * np.cos(az_rad), d * np.sin(az_rad)


def iono_coefficients_m(el_rad, az_rad, iono_m, honest: bool = True) -> np.ndarray:
    """Coefficients (..., 3) of d_0, d_N, d_E in the ionospheric residual (module
    docstring): 0.5 I_K (1, y / L, x / L) / sqrt(1 + (x^2 + y^2) / L^2)."""
    y, x = pierce_offset_m(el_rad, az_rad)
    y, x = y / IONO_CORR_LENGTH_M, x / IONO_CORR_LENGTH_M
    s = iono_sigma_m(iono_m, honest) / np.sqrt(1.0 + x * x + y * y)
    return np.stack([s, s * y, s * x], -1)


def common_sigmas_m(el_rad, iono_m, az_rad, honest: bool = True) -> np.ndarray:
    """The per-satellite coefficients (..., 4) of the common residuals (``COMMON_TERMS``):
    range error_s = sum_k c_s,k d_k with d_k unit variables, three for the ionosphere
    (:func:`iono_coefficients_m`) and one for the troposphere."""
    el = np.maximum(np.asarray(el_rad, dtype=float), 0.0)
    return np.concatenate([iono_coefficients_m(el, az_rad, iono_m, honest),
                           (tropo_sigma_m(el) * float(honest))[..., None]], -1)


def slow_sigma_m(sigma_corr_pr_m, el_rad, multipath: bool = True):
    """The slow share (signal in space) of the reported ``sigma_corr_pr_m``: less the
    airborne multipath, which decorrelates in seconds (a filter keeps it white, as the
    fixes do); floored at 1 mm."""
    mp = airborne_multipath_sigma_m(np.maximum(np.asarray(el_rad, float), 0.0))
    var = np.square(sigma_corr_pr_m) - (mp**2 if multipath else 0.0)
    return np.sqrt(np.maximum(var, 1e-6))


BUDGETS = ("standard", "multipath")


def full(cfg) -> bool:
    """The receiver reports the standard budget (signal in space, ionosphere, troposphere
    residuals besides multipath and noise): ``GnssConfig.budget == "standard"``."""
    return cfg.budget == "standard"


def has_budget(raw) -> bool:
    """The raw observables carry the receiver's correlated budget (``sigma_corr_pr_m``, the
    independent part; the common ionospheric part follows from ``iono_m``). Recordings
    made before it have only the code sigma."""
    return raw is not None and "sigma_corr_pr_m" in getattr(raw, "columns", ())


def correlated_time_s(cfg, raw) -> float:
    """Time constant a filter gives the receiver's correlated range / fix error: the
    documented ``CORRELATED_TIME_S`` when the budget has the signal-in-space and
    ionosphere terms (standard budget, ``sigma_corr_pr_m`` reported), else the multipath
    time constant of the receiver's configuration (its budget is multipath alone)."""
    if full(cfg) and has_budget(raw):
        return CORRELATED_TIME_S
    return cfg.multipath_corr_time_s
