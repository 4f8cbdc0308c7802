"""The deep scheme's receiver side: the filter's per-channel code / Doppler predictions that
drive the NCOs, the pre-filtered discriminator measurements and their noise (docs/deep.md).

Prediction at time t (Groves 2nd ed. 16.3; the same model as the tight rows,
harness.nav.kernels.tight_rows, so that the predictions at the filter epoch agree with it):
    r_a = r + C l,  v_a = v + C (w_eb x l)                      (INS antenna, the sample at
                                                                 or before t, + v dt)
    s, v_s  satellite at transmit time (cubic Hermite of the broadcast positions between
            the output epochs, velocity linear), rotated by w_ie rho / c (Sagnac)
    pr_hat  = |s - r_a| + I + T - c dt_s + b(t)                 code NCO target (m)
    rr_hat  = u^T (v_s - v_a) - c ddt_s + d(t)                  carrier NCO rate (m/s)
    b(t) = b + d (t - t_ref)                                    the filter's clock states
Noise of the pre-filtered discriminators over M correlator epochs of length T at the
estimated C/N0 c (linear, Hz):
    DLL dot product, per epoch (Betz & Kolodziejski 2009, infinite bandwidth; a loop of
    noise bandwidth Bn averaging it gives their Bn d / (2 c) (1 + 1 / (T c))):
        sigma_eps^2 = d / (4 T c) (1 + 1 / (T c)) chip^2,  mean of M: / M
    FLL: the mean of the M cross/dot outputs is the prompt phase change over the interval
    divided by its length (the differences telescope), so with the Costas-type phase noise
    per prompt sigma_phi^2 = (1 / (2 T c)) (1 + 1 / (2 T c)) rad^2 (K&H eq. 5.10 with
    2 Bn T = 1):  sigma_rr^2 = (lambda / 2 pi)^2 2 sigma_phi^2 / (M T)^2 (+ a floor).
Pseudorange at the end of the interval, carrier-aided (a Hatch filter within the interval,
Hatch 1982, "The synergism of GPS code and carrier measurements"): each epoch i's code measurement, the NCO at
its middle plus the DLL output, is moved to the end t_v with the carrier's own change,
    pr(t_v) = mean_i [ code_NCO(m_i) + eps_i chip + (phase_NCO(t_v) - phase_NCO(m_i))
                       + (phi(t_v) - phi_i) lambda / (2 pi) ],
    phi(t_v) - phi_i = T sum_{j > i} f_FLL,j + (T / 2) mean(f_FLL)
(the code-carrier divergence 2 dI/dt over < 1 s, mm, is neglected). The plain mean of the
DLL outputs is the interval's mean code error, half an interval (0.5 s) behind t_v: any
prediction error that changes within the interval (the receiver clock's frequency wander,
~0.2 m/s RMS at 1 Hz updates) became a pseudorange error at the epoch.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness import earth
from harness.field_ranges import check_fields
from harness.units import NON_NEGATIVE, POSITIVE, Range
from harness.sensors.constellation import C_M_S, GPS_OMEGA_E_RAD_S
from harness.sensors.tracking_signal import CHIP_M, L1_WAVELENGTH_M

SAT_COLS = ("sat_x_m", "sat_y_m", "sat_z_m", "sat_vx_m_s", "sat_vy_m_s", "sat_vz_m_s",
            "sat_clock_m", "sat_clock_drift_m_s", "iono_m", "tropo_m", "elevation_rad")


@dataclass(frozen=True)
class DeepConfig:
    """The deep receiver's parameters (SI)."""

    #: a channel's measurements are used (and it counts as locked) while its C/N0 estimate
    #: (the bank's 1 s narrow/wide-band power block) is at or above this; below it the
    #: channel is declared lost and re-acquired from the prediction every reacq_interval_s
    cn0_min_db_hz: float = 14.0
    reacq_interval_s: float = 1.0
    #: floor of the range-rate sigma: the interval mean against the value at the epoch
    #: (unmodelled clock / g-sensitivity change over one interval)
    rr_floor_m_s: float = 0.02
    pr_floor_m: float = 0.1
    #: pseudorange moved to the interval's end with the carrier (carrier_aided_pr); False:
    #: the plain mean of the DLL outputs on the code NCO at the end (the interval's mean)
    carrier_aided: bool = True

    def __post_init__(self):
        check_fields(self, {"cn0_min_db_hz": Range(0.0, 45.0), "reacq_interval_s": POSITIVE},
                     default=NON_NEGATIVE)


