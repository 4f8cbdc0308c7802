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
from scipy.optimize import minimize_scalar
from scipy.signal import lfilter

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
def gauss_markov(xi: np.ndarray, sigma: float, tau_s: float, dt: float) -> np.ndarray:
    """Stationary first-order GM samples along axis 0 from unit normals ``xi`` (n, k).

    x_0 = sigma xi_0;  x_j = phi x_{j-1} + sigma sqrt(1 - phi^2) xi_j,  phi = exp(-dt / tau)
    (exact discretisation of the continuous GM process; Brown & Hwang, Introduction to
    Random Signals and Applied Kalman Filtering, 4th ed., §2.9 and §3.9).
    """
    phi = np.exp(-dt / tau_s)
    w = xi * (sigma * np.sqrt(1.0 - phi**2))
    w[0] = xi[0] * sigma
    return lfilter([1.0], [1.0, -phi], w, axis=0)


def random_walk(xi: np.ndarray, k_rt_s: float, dt: float) -> np.ndarray:
    """Random walk starting at 0: x_0 = 0, x_j = x_{j-1} + K sqrt(dt) xi_j."""
    steps = xi * (k_rt_s * np.sqrt(dt))
    steps[0] = 0.0
    return np.cumsum(steps, axis=0)


def quantize_with_carry(increments: np.ndarray, quantum: float) -> np.ndarray:
    """Quantize increments (n, k) carrying the residual to the next sample.

    Equivalent to q_j = Q round((x_j + r_{j-1}) / Q), r_j = x_j + r_{j-1} - q_j, written as
    counts c_j = round(S_j / Q) of the running sum S_j, q_j = Q (c_j - c_{j-1}). The sum of
    the output is Q c_n, within Q/2 of the true sum: nothing is lost on average.
    """
    if quantum == 0.0:
        return increments
    counts = np.rint(np.cumsum(increments, axis=0) / quantum).astype(np.int64)
    return np.diff(counts, axis=0, prepend=0) * quantum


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


def _output_intervals(truth: pd.DataFrame, n: int, dt: float, spec):
    """The truth's increments per output interval (:func:`_truth_intervals`), through the
    spec's internal sampling and anti-alias filter when it has one (``[anti_alias]``,
    harness/sensors/antialias.py); row 0 stays the instantaneous rate * dt."""
    t_out, dth, dv = _truth_intervals(truth, n, dt)
    if not antialias.enabled(spec) or len(dth) < 2:
        return t_out, dth, dv
    n_i = antialias.internal_steps(spec, n / dt, n)
    body = slice(1, (len(dth) - 1) * n + 1)
    head = truth.iloc[:1]
    dth[1:] = antialias.filtered_increments(spec, vec(truth, DTHETA_COLS)[body],
                                            vec(head, RATE_COLS)[0], n_i, n, dt / n)
    dv[1:] = antialias.filtered_increments(spec, vec(truth, DV_COLS)[body],
                                           vec(head, SPECIFIC_FORCE_COLS)[0], n_i, n, dt / n)
    return t_out, dth, dv


def _in_run_bias(components, rrw: float, m: int, dt: float, rng) -> np.ndarray:
    """In-run bias (m, 3): sum of the GM components plus the random walk; the unit normals
    are drawn in a fixed order (random walk, then each component) whatever the values."""
    b = random_walk(rng.standard_normal((m, 3)), rrw, dt)
    for sigma, tau in components:
        b = b + gauss_markov(rng.standard_normal((m, 3)), sigma, tau, dt)
    return b


def _bias_increments(inst: ImuInstance, m: int, dt: float, rng):
    """Bias * dt for gyro and accel (m, 3) each: turn-on + in-run GM sum + random walk."""
    b_g = inst.gyro_bias_rad_s + _in_run_bias(inst.gyro_bias_components,
                                              inst.gyro_rrw_rad_s_rt_s, m, dt, rng)
    b_a = inst.accel_bias_m_s2 + _in_run_bias(inst.accel_bias_components,
                                              inst.accel_rrw_m_s2_rt_s, m, dt, rng)
    return b_g * dt, b_a * dt


