"""Jamming: the J/S windows of ``--gnss-jamming START:DUR:js=JS_DB`` and the effective C/N0.

Interference (K&H §9.3; Betz 2001): a jammer of power J relative to the signal power S lowers
the effective carrier-to-noise density to
    (C/N0)_eff = 1 / (1 / (C/N0) + (J/S) / (Q Rc)),   Rc = 1.023e6 chip/s,
Q the spectral separation coefficient (1 narrowband at the L1 centre, 1.5 band-limited white
noise, 2 matched spectrum).

Pure numpy (no numba), so GnssConfig can validate windows without importing the loops.
"""
from __future__ import annotations

import numpy as np

CHIP_RATE_HZ = 1.023e6
#: default spectral separation coefficient Q of the J/S formula (band-limited white noise)
DEFAULT_JS_Q = 1.5


def effective_cn0_db_hz(cn0_db_hz, js_db, q: float = DEFAULT_JS_Q, chip_rate_hz=CHIP_RATE_HZ):
    """(C/N0)_eff = 1 / (1 / (C/N0) + (J/S) / (Q Rc)), all in dB at the interface."""
    inv = 10.0 ** (-np.asarray(cn0_db_hz, float) / 10.0)
    inv = inv + 10.0 ** (np.asarray(js_db, float) / 10.0) / (q * chip_rate_hz)
    return -10.0 * np.log10(inv)


def apply_js(cn0_db_hz: np.ndarray, t_s: np.ndarray, windows, q: float = DEFAULT_JS_Q):
    """Lower C/N0 (N, S) at times ``t_s`` (N,) by the J/S windows (start_s, dur_s, js_db);
    overlapping jammers add their powers."""
    js_lin = np.zeros(np.shape(t_s))
    for start, dur, js in windows:
        js_lin = js_lin + 10.0 ** (js / 10.0) * ((t_s >= start) & (t_s < start + dur))
    on = js_lin > 0.0
    if not np.any(on):
        return cn0_db_hz
    # only the jammed rows go through the formula (a row without a jammer keeps its value
    # exactly, not the dB round trip: the same whichever rows are computed together)
    out = np.array(cn0_db_hz, dtype=float, copy=True)
    inv = 10.0 ** (-out[on] / 10.0) + (js_lin[on] / (q * CHIP_RATE_HZ))[:, None]
    out[on] = -10.0 * np.log10(inv)
    return out


def check_js_windows(windows) -> tuple[tuple[float, float, float], ...]:
    """Validate J/S windows (start_s >= 0, duration_s > 0, J/S in -50..120 dB)."""
    out = []
    for w in windows:
        vals = tuple(float(x) for x in w)
        if (len(vals) != 3 or not all(np.isfinite(vals)) or vals[0] < 0 or vals[1] <= 0
                or not -50.0 <= vals[2] <= 120.0):
            raise ValueError(f"GnssConfig.jamming_js: {w!r} must be (start_s, duration_s, "
                             "js_db) with start >= 0, duration > 0 and J/S in -50..120 dB")
        out.append(vals)
    return tuple(out)


def parse_jamming_windows(texts) -> tuple[tuple, tuple]:
    """Split ``--gnss-jamming`` values into (drop windows, J/S windows).

    ``START:DUR:DROP_DB`` lowers C/N0 by DROP_DB (the original meaning);
    ``START:DUR:js=JS_DB`` is a jammer at J/S = JS_DB dB through the effective C/N0 formula.
    """
    from harness.sensors.gnss_config import parse_jamming

    drops, js = [], []
    for text in texts:
        parts = str(text).split(":")
        if len(parts) == 3 and parts[2].strip().lower().startswith("js="):
            try:
                vals = (float(parts[0]), float(parts[1]), float(parts[2].split("=", 1)[1]))
                js.append(check_js_windows([vals])[0])
            except ValueError:
                raise ValueError(f"--gnss-jamming {text!r}: expected START_S:DURATION_S:js=JS_DB"
                                 " with START_S >= 0, DURATION_S > 0, JS_DB in -50..120, "
                                 "e.g. 300:60:js=40") from None
        else:
            drops.append(parse_jamming(text))
    return tuple(drops), tuple(js)
