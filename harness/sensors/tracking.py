"""The tracking-model GNSS receiver (``GnssConfig.model = "tracking"``, ``--gnss-model``).

The antenna signal of each allocated satellite is built on a grid of half correlator epochs
(T / 2) from the flight truth, then tracked by :class:`tracking_loops.ChannelBank`:

    code_m  = rho + b_r - c dt_s + I + T + MP        (what a perfect DLL reads)
    phase_m = rho + b_r - c dt_s - I + T              (carrier 'phase range', iono advance)

rho(t) = |s(t) - r_ant(t)|: the antenna from the truth at every grid point (lever arm
included), s(t) the satellite position at transmit time in the receive-time ECEF frame,
a cubic Hermite between the output epochs' exact solutions (position R3(w tau) r_s and
velocity R3(w tau) v_s of constellation.geometry). The slow terms are those of the
measurement model (gnss._raw run without thermal noise: satellite clock, ionosphere,
troposphere, multipath and whatever other delay it puts in the pseudorange), interpolated
linearly; the carrier drops the code multipath and takes the ionosphere (its ``iono_m``) with
the other sign. The receiver clock b_r is
clock.py's (white FM h_0, random-walk FM h_-2, the measurement model's clock at the output
epochs, cubic Hermite between them), plus short-term white-FM phase noise h0_short on the grid
(clock.py's h_0 are fits over 1-1000 s; extrapolated to 10 ms they would give a TCXO a 25 deg
PLL jitter, far above real receivers' few degrees), plus the oscillator's g-sensitivity:
d(b_r)/dt += c Gamma . (f_ib_b - f_ib_b(0)) / g0 (the truth's specific force; the receiver is
fixed to the airframe; the start's 1 g offset belongs to the clock's initial drift).

C/N0 per epoch: gnss._cn0 (elevation model, noise, DROP_dB windows) at the output epochs,
interpolated, then the J/S jammers at the epoch times; no signal (-inf) where the satellite is
below the elevation or body-axes antenna mask (airframe shading), in an outage or outside a
partial-visibility window (gnss.tracked_mask). Channels: assigned causally (what the
receiver knows at the time, harness/sensors/tracking_stream.py): the ``n_channels`` highest
satellites above the elevation mask at the start; a channel whose satellite sets below the
mask is handed to the highest satellite above it not on a channel (its search restarts).
The receiver runs chunk by chunk with the flight (TrackingStream); the batch receiver is
the same code fed the whole truth at once.

Observables at the output epochs (rate_hz) from the NCOs at the epoch's boundary (the state
after the last correlator epoch before it): pseudorange = code NCO, range
rate = the carrier loop filter's rate state (the NCO rate without the proportional phase
term, which would add b3 w0 times the phase jitter), carrier phase = carrier NCO phase / lambda, C/N0 = the NWPR
estimate; a satellite is used while its channel is tracking (code lock), phase locked and
settled (``settle_s`` after an acquisition); cn0_true_db_hz is the signal's C/N0 at
the epoch (the model's, with the jammers, -inf without signal). The reported
sigma_pr is the DLL's theoretical jitter at the estimated C/N0 (Betz & Kolodziejski 2009),
sigma_rr the measurement model's rule at that C/N0. Fixes by the receiver's least squares.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from harness.sensors import gnss
from harness.sensors.tracking_loops import (
    L_CN0_EST,
    L_CN0_TRUE,
    L_DF_HZ,
    L_PHI_RAD,
    L_PLOCK,
    L_TAU_CHIPS,
    L_TRACKING,
    TrackingConfig,
    TrackingLog,
)
from harness.sensors.tracking_signal import CHIP_M

__all__ = ["TrackingOutputs", "build_receiver", "emulate_gnss_tracking", "lock_events",
           "TRACKING_COLS", "TrackingConfig"]

#: sub-streams of the "gnss" generator in tracking mode: gnss.GNSS_STREAMS + one
TRACKING_STREAM = "tracking"
#: tracking.parquet columns (long format, one row per channel and logged epoch)
TRACKING_COLS = ("t_s", "channel", "prn", "cn0_true_db_hz", "cn0_est_db_hz", "code_lock",
                 "phase_lock", "code_err_m", "carrier_err_cyc", "freq_err_hz")
#: extra gnss_raw columns in tracking mode (after GNSS_RAW_COLS)
RAW_EXTRA_COLS = ("carrier_phase_cyc", "phase_lock", "cn0_true_db_hz")


@dataclass(frozen=True)
class TrackingOutputs:
    """fixes / raw as emulate_gnss returns them, the tracking log frame, the receiver
    (harness.sensors.tracking_stream.TrackingStream, run to the end) and the PRN of each
    channel at each output epoch (N, C; 0 = an empty channel)."""

    fixes: pd.DataFrame
    raw: pd.DataFrame
    frame: pd.DataFrame = field(repr=False)
    receiver: object = field(repr=False)
    prn: np.ndarray = field(repr=False)


def _dll_sigma_m(tcfg: TrackingConfig, cn0_db_hz):
    """The DLL's thermal jitter (m) at C/N0 (Betz & Kolodziejski 2009, infinite bandwidth)."""
    c = 10.0 ** (np.asarray(cn0_db_hz, float) / 10.0)
    d, t = tcfg.spacing_chips, tcfg.t_int_s
    extra = 1.0 / (t * c) if tcfg.dll_discriminator == "dot" else 2.0 / ((2.0 - d) * t * c)
    return CHIP_M * np.sqrt(tcfg.dll_bn_hz * d / (2.0 * c) * (1.0 + extra))


