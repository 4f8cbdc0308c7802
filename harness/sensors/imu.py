"""IMU emulator: the paper's error model applied to truth increments at the IMU location.

Model (the paper; Groves 2nd ed. §4.4.6 "error models"), per output interval of length dt:

    f_meas = b_a(t) + M_a f + w_a
    w_meas = b_g(t) + M_g w + G_g f + w_g

with f = dv / dt and w = dtheta / dt the interval means of the truth (so the rate output is
exactly the increment output divided by dt), M = I + diag(scale factors) + misalignment
(off-diagonal), G_g the gyro g-sensitivity matrix and b(t) = turn-on bias (drawn once per
sensor) + in-run bias instability (a sum of Gauss-Markov processes whose Allan deviation is
flat at the spec's floor, ``presets.bias_model``) + bias random walk. Written on
increments (what is integrated over the interval):

    dtheta_meas = dtheta + (M_g - I) dtheta + G_g dv + b_g dt + N_g sqrt(dt) xi
    dv_meas     = dv     + (M_a - I) dv              + b_a dt + N_a sqrt(dt) xi

plus, when the spec sets them (off by default), a temperature drift of the biases
k_T (T(t) - T(0)) (warm-up exponential and the truth's ``air_temperature_degc`` if present)
and an accelerometer vibration rectification k_vre x (moving 1 s variance of f) per axis.

N the white-noise root-PSD (ARW / VRW), xi ~ N(0, 1). Then saturation (the interval-mean
rate is clipped at the range; the row is flagged) and quantization of the increments with
the residual carried to the next sample (IEEE Std 952 angle / velocity quantization), so the
running sum of the output never differs from the running sum of the input by more than half
a quantum.

Separation of model and truth: an :class:`~harness.sensors.presets.ImuSpec` is the class
(what the filter believes); :func:`draw` samples one :class:`ImuInstance` (this sensor's
actual biases, scale factors, misalignments) from it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import pandas as pd
import numba

from harness.conventions import (
    DTHETA_COLS,
    DV_COLS,
    INDEX,
    RATE_COLS,
    SPECIFIC_FORCE_COLS,
    vec,
)
from harness.sensors import antialias
from harness.sensors.columns import IMU_COLS
from harness.sensors.presets import ImuSpec, bias_model, gm_avar_shape, load_imu_spec  # noqa: F401

_INCREMENT_COLS = DTHETA_COLS + DV_COLS + RATE_COLS + SPECIFIC_FORCE_COLS
#: optional truth column the sensor temperature follows (with its thermal lag)
AIR_TEMP_COL = "air_temperature_degc"


@lru_cache(maxsize=1)
def gm_adev_peak_ratio() -> float:
    """Peak of the Allan deviation of a unit-variance first-order Gauss-Markov process.

    With AVAR(tau) = s^2 g(tau / T) (:func:`~harness.sensors.presets.gm_avar_shape`) its
    square root peaks at u = 1.8926 with the value 0.61736 s. A single GM process is NOT
    how the emulator models the bias instability any more (see ``presets.bias_model``);
    this stays as a reference number for tests.
    """
    from scipy.optimize import minimize_scalar

    res = minimize_scalar(lambda u: -gm_avar_shape(u), bounds=(0.5, 5.0), method="bounded",
                          options={"xatol": 1e-10})
    return float(np.sqrt(-res.fun))


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ImuInstance:
    """One actual sensor drawn from a class: deterministic errors plus its noise parameters.

    Arrays are read-only. ``gyro_matrix`` is M_g, ``accel_matrix`` M_a, ``g_sensitivity``
    G_g (rad/s per m/s^2). The stochastic parameters default to the spec's; replace them
    (``dataclasses.replace``) to emulate a sensor noisier than its class claims.
    """

    spec: ImuSpec
    gyro_bias_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray
    gyro_matrix: np.ndarray
    accel_matrix: np.ndarray
    g_sensitivity: np.ndarray
    arw_rad_s_rt_hz: float
    vrw_m_s2_rt_hz: float
    gyro_bias_components: tuple[tuple[float, float], ...]  # in-run GM (sigma, tau_s)
    accel_bias_components: tuple[tuple[float, float], ...]
    gyro_rrw_rad_s_rt_s: float
    accel_rrw_m_s2_rt_s: float
    gyro_range_rad_s: float
    accel_range_m_s2: float
    gyro_quant_rad: float
    accel_quant_m_s: float
    name: str = field(default="")
    #: this sensor's bias temperature coefficients (per axis, per degC) and vibration
    #: rectification coefficients (per axis, s^2/m); the warm-up of its temperature
    gyro_temp_coeff: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_temp_coeff: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_vre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    temp_warmup_rise_degc: float = 0.0
    temp_warmup_time_s: float = 600.0

    def __post_init__(self):
        for name in ("gyro_bias_rad_s", "accel_bias_m_s2", "gyro_matrix", "accel_matrix",
                     "g_sensitivity", "gyro_temp_coeff", "accel_temp_coeff", "accel_vre"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))


def _error_matrix(rng: np.random.Generator, scale_sigma: float, mis_sigma: float) -> np.ndarray:
    """M = I + diag(s) + off-diagonal misalignment; s ~ N(0, scale_sigma), m ~ N(0, mis_sigma)."""
    s = rng.standard_normal(3) * scale_sigma
    m = rng.standard_normal(6) * mis_sigma
    mat = np.eye(3) + np.diag(s)
    mat[~np.eye(3, dtype=bool)] += m  # row-major order: (0,1) (0,2) (1,0) (1,2) (2,0) (2,1)
    return mat


def draw(spec: ImuSpec, rng: np.random.Generator) -> ImuInstance:
    """Sample one sensor from its class: biases, scale factors, misalignments, G_g.

    Each element is an independent zero-mean normal with the spec's 1-sigma. Draw order is
    fixed (gyro bias, accel bias, M_g, M_a, G_g, then the optional gyro and accel
    temperature coefficients and vibration rectification, drawn even when 0), so a seed
    always gives the same sensor.
    The in-run processes come from :func:`~harness.sensors.presets.bias_model`, so that the
    Allan-deviation floor equals the spec's bias instability.
    """
    spec = load_imu_spec(spec)
    b_g = rng.standard_normal(3) * spec.gyro_bias_rad_s
    b_a = rng.standard_normal(3) * spec.accel_bias_m_s2
    m_g = _error_matrix(rng, spec.gyro_scale_factor, spec.gyro_misalignment_rad)
    m_a = _error_matrix(rng, spec.accel_scale_factor, spec.accel_misalignment_rad)
    g_g = rng.standard_normal((3, 3)) * spec.gyro_g_sensitivity_rad_s_per_m_s2
    k_tg = rng.standard_normal(3) * spec.gyro_bias_temp_coeff_rad_s_per_degc
    k_ta = rng.standard_normal(3) * spec.accel_bias_temp_coeff_m_s2_per_degc
    k_vre = rng.standard_normal(3) * spec.accel_vibration_rectification_s2_m
    return ImuInstance(
        spec=spec, gyro_bias_rad_s=b_g, accel_bias_m_s2=b_a, gyro_matrix=m_g,
        accel_matrix=m_a, g_sensitivity=g_g,
        arw_rad_s_rt_hz=spec.arw_rad_s_rt_hz, vrw_m_s2_rt_hz=spec.vrw_m_s2_rt_hz,
        gyro_bias_components=bias_model(spec, "gyro").components,
        accel_bias_components=bias_model(spec, "accel").components,
        gyro_rrw_rad_s_rt_s=spec.gyro_rrw_rad_s_rt_s,
        accel_rrw_m_s2_rt_s=spec.accel_rrw_m_s2_rt_s,
        gyro_range_rad_s=spec.gyro_range_rad_s, accel_range_m_s2=spec.accel_range_m_s2,
        gyro_quant_rad=spec.gyro_quant_rad, accel_quant_m_s=spec.accel_quant_m_s,
        name=spec.name, gyro_temp_coeff=k_tg, accel_temp_coeff=k_ta, accel_vre=k_vre,
        temp_warmup_rise_degc=spec.temp_warmup_rise_degc,
        temp_warmup_time_s=spec.temp_warmup_time_s,
    )


def ideal_instance() -> ImuInstance:
    """The error-free sensor (the ``ideal`` preset, drawn: everything exactly zero)."""
    return draw(load_imu_spec("ideal"), np.random.default_rng(0))


# -------------------------------------------------------------------------- processes
def gauss_markov(xi: np.ndarray, sigma: float, tau_s: float, dt: float,
                 x_prev: np.ndarray | None = None) -> np.ndarray:
    """Stationary first-order GM samples along axis 0 from unit normals ``xi`` (n, k).

    x_0 = sigma xi_0;  x_j = phi x_{j-1} + sigma sqrt(1 - phi^2) xi_j,  phi = exp(-dt / tau)
    (exact discretisation of the continuous GM process; Brown & Hwang, Introduction to
    Random Signals and Applied Kalman Filtering, 4th ed., §2.9 and §3.9). ``x_prev`` (k,):
    the process's value just before ``xi[0]`` when a run is continued chunk by chunk; the
    samples are then exactly those of one call over the whole record.
    """
    phi = np.exp(-dt / tau_s)
    w = xi * (sigma * np.sqrt(1.0 - phi**2))
    if len(w) == 0:
        return w
    if x_prev is None:
        w[0] = xi[0] * sigma
        prev = np.zeros(w.shape[1:])
    else:
        prev = np.asarray(x_prev, dtype=float)
    shape = w.shape
    out = np.empty(shape)
    _ar1(np.ascontiguousarray(w.reshape(shape[0], -1)), float(phi),
         np.ascontiguousarray(prev.reshape(-1)), out.reshape(shape[0], -1))
    return out


@numba.njit(cache=True)
def _ar1(w, phi, prev, out):
    """out_j = phi out_{j-1} + w_j along axis 0 from out_{-1} = prev (the recursion of
    scipy.signal.lfilter([1], [1, -phi]), same operations, so the same bits)."""
    for k in range(w.shape[1]):
        y = prev[k]
        for j in range(w.shape[0]):
            y = phi * y + w[j, k]
            out[j, k] = y


def random_walk(xi: np.ndarray, k_rt_s: float, dt: float,
                x_prev: np.ndarray | None = None) -> np.ndarray:
    """Random walk starting at 0: x_0 = 0, x_j = x_{j-1} + K sqrt(dt) xi_j (``x_prev``: the
    value before ``xi[0]`` when continued; the sum runs on sequentially, so chunks add up to
    the one-call record exactly)."""
    steps = xi * (k_rt_s * np.sqrt(dt))
    if x_prev is None:
        if len(steps):
            steps[0] = 0.0
        return np.cumsum(steps, axis=0)
    return np.cumsum(np.concatenate([np.asarray(x_prev, float)[None], steps]), axis=0)[1:]


class Quantizer:
    """Quantization with the residual carried to the next sample, across calls.

    q_j = Q round((x_j + r_{j-1}) / Q), r_j = x_j + r_{j-1} - q_j, written as counts
    c_j = round(S_j / Q) of the running sum S_j, q_j = Q (c_j - c_{j-1}) (IEEE Std 952).
    The running sum and the last count are carried, so chunks give the one-call output."""

    def __init__(self, quantum: float, k: int = 3):
        self.quantum = float(quantum)
        self._sum = np.zeros(k)
        self._count = np.zeros(k, dtype=np.int64)

    def __call__(self, increments: np.ndarray) -> np.ndarray:
        if self.quantum == 0.0 or len(increments) == 0:
            return increments
        run = np.cumsum(np.concatenate([self._sum[None], increments]), axis=0)[1:]
        counts = np.rint(run / self.quantum).astype(np.int64)
        out = np.diff(counts, axis=0, prepend=self._count[None]) * self.quantum
        self._sum, self._count = run[-1], counts[-1]
        return out


def quantize_with_carry(increments: np.ndarray, quantum: float) -> np.ndarray:
    """Quantize increments (n, k) carrying the residual to the next sample (one call of a
    :class:`Quantizer`): the sum of the output is Q c_n, within Q/2 of the true sum."""
    return Quantizer(quantum, increments.shape[1])(increments)


# -------------------------------------------------------------------------- emulation
def _decimation(truth: pd.DataFrame, rate_hz: float) -> tuple[int, float]:
    """(n, dt_out): output every n-th truth epoch; checks the truth is uniform."""
    t = np.asarray(truth.index, dtype=float)
    if t.size < 2:
        raise ValueError("truth: need at least 2 epochs to emulate an IMU")
    dt_truth = (t[-1] - t[0]) / (t.size - 1)
    if np.max(np.abs(np.diff(t) - dt_truth)) > 1e-6 * dt_truth:
        raise ValueError("truth: index 't_s' must be uniformly sampled (t_s = k * dt)")
    if not rate_hz > 0.0:
        raise ValueError(f"rate_hz: expected a positive output rate, got {rate_hz!r}")
    ratio = 1.0 / (dt_truth * rate_hz)
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-6 * n:
        raise ValueError(f"rate_hz = {rate_hz!r}: the IMU rate must be the truth rate "
                         f"{1.0 / dt_truth:.6g} Hz divided by an integer")
    return n, n * dt_truth


def _truth_intervals(truth: pd.DataFrame, n: int, dt: float):
    """Truth increments summed over each output interval; row 0 = instantaneous rate * dt."""
    dth, dv = vec(truth, DTHETA_COLS), vec(truth, DV_COLS)
    m = (len(truth) - 1) // n + 1
    if n == 1:
        dth_out, dv_out = dth.copy(), dv.copy()
    else:
        body = slice(1, (m - 1) * n + 1)
        dth_out = np.zeros((m, 3))
        dv_out = np.zeros((m, 3))
        dth_out[1:] = dth[body].reshape(m - 1, n, 3).sum(axis=1)
        dv_out[1:] = dv[body].reshape(m - 1, n, 3).sum(axis=1)
    dth_out[0] = vec(truth.iloc[:1], RATE_COLS)[0] * dt
    dv_out[0] = vec(truth.iloc[:1], SPECIFIC_FORCE_COLS)[0] * dt
    return truth.index[: (m - 1) * n + 1 : n], dth_out, dv_out


def _saturate(incr: np.ndarray, limit: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Clip the interval-mean rate at +-limit on each axis; flag rows with any clipped axis."""
    over = np.abs(incr) > limit * dt
    if not over.any():
        return incr, np.zeros(len(incr), dtype=bool)
    return np.where(over, np.sign(incr) * (limit * dt), incr), over.any(axis=1)


