"""Adaptive noise (``--adaptive``): innovation-based covariance matching of R and of the IMU
noise part of Q, bounded and logged. Off by default (``FilterOptions.adaptive = None``).

R, per measurement kind (pos, vel, pr, rr), by innovation-based adaptive estimation (IAE;
Mohamed & Schwarz 1999, eq. 21; Groves 2nd ed. 3.4.4): over a sliding window of the last
N epochs of that kind, with y the innovation and H P^- H^T its predicted state part,
    R_hat = C_v - H P^- H^T,      C_v = (1/N) sum_j y_j y_j^T,
reduced to one variance factor on the receiver's reported R (its diagonal, so the
relative weighting of the axes and epochs the receiver reports stays):
    s_R = sum_j sum_i (y_ji^2 - (H P^- H^T)_ii) / sum_j sum_i R0_ji,
    clipped to [r_min, r_max]. R = s_R R0 from the next epoch on.
With the model right, E[y_i^2] = (H P^- H^T)_ii + R0_i, so s_R -> 1 with a relative
standard deviation of about sqrt(2 / (N m)) S/R0 (m rows per epoch; chi-square).

Q (the IMU's white noise: VRW and ARW PSDs): innovation covariance matching cannot tell a
too-small R from a too-small Q (both only raise C_v; Groves 3.4.4 notes they are not
separately observable from C_v). They differ in the innovations' time correlation: the
optimal filter's innovation sequence is white (Mehra 1970), a gain too low (P^- too small,
Q too low) leaves positively correlated innovations, a gain too high (R too small)
negatively correlated ones. So the Q factor follows the lag-1 autocorrelation of the
normalised innovations nu = y_i / sqrt(S_ii) of the kinds above over the same window,
    rho = sum_j nu_j . nu_{j-1} / sum_j nu_j . nu_j   (std 1 / sqrt(N m) when white),
once per window: rho > z_rho / sqrt(N m) doubles s_Q, rho < -z_rho / sqrt(N m) halves
it, clipped to [q_min, q_max]; VRW^2 and ARW^2 are scaled by s_Q. q_min = 1: the adaptive
filter never trusts the IMU more than its spec (the spec's white noise is what a quiet
bench measures; real motion only adds to it).
Every row in innovations.parquet gets the factors it was processed with (``r_factor``,
``q_factor``); metrics.json["adaptive"] the bounds and the factors' summary per kind.
"""
from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from harness.nav import measurements as meas
from harness.nav.error_model import continuous_q

ADAPTED_KINDS = ("pos", "vel", "pr", "rr")


@dataclass(frozen=True)
class AdaptiveOptions:
    window: int = 30         # epochs of one kind in the sliding window
    min_fill: int = 10       # epochs in the window before a factor is estimated
    r_min: float = 0.1       # bounds of the R variance factor (sigma x0.32 .. x5)
    r_max: float = 25.0
    q_min: float = 1.0       # bounds of the VRW^2 / ARW^2 factor (never below the spec)
    q_max: float = 100.0     # (white noise x10 in sigma)
    z_rho: float = 3.0       # whiteness threshold in standard deviations of rho

    def __post_init__(self):
        if not (isinstance(self.window, int) and 5 <= self.window <= 10000):
            raise ValueError(f"AdaptiveOptions.window = {self.window!r}; allowed: an "
                             "integer 5 to 10000 epochs")
        if not 2 <= self.min_fill <= self.window:
            raise ValueError(f"AdaptiveOptions.min_fill = {self.min_fill!r}; allowed: 2 to "
                             f"window ({self.window})")
        if not 0.0 < self.r_min <= 1.0 <= self.r_max:
            raise ValueError(f"AdaptiveOptions r_min = {self.r_min}, r_max = {self.r_max}; "
                             "allowed: 0 < r_min <= 1 <= r_max")
        if not 0.0 < self.q_min <= 1.0 <= self.q_max:
            raise ValueError(f"AdaptiveOptions q_min = {self.q_min}, q_max = {self.q_max}; "
                             "allowed: 0 < q_min <= 1 <= q_max")


