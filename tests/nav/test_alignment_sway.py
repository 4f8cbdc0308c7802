"""Ground alignment of an airframe parked in turbulence keeps what it learned (issue 12,
item 6): after the stationary fine alignment the heading error is within 1.5x the
theoretical gyrocompass sigma (RMS over seeds) and within 3 sigma of the filter's own
covariance (each seed), for every class that can gyrocompass.

Theory (Groves 2nd ed. 14.4.1; Titterton & Weston 10.2; Savage 2000, 6.1): at rest the
heading error shows as an east tilt rate, psi_dot_E = W_ie cos L psi + b_E + ARW noise,
and the fine alignment sees that tilt rate in the horizontal specific force (g psi_E).
Over a fine-alignment time T_f the rate is known to
    sigma_rate^2 = sigma_b^2 + ARW^2 / T_f + 12 VRW^2 / (g^2 T_f^3)
(the bias is indistinguishable from the heading; the angle random walk averaged over T_f;
the slope of a straight-line fit to the tilt g^-1 f_h, whose white noise has the PSD
(VRW / g)^2: sigma_slope^2 = 12 (VRW / g)^2 / T^3), so that
    sigma_psi = sigma_rate / (W_ie cos L)
with sigma_b the 1-sigma of the bias the emulator draws (turn-on and in-run Gauss-Markov
together: presets.bias_model(spec).p0_var). T_f = align_s - coarse_align_s: in
turbulence the coarse gyrocompass's mean rate holds the airframe's mean tilt rate (~0.1
deg of heading for a navigation-grade class; the coarse sigma is widened to cover it), so
what the heading can reach is what the fine stage's data allow. The rigid model's 2 cm/s
ZUPT noise threw the fine alignment's signal away (at 1 Hz it resolves a tilt rate of
only ~6e-8 rad/s in 240 s, 0.07 deg of heading); the 'sway' model (the default) takes the
ZUPT noise from the record's own sway (~0.1 mm/s here).

The seeds' RMS of N errors that scatter with the theoretical sigma is chi-distributed:
P(RMS > 1.5 sigma) = P(chi2_N > 2.25 N), 0.1% for N = 20 (the slow test), 4% for N = 6
(the CI test; the seeds are fixed, so the outcome is too). Measured (moderate
turbulence): 300 s, 20 seeds: nautical 0.96x, hg9900 1.04x, aircraft 1.10x,
intermediate 1.29x the theory; 120 s, 6 seeds: nautical 0.92x.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest

from analysis.scoring import nav_errors
from harness import earth
from harness.config import load_aircraft, load_profile
from harness.flight.fly import fly
from harness.nav.filter import FilterOptions
from harness.nav.navigate import navigate
from harness.pipeline import emulate_sensors
from harness.sensors.gnss_config import GnssConfig
from harness.sensors.presets import bias_model, load_imu_spec

AC = load_aircraft("c172x")
LAT_DEG = 45.3627  # ground_align_takeoff's runway
GYROCOMPASS_CLASSES = ["nautical", "hg9900", "aircraft", "intermediate"]
PROFILE = """name = "ground_hold_turbulence"
description = "ground_align_takeoff's parked phase, in moderate turbulence"
aircraft = "c172x"
[settings]
seed = {env_seed}
[start]
mode = "runway"
lat_deg = {lat}
lon_deg = 5.3294
alt_m = 400
heading_deg = 90
[environment]
turbulence = "moderate"
[[maneuver]]
type = "hold_ground"
duration_s = {hold_s}
"""


@lru_cache(maxsize=None)
def parked(tmp_dir: str, env_seed: int, hold_s: float):
    """The parked airframe in turbulence, flown once per (seed, length) and session (the
    inverted truth mode: the increments solved from the 200 Hz truth, fast)."""
    path = f"{tmp_dir}/hold_{env_seed}_{hold_s:.0f}.toml"
    with open(path, "w") as fh:
        fh.write(PROFILE.format(env_seed=env_seed, lat=LAT_DEG, hold_s=hold_s))
    return fly(load_profile(path), AC, truth_increments="inverted").truth


@pytest.fixture(scope="session")
def flights(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("parked"))
    return lambda env_seed, hold_s: parked(d, env_seed, hold_s)


def theoretical_sigma_rad(spec, fine_s: float) -> float:
    """sigma_psi = sqrt(sigma_b^2 + ARW^2 / T_f + 12 VRW^2 / (g^2 T_f^3)) / (W_ie cos L)
    (module docstring)."""
    lat = math.radians(LAT_DEG)
    s_b2 = bias_model(spec, "gyro").p0_var
    g = float(earth.normal_gravity(lat))
    s2 = (s_b2 + spec.arw_rad_s_rt_hz**2 / fine_s
          + 12.0 * spec.vrw_m_s2_rt_hz**2 / (g**2 * fine_s**3))
    return math.sqrt(s2) / (earth.OMEGA_IE_RAD_S * math.cos(lat))


def heading_after_alignment(truth, imu: str, seed: int, align_s: float, **kw):
    """(heading error, the filter's sigma) at the end of the stationary time, rad."""
    s = emulate_sensors(truth, AC, imu, GnssConfig(), seed, 100.0)
    res = navigate("loose", truth, s, AC, init="ground",
                   options=FilterOptions(align_s=align_s, **kw))
    assert res.info["alignment"]["gyrocompassed"]
    e = nav_errors(res.nav, truth)
    t_end = align_s - 1.0
    i = min(np.searchsorted(e.index, t_end), len(e) - 1)
    j = min(np.searchsorted(res.sigma.index, t_end), len(res.sigma) - 1)
    return float(e.psi_d_rad.iloc[i]), float(res.sigma.sigma_psi_d_rad.iloc[j])


def _check(flights, imu, cases, align_s):
    spec = load_imu_spec(imu)
    sigma_th = theoretical_sigma_rad(spec, align_s - FilterOptions().coarse_align_s)
    errs, beyond = [], []
    for env_seed, seed in cases:
        tr = flights(env_seed, align_s + 5.0)
        err, sig = heading_after_alignment(tr, imu, seed, align_s)
        if abs(err) >= 3.0 * sig:
            beyond.append((env_seed, seed, math.degrees(err), math.degrees(sig)))
        errs.append(err)
    # a consistent filter leaves |err| > 3 sigma with probability 0.27% per seed: for 20
    # seeds two or more such seeds have probability 0.14%, for 6 seeds one has 1.6%
    assert len(beyond) <= (1 if len(cases) >= 20 else 0), (imu, beyond)
    rms = math.sqrt(float(np.mean(np.square(errs))))
    assert rms < 1.5 * sigma_th, (imu, math.degrees(rms), math.degrees(sigma_th))
    return rms / sigma_th


@pytest.mark.parametrize("imu", ["nautical", "hg9900"])
def test_short_alignment_in_turbulence_reaches_the_gyrocompass_limit(flights, imu):
    """120 s parked (60 s coarse, 60 s fine), 6 seeds (see the module docstring)."""
    _check(flights, imu, [(1, s) for s in range(1, 7)], 120.0)


def test_sway_model_derives_a_zupt_noise_from_the_record(flights):
    """The parked airframe's IMU point barely moves (rocking of a few millidegrees): the
    derived ZUPT noise is far below the rigid model's 2 cm/s and still covers the truth's
    motion, here its 1 s mean velocity from the truth's positions (the 1 Hz ZUPT's time
    scale). Not from the truth's velocity column: JSBSim's gear contact makes it alternate
    sign every 200 Hz sample (+-2.4 mm/s in moderate turbulence, +-0.5 mm/s calm), a
    Nyquist-rate oscillation that the position does not show and a 100 Hz IMU's
    increments average out."""
    tr = flights(1, 125.0)
    s = emulate_sensors(tr, AC, "hg9900", GnssConfig(), 1, 100.0)
    res = navigate("loose", tr, s, AC, init="ground", options=FilterOptions(align_s=120.0))
    sig = res.info["alignment"]["zupt_sigma_m_s"]
    seg = tr[(tr.index >= 10.0) & (tr.index <= 60.0)]
    k = int(round(1.0 / (seg.index[1] - seg.index[0])))
    r = seg[["pos_e_x_m", "pos_e_y_m", "pos_e_z_m"]].to_numpy()[::k]
    v_1s = float(np.max(np.abs(np.diff(r, axis=0))))  # m over 1 s
    assert v_1s < sig < 1e-3, (v_1s, sig)


@pytest.mark.slow
@pytest.mark.parametrize("imu", GYROCOMPASS_CLASSES)
def test_300s_alignment_in_turbulence_20_seeds(flights, imu):
    """ground_align_takeoff's 300 s on the runway, moderate turbulence: 20 sensor seeds
    (distinct: the heading error is mostly the drawn sensor's, so the seeds must be
    independent draws) over 4 turbulence seeds."""
    _check(flights, imu, [(1 + (s - 1) % 4, s) for s in range(1, 21)], 300.0)


@pytest.mark.parametrize("amp_m_s", [0.0, 0.005])
def test_sway_velocity_sigma_reads_a_known_sway(amp_m_s):
    """A body at rest plus a 2 Hz fore-aft sway of velocity amplitude A (RMS A / sqrt 2),
    tactical noise: the estimate is sqrt(A^2 / 2 + floor^2). The sensor-noise part
    removed, VRW^2 T / 12 = (0.45 mm/s)^2 here, is known to its sampling spread over 30
    windows (~25% of it, i.e. < 0.1 mm/s of sway): tolerance 5% of A / sqrt 2, and for
    A = 0 the estimate stays below the size of the removed noise term."""
    from harness import conventions as c
    from harness.flight.analytic import stationary_truth
    from harness.nav.alignment import REST_VELOCITY_FLOOR_M_S, sway_velocity_sigma
    from harness.sensors.imu import emulate_imu
    from harness.sensors.streams import sensor_rngs

    spec = load_imu_spec("tactical")
    tr = stationary_truth(math.radians(LAT_DEG), 0.0, 400.0, 300.0, 100.0)
    t = tr.index.to_numpy()
    v = amp_m_s * np.sin(2 * np.pi * 2.0 * t)
    dv = tr[list(c.DV_COLS)].to_numpy().copy()
    dv[1:, 0] += np.diff(v)
    tr[list(c.DV_COLS)] = dv
    imu, _ = emulate_imu(tr, spec, sensor_rngs(3)["imu"], rate_hz=100.0)
    got = sway_velocity_sigma(imu, spec)
    if amp_m_s:
        expect = math.hypot(amp_m_s / math.sqrt(2), REST_VELOCITY_FLOOR_M_S)
        assert got == pytest.approx(expect, rel=0.05)
    else:
        assert got < spec.vrw_m_s2_rt_hz * math.sqrt(10.0 / 12.0)
