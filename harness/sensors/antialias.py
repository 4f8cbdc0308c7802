"""The IMU's internal sampling and anti-alias (decimation) filter, an option of the spec.

A MEMS IMU samples its sensing elements at an internal rate f_i well above its output
rate f_o, low-pass filters there and then forms each output increment from the filtered
internal samples. Emulated here on the truth's increments (which are the exact integrals
of the body rate and specific force at the mount, vibration included, over each truth
interval; harness/flight/truth.py):

    x_j = (sum of the truth increments over internal interval j) / h     (h = 1 / f_i)
    y   = H(z) x                                       (the filter, at f_i, per axis)
    dtheta_k (dv_k) = h * sum of y_j over output interval k    (R = f_i / f_o samples)

x_j is the interval mean (an integrating converter); without a filter (H = 1) the output
is the truth's integral over the output interval, exactly as without the option. So the
filter's whole effect on a tone of frequency f is H(exp(2 pi i f / f_i)): the ratio of the
filtered to the unfiltered output, aliased or not, is |H| (the two integrations are common
to both). The integration over the output interval itself is a sinc (sin(pi f T)/(pi f T),
T = 1 / f_o) that alone does not stop a tone above f_o / 2 from aliasing.

Filters (``[anti_alias]`` in the IMU spec TOML; ``kind``, ``order``, ``cutoff_hz``):
- "butterworth": digital Butterworth of the given order designed at f_i by the bilinear
  transform with pre-warping (scipy.signal.butter, second-order sections), so
  |H(f)|^2 = 1 / (1 + (tan(pi f / f_i) / tan(pi f_c / f_i))^(2 N)) exactly;
- "cic": an N-stage cascaded integrator-comb, i.e. N moving averages of L = f_i / f_c
  samples (``cutoff_hz`` is its first null, f_i / L): H(f) = [sin(pi f L / f_i) /
  (L sin(pi f / f_i))]^N exp(-i pi f N (L - 1) / f_i) (Hogenauer 1981).
Both start in their steady state for the first sample (no start-up transient). The
filter's delay (phase lag) is part of the model, as it is of a real IMU's output.
"""
from __future__ import annotations

import math

import numpy as np
# scipy.signal is imported where a filter is designed or run (about 0.5 s of CPU at
# import: most IMU classes have no anti-alias filter, and the live stream's start waits)

KINDS = ("butterworth", "cic")
_TABLE_KEYS = ("kind", "order", "cutoff_hz")
MAX_ORDER = 8


def parse_anti_alias(table, where: str) -> dict:
    """The ``[anti_alias]`` table -> ImuSpec fields; ValueError naming file, key and range."""
    if not isinstance(table, dict):
        raise ValueError(f"{where}: 'anti_alias' must be a table [anti_alias] with keys "
                         f"{list(_TABLE_KEYS)}, got {table!r}")
    unknown = sorted(set(table) - set(_TABLE_KEYS))
    missing = [k for k in _TABLE_KEYS if k not in table]
    if unknown or missing:
        raise ValueError(f"{where}: [anti_alias] needs exactly the keys {list(_TABLE_KEYS)}"
                         f" (unknown {unknown}, missing {missing})")
    kind, order, cutoff = table["kind"], table["order"], table["cutoff_hz"]
    if kind not in KINDS:
        raise ValueError(f"{where}: [anti_alias] kind = {kind!r}; allowed: {list(KINDS)}")
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= MAX_ORDER:
        raise ValueError(f"{where}: [anti_alias] order = {order!r}; expected an integer "
                         f"from 1 to {MAX_ORDER}")
    if (isinstance(cutoff, bool) or not isinstance(cutoff, (int, float))
            or not math.isfinite(cutoff) or cutoff <= 0.0):
        raise ValueError(f"{where}: [anti_alias] cutoff_hz = {cutoff!r}; expected a "
                         f"positive finite frequency (Hz) below half the internal rate")
    return {"anti_alias_kind": kind, "anti_alias_order": int(order),
            "anti_alias_cutoff_hz": float(cutoff)}


def enabled(spec) -> bool:
    """True when the spec has an anti-alias filter."""
    return getattr(spec, "anti_alias_kind", "none") in KINDS


def internal_steps(spec, truth_rate_hz: float, n_out: int) -> int:
    """Truth epochs per internal sample (the internal rate 0 means the truth rate).

    The internal rate must divide the truth rate and be a multiple of the output rate
    (``n_out`` truth epochs per output sample)."""
    f_i = spec.internal_rate_hz or truth_rate_hz
    out_hz = truth_rate_hz / n_out
    ratio = truth_rate_hz / f_i
    n_i = int(round(ratio))
    if n_i < 1 or abs(ratio - n_i) > 1e-6 * n_i or n_out % n_i:
        raise ValueError(
            f"{spec.source or spec.name}: internal_rate_hz = {spec.internal_rate_hz!r} must "
            f"be the truth rate {truth_rate_hz:.6g} Hz divided by an integer and a multiple "
            f"of the output rate {out_hz:.6g} Hz (fly the truth at a higher rate, e.g. "
            f"truth_rate = 1000 Hz, for a higher internal rate)")
    return n_i


