"""Short reference runs of every scheme and the hashes of their outputs.

Run as a script (``.venv/bin/python tests/nav/reference_outputs.py``) to print the hashes;
tests/nav/test_reference_outputs.py asserts them. The expected values there were computed
from the code before the Coupling refactor (branch point b5cff46), so a refactor that
changes any number of nav, sigma, innovations or states output fails the test.

What the navigation code reads from outside harness/nav is frozen, so that later changes
of the emulators, presets or flight code (which legitimately change the numbers) do not
touch this test: the sensor inputs (IMU, fixes, raw measurements, the IMU class spec and
the GNSS config as emulated at b5cff46, and the first truth rows) are stored in
tests/nav/data/reference/ (``--freeze`` rewrites them), and the two model functions the
filter imports from the sensor side, ``imu_noise``'s bias PSD and the P0 bias sigma
(``bias_model``), are pinned to their b5cff46 definitions during the runs, and so is the
process noise for the unmodelled IMU errors (``filter._dynamic_q``: the model that
replaced its gain of 7 is a new model, not a refactor).

The runs: level_short (60 s cruise, calm air) with the tactical IMU for free, loose (15 and
21 states, truth and gnss init), tight; and a short ground-hold-then-takeoff profile with
the automotive IMU (cannot gyrocompass: heading reset from the GNSS track) and loose / tight
``init="ground"`` (ZUPT fine alignment, clock initialisation).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
import tempfile
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace

import numba
import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
from flight_cache import flown  # noqa: E402

from harness.config import load_aircraft  # noqa: E402
from harness.nav import filter as nav_filter  # noqa: E402
from harness.nav.filter import FilterOptions  # noqa: E402
from harness.nav.navigate import navigate  # noqa: E402
from harness.pipeline import SensorOutputs, emulate_sensors  # noqa: E402
from harness.sensors.gnss_config import GnssConfig  # noqa: E402
from harness.sensors.presets import ImuSpec  # noqa: E402

DATA = Path(__file__).parent / "data" / "reference"
#: the Gauss-Markov Allan-deviation peak ratio of b5cff46 (harness.sensors.imu)
GM_PEAK_RATIO_B5CFF46 = 0.6173642831444414

GROUND_PROFILE = """name = "ground_short"
description = "test: 80 s parked, takeoff, climb"
aircraft = "c172x"
[start]
mode = "runway"
lat_deg = 45.0
lon_deg = 6.0
alt_m = 300
heading_deg = 45
[[maneuver]]
type = "hold_ground"
duration_s = 80
[[maneuver]]
type = "takeoff"
climb_to_agl_m = 100
[[maneuver]]
type = "level"
duration_s = 10
"""

#: the integrity of b5cff46 (hard chi-square gate, inflation after 10 rejected epochs) and
#: its ground alignment (fixed ZUPT noise, no rocking term in the coarse heading sigma)
B5 = {"robust": "none", "max_rejected_run": 10, "align_model": "rigid",
      "heading_reset_tilt": "levelling"}

#: (name, profile, imu, scheme, init, FilterOptions kwargs)
CASES = (
    ("free", "level_short", "tactical", "free", "truth", B5),
    ("loose", "level_short", "tactical", "loose", "truth", B5),
    ("loose21_gnss", "level_short", "tactical", "loose", "gnss", {"scale_factors": True, **B5}),
    ("tight", "level_short", "tactical", "tight", "truth", B5),
    ("tight_nodoppler", "level_short", "tactical", "tight", "truth", {"use_doppler": False, **B5}),
    ("loose_ground", "ground", "automotive", "loose", "ground", {"align_s": 75.0, **B5}),
    ("tight_ground", "ground", "automotive", "tight", "ground", {"align_s": 75.0, **B5}),
)


@lru_cache(maxsize=None)
def _truth(profile: str):
    if profile == "ground":
        d = Path(tempfile.mkdtemp(prefix="ground_short_"))
        (d / "ground_short.toml").write_text(GROUND_PROFILE)
        return flown(str(d / "ground_short.toml"), "c172x").truth
    return flown(profile, "c172x").truth


def digest(df: pd.DataFrame | None) -> str:
    """sha256 over the column names, the index and every column's values (bytes)."""
    if df is None:
        return "none"
    h = hashlib.sha256()
    h.update(repr(list(df.columns)).encode())
    h.update(np.ascontiguousarray(df.index.to_numpy(dtype=float)).tobytes())
    for col in df.columns:
        v = df[col]
        if isinstance(v.dtype, pd.CategoricalDtype) or v.dtype == object:
            h.update("|".join(map(str, v.astype(str))).encode())
        else:
            h.update(np.ascontiguousarray(v.to_numpy()).tobytes())
    return h.hexdigest()[:16]


