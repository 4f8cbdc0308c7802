"""How fast the truth is flown: JSBSim alone against `fly`, for issue 14's speed figures.

``fly_speed(profile, aircraft, truth_rate_hz, repeat)`` measures, in one process and
interleaved (so a shared machine slows all three alike):

    jsbsim      JSBSim alone at the integrated mode's internal rate (trimmed, controls fixed,
                nothing read): the floor the harness cannot beat;
    integrated  `fly` in the default mode (JSBSim at that rate + autopilot + the rates read
                every step + the truth with integrated increments);
    inverted    `fly --truth-increments inverted` (JSBSim at the truth rate, increments
                solved from the samples).

It returns the x real time (simulated seconds / wall seconds, median of ``repeat``) of each
and ``ratio_fly_over_jsbsim`` = x(jsbsim) / x(integrated) (issue 14: at most 1.3; the
inverted mode at least 200x). Registered as the ``fly_speed`` stage of `harness bench`.
"""
from __future__ import annotations

import statistics
import time

from harness.config import AircraftConfig, Profile
from harness.flight.fly import fly, sim_substeps
from harness.flight.jsbsim_model import INTEGRATORS_HIGH_ORDER, JsbsimAircraft, StartCondition


def jsbsim_alone_wall_s(profile: Profile, aircraft: AircraftConfig, sim_s: float,
                        truth_rate_hz: float) -> tuple[float, float]:
    """(wall seconds, internal rate Hz) for JSBSim to fly ``sim_s`` trimmed at the
    integrated mode's internal rate, with nothing read or set between the steps."""
    sub = sim_substeps(truth_rate_hz, profile.settings["sim_substeps"], "integrated")
    dt = 1.0 / (truth_rate_hz * sub)
    jsb = JsbsimAircraft(aircraft.jsbsim_model, dt, INTEGRATORS_HIGH_ORDER)
    st = profile.start
    jsb.initialise(StartCondition(st["lat"], st["lon"], st["alt"] or aircraft.start["alt"],
                                  st["heading"], st["cas"] or aircraft.start["cas"], False))
    run = jsb.fdm.run
    n = int(round(sim_s / dt))
    t0 = time.perf_counter()
    for _ in range(n):
        run()
    return time.perf_counter() - t0, 1.0 / dt


def _fly_wall(profile, aircraft, rate, mode) -> tuple[float, float]:
    t0 = time.perf_counter()
    res = fly(profile, aircraft, truth_rate_hz=rate, truth_increments=mode)
    return time.perf_counter() - t0, float(res.truth.index[-1])


def fly_speed(profile: Profile, aircraft: AircraftConfig, truth_rate_hz: float = 200.0,
              repeat: int = 1) -> dict:
    """The three x-real-time figures and their ratio (see the module docstring)."""
    walls: dict[str, list[float]] = {"integrated": [], "inverted": [], "jsbsim": []}
    sim_s, sim_rate = 0.0, 0.0
    for _ in range(repeat):
        w, sim_s = _fly_wall(profile, aircraft, truth_rate_hz, "integrated")
        walls["integrated"].append(w)
        w, sim_rate = jsbsim_alone_wall_s(profile, aircraft, sim_s, truth_rate_hz)
        walls["jsbsim"].append(w)
        walls["inverted"].append(_fly_wall(profile, aircraft, truth_rate_hz, "inverted")[0])
    x = {k: sim_s / statistics.median(v) for k, v in walls.items()}
    return {"sim_s": sim_s, "wall_s": statistics.median(walls["integrated"]),
            "profile": profile.name, "aircraft": aircraft.name,
            "truth_rate_hz": truth_rate_hz, "sim_rate_hz": sim_rate,
            "x_real_time_jsbsim": round(x["jsbsim"], 1),
            "x_real_time_fly_integrated": round(x["integrated"], 1),
            "x_real_time_fly_inverted": round(x["inverted"], 1),
            "ratio_fly_over_jsbsim": round(x["jsbsim"] / x["integrated"], 3)}


def bench_stage(ctx, repeat: int) -> dict:
    """`harness bench` stage ``fly_speed``: cruise_1h (the quick profile with --quick) on
    the c172x at a 200 Hz truth rate (one warm-up flight first: imports, numba cache)."""
    fly(ctx.short, ctx.aircraft, truth_rate_hz=200.0)
    return fly_speed(ctx.profile, ctx.aircraft, 200.0, repeat)
