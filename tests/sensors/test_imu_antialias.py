"""The IMU spec's internal rate and anti-alias filter (harness/sensors/antialias.py).

The emulator takes the truth's exact increments at the truth rate (here 2 kHz, the
internal rate), forms the interval means, filters them, and sums the filtered samples over
each output interval. Expected values come from closed forms, not from the emulator:
- a tone of amplitude A at f has interval means of amplitude A |sinc(f T)| at the output
  rate 1/T (the integral of the sinusoid over the interval, divided by T); above the
  output Nyquist frequency that sequence is the alias at |f - k/T|;
- the filter multiplies it by |H(f)|: for the bilinear Butterworth
  |H|^2 = 1 / (1 + (tan(pi f / f_i) / tan(pi f_c / f_i))^(2N)), for an N-stage CIC of
  length L |H| = |sin(pi f L / f_i) / (L sin(pi f / f_i))|^N (both standard results);
- pure coning of half-angle beta at W with the filter: the transverse rate is scaled by
  |H(W)| (sin beta' = |H| sin beta), the cone-axis rate is not (H(0) = 1), so the output
  is exact coning at beta' plus an extra axial rate W (cos beta - cos beta'): the drift
  relative to the unfiltered chain is that rate plus the change of the strapdown's own
  residual coning error, (|H|^2 - 1) eps(beta) (Savage / Ignagni, tests/nav/test_strapdown.py).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from harness import conventions as c
from harness import frames
from harness.flight.analytic import stationary_truth
from harness.nav.strapdown import integrate
from harness.sensors import antialias
from harness.sensors.imu import emulate_imu
from harness.sensors.presets import load_imu_spec, spec_from_table

F_TRUTH, F_OUT = 2000.0, 100.0
LAT, LON = np.radians(45.0), np.radians(7.0)


def _spec(kind="none", order=0, cutoff_hz=0.0, internal_rate_hz=0.0, base="ideal"):
    return dataclasses.replace(load_imu_spec(base), anti_alias_kind=kind,
                               anti_alias_order=order, anti_alias_cutoff_hz=cutoff_hz,
                               internal_rate_hz=internal_rate_hz)


def _tone_truth(f_hz, amp_rate, amp_acc, duration_s=4.0):
    """Stationary truth at 2 kHz plus a gyro-x tone amp_rate sin(2 pi f t) and an accel-y
    tone amp_acc cos(2 pi f t), with their exact increments over each interval."""
    tr = stationary_truth(LAT, LON, 300.0, duration_s, F_TRUTH)
    t = tr.index.to_numpy()
    w = 2 * np.pi * f_hz
    dth = np.zeros(t.size)
    dv = np.zeros(t.size)
    dth[1:] = amp_rate / w * (np.cos(w * t[:-1]) - np.cos(w * t[1:]))
    dv[1:] = amp_acc / w * (np.sin(w * t[1:]) - np.sin(w * t[:-1]))
    tr[c.DTHETA_COLS[0]] += dth
    tr[c.DV_COLS[1]] += dv
    tr.loc[0.0, c.SPECIFIC_FORCE_COLS[1]] += amp_acc  # the instantaneous value at t = 0
    return tr


def _amplitude(y, t, f_hz):
    """Least-squares amplitude of a sinusoid of frequency f_hz (plus a constant) in y(t)."""
    A = np.column_stack([np.sin(2 * np.pi * f_hz * t), np.cos(2 * np.pi * f_hz * t),
                         np.ones_like(t)])
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    return float(np.hypot(coef[0], coef[1]))


def _butter_mag(f, fc, order, fs):
    return 1.0 / np.sqrt(1.0 + (np.tan(np.pi * f / fs) / np.tan(np.pi * fc / fs)) ** (2 * order))


def _cic_mag(f, L, order, fs):
    return abs(np.sin(np.pi * f * L / fs) / (L * np.sin(np.pi * f / fs))) ** order


@pytest.fixture(scope="module")
def tone():
    return _tone_truth(130.0, 0.02, 0.5)  # 130 Hz: above the 50 Hz Nyquist, alias 30 Hz


CASES = [("butterworth", 4, 40.0, _butter_mag(130.0, 40.0, 4, F_TRUTH)),
         ("cic", 3, 100.0, _cic_mag(130.0, 20, 3, F_TRUTH))]


@pytest.mark.parametrize("kind, order, cutoff, gain", CASES)
def test_tone_above_nyquist_aliases_and_the_filter_attenuates_it(tone, kind, order, cutoff,
                                                                 gain):
    """Without the filter the 130 Hz tone is in the 100 Hz output as a 30 Hz alias of
    amplitude A |sinc(1.3)| = 0.198 A; with it, that times the filter's |H(130 Hz)|.
    The fit skips the first 0.5 s (the filters' transients decay in < 0.1 s) and spans
    105 alias periods, so it is exact to rounding: 1e-3 relative is a generous bound."""
    rng = np.random.default_rng(0)
    plain, _ = emulate_imu(tone, _spec(), rng, rate_hz=F_OUT)
    filt, _ = emulate_imu(tone, _spec(kind, order, cutoff), rng, rate_hz=F_OUT)
    t = plain.index.to_numpy()
    keep = t > 0.5
    sinc = abs(np.sinc(130.0 / F_OUT))  # numpy sinc(x) = sin(pi x) / (pi x)
    for col, amp in ((c.RATE_COLS[0], 0.02), (c.SPECIFIC_FORCE_COLS[1], 0.5)):
        a_plain = _amplitude(plain[col].to_numpy()[keep], t[keep], 30.0)
        a_filt = _amplitude(filt[col].to_numpy()[keep], t[keep], 30.0)
        assert a_plain == pytest.approx(amp * sinc, rel=1e-3), col
        assert a_filt == pytest.approx(amp * sinc * gain, rel=1e-3), col
    # the module's own response function agrees with the closed forms
    h = antialias.response(_spec(kind, order, cutoff), [130.0], F_TRUTH)
    assert abs(h[0]) == pytest.approx(gain, rel=1e-9)


def test_in_band_tone_passes_with_the_filter_phase(tone):
    """A 5 Hz tone through the 4th-order 40 Hz Butterworth: gain |H(5 Hz)| (0.99999...)
    and the delay arg H / (2 pi f) of the filter, in the output."""
    tr = _tone_truth(5.0, 0.02, 0.0)
    spec = _spec("butterworth", 4, 40.0)
    out, _ = emulate_imu(tr, spec, np.random.default_rng(0), rate_hz=F_OUT)
    ref, _ = emulate_imu(tr, _spec(), np.random.default_rng(0), rate_hz=F_OUT)
    t = out.index.to_numpy()
    keep = t > 0.5
    col = c.RATE_COLS[0]
    y, y0 = out[col].to_numpy()[keep], ref[col].to_numpy()[keep]
    h = antialias.response(spec, [5.0], F_TRUTH)[0]
    A = np.column_stack([np.sin(2 * np.pi * 5.0 * t[keep]), np.cos(2 * np.pi * 5.0 * t[keep]),
                         np.ones(keep.sum())])
    z, z0 = (np.linalg.lstsq(A, v, rcond=None)[0] for v in (y, y0))
    # a sin + b cos = |z| sin(w t + arg z) with z = a + i b: the ratio is H(5 Hz)
    ratio = complex(z[0], z[1]) / complex(z0[0], z0[1])
    assert abs(ratio) == pytest.approx(abs(h), rel=1e-4)
    assert np.angle(ratio) == pytest.approx(np.angle(h), abs=1e-4)
    assert np.angle(h) < -0.3  # the 40 Hz filter's lag at 5 Hz: 0.33 rad (10 ms)


def test_options_off_change_nothing(tone):
    """No [anti_alias] table (any internal rate): bit-identical to the plain emulator."""
    a, _ = emulate_imu(tone, _spec(), np.random.default_rng(3), rate_hz=F_OUT)
    b, _ = emulate_imu(tone, _spec(internal_rate_hz=1000.0), np.random.default_rng(3),
                       rate_hz=F_OUT)
    assert a.equals(b)


def test_internal_rate_below_the_truth_rate():
    """Internal rate 1 kHz (two truth steps per internal sample): the filter runs at 1 kHz,
    so |H| is the 1 kHz design's."""
    tr = _tone_truth(130.0, 0.02, 0.0)
    spec = _spec("butterworth", 2, 60.0, internal_rate_hz=1000.0)
    out, _ = emulate_imu(tr, spec, np.random.default_rng(0), rate_hz=F_OUT)
    t = out.index.to_numpy()
    keep = t > 0.5
    a = _amplitude(out[c.RATE_COLS[0]].to_numpy()[keep], t[keep], 30.0)
    expected = 0.02 * abs(np.sinc(1.3)) * _butter_mag(130.0, 60.0, 2, 1000.0)
    assert a == pytest.approx(expected, rel=1e-3)


def _coning_truth(beta, f_cone, duration_s):
    """Stationary truth at 2 kHz with classic coning's body rate added (closed-form
    increments): W (-sin b sin Wt, sin b cos Wt, cos b - 1)."""
    tr = stationary_truth(LAT, LON, 300.0, duration_s, F_TRUTH)
    t = tr.index.to_numpy()
    W, sb = 2 * np.pi * f_cone, np.sin(beta)
    inc = np.zeros((t.size, 3))
    inc[1:, 0] = sb * (np.cos(W * t[1:]) - np.cos(W * t[:-1]))
    inc[1:, 1] = sb * (np.sin(W * t[1:]) - np.sin(W * t[:-1]))
    inc[1:, 2] = W * (np.cos(beta) - 1.0) / F_TRUTH
    for i in range(3):
        tr[c.DTHETA_COLS[i]] += inc[:, i]
    tr.loc[0.0, c.RATE_COLS[1]] += W * sb
    tr.loc[0.0, c.RATE_COLS[2]] += W * (np.cos(beta) - 1.0)
    return tr


def _strapdown_eps(beta, w_cone, h):
    """The two-sample algorithm's residual coning drift (tests/nav/test_strapdown.py::
    _coning_drift_formula; Ignagni 1990, Savage §7.1.1.1)."""
    a2, lam = np.sin(beta) ** 2, w_cone * h
    return (a2 * np.sin(lam / 2) ** 2 * np.sin(lam) / 3 - a2 * (lam - np.sin(lam)) / 2) / h


@pytest.mark.parametrize("kind, order, cutoff", [("butterworth", 2, 50.0), ("cic", 2, 200.0)])
def test_coning_at_a_vibration_frequency_through_the_filter(kind, order, cutoff):
    """Coning at 30 Hz, beta = 5 mrad, 200 Hz output: the filtered chain drifts about the
    cone axis, relative to the unfiltered one, by W (cos b - cos b') + (|H|^2 - 1) eps(b)
    (module docstring). Neglected: the Earth rate's coupling (7e-5 rad/s against W = 188
    rad/s) and the O(beta^2) = 2.5e-5 tilt of the body z axis from the cone axis; the
    periodic part of the error biases the fitted slope over 230 cycles by < 0.1 %: 1 %."""
    beta, f_cone, rate = 5e-3, 30.0, 200.0
    tr = _coning_truth(beta, f_cone, 8.0)
    spec = _spec(kind, order, cutoff)
    runs = []
    for s in (_spec(), spec):
        imu, _ = emulate_imu(tr, s, np.random.default_rng(0), rate_hz=rate)
        C0 = frames.C_en(LAT, LON) @ frames.euler_to_dcm(0.0, 0.0, 0.0)
        r0 = frames.lla_to_ecef(LAT, LON, 300.0)
        runs.append(integrate(imu.index.to_numpy(), c.vec(imu, c.DTHETA_COLS),
                              c.vec(imu, c.DV_COLS), C0, np.zeros(3), r0))
    t = runs[0].t_s
    err = frames.dcm_to_rotvec(np.einsum("nji,njk->nik", runs[0].C_eb, runs[1].C_eb))
    keep = t > 0.3
    slope = np.polyfit(t[keep], err[keep, 2], 1)[0]
    W = 2 * np.pi * f_cone
    H2 = abs(antialias.response(spec, [f_cone], F_TRUTH)[0]) ** 2
    b2 = np.arcsin(np.sqrt(H2) * np.sin(beta))
    expected = W * (np.cos(beta) - np.cos(b2)) + (H2 - 1.0) * _strapdown_eps(beta, W, 1 / rate)
    assert 0.02 < 1.0 - H2 < 0.98  # a real test: the filter takes a fair part of the cone
    assert slope == pytest.approx(expected, rel=0.01), (slope, expected, H2)


def test_anti_alias_table_parses_and_bad_values_are_rejected():
    import tomllib

    from harness.sensors.presets import PRESET_DIR

    with (PRESET_DIR / "tactical.toml").open("rb") as fh:
        table = tomllib.load(fh)
    spec = spec_from_table({**table, "internal_rate_hz": 2000.0,
                            "anti_alias": {"kind": "butterworth", "order": 2,
                                           "cutoff_hz": 80.0}}, "x.toml")
    assert (spec.anti_alias_kind, spec.anti_alias_order, spec.anti_alias_cutoff_hz,
            spec.internal_rate_hz) == ("butterworth", 2, 80.0, 2000.0)
    assert load_imu_spec("tactical").anti_alias_kind == "none"  # off by default
    bad = [({"kind": "bessel", "order": 2, "cutoff_hz": 80.0}, "kind"),
           ({"kind": "cic", "order": 0, "cutoff_hz": 80.0}, "order"),
           ({"kind": "cic", "order": 2, "cutoff_hz": -1.0}, "cutoff_hz"),
           ({"kind": "cic", "order": 2}, "missing"),
           ("cic", "table")]
    for value, word in bad:
        with pytest.raises(ValueError, match=f"x.toml.*{word}"):
            spec_from_table({**table, "anti_alias": value}, "x.toml")


def test_rates_that_do_not_fit_are_rejected(tone):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="internal_rate_hz = 3000"):
        emulate_imu(tone, _spec("cic", 2, 100.0, internal_rate_hz=3000.0), rng, rate_hz=F_OUT)
    with pytest.raises(ValueError, match="internal_rate_hz = 250"):  # not a multiple of 100
        emulate_imu(tone, _spec("cic", 2, 100.0, internal_rate_hz=250.0), rng, rate_hz=F_OUT)
    with pytest.raises(ValueError, match="half the internal rate"):
        emulate_imu(tone, _spec("butterworth", 2, 1500.0), rng, rate_hz=F_OUT)
    with pytest.raises(ValueError, match="divided by an integer >= 2"):
        emulate_imu(tone, _spec("cic", 2, 300.0), rng, rate_hz=F_OUT)