class Adaptive:
    """The per-run adaptive state: windows per kind, factors, history for the summary."""

    def __init__(self, opts: AdaptiveOptions, em, lay):
        self.opts, self.em, self.lay = opts, em, lay
        self.base_noise = em.noise
        self.r: dict[str, float] = {}
        self.win: dict[str, deque] = {}
        self.nu: deque = deque(maxlen=opts.window)  # normalised innovation vectors
        self.since_q = 0
        self.q = 1.0
        self.q_changes: list[dict] = []
        self.hist: dict[str, list] = {}
        self._used: np.ndarray | None = None

    # ---------------------------------------------------------------- before the update
    def scale(self, mz: meas.Measurement) -> meas.Measurement:
        """The set with its R scaled by the current factor of each row's kind."""
        f = np.array([self.r.get(k, 1.0) if k in ADAPTED_KINDS else 1.0 for k in mz.kind])
        self._used = f
        if np.all(f == 1.0):
            return mz
        return dataclasses.replace(mz, R=mz.R * f)

    # ----------------------------------------------------------------- after the update
    def observe(self, mz: meas.Measurement, log, t_s: float) -> None:
        """Read the set's innovations back from the log (the last entry), push them into
        the windows, re-estimate the factors; tag the log rows with the factors used."""
        y = -np.asarray(log.innovation[-1])        # predicted minus measured
        S = np.asarray(log.sigma[-1]) ** 2
        keep = np.asarray(log.accepted[-1])
        R_used = mz.R * self._used
        hph = S - R_used
        log.extra_rows({"r_factor": self._used.copy(), "q_factor": np.full(len(y), self.q)})
        kinds = np.asarray(mz.kind)
        nu = []
        for kind in dict.fromkeys(mz.kind):
            if kind not in ADAPTED_KINDS:
                continue
            rows = (kinds == kind) & keep
            if not rows.any():
                continue
            num = float(np.sum(y[rows] ** 2 - hph[rows]))
            den = float(np.sum(mz.R[rows]))
            w = self.win.setdefault(kind, deque(maxlen=self.opts.window))
            w.append((num, den))
            if len(w) >= self.opts.min_fill:
                s = sum(a for a, _ in w) / max(sum(b for _, b in w), 1e-300)
                self.r[kind] = float(np.clip(s, self.opts.r_min, self.opts.r_max))
            self.hist.setdefault(kind, []).append((t_s, self.r.get(kind, 1.0)))
            nu.append(np.where(rows, y / np.sqrt(S), np.nan)[kinds == kind])
        if nu:
            self._whiteness(np.concatenate(nu), t_s)

    def _whiteness(self, nu: np.ndarray, t_s: float) -> None:
        """Lag-1 autocorrelation of the normalised innovations; once per window."""
        self.nu.append(nu)
        self.since_q += 1
        if self.since_q < self.opts.window or len(self.nu) < self.opts.window:
            return
        num = den = 0.0
        m = 0
        seq = list(self.nu)
        for a, b in zip(seq[1:], seq[:-1]):
            if a.shape != b.shape:
                continue
            ok = np.isfinite(a) & np.isfinite(b)
            num += float(np.sum(a[ok] * b[ok]))
            den += float(np.sum(a[ok] ** 2))
            m += int(ok.sum())
        if m < 2 or den <= 0.0:
            return
        rho, lim = num / den, self.opts.z_rho / math.sqrt(m)
        self.since_q = 0
        q = self.q * (2.0 if rho > lim else 0.5 if rho < -lim else 1.0)
        q = float(np.clip(q, self.opts.q_min, self.opts.q_max))
        if q != self.q:
            self.q_changes.append({"t_s": float(t_s), "rho": float(rho), "limit": float(lim),
                                   "q_factor": q})
            self.set_q(q)

    def set_q(self, q: float) -> None:
        """Scale VRW^2 and ARW^2 of the error model's continuous Q by q."""
        self.q = q
        nm = self.base_noise
        self.em._qc = continuous_q(self.lay, dataclasses.replace(
            nm, vrw=nm.vrw * math.sqrt(q), arw=nm.arw * math.sqrt(q)))

    # ----------------------------------------------------------------------- summary
    def summary(self) -> dict:
        o = self.opts
        out = {"method": "IAE R per kind (Mohamed & Schwarz 1999) + innovation whiteness "
                         "for the IMU white noise (Mehra 1970)",
               "window_epochs": o.window, "min_fill": o.min_fill,
               "r_bounds": [o.r_min, o.r_max], "q_bounds": [o.q_min, o.q_max],
               "z_rho": o.z_rho, "q_factor_final": self.q, "q_changes": self.q_changes,
               "r_factor": {}}
        for kind, h in self.hist.items():
            f = np.array([v for _, v in h])
            half = f[len(f) // 2:]
            out["r_factor"][kind] = {"final": float(f[-1]), "min": float(f.min()),
                                     "max": float(f.max()),
                                     "mean_second_half": float(half.mean()),
                                     "sigma_scale_final": float(math.sqrt(f[-1]))}
        return out


def make(opts: AdaptiveOptions | None, em, lay) -> Adaptive | None:
    return None if opts is None else Adaptive(opts, em, lay)