def _half_cycle(cyc):
    """Carrier error modulo the Costas loop's half-cycle ambiguity, in [-0.25, 0.25)
    (after an acquisition the loop settles at any multiple of half a cycle)."""
    return (cyc + 0.25) % 0.5 - 0.25


def _frame(log: TrackingLog, prn: np.ndarray, every: int) -> pd.DataFrame:
    """tracking.parquet: one row per channel and logged epoch (every ``every`` epochs);
    ``prn`` (n, C): the satellite each channel tracks at each log row (0: none; an empty
    channel has no row). Errors are true minus NCO: code (m), carrier (cycles, modulo half
    a cycle), frequency."""
    sel = log.epoch % every == 0
    lg = log.log[sel]
    n, c = lg.shape[:2]
    prn = np.asarray(prn)[sel]
    cn0_true = lg[..., L_CN0_TRUE]
    cols = {"t_s": np.repeat(log.t_s[sel], c), "channel": np.tile(np.arange(c), n),
            "prn": prn.ravel(),
            "cn0_true_db_hz": np.where(np.isfinite(cn0_true), cn0_true, np.nan).ravel(),
            "cn0_est_db_hz": lg[..., L_CN0_EST].ravel(),
            "code_lock": (lg[..., L_TRACKING] == 1.0).ravel(),
            "phase_lock": (lg[..., L_PLOCK] == 1.0).ravel(),
            "code_err_m": (lg[..., L_TAU_CHIPS] * CHIP_M).ravel(),
            "carrier_err_cyc": _half_cycle(lg[..., L_PHI_RAD] / (2.0 * np.pi)).ravel(),
            "freq_err_hz": lg[..., L_DF_HZ].ravel()}
    keep = prn.ravel() != 0
    return pd.DataFrame({k: v[keep] for k, v in cols.items()})[list(TRACKING_COLS)]


def _truth_dt(truth: pd.DataFrame) -> float:
    t = np.asarray(truth.index, dtype=float)
    return (t[-1] - t[0]) / (len(t) - 1)


def build_receiver(truth: pd.DataFrame, cfg: gnss.GnssConfig, lever_arm_b_m,
                   rng: np.random.Generator, tcfg: TrackingConfig | None = None):
    """The tracking receiver (TrackingStream) run over the whole truth: its scalar bank has
    tracked to the end; ``bank.clone()`` is a fresh bank on the same signal and noise (the
    deep scheme's). ``rng`` is spawned into gnss.GNSS_STREAMS + ("tracking",): the clock,
    C/N0, multipath and fix streams are those of the measurement model."""
    return emulate_gnss_tracking(truth, cfg, lever_arm_b_m, rng, tcfg).receiver


def emulate_gnss_tracking(truth: pd.DataFrame, cfg: gnss.GnssConfig, lever_arm_b_m,
                          rng: np.random.Generator,
                          tcfg: TrackingConfig | None = None) -> TrackingOutputs:
    """The receiver of ``gnss.emulate_gnss`` with scalar-loop observables (module doc):
    one TrackingStream push of the whole truth."""
    from harness.sensors.tracking_stream import TrackingStream

    gnss._gnss_epochs(truth, cfg.rate_hz)  # (the rate check of the measurement model)
    rx = TrackingStream(cfg, lever_arm_b_m, rng, _truth_dt(truth), tcfg)
    f1, r1 = rx.push(truth)
    f2, r2 = rx.finish()
    fixes = pd.concat([f1, f2]) if len(f2) else f1
    raw = pd.concat([r1, r2], ignore_index=True) if len(r2) else r1
    return TrackingOutputs(fixes, raw, rx.pop_frame(), rx, rx.sky.prn(rx.sky.sat))


def lock_events(frame: pd.DataFrame) -> pd.DataFrame:
    """Code-lock losses and regains per channel from a tracking frame (tracking.parquet).

    One row per loss: ``channel, prn, t_lost_s, cn0_lost_db_hz`` (the true C/N0 at the first
    unlocked row; NaN when the signal was gone, e.g. shading), ``t_regained_s``,
    ``cn0_regained_db_hz`` and ``outage_s`` = regain - loss (NaN if never regained)."""
    rows = []
    for ch, g in frame.sort_values("t_s").groupby("channel", sort=True):
        lock = g["code_lock"].to_numpy(dtype=bool)
        t, cn0 = g["t_s"].to_numpy(), g["cn0_true_db_hz"].to_numpy()
        edges = np.flatnonzero(np.diff(lock.astype(int))) + 1
        for i in edges[~lock[edges]]:  # True -> False
            nxt = edges[(edges > i) & lock[edges]]
            j = nxt[0] if len(nxt) else None
            rows.append({"channel": int(ch), "prn": int(g["prn"].iloc[0]), "t_lost_s": t[i],
                         "cn0_lost_db_hz": cn0[i],
                         "t_regained_s": t[j] if j is not None else np.nan,
                         "cn0_regained_db_hz": cn0[j] if j is not None else np.nan})
    out = pd.DataFrame(rows, columns=["channel", "prn", "t_lost_s", "cn0_lost_db_hz",
                                      "t_regained_s", "cn0_regained_db_hz"])
    out["outage_s"] = out["t_regained_s"] - out["t_lost_s"]
    return out
