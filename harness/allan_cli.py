"""``harness allan FILE``: an IMU spec TOML estimated from a static recording.

Overlapping Allan deviation (allantools.oadev, octave-spaced taus) of each gyro and
accelerometer axis's rate samples, then per sensor (the worst of the three axes):
    white noise N (ARW / VRW): sigma(tau) = N / sqrt(tau) on the -1/2 slope, read at the
        shortest tau as N = sigma(tau) sqrt(tau) (IEEE Std 952-1997, annex C)
    bias instability: the Allan floor (the minimum of sigma), which is what the harness's
        ImuSpec calls bias instability (harness.sensors.imu.gm_adev_peak_ratio); its
        correlation time = tau at the floor / 1.8926 (where a Gauss-Markov ADEV peaks)
    rate random walk K: sigma(tau) = K sqrt(tau / 3) on the +1/2 slope, from the longest
        tau when sigma rises there, else 0
Everything a static recording cannot tell (turn-on bias, scale factor, misalignment, range,
quantisation) is copied from ``--base`` (a class or preset). Noise densities assume the
recording's own band: a sensor filtered below its Nyquist rate reads low at short taus.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from harness import conventions as c

GM_PEAK_U = 1.8926  # tau / T at the peak of a Gauss-Markov process's Allan deviation


def register(sub) -> None:
    p = sub.add_parser("allan", help="estimate an IMU spec TOML from a static recording "
                       "(Allan deviation)")
    p.add_argument("inputs", nargs="+", metavar="FILE", help="IMU table (imu.csv/.parquet "
                   "of the import contract) or any log harness process reads")
    p.add_argument("--format", default="auto")
    p.add_argument("--base", default="automotive", help="class or preset for what a static "
                   "recording cannot tell (default automotive)")
    p.add_argument("--name", help="name of the estimated spec (default: the file's stem)")
    p.add_argument("--out", help="spec TOML to write (default <name>_allan.toml)")
    p.set_defaults(func=cmd_allan)


def cmd_allan(args) -> int:
    try:
        imu, where = _read_imu(args)
        name = args.name or Path(args.inputs[0]).stem + "_allan"
        table, info = estimate_spec(imu, args.base, name, where)
        from harness.io import write_toml
        from harness.sensors.presets import spec_from_table

        out = Path(args.out or f"{name}.toml")
        spec_from_table(table, str(out), default_name=name)  # what we write must load back
        write_toml(table, out)
    except ValueError as exc:
        print(f"harness allan: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}: ARW {info['arw_deg_rt_h']:.3g} deg/rt(h), gyro bias instability "
          f"{info['gyro_bi_deg_h']:.3g} deg/h, VRW {info['vrw_m_s_rt_h']:.3g} m/s/rt(h), "
          f"accel bias instability {info['accel_bi_ug']:.3g} ug ({info['duration_s']:.0f} s)")
    return 0


def _read_imu(args):
    from harness.importers import ImportOptions, load_log
    from harness.importers.contract import _imu, _times, read_table

    paths = [Path(p) for p in args.inputs]
    if len(paths) == 1 and paths[0].suffix in (".csv", ".parquet") and \
            paths[0].stem.lower().startswith("imu"):
        df = read_table(paths[0])
        t, _ = _times(df, paths[0])
        return _imu(df, paths[0], t, ImportOptions()), str(paths[0])
    return load_log(paths, args.format).imu, ", ".join(map(str, paths))


def _adev(x: np.ndarray, rate: float):
    import allantools

    taus, ad, _, _ = allantools.oadev(x, rate=rate, data_type="freq", taus="octave")
    return np.asarray(taus), np.asarray(ad)


def _terms(X: np.ndarray, rate: float) -> tuple[float, float, float, float]:
    """(white N, floor B, tau at floor / GM peak, K) worst over the axes."""
    out = []
    for j in range(X.shape[1]):
        taus, ad = _adev(X[:, j], rate)
        n = float(ad[0] * np.sqrt(taus[0]))
        k = int(np.argmin(ad))
        slope = np.log(ad[-1] / ad[-2]) / np.log(taus[-1] / taus[-2]) if len(ad) > 2 else 0.0
        rrw = float(ad[-1] * np.sqrt(3.0 / taus[-1])) if slope > 0.25 else 0.0
        out.append((n, float(ad[k]), float(taus[k] / GM_PEAK_U), rrw))
    a = np.array(out)
    return tuple(float(v) for v in a.max(axis=0))


def estimate_spec(imu, base: str, name: str, where: str) -> tuple[dict, dict]:
    from dataclasses import asdict

    from harness.sensors.presets import load_imu_spec

    t = imu.index.to_numpy(dtype=float)
    if t.size < 1000 or t[-1] - t[0] < 10.0:
        raise ValueError(f"{where}: {t.size} samples over {t[-1] - t[0]:.1f} s; an Allan "
                         "estimate needs a static recording of at least 10 s and 1000 samples")
    rate = 1.0 / float(np.median(np.diff(t)))
    w, f = c.vec(imu, c.RATE_COLS), c.vec(imu, c.SPECIFIC_FORCE_COLS)
    gn, gb, gt, gk = _terms(w, rate)
    an, ab, at, ak = _terms(f, rate)
    b = asdict(load_imu_spec(base))
    table = {"name": name, "grade": "estimated",
             "description": f"Allan-deviation estimate from {where} (base {b['name']})",
             "reference": "harness allan (IEEE Std 952-1997 annex C)",
             "gyro_bias_rad_s": b["gyro_bias_rad_s"], "arw_rad_s_rt_hz": gn,
             "gyro_bias_instability_rad_s": gb, "gyro_bias_corr_time_s": gt,
             "gyro_rrw_rad_s_rt_s": gk, "gyro_scale_factor_ppm": b["gyro_scale_factor"] * 1e6,
             "gyro_misalignment_rad": b["gyro_misalignment_rad"],
             "gyro_g_sensitivity_rad_s_m_s2": b["gyro_g_sensitivity_rad_s_per_m_s2"],
             "gyro_range_rad_s": b["gyro_range_rad_s"], "gyro_quant_rad": b["gyro_quant_rad"],
             "accel_bias_m_s2": b["accel_bias_m_s2"], "vrw_m_s2_rt_hz": an,
             "accel_bias_instability_m_s2": ab, "accel_bias_corr_time_s": at,
             "accel_rrw_m_s2_rt_s": ak, "accel_scale_factor_ppm": b["accel_scale_factor"] * 1e6,
             "accel_misalignment_rad": b["accel_misalignment_rad"],
             "accel_range_m_s2": b["accel_range_m_s2"], "accel_quant_m_s": b["accel_quant_m_s"]}
    info = {"arw_deg_rt_h": np.degrees(gn) * 60.0, "gyro_bi_deg_h": np.degrees(gb) * 3600.0,
            "vrw_m_s_rt_h": an * 60.0, "accel_bi_ug": ab / c.G0_M_S2 * 1e6,
            "duration_s": float(t[-1] - t[0])}
    return table, info
