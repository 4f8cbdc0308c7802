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
partial-visibility window (gnss.tracked_mask). Channels: the ``n_channels`` satellites that
rise highest during the flight; a satellite not yet visible at the start is acquired later.

Observables at the output epochs (rate_hz) from the NCOs: pseudorange = code NCO, range
rate = the carrier loop filter's rate state (the NCO rate without the proportional phase
term, which would add b3 w0 times the phase jitter), carrier phase = carrier NCO phase / lambda, C/N0 = the NWPR
estimate; a satellite is used while its channel is tracking (code lock), phase locked and
settled (``settle_s`` after an acquisition). The reported
sigma_pr is the DLL's theoretical jitter at the estimated C/N0 (Betz & Kolodziejski 2009),
sigma_rr the measurement model's rule at that C/N0. Fixes by the receiver's least squares.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
import pandas as pd

from harness import frames
from harness.conventions import (
    ECEF_POS_COLS,
    G0_M_S2,
    POSITION_COLS,
    QUAT_COLS,
    SPECIFIC_FORCE_COLS,
)
from harness.sensors import clock, constellation, gnss
from harness.sensors.columns import GNSS_RAW_COLS
from harness.sensors.tracking_jamming import apply_js
from harness.sensors.tracking_loops import (
    L_CN0_EST,
    L_CN0_TRUE,
    L_CODE_M,
    L_DF_HZ,
    L_PHASE_M,
    L_PHI_RAD,
    L_PLOCK,
    L_RATE_FILT_M_S,
    L_TAU_CHIPS,
    L_TRACKING,
    ChannelBank,
    SignalTruth,
    TrackingConfig,
    TrackingLog,
)
from harness.sensors.tracking_signal import CHIP_M, data_bits

__all__ = ["Receiver", "TrackingOutputs", "build_receiver", "emulate_gnss_tracking",
           "lock_events", "TRACKING_COLS", "TrackingConfig"]

#: sub-streams of the "gnss" generator in tracking mode: gnss.GNSS_STREAMS + one
TRACKING_STREAM = "tracking"
#: tracking.parquet columns (long format, one row per channel and logged epoch)
TRACKING_COLS = ("t_s", "channel", "prn", "cn0_true_db_hz", "cn0_est_db_hz", "code_lock",
                 "phase_lock", "code_err_m", "carrier_err_cyc", "freq_err_hz")
#: extra gnss_raw columns in tracking mode (after GNSS_RAW_COLS)
RAW_EXTRA_COLS = ("carrier_phase_cyc", "phase_lock", "cn0_true_db_hz")


@dataclass(frozen=True)
class TrackingOutputs:
    """fixes / raw as emulate_gnss returns them, the tracking log frame, the raw log and
    the PRN of each channel."""

    fixes: pd.DataFrame
    raw: pd.DataFrame
    frame: pd.DataFrame = field(repr=False)
    log: TrackingLog = field(repr=False)
    prn: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class _Sky:
    """Output-epoch quantities shared by the signal builder and the observables."""

    rows: np.ndarray
    dt: float
    ant: gnss.AntennaState
    geo: constellation.Geometry
    alm: constellation.Almanac
    cn0: np.ndarray
    visible: np.ndarray
    streams: dict


def _grid_rows(truth: pd.DataFrame, t_int: float, t_out: np.ndarray) -> np.ndarray:
    """Truth rows at every half epoch T / 2 from the first to the last output epoch."""
    t = np.asarray(truth.index, dtype=float)
    dt = (t[-1] - t[0]) / (len(t) - 1)
    ratio = 0.5 * t_int / dt
    step = int(round(ratio))
    if step < 1 or abs(ratio - step) > 1e-6 * step:
        raise ValueError(f"TrackingConfig.t_int_s = {t_int!r}: half of it must be a whole "
                         f"number of truth steps ({dt:.6g} s); e.g. 0.02 or 0.01 at 200 Hz")
    n_epochs = int(np.floor((t_out[-1] - t_out[0]) / t_int + 1e-9))
    first = int(round((t_out[0] - t[0]) / dt))
    return first + step * np.arange(2 * n_epochs + 1)


def _channels(sky: _Sky, n_channels: int) -> np.ndarray:
    """Satellite columns allocated to channels: visible at some epoch, highest first."""
    el = np.where(sky.visible, sky.geo.elevation_rad, -np.inf).max(axis=0)
    order = np.argsort(-el, kind="stable")
    return np.sort(order[np.isfinite(el[order])][:n_channels])