def vibration_mean_square(f: np.ndarray, n_window: int) -> np.ndarray:
    """Causal moving variance of the specific force (m, 3) over ``n_window`` samples: the
    vibration power about the moving mean, (m^2/s^4) per axis (1 s windows in the emulator)."""
    return MovingVariance(n_window)(f)


class MovingVariance:
    """:func:`vibration_mean_square` continued across calls: the running sums of f and f^2
    (sequential, carried) and the last ``n_window`` of them are kept, so the windows that
    straddle two chunks are the one-call windows."""

    def __init__(self, n_window: int):
        self.n = max(int(n_window), 1)
        self._c1 = np.zeros((1, 3))  # running sums at global sample indices j0 .. j
        self._c2 = np.zeros((1, 3))
        self._j0 = 0  # index of _c1[0]; _c1[-1] is the sum of the first j samples

    def __call__(self, f: np.ndarray) -> np.ndarray:
        m = len(f)
        c1 = np.cumsum(np.concatenate([self._c1[-1:], f]), axis=0)[1:]
        c2 = np.cumsum(np.concatenate([self._c2[-1:], f * f]), axis=0)[1:]
        h1, h2 = np.concatenate([self._c1, c1]), np.concatenate([self._c2, c2])
        j_last = self._j0 + len(self._c1) - 1
        j = j_last + np.arange(1, m + 1)
        lo = np.maximum(j - self.n, 0)
        n = (j - lo)[:, None]
        mean = (h1[j - self._j0] - h1[lo - self._j0]) / n
        out = np.maximum((h2[j - self._j0] - h2[lo - self._j0]) / n - mean**2, 0.0)
        keep = min(len(h1), self.n + 1)
        self._c1, self._c2 = h1[-keep:], h2[-keep:]
        self._j0 = j_last + m - (keep - 1)
        return out