class SatTable:
    """Broadcast satellite quantities at the output epochs (the receiver's ephemeris and
    atmosphere models) for the satellite each channel tracks, interpolated to any time.

    ``SatTable(t_out, full, sat_cols)``: fixed arrays, ``sat_cols`` (C,) satellite columns
    of ``full``'s (N, S) arrays or (N, C) per output epoch (-1: an empty channel);
    :meth:`of` reads a growing receiver's sky (tracking_stream.SkyStore) instead, so a live
    run sees the epochs as they come. A channel tracks at time t the satellite assigned
    at the last output epoch at or before t; quantities at t in (t_(o-1) + LEAD_S,
    t_o + LEAD_S] come from epochs o - 1 and o (the cubic extrapolated by up to LEAD_S past
    t_o: the NCO commands of the epoch after a filter epoch need the prediction one
    correlator epoch ahead, which a receiver that has seen the sky up to t_o must take from
    what it has; satellite motion over 50 ms is a cubic to far below a millimetre), so a
    time needs no later epoch than the receiver has seen and live equals batch."""

    #: how far past an output epoch its interval's cubic is extrapolated (s; above the
    #: longest coherent integration, 20 ms)
    LEAD_S = 0.05

    def __init__(self, t_out: np.ndarray, full: dict, sat_cols: np.ndarray):
        t = np.asarray(t_out, dtype=float)
        sat = np.asarray(sat_cols, dtype=np.int64)
        self._fixed = {"t": t, "v": {k: np.asarray(full[k], float) for k in SAT_COLS},
                       "sat": np.broadcast_to(sat, (len(t),) + sat.shape[-1:])}
        self._fixed["pos"] = np.stack([self._fixed["v"][k] for k in SAT_COLS[:3]], -1)
        self._fixed["vel"] = np.stack([self._fixed["v"][k] for k in SAT_COLS[3:6]], -1)
        self._sky = None

    @classmethod
    def of(cls, sky) -> "SatTable":
        out = cls.__new__(cls)
        out._fixed, out._sky = None, sky
        return out

    @property
    def t(self) -> np.ndarray:
        return self._fixed["t"] if self._sky is None else self._sky.t_s

    @property
    def sat(self) -> np.ndarray:
        return self._fixed["sat"] if self._sky is None else self._sky.sat

    def _col(self, k: str) -> np.ndarray:
        return self._fixed["v"][k] if self._sky is None else self._sky.col(k)

    def _pv(self):
        if self._sky is None:
            return self._fixed["pos"], self._fixed["vel"]
        return self._sky.broadcast_pos, self._sky.broadcast_vel

    def sat_at(self, times) -> np.ndarray:
        """(n, C) satellite columns the channels track at ``times`` (-1: none)."""
        o = np.searchsorted(self.t, np.asarray(times, float) + 1e-9, side="right") - 1
        return self.sat[np.clip(o, 0, len(self.t) - 1)]

    def at(self, times: np.ndarray):
        """(pos (n, C, 3), vel (n, C, 3), corr_pr (n, C), corr_rr (n, C)) at times; NaN on
        an empty channel."""
        t = self.t
        times = np.asarray(times, dtype=float)
        j = np.clip(np.searchsorted(t, times - self.LEAD_S, side="left") - 1, 0,
                    len(t) - 2)[:, None]
        sat = self.sat_at(times)
        sc = np.maximum(sat, 0)
        h = (t[j + 1] - t[j])[..., None]
        s = ((times[:, None] - t[j]) / (t[j + 1] - t[j]))[..., None]
        P, V = self._pv()
        p0, p1, v0, v1 = P[j, sc], P[j + 1, sc], V[j, sc], V[j + 1, sc]
        pos = ((2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * h * v0
               + (-2 * s**3 + 3 * s**2) * p1 + (s**3 - s**2) * h * v1)
        vel = v0 + (v1 - v0) * s
        s2 = s[..., 0]

        def lin(k):
            a = self._col(k)
            return a[j, sc] + (a[j + 1, sc] - a[j, sc]) * s2

        corr_pr = lin("iono_m") + lin("tropo_m") - lin("sat_clock_m")
        empty = sat < 0
        pos[empty], vel[empty] = np.nan, np.nan
        return pos, vel, np.where(empty, np.nan, corr_pr), np.where(
            empty, np.nan, -lin("sat_clock_drift_m_s"))

    def epoch(self, o: int) -> dict:
        """The exact values at output epoch o for the channels' satellites then (for the
        tight rows; NaN on an empty channel)."""
        sat = self.sat[o]
        sc, empty = np.maximum(sat, 0), sat < 0
        P, V = self._pv()
        out = {k: np.where(empty, np.nan, self._col(k)[o, sc]) for k in SAT_COLS}
        pos, vel = P[o, sc].copy(), V[o, sc].copy()
        pos[empty], vel[empty] = np.nan, np.nan
        return out | {"pos": pos, "vel": vel}

    def elevation(self, o: int) -> np.ndarray:
        """(C,) elevation of the channels' satellites at output epoch o (-inf: empty)."""
        sat = self.sat[o]
        return np.where(sat >= 0, self._col("elevation_rad")[o, np.maximum(sat, 0)], -np.inf)

    def prn(self, o: int, prn_of_sat: np.ndarray) -> np.ndarray:
        """(C,) PRN the channels track at output epoch o (0: empty)."""
        sat = self.sat[o]
        return np.where(sat >= 0, np.asarray(prn_of_sat)[np.maximum(sat, 0)], 0)


def predict(ins, kmax: int, lever_b, sats: SatTable, times, clock) -> tuple:
    """Predicted code pseudorange (n, C) and range rate (n, C) at ``times`` from the INS
    samples up to ``kmax`` and the clock (b, d, t_ref) (module docstring)."""
    times = np.asarray(times, dtype=float)
    ti = ins.t
    i = np.clip(np.searchsorted(ti, times + 1e-9, side="right") - 1, 1, kmax)
    dt = times - ti[i]
    C, v = ins.C_out[i], ins.v_out[i]
    r = ins.r_out[i] + v * dt[:, None]
    w = ins.dth_c[i] / ins.dt[i][:, None]
    w_eb = w - earth.OMEGA_IE_RAD_S * C[:, 2, :]
    lever = np.asarray(lever_b, float)
    r_a = r + C @ lever
    v_a = v + np.einsum("nij,nj->ni", C, np.cross(w_eb, lever))
    pos, vel, corr_pr, corr_rr = sats.at(times)
    d0 = pos - r_a[:, None, :]
    rot = GPS_OMEGA_E_RAD_S * np.sqrt(np.einsum("nck,nck->nc", d0, d0)) / C_M_S
    c, s = np.cos(rot), np.sin(rot)
    px = c * pos[..., 0] + s * pos[..., 1]
    py = -s * pos[..., 0] + c * pos[..., 1]
    vx = c * vel[..., 0] + s * vel[..., 1]
    vy = -s * vel[..., 0] + c * vel[..., 1]
    d = np.stack([px, py, pos[..., 2]], -1) - r_a[:, None, :]
    rho = np.sqrt(np.einsum("nck,nck->nc", d, d))
    u = d / rho[..., None]
    dv = np.stack([vx, vy, vel[..., 2]], -1) - v_a[:, None, :]
    b, dr, t_ref = clock
    pr = rho + corr_pr + (b + dr * (times - t_ref))[:, None]
    rr = np.einsum("nck,nck->nc", u, dv) + corr_rr + dr
    return pr, rr


def nco_commands(pr_b: np.ndarray, rr_m: np.ndarray, code_next: np.ndarray, t_int: float):
    """Code and carrier NCO rate commands for n epochs from the predictions at their n + 1
    boundaries (pr_b) and n midpoints (rr_m): the code NCO is steered onto the predicted
    pseudorange at every boundary (starting from its value ``code_next`` at the first
    boundary), the carrier NCO runs at the predicted rate (a vector FLL)."""
    code = np.empty_like(rr_m)
    code[0] = (pr_b[1] - code_next) / t_int
    code[1:] = np.diff(pr_b[1:], axis=0) / t_int
    return code, rr_m


def carrier_aided_pr(rows: np.ndarray, code_end: np.ndarray, phase_end: np.ndarray,
                     t_int: float, chip_m: float, lam_m: float) -> np.ndarray:
    """(C,) pseudorange at the interval's end from its M (C, N_LOG) log rows and the NCO
    code / phase at the end boundary (module docstring); the first row's FLL output (it
    spans the previous interval's last epoch) is not used."""
    from harness.sensors.tracking_config import (
        L_CODE_M, L_CODE_RATE, L_DISC_DLL, L_DISC_FLL, L_FREQ_M_S, L_PHASE_M)

    half = 0.5 * t_int
    code_mid = rows[:, :, L_CODE_M] + half * rows[:, :, L_CODE_RATE]
    phase_mid = rows[:, :, L_PHASE_M] + half * rows[:, :, L_FREQ_M_S]
    fll = np.nan_to_num(rows[1:, :, L_DISC_FLL])
    # phi(t_v) - phi_i: the FLL outputs after epoch i, then half an epoch at the mean rate
    after = np.concatenate([np.cumsum(fll[::-1], axis=0)[::-1], np.zeros((1, rows.shape[1]))])
    tail = half * (fll.mean(axis=0) if len(fll) else 0.0)
    dphi = t_int * after + tail
    each = (code_mid + rows[:, :, L_DISC_DLL] * chip_m + (phase_end - phase_mid)
            + dphi * lam_m / (2.0 * np.pi))
    return each.mean(axis=0)


def sigmas(cn0_db_hz, m_epochs: int, t_int: float, spacing: float, disc: str,
           cfg: DeepConfig) -> tuple[np.ndarray, np.ndarray]:
    """(sigma_pr_m, sigma_rr_m_s) of the pre-filtered discriminators (module docstring)."""
    c = 10.0 ** (np.asarray(cn0_db_hz, float) / 10.0)
    tc = t_int * c
    extra = 1.0 / tc if disc == "dot" else 2.0 / ((2.0 - spacing) * tc)
    var_eps = spacing / (4.0 * tc) * (1.0 + extra) / m_epochs
    s_pr = np.hypot(CHIP_M * np.sqrt(var_eps), cfg.pr_floor_m)
    var_phi = 1.0 / (2.0 * tc) * (1.0 + 1.0 / (2.0 * tc))
    s_rr = L1_WAVELENGTH_M / (2.0 * np.pi) * np.sqrt(2.0 * var_phi) / (m_epochs * t_int)
    return s_pr, np.hypot(s_rr, cfg.rr_floor_m_s)


def lock_summary(events) -> dict:
    """metrics.json summary of tracking.lock_events: C/N0 at loss and regain (median,
    dB-Hz, true C/N0), time to reacquire (median / max, s)."""
    def med(col):
        x = events[col].to_numpy(dtype=float) if len(events) else np.zeros(0)
        x = x[np.isfinite(x)]
        return float(np.median(x)) if len(x) else None

    out = events["outage_s"].to_numpy(dtype=float) if len(events) else np.zeros(0)
    out = out[np.isfinite(out)]
    return {"losses": int(len(events)), "cn0_lost_db_hz": med("cn0_lost_db_hz"),
            "cn0_regained_db_hz": med("cn0_regained_db_hz"),
            "time_to_reacquire_s": float(np.median(out)) if len(out) else None,
            "time_to_reacquire_max_s": float(out.max()) if len(out) else None,
            "never_regained": int(np.sum(~np.isfinite(events["outage_s"].to_numpy(float))))
            if len(events) else 0}