def _imu_noise_b5cff46(spec, vrw_extra: float = 0.0, arw_extra: float = 0.0):
    """harness.nav.error_model.imu_noise as of b5cff46 (bias PSD 2 sigma_bi^2 / tau + K^2)."""
    def q_bias(sigma_bi, tau, rrw):
        gm = 2.0 * sigma_bi**2 / tau if (sigma_bi > 0 and math.isfinite(tau) and tau > 0) else 0.0
        return gm + rrw**2
    return (math.hypot(spec.vrw_m_s2_rt_hz, vrw_extra), math.hypot(spec.arw_rad_s_rt_hz, arw_extra),
            q_bias(spec.accel_bias_instability_m_s2, spec.accel_bias_corr_time_s,
                   spec.accel_rrw_m_s2_rt_s),
            q_bias(spec.gyro_bias_instability_rad_s, spec.gyro_bias_corr_time_s,
                   spec.gyro_rrw_rad_s_rt_s))


def _bias_model_b5cff46(spec, sensor: str):
    """The filter's P0 bias sigma as of b5cff46: turn-on bias and the Gauss-Markov sigma
    BI / peak ratio (the later ``presets.bias_model`` maps the spec differently)."""
    if sensor == "accel":
        on, bi = spec.accel_bias_m_s2, spec.accel_bias_instability_m_s2
    else:
        on, bi = spec.gyro_bias_rad_s, spec.gyro_bias_instability_rad_s
    return SimpleNamespace(p0_var=on**2 + (bi / GM_PEAK_RATIO_B5CFF46) ** 2)


def _dynamic_q_b5cff46(Q, ins, k_prev, kd, spec, opts, f_prev):
    """harness.nav.filter._dynamic_q as of b5cff46 (independent per-interval misalignment
    and scale-factor terms times the gain 7; now error_model.UnmodelledTracker)."""
    s_g = 0.0 if opts.scale_factors else spec.gyro_scale_factor
    s_a = 0.0 if opts.scale_factors else spec.accel_scale_factor
    f = np.empty(3)
    _dynamic_q_kernel_b5cff46(Q, ins.t, ins.dth_c, ins.dv_c, ins.C_out[kd], k_prev, kd, 7.0,
                              s_g, spec.gyro_misalignment_rad, s_a,
                              spec.accel_misalignment_rad,
                              f_prev if f_prev is not None else f, f_prev is not None, f)
    return f


@numba.njit(cache=True)
def _dynamic_q_kernel_b5cff46(Q, t, dth_c, dv_c, C, k_prev, kd, g, s_g, m_g, s_a, m_a,
                              f_prev, have_prev, f_out):
    dth, dvs = np.zeros(3), np.zeros(3)
    for k in range(k_prev + 1, kd + 1):
        for j in range(3):
            dth[j] += dth_c[k, j]
            dvs[j] += dv_c[k, j]
    T = t[kd] - t[k_prev]
    for j in range(3):
        f_out[j] = dvs[j] / T
    a2 = dth * dth
    q = s_g**2 * a2 + m_g**2 * (a2.sum() - a2)
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += C[i, k] * q[k] * C[j, k]
            Q[6 + i, 6 + j] += g * acc
    if have_prev:
        df2 = (f_out - f_prev) ** 2
        tot = df2.sum()
        for i in range(3):
            Q[9 + i, 9 + i] += g * (s_a**2 * df2[i] + m_a**2 * (tot - df2[i]))


