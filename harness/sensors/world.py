"""The GNSS world the receiver does not know exactly (``GnssConfig.world = "honest"``).

The receiver corrects its pseudoranges with the broadcast orbits and clocks, the Klobuchar
ionosphere and its own troposphere model (:mod:`harness.sensors.propagation`); the raw
columns ``sat_x_m``.., ``sat_clock_m``, ``iono_m``, ``tropo_m`` carry those. The truth the
pseudoranges are made from differs from them by:

- a signal-in-space range error (SISE) per satellite: orbit errors in the satellite's
  radial / along-track / cross-track axes and a clock error, each a first-order
  Gauss-Markov process (orbit errors vary over the hour, the clock faster). The range error
  at the receiver is  d_rho = u . dr - dc  (u the unit line of sight receiver ->
  satellite); its global-average RMS is the user range error
  URE^2 = sigma_R^2 + sigma_clk^2 + (sigma_A^2 + sigma_C^2) / 49 (the GPS SPS Performance
  Standard's weighting of along / cross-track errors seen from the Earth, 2020 ed. §3.4),
  0.63 m with the defaults;
- the ionosphere: truth = Klobuchar x exp(s g - s^2 / 2), g a zero-mean unit-variance
  random field over the ionospheric pierce points (350 km shell) and time, with a Gaussian
  spatial correlation of length ``iono_corr_length_m`` and a Gauss-Markov temporal
  correlation ``iono_corr_time_s``; s^2 = ln(1 + f^2) makes the residual fraction
  truth / Klobuchar - 1 have mean 0 and standard deviation exactly f
  (``iono_residual_fraction``, 0.5: Klobuchar removes about half the delay, IS-GPS-200
  §20.3.3.5.2.5 and Klobuchar 1987). The field is a sum of K random cosines with Gaussian
  wave vectors (random Fourier features, Rahimi & Recht 2007), whose covariance is
  exp(-d^2 / (2 L^2)) in expectation;
- the troposphere: truth from other met data and another mapping function than the
  receiver's: surface pressure off the ISA value by N(0, ``tropo_pressure_sigma_hpa``)
  (constant in a run), the wet zenith delay the receiver's 0.1 m times a lognormal factor
  of standard deviation ``tropo_zwd_fraction`` varying with ``tropo_corr_time_s``, and the
  Niell (1996) hydrostatic and wet mapping functions (coefficients at 45 deg latitude)
  instead of the receiver's single DO-229 mapping;
- multipath: per antenna environment (airborne / ground / urban), sigma(elevation) and
  correlation time the receiver is not told (:data:`MULTIPATH_ENVIRONMENTS`).

Range rates carry none of these. The real errors are smooth (broadcast clock-drift and
orbit-velocity errors are of the order of a millimetre per second); a first-order GM has a
white, unphysical derivative (its 1 s differences are sigma sqrt(2 dt / tau), 2.4 cm/s for
the clock), so it is not differentiated into the range rate. The fixes of
``fix_source = "model"`` (truth plus configured noise) do not see the world either.

Every draw comes from the generator passed in, in a fixed order; the SISE, ionosphere and
troposphere each draw from their own child of the receiver's "world" stream (harness.sensors.
gnss.GnssStream), epoch by epoch, so a run fed in chunks gets the same errors as one call.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.sensors.propagation import (
    isa_pressure_hpa,
    pierce_point_sc,
    saastamoinen_zhd_m,
    wet_zenith_delay_m,
)

IONO_SHELL_M = 6371e3 + 350e3  # IS-GPS-200's 350 km ionospheric shell on a 6371 km sphere
N_IONO_WAVES = 32

#: Niell (1996) mapping coefficients at 45 deg latitude (average; no seasonal amplitude,
#: no height correction): hydrostatic and wet (a, b, c) of the Marini continued fraction.
NIELL_HYDRO_45 = (1.2465397e-3, 2.9288445e-3, 62.610505e-3)
NIELL_WET_45 = (5.8021897e-4, 1.4275268e-3, 4.3472961e-2)


@dataclass(frozen=True)
class MultipathEnvironment:
    """Truth multipath: sigma(E) = a + b exp(-E / e0), first-order GM of tau_s per satellite."""

    a_m: float
    b_m: float
    e0_deg: float
    tau_s: float
    source: str

    def sigma_m(self, el_rad):
        return self.a_m + self.b_m * np.exp(-np.degrees(el_rad) / self.e0_deg)


MULTIPATH_ENVIRONMENTS = {
    # airframe reflections: DO-229D J.2.4's airborne curve, fast with the aircraft's motion
    "airborne": MultipathEnvironment(0.13, 0.53, 10.0, 8.0, "RTCA DO-229D J.2.4 (sigma)"),
    # a car or an airframe on the ground: ground and nearby reflectors, slower
    "ground": MultipathEnvironment(0.3, 1.2, 12.0, 30.0, "assumed (Misra & Enge ch. 5 range)"),
    # streets: strong reflections and diffraction, metres at low elevation
    "urban": MultipathEnvironment(0.6, 3.0, 15.0, 15.0, "assumed (Misra & Enge ch. 5 range)"),
}


def marini_mapping(el_rad, coeffs) -> np.ndarray:
    """m(E) = (1 + a/(1 + b/(1 + c))) / (sin E + a/(sin E + b/(sin E + c))) (Marini 1972)."""
    a, b, c = coeffs
    s = np.sin(el_rad)
    return (1.0 + a / (1.0 + b / (1.0 + c))) / (s + a / (s + b / (s + c)))


def _gm(xi, sigma, tau, dt, carry, key):
    """gauss_markov continued from ``carry[key]`` (a live run's chunks equal one call)."""
    from harness.sensors.imu import gauss_markov  # (here: GnssConfig's checks import this
    # module, and the stream's sender checks a GnssConfig without the IMU's numba kernels)

    x = gauss_markov(xi, sigma, tau, dt, None if carry is None else carry.get(key))
    if carry is not None and len(x):
        carry[key] = x[-1].copy()
    return x


def sise_m(cfg, sat_pos_e, sat_vel_e, los_e, dt: float, rng, carry: dict | None = None
           ) -> np.ndarray:
    """Signal-in-space range error (N, S): u . dr - dc (module docstring).

    Draws epoch by epoch: per epoch the radial, along, cross and clock unit normals (4, S),
    so a run fed in chunks (``carry`` keeps the processes' last values) gets the same errors.
    """
    shape = sat_pos_e.shape[:2]
    xi = np.moveaxis(rng.standard_normal(shape[:1] + (4,) + shape[1:]), 1, 0)
    orbit_tau, clk_tau = cfg.sise_orbit_corr_time_s, cfg.sise_clock_corr_time_s
    r_hat = sat_pos_e / np.linalg.norm(sat_pos_e, axis=-1, keepdims=True)
    c_hat = np.cross(r_hat, sat_vel_e)
    c_hat /= np.linalg.norm(c_hat, axis=-1, keepdims=True)
    a_hat = np.cross(c_hat, r_hat)
    dr = (_gm(xi[0], cfg.sise_radial_sigma_m, orbit_tau, dt, carry, "sise_r")[..., None] * r_hat
          + _gm(xi[1], cfg.sise_along_sigma_m, orbit_tau, dt, carry, "sise_a")[..., None] * a_hat
          + _gm(xi[2], cfg.sise_cross_sigma_m, orbit_tau, dt, carry, "sise_c")[..., None] * c_hat)
    dc = _gm(xi[3], cfg.sise_clock_sigma_m, clk_tau, dt, carry, "sise_clk")
    return np.einsum("nsk,nsk->ns", los_e, dr) - dc


def ure_rms_m(cfg) -> float:
    """Configured global-average URE: sqrt(R^2 + clk^2 + (A^2 + C^2) / 49)."""
    return float(np.sqrt(cfg.sise_radial_sigma_m**2 + cfg.sise_clock_sigma_m**2
                         + (cfg.sise_along_sigma_m**2 + cfg.sise_cross_sigma_m**2) / 49.0))


def iono_field(cfg, lat_rad, lon_rad, el_rad, az_rad, dt: float, rng,
               carry: dict | None = None) -> np.ndarray:
    """Unit-variance random field g (N, S) at the pierce points (module docstring).

    Draw order: wave vectors (K, 2) and phases (K,) once (kept in ``carry`` for the next
    chunk of a live run), then the amplitudes (N, K) unit normals epoch by epoch.
    """
    k = N_IONO_WAVES
    if carry is not None and "iono_waves" in carry:
        kappa, phase = carry["iono_waves"]
    else:
        kappa = rng.standard_normal((k, 2)) / cfg.iono_corr_length_m
        phase = rng.uniform(0.0, 2.0 * np.pi, k)
        if carry is not None:
            carry["iono_waves"] = (kappa, phase)
    amp = _gm(rng.standard_normal((len(lat_rad), k)), 1.0, cfg.iono_corr_time_s, dt, carry,
              "iono_amp")
    el = np.maximum(el_rad, 0.0)  # below the horizon: any finite value (never tracked)
    phi_i, lam_i = pierce_point_sc(lat_rad[:, None], lon_rad[:, None], el, az_rad)
    y = IONO_SHELL_M * phi_i * np.pi  # north, m on the shell
    x = IONO_SHELL_M * np.cos(phi_i * np.pi) * lam_i * np.pi  # east
    arg = x[..., None] * kappa[:, 0] + y[..., None] * kappa[:, 1] + phase
    return np.sqrt(2.0 / k) * np.einsum("nsk,nk->ns", np.cos(arg), amp)


def iono_truth_m(cfg, klobuchar_m, g) -> np.ndarray:
    """Truth delay = Klobuchar x exp(s g - s^2/2), s^2 = ln(1 + f^2)."""
    s = np.sqrt(np.log1p(cfg.iono_residual_fraction**2))
    return klobuchar_m * np.exp(s * g - 0.5 * s * s)


def tropo_truth_m(cfg, lat_rad, alt_m, el_rad, dt: float, rng,
                  carry: dict | None = None) -> np.ndarray:
    """Truth slant delay (N, S): other met data and the Niell mapping (module docstring).

    Draw order: pressure offset (1,) once (kept in ``carry`` for a live run's next chunk),
    then the wet-factor series (N,) unit normals.
    """
    n = len(alt_m)
    if carry is not None and "tropo_dp" in carry:
        d_p = carry["tropo_dp"]
    else:
        d_p = cfg.tropo_pressure_sigma_hpa * rng.standard_normal()
        if carry is not None:
            carry["tropo_dp"] = d_p
    g = _gm(rng.standard_normal((n, 1)), 1.0, cfg.tropo_corr_time_s, dt, carry, "tropo_g")[:, 0]
    s = np.sqrt(np.log1p(cfg.tropo_zwd_fraction**2))
    wet_factor = np.exp(s * g - 0.5 * s * s)[:, None]
    alt = np.asarray(alt_m, dtype=float)[:, None]
    p = isa_pressure_hpa(alt)
    p_true = p * (1.0 + d_p / 1013.25)  # the surface offset, carried up with the profile
    zhd = saastamoinen_zhd_m(p_true, lat_rad[:, None], alt)
    zwd = wet_zenith_delay_m(alt) * wet_factor
    return zhd * marini_mapping(el_rad, NIELL_HYDRO_45) + zwd * marini_mapping(el_rad,
                                                                                NIELL_WET_45)


def multipath_m(cfg, el_rad, shape, dt: float, rng, carry: dict | None = None) -> np.ndarray:
    """Truth multipath (N, S): the environment's sigma(E) and tau in the honest world, the
    receiver's own DO-229 sigma with ``multipath_corr_time_s`` in the known world.
    ``carry`` (a dict, live runs): the unit process's last value is kept there and the next
    call continues from it (chunks then equal one call)."""
    el = np.maximum(el_rad, 0.0)
    xi = rng.standard_normal(shape)
    env = MULTIPATH_ENVIRONMENTS["airborne" if cfg.world == "known" else cfg.environment]
    tau = cfg.multipath_corr_time_s if cfg.world == "known" else env.tau_s
    from harness.sensors.imu import gauss_markov  # (see _gm)

    unit = gauss_markov(xi, 1.0, tau, dt, None if carry is None else carry.get("mp"))
    if carry is not None and len(unit):
        carry["mp"] = unit[-1].copy()
    return unit * env.sigma_m(el)
