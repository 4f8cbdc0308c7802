"""The pipeline advanced chunk by chunk, for a live stream: flight -> sensors -> navigation.

``live_chunks(...)`` flies the profile with :func:`harness.flight.fly.fly_chunks` and passes
each truth chunk through the chunk-invariant emulators (:class:`harness.sensors.imu.ImuStream`,
:class:`harness.sensors.gnss.GnssStream`) and a free-inertial navigation continued from its
last state (:class:`FreeNavStream`, the same strapdown kernel as the batch
:func:`harness.nav.free.run_free`). Every row equals the batch run's row for the same
profile and seed (tests/telemetry/test_telemetry_live_pipeline.py); memory is one chunk.

What runs live: the free, loose, tight and deep schemes (the filter's forward pass through
:class:`FilterNavStream`, harness/nav/forward_stream.py, from any start: truth, gnss or
ground alignment, with or without adaptive noise; the smoother is a post-run step and is
not run live), the "integrated" truth, the PVT receiver model in either GNSS world and the
tracking receiver (``--gnss-model tracking``, the deep scheme's):
:class:`harness.sensors.tracking_stream.TrackingStream`, causal, chunk by chunk
(TRACKING_LIVE says what it knows when).
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pandas as pd

from harness import conventions as c

FIRST_CHUNK_S = 0.5  # the first chunk is short: the first position goes out at once
CHUNK_S = 2.0


@dataclass(frozen=True)
class LiveChunk:
    """One step of the live pipeline: the rows it completed (any may be empty)."""

    truth: pd.DataFrame
    imu: pd.DataFrame
    gnss: pd.DataFrame
    gnss_raw: pd.DataFrame
    nav: pd.DataFrame
    #: filter schemes: the epochs closed in this chunk (sigma.parquet, states.parquet
    #: rows) and their measurement records (innovations.parquet rows); None: free
    sigma: pd.DataFrame | None = None
    innovations: pd.DataFrame | None = None
    states: pd.DataFrame | None = None
    #: --gnss-model tracking: the tracking.parquet rows of this chunk (scalar receiver)
    tracking: pd.DataFrame | None = None


LIVE_SCHEMES = ("free", "loose", "tight", "deep")


#: how the tracking receiver (the deep scheme's, or --gnss-model tracking) goes live
TRACKING_LIVE = (
    "the tracking receiver runs with the flight (harness.sensors.tracking_stream): at each "
    "output epoch it knows the sky then (channels go to the highest satellites above the "
    "mask, a setting satellite's channel to the highest free one), the signal of the "
    "interval just ended and its loops up to that epoch; the first output waits for the "
    "first interval (the loops' start is fitted to its first 0.2 s)")


def live_supported(scheme: str, gnss_cfg) -> str | None:
    """None when the run can go live, else why it cannot (one line). Every init mode and
    --adaptive go live with loose, tight and deep (FilterNavStream), either GNSS model
    (TRACKING_LIVE)."""
    if scheme not in LIVE_SCHEMES:
        return (f"scheme {scheme!r} is not run live (live: {', '.join(LIVE_SCHEMES)}); it "
                "is computed before the stream starts")
    return None


# ------------------------------------------------------------------------ navigation
def _gradient_nonuniform(f: np.ndarray, t: np.ndarray) -> np.ndarray:
    """numpy.gradient(f, t, axis=0) as it computes it for non-uniform t (second-order
    interior differences, first-order one-sided at both ends), element by element."""
    out = np.empty_like(f)
    dx = np.diff(t)[:, None]
    dx1, dx2 = dx[:-1], dx[1:]
    a = -(dx2) / (dx1 * (dx1 + dx2))
    b = (dx2 - dx1) / (dx1 * dx2)
    cc = dx1 / (dx2 * (dx1 + dx2))
    out[1:-1] = a * f[:-2] + b * f[1:-1] + cc * f[2:]
    out[0] = (f[1] - f[0]) / dx[0]
    out[-1] = (f[-1] - f[-2]) / dx[-1]
    return out


class SolutionRows:
    """NavSolution rows handed out as their trajectory rows arrive, equal to the batch
    :func:`harness.nav.free.nav_frame` over the whole record: the interval-mean rate and
    specific force are extrapolated half an interval to the sample (``_at_epoch``) and
    the angular acceleration is numpy.gradient's, so a row goes out once the next row is
    there (:meth:`add` returns all but the newest, :meth:`finish` the last one). Rows are
    counted from the first one added (the batch frame's first row)."""

    TAIL = 3  # rows kept for the next call: two back for the rate at epoch, one for wdot

    def __init__(self, lever_b_m, gps_week0: int = 2300, gps_tow0_s: float = 345600.0):
        self.lever = np.asarray(lever_b_m, dtype=float)
        self.week0, self.tow0 = gps_week0, gps_tow0_s
        self._tail = None  # last TAIL rows: t, rate mean, force mean, C, v, r
        self.n_rows = 0  # rows added
        self.emitted = 0  # index of the next row to hand out

    def add(self, t, w_mean, f_mean, C, v, r) -> pd.DataFrame:
        """The rows these trajectory rows complete (all but the newest)."""
        if len(t) == 0:
            return _empty_nav()
        new = (t, w_mean, f_mean, C, v, r)
        rows = new if self._tail is None else tuple(
            np.concatenate([a, b]) for a, b in zip(self._tail, new))
        self.n_rows += len(t)
        self._tail = tuple(x[-self.TAIL:] for x in rows)
        return self._frame(rows, final=False)

    def finish(self) -> pd.DataFrame:
        """The last row (the record has ended)."""
        if self._tail is None:
            return _empty_nav()
        return self._frame(self._tail, final=True)

    def _frame(self, rows, final: bool) -> pd.DataFrame:
        """Rows [emitted, last) (or through the last, ``final``) of the window ``rows``
        whose first row has index n_rows - len(window)."""
        t, w_mean, f_mean, C, v, r = rows
        g0 = self.n_rows - len(t)  # index of rows[0]
        w, f = w_mean.copy(), f_mean.copy()
        late = np.arange(len(t)) + g0 >= 2  # x(t_k) ~ xbar_k + (xbar_k - xbar_{k-1}) / 2
        late[0] = False  # (its previous row is not in the window; never handed out here)
        w[late] += 0.5 * (w_mean[late] - w_mean[np.flatnonzero(late) - 1])
        f[late] += 0.5 * (f_mean[late] - f_mean[np.flatnonzero(late) - 1])
        if len(t) > 2:
            wdot = _gradient_nonuniform(w, t)
        else:
            wdot = np.zeros_like(w)
        i0 = self.emitted - g0
        i1 = len(t) if final else len(t) - 1
        if i1 <= i0:
            return _empty_nav()
        if i0 == 0 and g0 > 0:
            raise RuntimeError("SolutionRows: a row to hand out lost its neighbours")
        sl = slice(i0, i1)
        self.emitted = g0 + i1
        return _nav_frame(t[sl], C[sl], v[sl], r[sl], w[sl], wdot[sl], f[sl], self.lever,
                          self.week0, self.tow0)


class FreeNavStream:
    """Free-inertial navigation continued chunk by chunk (the "free" scheme of
    :func:`harness.nav.free.run_free` from a truth start, no initial errors).

    The strapdown state (C_eb, v_e, r_e and the previous increments for the coning and
    sculling terms) is carried between chunks; the rows go out through
    :class:`SolutionRows` (a row needs the next sample)."""

    def __init__(self, C_eb0, v_e0, r_e0, lever_b_m, gravity: str = "jsbsim"):
        from harness.nav.strapdown import gravity_constants

        self.C, self.v, self.r = (np.array(x, dtype=float) for x in (C_eb0, v_e0, r_e0))
        self.g = gravity_constants(gravity)
        self._prev = None  # (t, dth_raw, dv_raw) of the last integrated IMU row
        self.rows = SolutionRows(lever_b_m)

    def _integrate(self, t, dth, dv):
        """Trajectory at the chunk's rows (the batch kernel, continued)."""
        from harness.nav.strapdown import _run_corrected

        first = self._prev is None
        head = 0 if first else 1
        tt = t if first else np.r_[self._prev[0], t]
        th = dth if first else np.vstack([self._prev[1], dth])
        vv = dv if first else np.vstack([self._prev[2], dv])
        m = len(tt)
        dt = np.zeros(m)
        dt[1:] = np.diff(tt)
        C_out, v_out, r_out = np.empty((m, 3, 3)), np.empty((m, 3)), np.empty((m, 3))
        C_out[0], v_out[0], r_out[0] = self.C, self.v, self.r
        dth_c, dv_c = np.zeros((m, 3)), np.zeros((m, 3))
        if not first:  # previous increments: the coning / sculling terms of the first step
            dth_c[0], dv_c[0] = self._prev[1], self._prev[2]
        z = np.zeros(3)
        gm, j2, a = self.g
        _run_corrected(self.C, self.v, self.r, np.ascontiguousarray(th),
                       np.ascontiguousarray(vv), dt, 0, m - 1, z, z, z, z, gm, j2, a,
                       C_out, v_out, r_out, dth_c, dv_c)
        self._prev = (t[-1], dth[-1].copy(), dv[-1].copy())
        return C_out[head:], v_out[head:], r_out[head:]

    def push(self, imu: pd.DataFrame) -> pd.DataFrame:
        """Navigation rows completed by these IMU rows (all but the newest)."""
        if len(imu) == 0:
            return _empty_nav()
        t = imu.index.to_numpy(dtype=float)
        C, v, r = self._integrate(t, c.vec(imu, c.DTHETA_COLS), c.vec(imu, c.DV_COLS))
        return self.rows.add(t, c.vec(imu, c.RATE_COLS), c.vec(imu, c.SPECIFIC_FORCE_COLS),
                             C, v, r)

    def finish(self) -> pd.DataFrame:
        """The last navigation row (the run has ended)."""
        return self.rows.finish()


def _nav_frame(t, C, v, r, w, wdot, f, lever, gps_week0: int = 2300,
               gps_tow0_s: float = 345600.0) -> pd.DataFrame:
    """The NavSolution rows of :func:`harness.nav.free.nav_frame` for given rates and
    angular accelerations (the same function builds both)."""
    from harness.nav.free import solution_frame

    return solution_frame(t, C, r, v, w, wdot, f, lever, gps_week0, gps_tow0_s)


def _empty_nav() -> pd.DataFrame:
    from harness.nav.free import NAV_COLS

    return pd.DataFrame(np.empty((0, len(NAV_COLS))), columns=list(NAV_COLS),
                        index=pd.Index(np.empty(0), name=c.INDEX))


# ------------------------------------------------------------------------ the pipeline
class FilterNavStream:
    """A filter scheme's forward pass in the live pipeline (``init`` and ``options`` those
    of ``harness fly --scheme ... --init ... --adaptive``): the rows are held until the
    start can be computed from the data so far, then
    :class:`harness.nav.forward_stream.ForwardStream` steps the filter as the IMU rows
    and fixes arrive. :meth:`push` / :meth:`finish` return (nav, sigma, innovations,
    states); no row goes out before the start (the batch navigation starts there too).
    ``receiver``: the deep scheme's tracking receiver (the TrackingStream the pipeline
    pushes the truth through; the filter steps its own clone of the channel bank on the
    receiver's growing signal).

    When the start is known (:meth:`_start_due`), as :func:`harness.nav.navigate._start`
    computes it from the record:

    - ``truth``: the first valid fix has arrived (the scheme's state layout reads the
      receiver's reported sigmas); without one in the first START_WAIT_S the filter starts
      anyway (the layout from the fixes so far: then it may differ from the batch run's,
      if a valid fix comes later);
    - ``gnss``: the first valid fix has arrived and the IMU has reached its time (the
      start sample is the first one at or after it);
    - ``ground``: the IMU has reached the end of the coarse alignment (coarse_align_s
      from the first sample; it reads the IMU from settle_s to there and the last fix
      before it, all received by then: a fix arrives with the truth row it is valid at).

    Until then the pipeline has no navigation row and the stream sends heartbeats only
    (harness.telemetry.livefeed waits for the first navigation row; GPS_RAW_INT and the
    rest start with it, at the start time): docs/telemetry.md, "the alignment window"."""

    START_WAIT_S = 10.0

    def __init__(self, scheme: str, imu, gnss_cfg, seed: int, aircraft, options=None,
                 init: str = "truth", receiver=None):
        from harness.nav.filter import FilterOptions
        from harness.nav.navigate import INIT_MODES
        from harness.sensors.presets import load_imu_spec

        if init not in INIT_MODES:
            raise ValueError(f"init {init!r} unknown; choose one of {', '.join(INIT_MODES)}")
        self.scheme, self.gnss_cfg, self.seed, self.aircraft = scheme, gnss_cfg, seed, aircraft
        self.init = init
        self.receiver = receiver  # the tracking receiver (TrackingStream) the deep scheme steps
        self.spec = load_imu_spec(imu)
        self.instance = imu_instance_of(self.spec, seed)
        self.opts = options or FilterOptions()
        if init == "ground" and self.opts.align_s <= self.opts.coarse_align_s:
            raise ValueError(f"init 'ground': the stationary time align_s = "
                             f"{self.opts.align_s} s must exceed the coarse alignment "
                             f"({self.opts.coarse_align_s} s); give the profile's time on "
                             "the ground with --align-s")
        self._held: list = []  # (truth, imu, fixes, raw) before the filter starts
        self.fs = None
        self.align: dict | None = None  # the start's record (navigate's "alignment")

    def _start_due(self, imu_all: pd.DataFrame, fixes_all: pd.DataFrame) -> bool:
        """Whether the start can be computed from the rows so far (class docstring)."""
        if len(imu_all) < 3:
            return False
        t = imu_all.index.to_numpy(dtype=float)
        valid = fixes_all.index.to_numpy(dtype=float)[fixes_all["fix_type"].to_numpy() >= 3]
        if self.init == "truth":
            return len(valid) > 0 or t[-1] - t[0] >= self.START_WAIT_S
        if self.init == "gnss":
            return len(valid) > 0 and t[-1] >= valid[0] - 1e-9
        return t[-1] >= t[0] + self.opts.coarse_align_s - 1e-9  # ground

    def push(self, truth, imu, fixes, raw):
        if self.fs is not None:
            return self.fs.push(imu, fixes, raw)
        self._held.append((truth, imu, fixes, raw))
        parts = list(zip(*self._held))
        imu_all, fixes_all = pd.concat(parts[1]), pd.concat(parts[2])
        if not self._start_due(imu_all, fixes_all):
            return _empty_nav(), None, None, None
        return self._begin(parts, imu_all, fixes_all)

    def _begin(self, parts, imu_all, fixes_all):
        """The start from the held rows (navigate._start, as the batch run), the filter
        built and stepped over them."""
        import dataclasses

        from harness.nav.forward_stream import ForwardStream
        from harness.nav.navigate import _start
        from harness.pipeline import SensorOutputs

        sensors = SensorOutputs(imu_all, fixes_all, pd.concat(parts[3], ignore_index=True),
                                self.spec, self.instance, self.gnss_cfg, self.seed,
                                receiver=self.receiver)
        start, self.align = _start(self.init, pd.concat(parts[0]), sensors, self.aircraft,
                                   None, self.opts)
        opts = self.opts
        if "zupt_sigma_m_s" in self.align:  # the fine alignment's ZUPT noise (navigate)
            opts = dataclasses.replace(opts, zupt_sigma_m_s=self.align["zupt_sigma_m_s"])
        self._held = []
        self.fs = ForwardStream(self.scheme, sensors, self.aircraft, start, opts)
        return self.fs.push(imu_all.iloc[:0], fixes_all.iloc[:0])

    def finish(self):
        if self.fs is None and self._held and self.init != "truth":
            why = ("no valid GNSS fix in the record" if self.init == "gnss" else
                   f"the record is shorter than the coarse alignment "
                   f"({self.opts.coarse_align_s} s)")
            raise ValueError(f"live filter, init {self.init!r}: the run ended before the "
                             f"navigation could start: {why}")
        return self.fs.finish() if self.fs is not None else (_empty_nav(), None, None, None)


class _FreeNav:
    """FreeNavStream started from the truth at the first IMU row, with the filter's
    push / finish signature."""

    def __init__(self, lever):
        self.lever, self.nav = lever, None

    def push(self, truth, imu, fixes, raw):
        from harness.nav.free import truth_initial_state

        if self.nav is None and len(imu):
            C0, v0, r0 = truth_initial_state(truth, float(imu.index[0]), self.lever)
            self.nav = FreeNavStream(C0, v0, r0, self.lever)
        return (self.nav.push(imu) if self.nav is not None else _empty_nav()), None, None, None

    def finish(self):
        return (self.nav.finish() if self.nav is not None else _empty_nav()), None, None, None


def live_chunks(profile, aircraft, imu, gnss_cfg, seed: int, imu_rate_hz: float,
                truth_rate_hz: float, chunk_s: float = CHUNK_S,
                first_chunk_s: float = FIRST_CHUNK_S, stop=None,
                scheme: str = "free", init: str = "truth",
                options=None) -> Iterator[LiveChunk]:
    """The run of ``profile`` on ``aircraft`` with ``scheme`` (LIVE_SCHEMES) chunk by chunk
    (see the module docstring). ``imu``: an IMU class name, preset, TOML path or ImuSpec.
    ``init`` / ``options`` (a FilterOptions): the filter's start and options, as
    :func:`harness.nav.navigate.navigate` takes them (the free scheme: init truth only).
    ``stop()``: asked between chunks; True ends the flight there. Raises what :func:`fly`
    raises (TrimError, FlightFailure with ``partial`` None after the rows flown were
    yielded, ValueError)."""
    from harness.flight.fly import fly_chunks
    from harness.pipeline import receiver_config
    from harness.sensors.imu import ImuStream
    from harness.sensors.streams import sensor_rngs

    gnss_cfg = receiver_config(scheme, gnss_cfg)  # deep: the tracking receiver
    why = live_supported(scheme, gnss_cfg)
    if why:
        raise ValueError(f"live pipeline: {why}")
    if scheme == "free" and (init != "truth" or options is not None):
        raise ValueError(f"live pipeline: the free scheme starts from the truth (init "
                         f"{init!r} and filter options need loose or tight)")
    dt_truth = 1.0 / float(truth_rate_hz)
    rngs = sensor_rngs(seed)
    imu_stream = ImuStream(imu, rngs["imu"], imu_rate_hz, dt_truth)
    gnss_stream = _gnss_stream(gnss_cfg, aircraft, rngs["gnss"], dt_truth, scheme)
    nav = (_FreeNav(aircraft.imu_lever_arm_b_m) if scheme == "free" else
           FilterNavStream(scheme, imu, gnss_cfg, seed, aircraft, options, init,
                           receiver=gnss_stream if scheme == "deep" else None))
    flight = fly_chunks(profile, aircraft, chunk_s, truth_rate_hz=truth_rate_hz, seed=seed,
                        first_chunk_s=first_chunk_s)
    truth = None
    for truth in flight:
        imu_rows = imu_stream.push(truth)
        fixes, raw = gnss_stream.push(truth)
        yield LiveChunk(truth, imu_rows, fixes, raw, *nav.push(truth, imu_rows, fixes, raw),
                        tracking=_frame_rows(gnss_stream, scheme))
        if stop is not None and stop():
            flight.close()
            break
    if truth is not None:
        yield _last_chunk(truth, imu_rows, fixes, raw, gnss_stream, nav, scheme)


def _gnss_stream(gnss_cfg, aircraft, rng, dt_truth: float, scheme: str):
    """The receiver fed truth chunks: the PVT model's GnssStream or the tracking receiver
    (its signal kept as a window behind its channel banks: the scalar one, and deep's)."""
    if gnss_cfg.model == "tracking":
        from harness.sensors.tracking_stream import TrackingStream

        return TrackingStream(gnss_cfg, aircraft.gnss_antenna_b_m, rng, dt_truth,
                              window_banks=2 if scheme == "deep" else 1)
    from harness.sensors.gnss import GnssStream

    return GnssStream(gnss_cfg, aircraft.gnss_antenna_b_m, rng, dt_truth)


def _frame_rows(gnss_stream, scheme: str):
    """The scalar tracking receiver's log rows of the chunk (popped, so it does not grow),
    or None: a deep run's tracking.parquet is its own receiver's log (the deep channel
    bank, aided by the filter), which the batch run writes over the scalar one and which
    the deep coupling builds at the end of the run, so a live deep folder has none."""
    rows = gnss_stream.pop_frame() if hasattr(gnss_stream, "pop_frame") else None
    return None if scheme == "deep" else rows


def _last_chunk(truth, imu_rows, fixes, raw, gnss_stream, nav, scheme: str) -> LiveChunk:
    """The end of the record: the receiver's last outputs (the tracking receiver's, when
    the record was shorter than its start window) go to the navigation, then its end."""
    end_f, end_r = (gnss_stream.finish() if hasattr(gnss_stream, "finish") else
                    (fixes.iloc[:0], raw.iloc[:0]))
    if len(end_f):
        parts = [nav.push(truth.iloc[:0], imu_rows.iloc[:0], end_f, end_r), nav.finish()]
        out = [_joined([p[i] for p in parts]) for i in range(4)]
    else:
        end_f, end_r, out = fixes.iloc[:0], raw.iloc[:0], list(nav.finish())
    return LiveChunk(truth.iloc[:0], imu_rows.iloc[:0], end_f, end_r, *out,
                     tracking=_frame_rows(gnss_stream, scheme))


def _joined(frames):
    frames = [f for f in frames if f is not None]
    if not frames:
        return None
    non_empty = [f for f in frames if len(f)]
    return pd.concat(non_empty) if non_empty else frames[0]


def imu_instance_of(imu, seed: int):
    """The IMU instance a live (or batch) run with this seed draws (for config.toml)."""
    from harness.sensors.imu import ImuInstance, draw
    from harness.sensors.presets import load_imu_spec
    from harness.sensors.streams import sensor_rngs

    if isinstance(imu, ImuInstance):
        return imu
    draw_rng, _ = sensor_rngs(seed)["imu"].spawn(2)
    return draw(load_imu_spec(imu), draw_rng)