def _cic_length(spec, f_i: float) -> int:
    ratio = f_i / spec.anti_alias_cutoff_hz
    L = int(round(ratio))
    if L < 2 or abs(ratio - L) > 1e-6 * L:
        raise ValueError(f"{spec.source or spec.name}: [anti_alias] cutoff_hz = "
                         f"{spec.anti_alias_cutoff_hz!r}: a CIC's first null must be the "
                         f"internal rate {f_i:.6g} Hz divided by an integer >= 2")
    return L


def _butter_sos(spec, f_i: float) -> np.ndarray:
    if not spec.anti_alias_cutoff_hz < 0.5 * f_i:
        raise ValueError(f"{spec.source or spec.name}: [anti_alias] cutoff_hz = "
                         f"{spec.anti_alias_cutoff_hz!r} must be below half the internal "
                         f"rate ({0.5 * f_i:.6g} Hz)")
    from scipy.signal import butter

    return butter(spec.anti_alias_order, spec.anti_alias_cutoff_hz, btype="low", fs=f_i,
                  output="sos")


def response(spec, f_hz, internal_rate_hz: float) -> np.ndarray:
    """Complex gain H of the spec's filter at frequencies ``f_hz`` (internal rate f_i),
    from the closed forms of the module docstring (1 without a filter)."""
    f = np.asarray(f_hz, dtype=float)
    if not enabled(spec):
        return np.ones_like(f, dtype=complex)
    x = np.pi * f / internal_rate_hz
    if spec.anti_alias_kind == "butterworth":
        from scipy.signal import sosfreqz

        _, h = sosfreqz(_butter_sos(spec, internal_rate_hz), worN=2.0 * x)
        return h
    L = _cic_length(spec, internal_rate_hz)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.where(np.abs(np.sin(x)) > 1e-15, np.sin(L * x) / (L * np.sin(x)), 1.0)
    N = spec.anti_alias_order
    return d**N * np.exp(-1j * x * N * (L - 1))


class FilterState:
    """The spec's filter along time with its state carried between calls: feeding
    consecutive blocks of internal-rate samples gives the output of one call on all of them
    (a live run feeds the truth in chunks). Starts in the steady state of ``x0`` (3,)."""

    def __init__(self, spec, x0: np.ndarray, internal_rate_hz: float):
        x0 = np.asarray(x0, float)
        self.kind = spec.anti_alias_kind
        from scipy.signal import lfilter_zi, sosfilt_zi

        if self.kind == "butterworth":
            self.sos = _butter_sos(spec, internal_rate_hz)
            self.zi = [sosfilt_zi(self.sos)[:, :, None] * x0[None, None, :]]
        else:
            L = _cic_length(spec, internal_rate_hz)
            self.b = np.full(L, 1.0 / L)
            zi0 = lfilter_zi(self.b, [1.0])[:, None] * x0[None, :]
            self.zi = [zi0.copy() for _ in range(spec.anti_alias_order)]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter the internal-rate samples ``x`` (M, 3) that follow the previous call's."""
        from scipy.signal import lfilter, sosfilt

        if self.kind == "butterworth":
            y, self.zi[0] = sosfilt(self.sos, x, axis=0, zi=self.zi[0])
            return y
        y = x
        for i, zi in enumerate(self.zi):  # N cascaded moving averages of length L
            y, self.zi[i] = lfilter(self.b, [1.0], y, axis=0, zi=zi)
        return y


def apply_filter(spec, x: np.ndarray, x0: np.ndarray, internal_rate_hz: float) -> np.ndarray:
    """Filter the internal-rate samples ``x`` (M, 3) along time, starting in the steady
    state of the value ``x0`` (3,) (the truth's rate or specific force at the start)."""
    return FilterState(spec, x0, internal_rate_hz)(x)


def filtered_increments(spec, inc: np.ndarray, state: FilterState, n_i: int, n_out: int,
                        truth_dt: float) -> np.ndarray:
    """Output increments (m, 3) from the truth increments ``inc`` (m n_out, 3) of complete
    output intervals: internal means, the filter (``state``, carried), the sums per output
    interval (module docstring)."""
    h = n_i * truth_dt
    x = inc.reshape(-1, n_i, 3).sum(axis=1) / h
    y = state(x)
    return y.reshape(-1, n_out // n_i, 3).sum(axis=1) * h