@contextmanager
def _pinned_models():
    saved = nav_filter.imu_noise, nav_filter.bias_model, nav_filter._dynamic_q
    nav_filter.imu_noise = _imu_noise_b5cff46
    nav_filter.bias_model = _bias_model_b5cff46
    nav_filter._dynamic_q = _dynamic_q_b5cff46
    try:
        yield
    finally:
        nav_filter.imu_noise, nav_filter.bias_model, nav_filter._dynamic_q = saved


def _inputs_key(profile: str, imu: str) -> str:
    return f"{profile}_{imu}"


def freeze() -> None:
    """Write the sensor inputs of every case (run on the b5cff46 emulators)."""
    ac = load_aircraft("c172x")
    for key in sorted({(c[1], c[2]) for c in CASES}):
        profile, imu = key
        truth = _truth(profile)
        s = emulate_sensors(truth, ac, imu, GnssConfig(), 1, 100.0)
        d = DATA / _inputs_key(profile, imu)
        d.mkdir(parents=True, exist_ok=True)
        s.imu.to_parquet(d / "imu.parquet")
        s.gnss.to_parquet(d / "gnss.parquet")
        s.gnss_raw.to_parquet(d / "gnss_raw.parquet")
        truth.iloc[:3].to_parquet(d / "truth_head.parquet")
        spec = {k: v for k, v in dataclasses.asdict(s.imu_spec).items() if k != "source"}
        cfg = dataclasses.asdict(s.gnss_config)
        lever = {"imu_lever_arm_b_m": list(ac.imu_lever_arm_b_m),
                 "gnss_antenna_b_m": list(ac.gnss_antenna_b_m)}
        (d / "config.json").write_text(json.dumps({"imu_spec": spec, "gnss_config": cfg,
                                                   "seed": s.seed, "aircraft": lever},
                                                  indent=1))


@lru_cache(maxsize=None)
def _frozen(profile: str, imu: str):
    import pandas as pd

    d = DATA / _inputs_key(profile, imu)
    cfg = json.loads((d / "config.json").read_text())
    known = {f.name for f in dataclasses.fields(GnssConfig)}  # fields added later: defaults
    gc = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg["gnss_config"].items()
          if k in known}
    known = {f.name for f in dataclasses.fields(ImuSpec)}
    spec = ImuSpec(**{k: v for k, v in cfg["imu_spec"].items() if k in known})
    s = SensorOutputs(imu=pd.read_parquet(d / "imu.parquet"),
                      gnss=pd.read_parquet(d / "gnss.parquet"),
                      gnss_raw=pd.read_parquet(d / "gnss_raw.parquet"), imu_spec=spec,
                      imu_instance=None, gnss_config=GnssConfig(**gc), seed=cfg["seed"])
    ac = SimpleNamespace(**{k: tuple(v) for k, v in cfg["aircraft"].items()})
    return pd.read_parquet(d / "truth_head.parquet"), s, ac


def run_case(name: str):
    _, profile, imu, scheme, init, kw = next(c for c in CASES if c[0] == name)
    truth, s, ac = _frozen(profile, imu)
    with _pinned_models():
        return navigate(scheme, truth, s, ac, init=init, options=FilterOptions(**kw))


#: the innovations columns of the reference code (later columns are not hashed)
INNOVATION_COLS_B5CFF46 = ["t_s", "t_update_s", "kind", "channel", "innovation", "sigma",
                           "ratio", "accepted"]


def case_hashes(name: str) -> dict[str, str]:
    res = run_case(name)
    out = {k: digest(getattr(res, k)) for k in ("nav", "nav_smoothed", "sigma",
                                                 "sigma_smoothed", "states")}
    inn = res.innovations
    out["innovations"] = digest(None if inn is None else inn[INNOVATION_COLS_B5CFF46])
    return out


if __name__ == "__main__":
    if "--freeze" in sys.argv:
        freeze()
    print(json.dumps({name: case_hashes(name) for name, *_ in CASES}, indent=1))