def _knots(t_knot, t):
    """Interval index i and fraction s of times t between knots (clipped to the ends)."""
    i = np.clip(np.searchsorted(t_knot, t, side="right") - 1, 0, len(t_knot) - 2)
    h = t_knot[i + 1] - t_knot[i]
    return i, (t - t_knot[i]) / h, h


@numba.njit(cache=True)
def _hermite_kernel(i, s, h, p, v, out):
    for g in range(i.shape[0]):
        a, x, hh = i[g], s[g], h[g]
        h00, h10 = 2 * x**3 - 3 * x**2 + 1, (x**3 - 2 * x**2 + x) * hh
        h01, h11 = -2 * x**3 + 3 * x**2, (x**3 - x**2) * hh
        for c in range(p.shape[1]):
            for k in range(p.shape[2]):
                out[g, c, k] = (h00 * p[a, c, k] + h10 * v[a, c, k] + h01 * p[a + 1, c, k]
                                + h11 * v[a + 1, c, k])


def _hermite(t_knot, p, v, t):
    """Cubic Hermite of p (K, C, 3) with derivative v at times t (G,) -> (G, C, 3)."""
    i, s, h = _knots(t_knot, t)
    out = np.empty((len(t),) + p.shape[1:])
    _hermite_kernel(i, s, h, np.ascontiguousarray(p, dtype=float),
                    np.ascontiguousarray(v, dtype=float), out)
    return out


def _linear_uniform(a, per: int, offset: float = 0.0):
    """Linear interpolation of a (K, C) given at uniform knots onto ``per`` points per
    interval at fractions (j + offset) / per; with offset 0 the last knot is appended."""
    frac = (np.arange(per) + offset) / per
    da = np.diff(a, axis=0)
    body = (a[:-1, None, :] + da[:, None, :] * frac[None, :, None])
    body = body.reshape((a.shape[0] - 1) * per, a.shape[1])
    return np.concatenate([body, a[-1:]]) if offset == 0.0 else body


def _columns(truth, cols, rows) -> np.ndarray:
    """truth[cols] at integer rows as one float array (no DataFrame take)."""
    return np.column_stack([truth[c].to_numpy(dtype=float)[rows] for c in cols])


def _antenna_positions(truth, lever_arm_b_m, rows):
    """Antenna ECEF positions at truth rows: r_cg + C_eb l (gnss.antenna_state without
    the velocities and geodetic coordinates the grid does not need)."""
    if all(c in truth.columns for c in ECEF_POS_COLS):
        r_cg = _columns(truth, ECEF_POS_COLS, rows)
    else:
        r_cg = frames.lla_to_ecef(*_columns(truth, POSITION_COLS, rows).T)
    lever = np.asarray(lever_arm_b_m, dtype=float).reshape(3)
    if not np.any(lever):
        return r_cg
    lat, lon = _columns(truth, POSITION_COLS[:2], rows).T
    c_eb = frames.C_en(lat, lon) @ frames.quat_to_dcm(_columns(truth, QUAT_COLS, rows))
    return r_cg + c_eb @ lever


def _receiver_clock(truth, grid_rows, half_dt, out_every, cfg, tcfg, rng_clock, rng_short):
    """Receiver clock bias (m) and drift (m/s) on the grid (module docstring).

    clock.py's bias / drift at the output epochs (the measurement model's clock, same
    stream), cubic-Hermite between them, plus the short-term white-FM phase noise h0_short
    (a random walk of the bias with S_f = h0 c^2 / 2) and the g-sensitivity term."""
    n_out = (len(grid_rows) - 1) // out_every + 1
    dt_out = half_dt * out_every
    b, d = clock.simulate_clock(clock.oscillator(cfg.oscillator), dt_out, n_out, rng_clock)
    t_k = np.arange(n_out) * dt_out
    t_g = np.arange(len(grid_rows)) * half_dt
    pv = _hermite(t_k, b[:, None, None], d[:, None, None], t_g)[:, 0, 0]
    drift = np.interp(t_g, t_k, d)
    step = np.sqrt(0.5 * tcfg.osc_h0_short * half_dt) * constellation.C_M_S
    w = rng_short.standard_normal(len(grid_rows)) * step
    w[0] = 0.0
    bias = pv + np.cumsum(w)
    gamma_b = np.asarray(tcfg.g_sensitivity_b_per_g, float)
    if all(c in truth.columns for c in SPECIFIC_FORCE_COLS) and np.any(gamma_b):
        f_b = _columns(truth, SPECIFIC_FORCE_COLS, grid_rows)
        d_g = constellation.C_M_S * (f_b @ gamma_b) / G0_M_S2
        d_g = d_g - d_g[0]  # the 1 g offset at the start is part of the clock's drift
        bias = bias + np.concatenate([[0.0], np.cumsum(0.5 * (d_g[1:] + d_g[:-1])) * half_dt])
        drift = drift + d_g
    return bias, drift


