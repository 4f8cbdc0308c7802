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
inverted mode at least 200x). The same figures from the process's CPU time
(``*_cpu``) are given too: on a shared machine the wall clock counts the other processes'
turns, the CPU time only this one's. Registered as the ``fly_speed`` stage of
`harness bench`.
"""
from __future__ import annotations

import statistics
import time

from harness.config import AircraftConfig, Profile
from harness.flight.fly import fly, sim_substeps
from harness.flight.jsbsim_model import INTEGRATORS_HIGH_ORDER, JsbsimAircraft, StartCondition


def jsbsim_alone_s(profile: Profile, aircraft: AircraftConfig, sim_s: float,
                   truth_rate_hz: float) -> tuple[float, float, float]:
    """(wall s, CPU s, internal rate Hz) for JSBSim to fly ``sim_s`` trimmed at the
    integrated mode's internal rate, with nothing read or set between the steps."""
    sub = sim_substeps(truth_rate_hz, profile.settings["sim_substeps"], "integrated")
    dt = 1.0 / (truth_rate_hz * sub)
    jsb = JsbsimAircraft(aircraft.jsbsim_model, dt, INTEGRATORS_HIGH_ORDER)
    st = profile.start
    jsb.initialise(StartCondition(st["lat"], st["lon"], st["alt"] or aircraft.start["alt"],
                                  st["heading"], st["cas"] or aircraft.start["cas"], False))
    run = jsb.fdm.run
    n = int(round(sim_s / dt))
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        run()
    return time.perf_counter() - t0, time.process_time() - c0, 1.0 / dt


def _fly_s(profile, aircraft, rate, mode) -> tuple[float, float, float]:
    """(wall s, CPU s, simulated s) of one flight."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = fly(profile, aircraft, truth_rate_hz=rate, truth_increments=mode)
    return time.perf_counter() - t0, time.process_time() - c0, float(res.truth.index[-1])


def fly_speed(profile: Profile, aircraft: AircraftConfig, truth_rate_hz: float = 200.0,
              repeat: int = 1) -> dict:
    """The three x-real-time figures and their ratio (see the module docstring)."""
    walls: dict[str, list[tuple[float, float]]] = {"integrated": [], "inverted": [],
                                                   "jsbsim": []}
    sim_s, sim_rate = 0.0, 0.0
    for _ in range(repeat):
        w, c, sim_s = _fly_s(profile, aircraft, truth_rate_hz, "integrated")
        walls["integrated"].append((w, c))
        w, c, sim_rate = jsbsim_alone_s(profile, aircraft, sim_s, truth_rate_hz)
        walls["jsbsim"].append((w, c))
        walls["inverted"].append(_fly_s(profile, aircraft, truth_rate_hz, "inverted")[:2])
    out = {"sim_s": sim_s, "wall_s": statistics.median(w for w, _ in walls["integrated"]),
           "profile": profile.name, "aircraft": aircraft.name,
           "truth_rate_hz": truth_rate_hz, "sim_rate_hz": sim_rate}
    for i, tag in ((0, ""), (1, "_cpu")):
        x = {k: sim_s / statistics.median(v[i] for v in vals) for k, vals in walls.items()}
        out.update({f"x_real_time_jsbsim{tag}": round(x["jsbsim"], 1),
                    f"x_real_time_fly_integrated{tag}": round(x["integrated"], 1),
                    f"x_real_time_fly_inverted{tag}": round(x["inverted"], 1),
                    f"ratio_fly_over_jsbsim{tag}": round(x["jsbsim"] / x["integrated"], 3)})
    return out


def bench_stage(ctx, repeat: int) -> dict:
    """`harness bench` stage ``fly_speed``: cruise_1h (the quick profile with --quick) on
    the c172x at a 200 Hz truth rate (a warm-up flight in each mode first: imports and
    the numba kernels of both modes loaded from the cache)."""
    for mode in ("integrated", "inverted"):
        fly(ctx.short, ctx.aircraft, truth_rate_hz=200.0, truth_increments=mode)
    return fly_speed(ctx.profile, ctx.aircraft, 200.0, repeat)
