"""Measurement integrity of the closed-loop filters: gating, robust weighting, inflation.

Per measurement set (one epoch's rows of one kind group), with the innovation y (predicted
minus measured, after the prior) and its covariance S = H P H^T + R:
    d^2     normalised squared distance: y^T S^-1 y over each NED 3-block (3 degrees of
            freedom), y_i^2 / S_ii for scalar rows (1 degree of freedom). S contains P, so
            the gates widen by themselves while the filter coasts.
    robust = "huber" (default):
        d^2 <= g_soft (chi-square at gate_prob)     weight 1 (the ordinary update)
        g_soft < d^2 <= g_hard (at reject_prob)     Huber weight w = sqrt(g_soft / d^2): the
            update runs with S / w, i.e. R' = R + (1/w - 1) S (Huber 1964; the IRLS form of
            robust Kalman filtering, e.g. Karlgaard & Schaub 2007), so the correction is that
            of a measurement at the soft gate: bounded, never zero
        d^2 > g_hard                               rejected (a gross error)
    robust = "none": rejected beyond g_soft (the chi-square gate of b5cff46).
A kind (pos, vel, pr, rr, zupt...) with every row rejected ``max_rejected_run`` epochs in a
row means the INS and the GNSS disagree persistently: the matching block of P (position or
velocity) is widened to the size of the disagreement (``inflate``), so the next epoch takes
the measurements again. Each row's weight (0 = rejected) and the inflation flag go to
innovations.parquet; the counts to metrics.json.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from harness.nav import kernels
from harness.nav.chi2 import chi2_ppf
from harness.nav import measurements as meas
from harness.nav.error_model import StateLayout

ROBUST_MODES = ("huber", "none")


@dataclass(frozen=True)
class Gates:
    """Chi-square thresholds on d^2 for 1 and 3 degrees of freedom."""

    soft1: float
    soft3: float
    hard1: float
    hard3: float
    robust: bool

    @classmethod
    def from_options(cls, gate_prob: float, reject_prob: float, robust: str) -> "Gates":
        if robust not in ROBUST_MODES:
            raise ValueError(f"FilterOptions.robust = {robust!r}; choose one of "
                             f"{', '.join(ROBUST_MODES)}")
        if not 0.0 < gate_prob < 1.0 or not gate_prob <= reject_prob < 1.0:
            raise ValueError(f"FilterOptions: gate_prob = {gate_prob} and reject_prob = "
                             f"{reject_prob} must satisfy 0 < gate_prob <= reject_prob < 1")
        return cls(chi2_ppf(gate_prob, 1), chi2_ppf(gate_prob, 3), chi2_ppf(reject_prob, 1),
                   chi2_ppf(reject_prob, 3), robust == "huber")


@dataclass
class InnovationLog:
    """Per scalar measurement, appended per epoch as arrays (one DataFrame at the end)."""

    t_s: list = field(default_factory=list)
    t_update_s: list = field(default_factory=list)
    kind: list = field(default_factory=list)
    channel: list = field(default_factory=list)
    innovation: list = field(default_factory=list)
    sigma: list = field(default_factory=list)
    accepted: list = field(default_factory=list)
    weight: list = field(default_factory=list)
    inflated: list = field(default_factory=list)
    #: optional per-row columns (e.g. the adaptive factors), one array per set when used
    extra: dict = field(default_factory=dict)

    def extra_rows(self, cols: dict) -> None:
        """Per-row values of optional columns for the last set added."""
        for name, v in cols.items():
            self.extra.setdefault(name, []).append(np.asarray(v))

    def add(self, tv, td, mz, y, sd, keep, w):
        n = len(y)
        self.t_s.append(np.full(n, tv))
        self.t_update_s.append(np.full(n, td))
        self.kind += mz.kind
        self.channel += mz.channel
        self.innovation.append(-y)
        self.sigma.append(sd)
        self.accepted.append(keep)
        self.weight.append(w)
        self.inflated.append(np.zeros(n, dtype=bool))

    def mark_inflated(self, kind: str) -> None:
        """The last set's rows of ``kind`` triggered an inflation."""
        n = len(self.inflated[-1])
        kinds = np.asarray(self.kind[len(self.kind) - n:])
        self.inflated[-1] |= kinds == kind

    def frame(self) -> pd.DataFrame:
        from harness.nav.schemes import INNOVATION_COLS

        if not self.kind:
            return pd.DataFrame({k: [] for k in INNOVATION_COLS})
        innov, sig = np.concatenate(self.innovation), np.concatenate(self.sigma)
        df = pd.DataFrame({
            "t_s": np.concatenate(self.t_s), "t_update_s": np.concatenate(self.t_update_s),
            "kind": pd.Categorical(self.kind), "channel": pd.Categorical(self.channel),
            "innovation": innov, "sigma": sig, "ratio": innov / sig,
            "accepted": np.concatenate(self.accepted), "weight": np.concatenate(self.weight),
            "inflated": np.concatenate(self.inflated)})[list(INNOVATION_COLS)]
        for name, parts in self.extra.items():
            if len(parts) == len(self.innovation):
                df[name] = np.concatenate(parts)
        return df


