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

Between satellites the ionospheric residual is taken as fully correlated: the Klobuchar
error is dominated by the day's departure of the vertical electron content from the
model's large-scale shape, which decorrelates over thousands of kilometres in quiet
conditions (Klobuchar 1987; Misra & Enge 2nd ed. §5.3.1), wider than the spread of one
receiver's pierce points, so it is one common scale error of the model: residual_s =
0.5 I_K,s x d with d a common unit variable. The troposphere residual is
likewise one error of the zenith delay mapped to each satellite: residual_s = 0.12 m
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

In the "known" world (``GnssConfig.world``) the receiver's models are exact by construction
and its budget is the multipath and the noise alone (the behaviour before the honest world).
"""
from __future__ import annotations

import numpy as np

from harness.sensors.propagation import airborne_multipath_sigma_m

SIS_URE_SIGMA_M = 0.7
IONO_RESIDUAL_FRACTION = 0.5
TROPO_ZENITH_SIGMA_M = 0.12
CORRELATED_TIME_S = 1800.0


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


def common_sigmas_m(el_rad, iono_m, honest: bool = True) -> np.ndarray:
    """The per-satellite coefficients (..., 2) of the two common residuals, ionosphere and
    troposphere: range error_s = c_s,0 d_I + c_s,1 d_T with d_I, d_T unit variables."""
    el = np.maximum(np.asarray(el_rad, dtype=float), 0.0)
    return np.stack([iono_sigma_m(iono_m, honest), tropo_sigma_m(el) * float(honest)], -1)


def has_budget(raw) -> bool:
    """The raw observables carry the receiver's correlated budget (``sigma_corr_pr_m``, the
    independent part; the common ionospheric part follows from ``iono_m``). Recordings
    made before it have only the code sigma."""
    return raw is not None and "sigma_corr_pr_m" in getattr(raw, "columns", ())


def correlated_time_s(cfg, raw) -> float:
    """Time constant a filter gives the receiver's correlated range / fix error: the
    documented ``CORRELATED_TIME_S`` when the budget has the signal-in-space and
    ionosphere terms (honest world, ``sigma_corr_pr_m`` reported), else the multipath
    time constant of the receiver's configuration (its budget is multipath alone)."""
    if cfg.world == "honest" and has_budget(raw):
        return CORRELATED_TIME_S
    return cfg.multipath_corr_time_s