def sensor_temperature_change(inst: ImuInstance, t_s: np.ndarray,
                              air_temp_degc: np.ndarray | None = None) -> np.ndarray:
    """T(t) - T(0) of the sensor (degC): warm-up rise (1 - exp(-t / tau_w)) plus the air
    temperature change seen through a first-order thermal lag of the same tau_w."""
    tau = inst.temp_warmup_time_s
    d_t = inst.temp_warmup_rise_degc * (1.0 - np.exp(-np.asarray(t_s, float) / tau))
    if air_temp_degc is not None and len(t_s) > 1:
        dt = float(t_s[1] - t_s[0])
        a = np.exp(-dt / tau)
        air = np.asarray(air_temp_degc, float) - air_temp_degc[0]
        from scipy.signal import lfilter

        d_t = d_t + lfilter([1.0 - a], [1.0, -a], air)
    return d_t


def _times(x: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """Rows of ``x`` (m, 3) times ``mat.T``, element by element (each row alone, whatever m,
    so a record computed in chunks equals the one-call record bit for bit)."""
    return x[:, 0:1] * mat[:, 0] + x[:, 1:2] * mat[:, 1] + x[:, 2:3] * mat[:, 2]


class ImuErrorProcess:
    """The error model of :func:`apply_errors`, advanced chunk by chunk with its state.

    Every random process draws from its own child generator of ``rng`` (``rng.spawn``: gyro
    white, accel white, gyro random walk, accel random walk, then one per gyro and per accel
    Gauss-Markov component), and the Gauss-Markov / random-walk values, the vibration
    window and the sample count are carried, so that any chunking of a record gives the
    outputs of one call over it, bit for bit (a generator's normals come out in the same
    order whatever the block sizes)."""

    def __init__(self, inst: ImuInstance, dt: float, rng: np.random.Generator):
        self.inst, self.dt = inst, float(dt)
        wg, wa, rg, ra, gg, ga = rng.spawn(6)
        self._white = (wg, wa)
        self._procs = {}  # name -> [generator, sigma or K, tau or None, last value]
        for key, comps, rrw, rw_rng, gm_rng in (
                ("g", inst.gyro_bias_components, inst.gyro_rrw_rad_s_rt_s, rg, gg),
                ("a", inst.accel_bias_components, inst.accel_rrw_m_s2_rt_s, ra, ga)):
            procs = [[rw_rng, rrw, None, None]]
            procs += [[g, sigma, tau, None] for g, (sigma, tau)
                      in zip(gm_rng.spawn(len(comps)), comps)]
            self._procs[key] = procs
        self._vib = MovingVariance(round(1.0 / self.dt)) if np.any(inst.accel_vre) else None
        self.n_done = 0

    def _in_run(self, key: str, m: int) -> np.ndarray:
        """In-run bias (m, 3): the random walk plus the GM components, each continued."""
        b = np.zeros((m, 3))
        for p in self._procs[key]:
            gen, k, tau, prev = p
            xi = gen.standard_normal((m, 3))
            x = (random_walk(xi, k, self.dt, prev) if tau is None
                 else gauss_markov(xi, k, tau, self.dt, prev))
            if m:
                p[3] = x[-1].copy()
            b = b + x
        return b

    def apply(self, dth: np.ndarray, dv: np.ndarray, temp_change_degc=None):
        """(dtheta_meas, dv_meas, gyro_saturated, accel_saturated) of the next ``len(dth)``
        intervals (see :func:`apply_errors`)."""
        inst, dt, m = self.inst, self.dt, len(dth)
        xi_g = self._white[0].standard_normal((m, 3))
        xi_a = self._white[1].standard_normal((m, 3))
        bias_g = (inst.gyro_bias_rad_s + self._in_run("g", m)) * dt
        bias_a = (inst.accel_bias_m_s2 + self._in_run("a", m)) * dt
        if temp_change_degc is None:
            temp_change_degc = sensor_temperature_change(
                inst, (self.n_done + np.arange(m)) * dt)
        temp = np.asarray(temp_change_degc)[:, None]
        det_g, det_a = temp * inst.gyro_temp_coeff, temp * inst.accel_temp_coeff
        if self._vib is not None:
            det_a = det_a + self._vib(dv / dt) * inst.accel_vre
        self.n_done += m
        dth_m = (dth + _times(dth, inst.gyro_matrix - np.eye(3)) + _times(dv, inst.g_sensitivity)
                 + bias_g + det_g * dt + xi_g * (inst.arw_rad_s_rt_hz * np.sqrt(dt)))
        dv_m = (dv + _times(dv, inst.accel_matrix - np.eye(3))
                + bias_a + det_a * dt + xi_a * (inst.vrw_m_s2_rt_hz * np.sqrt(dt)))
        dth_m, sat_g = _saturate(dth_m, inst.gyro_range_rad_s, dt)
        dv_m, sat_a = _saturate(dv_m, inst.accel_range_m_s2, dt)
        return dth_m, dv_m, sat_g, sat_a


def apply_errors(inst: ImuInstance, dth: np.ndarray, dv: np.ndarray, dt: float,
                 rng: np.random.Generator, temp_change_degc: np.ndarray | None = None):
    """Measured increments (m, 3) from true ones over intervals of ``dt`` seconds.

    Returns (dtheta_meas, dv_meas, gyro_saturated, accel_saturated), before quantization:
    one chunk of an :class:`ImuErrorProcess` drawn from ``rng`` (its streams are listed
    there). ``temp_change_degc`` (m,): the sensor's temperature change since the first
    sample (default: the warm-up alone); temperature drift and vibration rectification
    are deterministic given the instance (no draws).
    """
    return ImuErrorProcess(inst, dt, rng).apply(dth, dv, temp_change_degc)


def emulate_imu(truth: pd.DataFrame, spec_or_instance, rng: np.random.Generator,
                rate_hz: float = 200.0) -> tuple[pd.DataFrame, ImuInstance]:
    """Emulate the IMU on a Truth DataFrame; returns (imu_df, instance).

    ``spec_or_instance``: an :class:`ImuInstance`, an :class:`ImuSpec` or a preset name /
    TOML path (then a sensor is drawn). ``rng`` is split with ``rng.spawn(2)`` into the
    instance draw and the noise stream. ``rate_hz`` must divide the truth rate; output
    epochs are every n-th truth epoch starting at the first, increments are the truth's
    summed over each output interval (through the spec's internal sampling and anti-alias
    filter when it has an ``[anti_alias]`` table: :func:`_output_intervals`), columns
    :data:`~harness.sensors.columns.IMU_COLS`. Row 0 holds zero increments (no interval yet) and the error model applied to the
    truth's instantaneous rate and specific force. Truth epochs after the last complete
    output interval are dropped. One :class:`ImuStream` chunk: a live run that feeds the
    truth in chunks gets the same rows.
    """
    n, dt = _decimation(truth, rate_hz)
    t = np.asarray(truth.index, dtype=float)
    dt_truth = (t[-1] - t[0]) / (t.size - 1)
    hz = round(1.0 / dt_truth)
    if hz >= 1 and abs(1.0 / dt_truth - hz) <= 1e-9 * hz:
        dt_truth = 1.0 / hz  # an integer truth rate: its exact period (what a live run uses)
    stream = ImuStream(spec_or_instance, rng, rate_hz, dt_truth, n=n)
    return stream.push(truth), stream.inst


class ImuStream:
    """The IMU emulator fed with consecutive truth chunks (uniform ``truth_dt_s``).

    :meth:`push` returns the IMU rows completed by the chunk (an empty frame when none);
    the truth rows of an unfinished output interval, the error processes, the quantization
    residuals and the temperature lag are carried to the next chunk, so every chunking of
    a truth gives the rows of :func:`emulate_imu` on the whole of it."""

    def __init__(self, spec_or_instance, rng: np.random.Generator, rate_hz: float,
                 truth_dt_s: float, n: int | None = None):
        if n is None:
            ratio = 1.0 / (truth_dt_s * rate_hz)
            n = int(round(ratio))
            if n < 1 or abs(ratio - n) > 1e-6 * n:
                raise ValueError(f"rate_hz = {rate_hz!r}: the IMU rate must be the truth rate "
                                 f"{1.0 / truth_dt_s:.6g} Hz divided by an integer")
        self.n, self.dt = n, n * truth_dt_s
        draw_rng, noise_rng = rng.spawn(2)
        self.inst = (spec_or_instance if isinstance(spec_or_instance, ImuInstance)
                     else draw(load_imu_spec(spec_or_instance), draw_rng))
        self.errors = ImuErrorProcess(self.inst, self.dt, noise_rng)
        self._q = (Quantizer(self.inst.gyro_quant_rad), Quantizer(self.inst.accel_quant_m_s))
        self._pending = None  # truth rows (t, dtheta, dv, air) of the open interval
        self._t0 = None  # time and air temperature of the first output epoch
        self._air0, self._air_y = None, None
        self._aa = None  # (n_i, gyro FilterState, accel FilterState) with [anti_alias]

    def _temperature(self, t_out: np.ndarray, air: np.ndarray | None) -> np.ndarray:
        """sensor_temperature_change over the output epochs, the air lag continued."""
        inst = self.inst
        d_t = inst.temp_warmup_rise_degc * (1.0 - np.exp(-(t_out - self._t0)
                                                          / inst.temp_warmup_time_s))
        if air is None or not len(air):
            return d_t
        if self._air0 is None:
            self._air0 = air[0]
        from scipy.signal import lfilter

        a = np.exp(-self.dt / inst.temp_warmup_time_s)
        x = air - self._air0
        zi = None if self._air_y is None else np.array([a * self._air_y])
        y = (lfilter([1.0 - a], [1.0, -a], x) if zi is None
             else lfilter([1.0 - a], [1.0, -a], x, zi=zi)[0])
        self._air_y = y[-1]
        return d_t + y

    def _intervals(self, truth: pd.DataFrame):
        """(t_out, dtheta, dv, air) of the output intervals this chunk completes."""
        t = np.asarray(truth.index, dtype=float)
        dth, dv = vec(truth, DTHETA_COLS), vec(truth, DV_COLS)
        air = (truth[AIR_TEMP_COL].to_numpy(dtype=float) if AIR_TEMP_COL in truth.columns
               else None)
        first = []
        if self._t0 is None:  # the first epoch: the instantaneous rate and force times dt
            self._t0 = float(t[0])
            self._start_anti_alias(truth)
            first = [(t[:1], vec(truth.iloc[:1], RATE_COLS) * self.dt,
                      vec(truth.iloc[:1], SPECIFIC_FORCE_COLS) * self.dt,
                      None if air is None else air[:1])]
            t, dth, dv, air = t[1:], dth[1:], dv[1:], None if air is None else air[1:]
        if self._pending is not None:
            pt, pth, pv, pa = self._pending
            t, dth, dv = np.r_[pt, t], np.vstack([pth, dth]), np.vstack([pv, dv])
            air = None if air is None else np.r_[pa, air]
        m = len(t) // self.n
        k = m * self.n
        self._pending = (t[k:], dth[k:], dv[k:], None if air is None else air[k:])
        if self._aa is not None:  # internal sampling and the anti-alias filter
            n_i, f_g, f_a = self._aa
            h = self.dt / self.n
            sums = (antialias.filtered_increments(self.inst.spec, dth[:k], f_g, n_i, self.n, h),
                    antialias.filtered_increments(self.inst.spec, dv[:k], f_a, n_i, self.n, h))
        elif self.n == 1:
            sums = (dth[:k].copy(), dv[:k].copy())
        else:
            sums = tuple(x[:k].reshape(m, self.n, 3).sum(axis=1) for x in (dth, dv))
        body = (t[self.n - 1:k:self.n], sums[0], sums[1],
                None if air is None else air[self.n - 1:k:self.n])
        parts = first + [body]
        return (np.concatenate([p[0] for p in parts]), np.vstack([p[1] for p in parts]),
                np.vstack([p[2] for p in parts]),
                None if air is None else np.concatenate([p[3] for p in parts]))

    def _start_anti_alias(self, truth: pd.DataFrame) -> None:
        """The spec's internal sampling and anti-alias filter (harness/sensors/antialias.py),
        started in the steady state of the first epoch's rate and specific force."""
        spec = self.inst.spec
        if not antialias.enabled(spec):
            return
        truth_hz = self.n / self.dt
        n_i = antialias.internal_steps(spec, truth_hz, self.n)
        f_i = truth_hz / n_i
        self._aa = (n_i, antialias.FilterState(spec, vec(truth.iloc[:1], RATE_COLS)[0], f_i),
                    antialias.FilterState(spec, vec(truth.iloc[:1], SPECIFIC_FORCE_COLS)[0], f_i))

    def push(self, truth: pd.DataFrame) -> pd.DataFrame:
        """The IMU rows (columns IMU_COLS) this truth chunk completes."""
        row0 = self._t0 is None
        t_out, dth, dv, air = self._intervals(truth)
        temp = self._temperature(t_out, air)
        dth_m, dv_m, sat_g, sat_a = self.errors.apply(dth, dv, temp)
        dt = self.dt
        if row0 and len(t_out):
            rates0 = np.concatenate([dth_m[0], dv_m[0]]) / dt
            dth_m[0] = 0.0
            dv_m[0] = 0.0
        dth_q, dv_q = self._q[0](dth_m), self._q[1](dv_m)
        data = np.hstack([dth_q, dv_q, dth_q / dt, dv_q / dt])
        if row0 and len(t_out):
            data[0, 6:12] = rates0
        imu = pd.DataFrame(data, columns=list(_INCREMENT_COLS),
                           index=pd.Index(t_out, name=INDEX))
        imu["gyro_saturated"] = sat_g
        imu["accel_saturated"] = sat_a
        return imu[list(IMU_COLS)]