def _weights(y, S, mz, g: Gates):
    """(keep, weight, accepted rows, rows at full weight) per row (see the module
    docstring; one numba pass, harness.nav.kernels.gate_weights)."""
    keep = np.empty(len(y), dtype=np.bool_)
    w = np.empty(len(y))
    nacc, nunit = kernels.gate_weights(y, S, mz.gate_dof == 3, g.soft1, g.soft3, g.hard1,
                                       g.hard3, g.robust, keep, w)
    return keep, w, nacc, nunit


def _robust_R(mz, S, keep, w, block3) -> np.ndarray:
    """R' = R + (1/w - 1) S on the down-weighted rows (3-blocks: the whole block)."""
    R = np.diag(mz.R)
    step = 3 if block3 else 1
    for a in range(0, len(w), step):
        if keep[a] and w[a] < 1.0:
            b = slice(a, a + step)
            R[b, b] += (1.0 / w[a] - 1.0) * (S[b, b] if block3 else S[a, a])
    return R


def apply(kf, mz: meas.Measurement, Phi_b_inv, g: Gates, tv, td, log: InnovationLog,
          counts):
    """Gate, weight and apply one measurement set; returns [(kind, any accepted, largest
    |innov|)] per measurement kind in the set."""
    # H = H_v Phi_b^-1, y = dz - H x (predicted minus measured, after the prior),
    # S = H P H^T + diag(R), sd = sqrt(diag S): one numba call (harness.nav.kernels)
    H, y, S, sd = kernels.innovation(_c(mz.H), Phi_b_inv, _c(mz.dz), _c(kf.x[:, 0]), _c(kf.P),
                                     _c(mz.R))
    keep, w, nacc, nunit = _weights(y, S, mz, g)
    log.add(tv, td, mz, y, sd, keep, w)
    plain = nacc == len(y) and nunit == len(y)  # the usual epoch: all in, unit weight
    _count(counts, mz, keep, w, plain)
    if nacc:
        kf.dim_z = nacc
        if nunit == nacc:  # every accepted row at full weight (rejected rows have w = 0)
            R = np.diag(mz.R) if nacc == len(y) else np.diag(mz.R[keep])
        else:
            R = _robust_R(mz, S, keep, w, mz.gate_dof == 3)[np.ix_(keep, keep)]
        # filterpy's Joseph-form update, bit-identical without its bookkeeping (kernels)
        if nacc == len(y):
            kernels.kf_update(kf, mz.dz[:, None], R, H)
        else:
            kernels.kf_update(kf, mz.dz[keep][:, None], R, H[keep])
    return _by_kind(mz, y, keep)


def _c(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _count(counts, mz, keep, w, plain: bool = False) -> None:
    if plain:  # every row accepted at full weight: nothing to tabulate by kind
        counts["accepted"] += len(keep)
        return
    nacc = int(keep.sum())
    counts["rejected"] += len(keep) - nacc
    counts["accepted"] += nacc
    for key, rows in (("rejected_by_kind", ~keep), ("downweighted_by_kind", keep & (w < 1))):
        if rows.any():
            tab = counts[key]
            for i in np.flatnonzero(rows):
                tab[mz.kind[i]] = tab.get(mz.kind[i], 0) + 1
    counts["downweighted"] += int((keep & (w < 1)).sum())


def _by_kind(mz, y, keep) -> list:
    """[(kind, any accepted, largest |innovation|)]; kinds come in contiguous runs (plain
    Python on the few rows of a set: cheaper than numpy's per-call cost)."""
    out, i, kinds = [], 0, mz.kind
    ay, kp = np.abs(y).tolist(), keep.tolist()
    n = len(ay)
    while i < n:
        k = kinds[i]
        j = i + 1
        while j < n and kinds[j] == k:
            j += 1
        out.append((k, any(kp[i:j]), max(ay[i:j])))
        i = j
    return out


def inflate(kf, lay: StateLayout, kind: str, worst: float) -> None:
    """After ``max_rejected_run`` epochs in a row with every measurement of a kind rejected,
    widen the matching block (position for pos / pr ..., velocity for vel / rr / zupt) to
    the size of the disagreement, uncorrelated, so that the next measurements are taken
    again (a reset to GNSS; the event is reported in metrics)."""
    b = lay.VEL if kind in meas.VELOCITY_KINDS else lay.POS
    s2 = max(worst**2, float(np.max(np.diag(kf.P)[b])))
    kf.P[b, :] = 0.0
    kf.P[:, b] = 0.0
    kf.P[b, b] = np.eye(3) * s2