def _signal(truth, cfg, tcfg, lever_arm_b_m, sky, ch, clk_grid, grid_rows, slow, rng):
    """The SignalTruth of channels ``ch`` (satellite columns)."""
    t_int = tcfg.t_int_s
    r_ant = _antenna_positions(truth, lever_arm_b_m, grid_rows)
    geo, t_out = sky.geo, sky.ant.t_s
    t_g = sky.ant.t_s[0] + np.arange(len(grid_rows)) * 0.5 * t_int
    s_pos = sky.ant.r_e[:, None, :] + geo.los_e[:, ch] * geo.range_m[:, ch, None]
    rot = constellation.GPS_OMEGA_E_RAD_S * geo.transit_s[:, ch]
    s_vel = constellation.rotate_earth(geo.sat_vel_e[:, ch], rot)
    sat = _hermite(t_out, s_pos, s_vel, t_g)
    dif = sat - r_ant[:, None, :]
    rho = np.sqrt(np.einsum("gck,gck->gc", dif, dif))

    per = (len(grid_rows) - 1) // (len(t_out) - 1)  # grid steps per output interval
    # slow terms: noise-free pseudorange minus range and receiver clock = -c dt_s + delays +
    # multipath; the carrier has no code multipath and the ionosphere with the other sign
    code_slow = (slow["pseudorange_m"][:, ch] - slow["range_m"][:, ch]
                 - slow["clock_bias_m"][:, ch])
    phase_slow = code_slow - slow["multipath_m"][:, ch] - 2.0 * slow["iono_m"][:, ch]
    common = rho + clk_grid[0][:, None]
    code = common + _linear_uniform(code_slow, per)
    phase = common + _linear_uniform(phase_slow, per)
    n = (len(grid_rows) - 1) // 2
    t_mid = t_g[1:-1:2]
    cn0 = _linear_uniform(sky.cn0[:, ch], per // 2, 0.5)
    cn0 = apply_js(cn0, t_mid, cfg.jamming_js, cfg.jamming_q)
    k_out = np.clip(np.searchsorted(t_out, t_mid, side="right") - 1, 0, len(t_out) - 1)
    cn0 = np.where(sky.visible[k_out][:, ch], cn0, -np.inf)
    bits = data_bits(n, len(ch), t_int, rng)
    return SignalTruth(float(t_g[0]), t_int, code, phase, cn0, bits)


def _sky(truth, cfg, lever_arm_b_m, rng) -> _Sky:
    rows = gnss._gnss_epochs(truth, cfg.rate_hz)
    names = gnss.GNSS_STREAMS + (TRACKING_STREAM,)
    streams = dict(zip(names, rng.spawn(len(names))))
    alm = constellation.load_almanac(cfg.almanac_path or None)
    ant = gnss.antenna_state(truth, lever_arm_b_m, rows)
    geo = constellation.geometry(alm, cfg.start_gps_week, cfg.start_tow_s + ant.t_s, ant.r_e,
                                 ant.v_e, ant.lat, ant.lon)
    cn0 = gnss._cn0(cfg, geo, ant.t_s, streams["cn0"])
    visible = gnss.tracked_mask(cfg, geo, ant, np.full(cn0.shape, np.inf))
    return _Sky(rows, 1.0 / cfg.rate_hz, ant, geo, alm, cn0, visible, streams)


def _dll_sigma_m(tcfg: TrackingConfig, cn0_db_hz):
    """The DLL's thermal jitter (m) at C/N0 (Betz & Kolodziejski 2009, infinite bandwidth)."""
    c = 10.0 ** (np.asarray(cn0_db_hz, float) / 10.0)
    d, t = tcfg.spacing_chips, tcfg.t_int_s
    extra = 1.0 / (t * c) if tcfg.dll_discriminator == "dot" else 2.0 / ((2.0 - d) * t * c)
    return CHIP_M * np.sqrt(tcfg.dll_bn_hz * d / (2.0 * c) * (1.0 + extra))


def _settled(track: np.ndarray, dt_row: float, settle_s: float) -> np.ndarray:
    """Rows (n, C) where the channel has tracked for settle_s without a break (channels
    tracking at the first row count as settled: the receiver ran before the record)."""
    run = np.zeros(track.shape)
    acc = np.where(track[0], np.inf, 0.0)
    for i in range(track.shape[0]):
        acc = np.where(track[i], acc + dt_row, 0.0)
        run[i] = acc
    return track & (run >= settle_s)


def _observables(full, cfg, tcfg, log, ch, obs_every, n_out):
    """Raw arrays (N, S) with the channels' NCO observables; the 'used' mask (N, S)."""
    keep = int(log.epoch[1] - log.epoch[0]) if len(log.epoch) > 1 else 1
    track = log.column(L_TRACKING) == 1.0
    # used: settled after (re)acquisition and phase locked (the detector reacts within
    # ~0.2 s when the signal goes, the 1 s C/N0 block only later)
    ok = _settled(track, keep * tcfg.t_int_s, tcfg.settle_s) & (log.column(L_PLOCK) == 1.0)
    pos = np.arange(n_out) * obs_every // keep
    valid = pos < len(log.epoch)
    pos = pos[valid]
    lg = log.log[pos]
    raw = {k: np.array(v, dtype=float if k != "prn" else None) for k, v in full.items()}
    for k in RAW_EXTRA_COLS:
        raw[k] = np.full(raw["pseudorange_m"].shape, np.nan)
    used = np.zeros(raw["pseudorange_m"].shape, dtype=bool)
    rows = np.flatnonzero(valid)[:, None]
    cn0_est = lg[..., L_CN0_EST]
    rr = lg[..., L_RATE_FILT_M_S]
    upd = {"pseudorange_m": lg[..., L_CODE_M], "range_rate_m_s": rr,
           "doppler_hz": -rr / constellation.L1_WAVELENGTH_M, "cn0_db_hz": cn0_est,
           "sigma_pr_m": _dll_sigma_m(tcfg, cn0_est),
           "sigma_rr_m_s": cfg.sigma_rr_m_s * 10.0 ** ((cfg.cn0_ref_db_hz - cn0_est) / 20.0),
           "carrier_phase_cyc": lg[..., L_PHASE_M] / constellation.L1_WAVELENGTH_M,
           "phase_lock": lg[..., L_PLOCK], "cn0_true_db_hz": lg[..., L_CN0_TRUE]}
    for k, v in upd.items():
        raw[k][rows, ch[None, :]] = v
    used[rows, ch[None, :]] = ok[pos]
    return raw, used


def _half_cycle(cyc):
    """Carrier error modulo the Costas loop's half-cycle ambiguity, in [-0.25, 0.25)
    (after an acquisition the loop settles at any multiple of half a cycle)."""
    return (cyc + 0.25) % 0.5 - 0.25


def _frame(log: TrackingLog, ch, prn, every: int) -> pd.DataFrame:
    """tracking.parquet: one row per channel and logged epoch (every ``every`` epochs).
    Errors are true minus NCO: code (m), carrier (cycles, modulo half a cycle), frequency."""
    sel = log.epoch % every == 0
    lg = log.log[sel]
    n, c = lg.shape[:2]
    cn0_true = lg[..., L_CN0_TRUE]
    cols = {"t_s": np.repeat(log.t_s[sel], c), "channel": np.tile(np.arange(c), n),
            "prn": np.tile(prn[ch], n),
            "cn0_true_db_hz": np.where(np.isfinite(cn0_true), cn0_true, np.nan).ravel(),
            "cn0_est_db_hz": lg[..., L_CN0_EST].ravel(),
            "code_lock": (lg[..., L_TRACKING] == 1.0).ravel(),
            "phase_lock": (lg[..., L_PLOCK] == 1.0).ravel(),
            "code_err_m": (lg[..., L_TAU_CHIPS] * CHIP_M).ravel(),
            "carrier_err_cyc": _half_cycle(lg[..., L_PHI_RAD] / (2.0 * np.pi)).ravel(),
            "freq_err_hz": lg[..., L_DF_HZ].ravel()}
    return pd.DataFrame(cols)[list(TRACKING_COLS)]


@dataclass(frozen=True)
class Receiver:
    """A tracking receiver set up on one flight: its channel bank (``bank.run()`` for the
    scalar loops, ``bank.step(code_rate_m_s, carrier_rate_m_s)`` for external NCO commands,
    e.g. the deep scheme's) and :meth:`outputs` turning the bank's log into observables.
    Channel c tracks PRN ``prn[c]`` (satellite column ``sat[c]`` of the almanac)."""

    cfg: gnss.GnssConfig
    tcfg: TrackingConfig
    sky: _Sky = field(repr=False)
    full: dict = field(repr=False)
    sat: np.ndarray
    prn: np.ndarray
    bank: ChannelBank = field(repr=False)
    clk_out: tuple = field(repr=False)
    obs_every: int
    log_every: int

    @property
    def keep_every(self) -> int:
        """Log stride (epochs) that holds both the output and the 10 Hz log epochs."""
        return math.gcd(self.obs_every, self.log_every)

    def outputs(self, log: TrackingLog) -> TrackingOutputs:
        """Fixes, raw observables and the tracking frame from a log kept every
        ``keep_every`` epochs (with the final boundary row, ``run(with_final=True)``)."""
        sky, cfg = self.sky, self.cfg
        raw_full, used = _observables(self.full, cfg, self.tcfg, log, self.sat, self.obs_every,
                                      len(sky.ant.t_s))
        cols = list(GNSS_RAW_COLS) + list(RAW_EXTRA_COLS)
        raw = pd.DataFrame({k: raw_full[k][used] for k in cols})[cols]
        fixes = gnss._fixes(cfg, sky.ant, sky.geo, used, self.clk_out, sky.streams["fix"],
                            sky.dt, raw_full)
        frame = _frame(log, self.sat, sky.alm.prn, self.log_every)
        return TrackingOutputs(fixes, raw, frame, log, self.prn)


def build_receiver(truth: pd.DataFrame, cfg: gnss.GnssConfig, lever_arm_b_m,
                   rng: np.random.Generator, tcfg: TrackingConfig | None = None) -> Receiver:
    """Signals of the allocated channels on the flight truth and a fresh channel bank.

    ``rng`` is spawned into gnss.GNSS_STREAMS + ("tracking",): the clock, C/N0, multipath
    and fix streams are those of the measurement model."""
    tcfg = tcfg or TrackingConfig()
    sky = _sky(truth, cfg, lever_arm_b_m, rng)
    t_out = sky.ant.t_s
    obs = sky.dt / tcfg.t_int_s
    obs_every = int(round(obs))
    if abs(obs - obs_every) > 1e-6 * obs_every:
        raise ValueError(f"GnssConfig.rate_hz = {cfg.rate_hz!r}: the output period must be a "
                         f"whole number of {tcfg.t_int_s} s correlator epochs")
    grid_rows = _grid_rows(truth, tcfg.t_int_s, t_out)
    bits_rng, bank_rng, clock_rng = sky.streams[TRACKING_STREAM].spawn(3)
    clk_grid = _receiver_clock(truth, grid_rows, 0.5 * tcfg.t_int_s, 2 * obs_every, cfg, tcfg,
                               sky.streams["clock"], clock_rng)
    k_out = np.arange(len(t_out)) * 2 * obs_every
    clk_out = (clk_grid[0][k_out], clk_grid[1][k_out])
    # the measurement model's observables without their thermal noise (C/N0 -> inf makes its
    # sigma 0): the code pseudorange every delay term of gnss._raw included
    _, full = gnss._raw(cfg, sky.alm, sky.ant, sky.geo, sky.visible, np.full(sky.cn0.shape, np.inf),
                        clk_out, sky.streams, sky.dt)
    ch = _channels(sky, tcfg.n_channels)
    sig = _signal(truth, cfg, tcfg, lever_arm_b_m, sky, ch, clk_grid, grid_rows, full, bits_rng)
    log_every = max(1, int(round(1.0 / (tcfg.log_rate_hz * tcfg.t_int_s))))
    return Receiver(cfg, tcfg, sky, full, ch, sky.alm.prn[ch], ChannelBank(sig, tcfg, bank_rng),
                    clk_out, obs_every, log_every)


def emulate_gnss_tracking(truth: pd.DataFrame, cfg: gnss.GnssConfig, lever_arm_b_m,
                          rng: np.random.Generator,
                          tcfg: TrackingConfig | None = None) -> TrackingOutputs:
    """The receiver of ``gnss.emulate_gnss`` with scalar-loop observables (module doc)."""
    rx = build_receiver(truth, cfg, lever_arm_b_m, rng, tcfg)
    return rx.outputs(rx.bank.run(keep_every=rx.keep_every, with_final=True))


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
