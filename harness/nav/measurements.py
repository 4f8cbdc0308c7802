"""Measurement models of the closed-loop filters: ``dz = z_hat - z = H x + noise``.

Every model takes the navigation state at the measurement's time of validity (IMU point:
C = C_eb_hat, v = v_e_hat, r = r_e_hat, corrected body rate w_ib_b) and returns a
:class:`Measurement` (dz, H, R, labels). Error-state signs follow harness.nav.error_model.

Antenna at lever l (body axes, from the IMU point; Groves 2nd ed. 14.3.1):
    r_a = r + C l,             dr_a = dr - [(C l) x] psi
    v_a = v + C (w_eb x l),    dv_a = dv - [(C (w_eb x l)) x] psi - C [l x] x_bg,
    w_eb = w_ib - C^T w_ie
Loosely coupled (NED innovations, dz_n = C_ne dz_e): position and velocity of the fix;
the fix's correlated error e_gm (NED) enters as z = r_a + e_gm + white, so H_gm = -I.
Tightly coupled, per satellite s (u = unit line of sight antenna -> satellite; MP_s the
PRN's multipath, a Gauss-Markov state with the DO-229 airborne sigma at its elevation):
    rho_hat = |R3(w_ie tau) r_s - r_a|           (Sagnac: the satellite position of
                                                 transmit time in the receive-time frame)
    pr_hat  = rho_hat - c dt_s + I + T            z = pr + ... + b + MP_s
                                                  ->  H = [-u^T ... -1 (b) ... -1 (MP_s)]
    rr_hat  = u^T (R3 v_s - v_a) - c ddt_s        z = rr + ... + d  ->  H = [-u^T ... -1]
with the broadcast satellite clock, the Klobuchar ionosphere and the Saastamoinen
troposphere the receiver models (the emulator's ``sat_clock_m``, ``iono_m``, ``tropo_m``:
the same broadcast models, so their residual is not emulated). The receiver clock bias b
and drift d are filter states (not fed back). Noise: the receiver's reported code / rate
sigma (multipath is a state; without those states, or with the receiver's standard
budget whose per-PRN states are the slow signal-in-space error, its DO-229 sigma is added
to R; the budget's common ionosphere / troposphere states enter with H = -coefficient). The
antenna kinematics are computed in the numba kernels (harness.nav.kernels).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness import frames
from harness.nav import kernels
from harness.nav.error_model import StateLayout
from harness.sensors import budget
from harness.sensors.constellation import C_M_S, GPS_OMEGA_E_RAD_S
from harness.sensors.propagation import airborne_multipath_sigma_m

#: measurement kinds that observe the velocity (a run of their rejections widens the
#: velocity block); every other kind observes the position
VELOCITY_KINDS = frozenset({"vel", "rr", "zupt"})


@dataclass
class Measurement:
    dz: np.ndarray       # (m,) predicted minus measured
    H: np.ndarray        # (m, n)
    R: np.ndarray        # (m,) variances (independent measurements)
    kind: list[str]      # per row: pos, vel, pr, rr, zupt
    channel: list[str]   # per row: n/e/d or the PRN
    #: rows gated together: 3 (NED 3-vectors, NIS over each 3x3 block) or 1 (scalars)
    gate_dof: int = 1


def loose(lay: StateLayout, C, v, r, w_ib_b, lever_b, fix, sigma_white) -> Measurement:
    """GNSS position (geodetic) and NED velocity fix at the antenna.
    ``fix`` = (lat, lon, alt, vn, ve, vd); ``sigma_white`` = 6 white 1-sigmas (NED).
    (numba kernel harness.nav.kernels.loose_rows.)"""
    H = np.empty((6, lay.n))
    dz = np.empty(6)
    kernels.loose_rows(C, v, r, np.asarray(w_ib_b, float), np.asarray(lever_b, float),
                       np.asarray(fix, float), lay.gnss_gm, H, dz)
    return Measurement(dz, H, np.asarray(sigma_white, float) ** 2, _LOOSE_KIND, _LOOSE_CHAN, 3)


_LOOSE_KIND = ["pos"] * 3 + ["vel"] * 3
_LOOSE_CHAN = ["n", "e", "d"] * 2


def zupt(lay: StateLayout, C, v, r, sigma_m_s: float) -> Measurement:
    """Zero velocity while stationary on the ground (NED components)."""
    lat, lon, _ = frames.ecef_to_lla(r)
    C_ne = frames.C_ne(lat, lon)
    H = np.zeros((3, lay.n))
    H[:, lay.VEL] = C_ne
    return Measurement(C_ne @ v, H, np.full(3, sigma_m_s**2), ["zupt"] * 3, ["n", "e", "d"], 3)


def tight(lay: StateLayout, C, v, r, w_ib_b, lever_b, sats: dict,
          use_doppler: bool = True, multipath: bool = True,
          full_budget: bool = False) -> Measurement:
    """Pseudoranges (and range rates) of the satellites tracked at one epoch. ``sats``
    holds arrays (S,) / (S, 3) from gnss_raw: pos, vel, pr, rr, sat_clock, sat_clock_drift,
    iono, tropo, sigma_pr, sigma_rr, elevation, prn (numba kernel kernels.tight_rows).
    ``full_budget``: the per-PRN states carry the receiver's whole correlated error and the
    layout's last two states are the common ionospheric and tropospheric residuals d_I, d_T
    (pr = ... + 0.5 I_K d_I + 0.12 m m(E) d_T: H = -coefficient, harness.sensors.budget)."""
    s = len(sats["pr"])
    m = 2 * s if use_doppler else s
    H = np.empty((m, lay.n))
    dz = np.empty(m)
    corr_pr = sats["iono"] + sats["tropo"] - sats["sat_clock"]
    corr_rr = -sats["sat_clock_drift"]
    kernels.tight_rows(C, v, r, np.asarray(w_ib_b, float), np.asarray(lever_b, float),
                       sats["pos"], sats["vel"], corr_pr, corr_rr, sats["pr"], sats["rr"],
                       lay.clock, use_doppler, GPS_OMEGA_E_RAD_S, C_M_S, H, dz)
    R = np.maximum(sats["sigma_pr"], 1e-3) ** 2
    if lay.mp >= 0:  # multipath is a state per PRN: pr = ... + MP  ->  H = -1
        H[np.arange(s), lay.mp + sats["prn"].astype(np.int64) - 1] = -1.0
        if full_budget and lay.n > lay.mp + lay.N_MP:
            c = budget.common_sigmas_m(sats["elevation"], sats["iono"], sats["azimuth"])
            H[:s, lay.mp + lay.N_MP:lay.mp + lay.N_MP + c.shape[1]] = -c
        if full_budget and multipath:  # the fast multipath: white, as in the fixes' R
            R = R + airborne_multipath_sigma_m(np.maximum(sats["elevation"], 0.0)) ** 2
    elif multipath:
        R = R + airborne_multipath_sigma_m(np.maximum(sats["elevation"], 0.0)) ** 2
    chan = sats.get("channels") or [f"G{int(p):02d}" for p in sats["prn"]]
    if use_doppler:
        R = np.concatenate([R, np.maximum(sats["sigma_rr"], 1e-4) ** 2])
        return Measurement(dz, H, R, ["pr"] * s + ["rr"] * s, chan * 2)
    return Measurement(dz, H, R, ["pr"] * s, chan)


def clock_guess(C, v, r, w_ib_b, lever_b, sats: dict) -> tuple[float, float]:
    """Receiver clock bias and drift from one epoch's residuals (median), to start the
    clock states near their value (they enter the measurements linearly)."""
    from harness.nav.error_model import N_CORE

    lay = StateLayout(N_CORE + 2, False, -1, N_CORE)  # the INS core and the clock
    mz = tight(lay, C, v, r, w_ib_b, lever_b, sats)
    s = len(sats["pr"])
    return float(np.median(-mz.dz[:s])), float(np.median(-mz.dz[s:]))