def _saturate(incr: np.ndarray, limit: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Clip the interval-mean rate at +-limit on each axis; flag rows with any clipped axis."""
    over = np.abs(incr) > limit * dt
    if not over.any():
        return incr, np.zeros(len(incr), dtype=bool)
    return np.where(over, np.sign(incr) * (limit * dt), incr), over.any(axis=1)


def vibration_mean_square(f: np.ndarray, n_window: int) -> np.ndarray:
    """Causal moving variance of the specific force (m, 3) over ``n_window`` samples: the
    vibration power about the moving mean, (m^2/s^4) per axis (1 s windows in the emulator)."""
    n_window = max(int(n_window), 1)
    c1 = np.cumsum(np.vstack([np.zeros((1, 3)), f]), axis=0)
    c2 = np.cumsum(np.vstack([np.zeros((1, 3)), f * f]), axis=0)
    j = np.arange(1, len(f) + 1)
    lo = np.maximum(j - n_window, 0)
    n = (j - lo)[:, None]
    mean = (c1[j] - c1[lo]) / n
    return np.maximum((c2[j] - c2[lo]) / n - mean**2, 0.0)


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
        d_t = d_t + lfilter([1.0 - a], [1.0, -a], air)
    return d_t


def _deterministic_bias(inst: ImuInstance, dv: np.ndarray, dt: float, temp_change):
    """Temperature drift (gyro, accel) and vibration rectification (accel), (m, 3) each."""
    m = len(dv)
    if temp_change is None:
        temp_change = sensor_temperature_change(inst, np.arange(m) * dt)
    b_g = np.asarray(temp_change)[:, None] * inst.gyro_temp_coeff
    b_a = np.asarray(temp_change)[:, None] * inst.accel_temp_coeff
    if np.any(inst.accel_vre):
        b_a = b_a + vibration_mean_square(dv / dt, round(1.0 / dt)) * inst.accel_vre
    return b_g, b_a


def apply_errors(inst: ImuInstance, dth: np.ndarray, dv: np.ndarray, dt: float,
                 rng: np.random.Generator, temp_change_degc: np.ndarray | None = None):
    """Measured increments (m, 3) from true ones over intervals of ``dt`` seconds.

    Returns (dtheta_meas, dv_meas, gyro_saturated, accel_saturated), before quantization.
    The (m, 3) unit-normal blocks are always drawn in the same order (gyro white, accel
    white, then the gyro and the accel in-run bias, see :func:`_in_run_bias`) whatever the
    parameters. ``temp_change_degc`` (m,): the sensor's temperature change since the first
    sample (default: the warm-up alone); temperature drift and vibration rectification
    are deterministic given the instance (no draws).
    """
    xi = rng.standard_normal((2, len(dth), 3))
    bias_g, bias_a = _bias_increments(inst, len(dth), dt, rng)
    det_g, det_a = _deterministic_bias(inst, dv, dt, temp_change_degc)
    dth_m = (dth + dth @ (inst.gyro_matrix - np.eye(3)).T + dv @ inst.g_sensitivity.T
             + bias_g + det_g * dt + xi[0] * (inst.arw_rad_s_rt_hz * np.sqrt(dt)))
    dv_m = (dv + dv @ (inst.accel_matrix - np.eye(3)).T
            + bias_a + det_a * dt + xi[1] * (inst.vrw_m_s2_rt_hz * np.sqrt(dt)))
    dth_m, sat_g = _saturate(dth_m, inst.gyro_range_rad_s, dt)
    dv_m, sat_a = _saturate(dv_m, inst.accel_range_m_s2, dt)
    return dth_m, dv_m, sat_g, sat_a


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
    output interval are dropped.
    """
    n, dt = _decimation(truth, rate_hz)
    draw_rng, noise_rng = rng.spawn(2)
    inst = (spec_or_instance if isinstance(spec_or_instance, ImuInstance)
            else draw(load_imu_spec(spec_or_instance), draw_rng))
    t_out, dth, dv = _output_intervals(truth, n, dt, inst.spec)
    air = (truth[AIR_TEMP_COL].to_numpy(dtype=float)[: (len(dth) - 1) * n + 1 : n]
           if AIR_TEMP_COL in truth.columns else None)
    t_rel = np.asarray(t_out, dtype=float) - float(t_out[0])
    temp_change = sensor_temperature_change(inst, t_rel, air)
    dth_m, dv_m, sat_g, sat_a = apply_errors(inst, dth, dv, dt, noise_rng, temp_change)
    rates0 = np.concatenate([dth_m[0], dv_m[0]]) / dt
    dth_m[0] = 0.0
    dv_m[0] = 0.0
    dth_q = quantize_with_carry(dth_m, inst.gyro_quant_rad)
    dv_q = quantize_with_carry(dv_m, inst.accel_quant_m_s)
    data = np.hstack([dth_q, dv_q, dth_q / dt, dv_q / dt])
    data[0, 6:12] = rates0
    imu = pd.DataFrame(data, columns=list(_INCREMENT_COLS),
                       index=pd.Index(np.asarray(t_out, dtype=float), name=INDEX))
    imu["gyro_saturated"] = sat_g
    imu["accel_saturated"] = sat_a
    return imu[list(IMU_COLS)], inst
