"""`harness bench` stage ``imu``: the IMU emulator alone, with and without the anti-alias
option (harness/sensors/antialias.py), over the bench flight's truth.

``x_real_time`` is the emulator as shipped (options off: tactical, 100 Hz output from the
200 Hz truth); ``x_real_time_antialias`` the same with a 4th-order 40 Hz Butterworth at the
internal rate = the truth rate, ``x_real_time_cic`` with a 3-stage CIC of first null 100 Hz.
"""
from __future__ import annotations

import dataclasses

import numpy as np

IMU_RATE_HZ = 100.0


def _options(spec, kind: str, order: int, cutoff_hz: float):
    return dataclasses.replace(spec, anti_alias_kind=kind, anti_alias_order=order,
                               anti_alias_cutoff_hz=cutoff_hz)


def stage_imu(ctx, repeat: int) -> dict:
    """Time emulate_imu (tactical) on ctx's truth: options off, Butterworth, CIC."""
    from harness.bench import IMU_CLASS, _timed
    from harness.sensors.imu import emulate_imu
    from harness.sensors.presets import load_imu_spec

    truth = ctx.truth()
    spec = load_imu_spec(IMU_CLASS)
    specs = {"off": spec, "antialias": _options(spec, "butterworth", 4, 40.0),
             "cic": _options(spec, "cic", 3, 100.0)}
    for s in specs.values():  # warm-up (imports, caches)
        emulate_imu(truth.iloc[:2001], s, np.random.default_rng(1), rate_hz=IMU_RATE_HZ)
    walls = {k: _timed(lambda s=s: emulate_imu(truth, s, np.random.default_rng(1),
                                               rate_hz=IMU_RATE_HZ), repeat)
             for k, s in specs.items()}
    sim = float(truth.index[-1])
    return {"sim_s": sim, "wall_s": walls["off"], "imu": IMU_CLASS, "imu_rate_hz": IMU_RATE_HZ,
            "x_real_time_antialias": round(sim / walls["antialias"], 1),
            "x_real_time_cic": round(sim / walls["cic"], 1)}
