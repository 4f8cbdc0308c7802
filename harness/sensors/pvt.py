"""The receiver's own position / velocity fix: weighted least squares on its observables.

Per epoch with the tracked satellites s (Groves 2nd ed. 9.4.1-9.4.2), from the corrected
pseudoranges  p_s = pr_s + c dt_s - I_s - T_s  (broadcast clock, Klobuchar, Saastamoinen):
    p_s = |R3(w_ie tau_s) r_s - x| + b,     H_s = [-u_s^T, 1]
    Gauss-Newton:  [dx, db] = (H^T W H)^-1 H^T W (p - p_hat),  W = diag(1 / sigma_s^2)
and from the range rates  d_s = rr_s + c ddt_s = u_s^T (R3 v_s - v) + b_dot  (linear in
[v, b_dot] once u_s is known). sigma_s^2 = the receiver's code sigma^2 (white) + the
correlated part of its user-range-error budget at the satellite's elevation
(:mod:`harness.sensors.budget`: signal in space, Klobuchar and troposphere residuals in the
honest world, DO-229 airborne multipath when multipath is modelled). The reported 1-sigma
values are the square roots of the NED-rotated diagonal of (H^T W H)^-1, i.e. DOP times the
range sigma: what a receiver reports as its estimated accuracy; the correlated share of it
(G diag(sigma_corr^2) G^T, G = (H^T W H)^-1 H^T W) is reported too. Fewer than four satellites give
no fix. All epochs are solved at once (batched 4x4 normal equations).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness import frames
from harness.sensors.constellation import C_M_S, GPS_OMEGA_E_RAD_S, rotate_earth
from harness.sensors.budget import common_sigmas_m, correlated_variance_m2


@dataclass(frozen=True)
class PvtSolution:
    ok: np.ndarray          # (N,) a fix was computed
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    v_n: np.ndarray         # (N, 3)
    sigma_ned: np.ndarray   # (N, 3) position 1-sigma
    sigma_v_ned: np.ndarray  # (N, 3)
    sigma_mp_ned: np.ndarray  # (N, 3) the time-correlated part of sigma_ned
    clock_bias_m: np.ndarray
    clock_drift_m_s: np.ndarray


def _normal_solve(H, w, y, ok, with_gain=False):
    """Batched weighted least squares: returns (dx, Q[, G]) with Q = (H^T W H)^-1 and the
    gain G = Q H^T W (the solution's sensitivity to each range error)."""
    Hw = H * w[..., None]
    N = np.einsum("nsi,nsj->nij", Hw, H)
    N[~ok] = np.eye(H.shape[-1])
    Q = np.linalg.inv(N)
    dx = np.einsum("nij,nj->ni", Q, np.einsum("nsi,ns->ni", Hw, y))
    if with_gain:
        return dx, Q, np.einsum("nij,nsj->nis", Q, Hw)
    return dx, Q


def least_squares_fixes(raw: dict, used: np.ndarray, r_guess: np.ndarray,
                        v_guess: np.ndarray, multipath: bool = True,
                        iterations: int = 6, honest: bool = True) -> PvtSolution:
    """Fixes from the full (N, S) raw arrays of ``gnss._raw`` and the tracked mask.
    ``r_guess``/``v_guess`` only start the iteration (the solution does not depend on them
    once converged; they are offset by 100 m / 1 m/s to show that). ``honest``: the budget
has the signal-in-space, ionosphere and troposphere residual terms (world "honest")."""
    ok = used.sum(axis=1) >= 4
    sat = np.stack([raw["sat_x_m"], raw["sat_y_m"], raw["sat_z_m"]], -1)
    satv = np.stack([raw["sat_vx_m_s"], raw["sat_vy_m_s"], raw["sat_vz_m_s"]], -1)
    p = raw["pseudorange_m"] + raw["sat_clock_m"] - raw["iono_m"] - raw["tropo_m"]
    d = raw["range_rate_m_s"] + raw["sat_clock_drift_m_s"]
    sig2 = np.maximum(raw["sigma_pr_m"], 1e-3) ** 2
    mp2 = correlated_variance_m2(raw["elevation_rad"], honest, multipath)
    a = common_sigmas_m(raw["elevation_rad"], raw["iono_m"], raw["azimuth_rad"],
                        honest)  # iono (value, gradients), tropo: common
    sig2 = sig2 + mp2 + np.sum(a * a, axis=-1)
    w = np.where(used, 1.0 / sig2, 0.0)
    w_rr = np.where(used, 1.0 / np.maximum(raw["sigma_rr_m_s"], 1e-4) ** 2, 0.0)
    x = np.asarray(r_guess, float) + 100.0
    b = np.zeros(len(x))
    for _ in range(iterations):
        rot = GPS_OMEGA_E_RAD_S * np.linalg.norm(sat - x[:, None, :], axis=-1) / C_M_S
        los = rotate_earth(sat, rot) - x[:, None, :]
        rho = np.linalg.norm(los, axis=-1)
        u = los / rho[..., None]
        H = np.concatenate([-u, np.ones(rho.shape + (1,))], axis=-1)
        y = np.where(used, p - (rho + b[:, None]), 0.0)
        dx, Q, G = _normal_solve(H, w, y, ok, with_gain=True)
        x = x + dx[:, :3]
        b = b + dx[:, 3]
    # velocity and clock drift (linear, with the converged lines of sight)
    vs = rotate_earth(satv, rot)
    Hv = np.concatenate([-u, np.ones(rho.shape + (1,))], axis=-1)
    yv = np.where(used, d - np.einsum("nsk,nsk->ns", u, vs), 0.0)
    sol_v, Qv = _normal_solve(Hv, w_rr, yv, ok)
    lat, lon, alt = frames.ecef_to_lla(x)
    C_ne = frames.C_ne(lat, lon)
    v_n = np.einsum("nij,nj->ni", C_ne, sol_v[:, :3])
    def ned_sigma(Qm):
        Qn = C_ne @ Qm[:, :3, :3] @ np.swapaxes(C_ne, 1, 2)
        return np.sqrt(np.clip(np.diagonal(Qn, axis1=1, axis2=2), 0.0, None))
    # the ionospheric and tropospheric residuals are common to the satellites (budget
    # module): their share is sum_k (G a_k)(G a_k)^T instead of G diag(sum_k a_k^2) G^T
    a = np.where(used[..., None], a, 0.0)
    Ga = np.einsum("nis,nsk->nik", G, a)
    common = np.einsum("nik,njk->nij", Ga, Ga)
    Q = Q + common - np.einsum("nis,ns,njs->nij", G, np.sum(a * a, axis=-1), G)
    # the reported correlated share: in the honest world the slow terms (SIS, iono, tropo:
    # tens of minutes; the multipath, seconds, is left with the white part), in the known
    # world the multipath alone
    slow2 = correlated_variance_m2(raw["elevation_rad"], honest, not honest) if honest else mp2
    Q_mp = np.einsum("nis,ns,njs->nij", G, np.where(used, slow2, 0.0), G) + common
    return PvtSolution(ok, lat, lon, alt, v_n, ned_sigma(Q), ned_sigma(Qv), ned_sigma(Q_mp), b,
                       sol_v[:, 3])
