"""Benchmark: fly cruise_1h and report real-time factors of JSBSim and of `harness fly`.

Prints one JSON line per measurement {"stage", "sim_s", "wall_s", "x_real_time",
"peak_rss_mb"}:
    jsbsim_1khz      JSBSim alone at the integrated mode's internal rate (trimmed, fixed
                     controls, nothing read): the floor the harness cannot beat
    fly_integrated   `fly` in the default mode (JSBSim at that rate + autopilot + reading
                     the rates every step + truth with integrated increments)
    fly_inverted     `fly --truth-increments inverted` (JSBSim at the 200 Hz truth rate)
and "ratio_fly_over_jsbsim" = x_real_time(jsbsim) / x_real_time(fly_integrated) (issue 14
asks for at most 1.3). The median of --repeat runs after one warm-up flight.
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import time

from harness.config import load_aircraft, load_profile
from harness.flight.fly import MIN_INTEGRATED_SIM_RATE_HZ, fly, sim_substeps
from harness.flight.jsbsim_model import INTEGRATORS_HIGH_ORDER, JsbsimAircraft, StartCondition


def _rss_mb() -> float:
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def jsbsim_alone(prof, ac, sim_s: float, truth_rate_hz: float) -> float:
    """Wall seconds for JSBSim to fly ``sim_s`` at the integrated mode's internal rate."""
    sub = sim_substeps(truth_rate_hz, prof.settings["sim_substeps"], "integrated")
    dt = 1.0 / (truth_rate_hz * sub)
    jsb = JsbsimAircraft(ac.jsbsim_model, dt, INTEGRATORS_HIGH_ORDER)
    st = prof.start
    jsb.initialise(StartCondition(st["lat"], st["lon"], st["alt"] or ac.start["alt"],
                                  st["heading"], st["cas"] or ac.start["cas"], False))
    run = jsb.fdm.run
    n = int(round(sim_s / dt))
    t0 = time.perf_counter()
    for _ in range(n):
        run()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="cruise_1h")
    ap.add_argument("--aircraft", default="c172x")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    prof, ac = load_profile(args.profile), load_aircraft(args.aircraft)
    rate = float(prof.settings["truth_rate"])
    fly(load_profile("acceptance"), ac, truth_increments="inverted")  # warm-up
    out = {}
    for stage, fn in (
            ("fly_inverted", lambda: fly(prof, ac, truth_increments="inverted")),
            ("fly_integrated", lambda: fly(prof, ac, truth_increments="integrated")),
            ("jsbsim_1khz", None)):
        walls, sim = [], out.get("fly_integrated", {}).get("sim_s", 3600.0)
        for _ in range(args.repeat):
            if fn is None:
                walls.append(jsbsim_alone(prof, ac, sim, rate))
            else:
                t0 = time.perf_counter()
                res = fn()
                walls.append(time.perf_counter() - t0)
                sim = float(res.truth.index[-1])
        wall = statistics.median(walls)
        out[stage] = {"stage": stage, "profile": args.profile, "aircraft": args.aircraft,
                      "sim_s": round(sim, 3), "wall_s": round(wall, 3),
                      "x_real_time": round(sim / wall, 1), "peak_rss_mb": _rss_mb()}
        if stage == "jsbsim_1khz":
            out[stage]["sim_rate_hz"] = rate * sim_substeps(
                rate, prof.settings["sim_substeps"], "integrated")
        print(json.dumps(out[stage]), flush=True)
    ratio = out["jsbsim_1khz"]["x_real_time"] / out["fly_integrated"]["x_real_time"]
    print(json.dumps({"stage": "ratio_fly_over_jsbsim", "value": round(ratio, 3),
                      "min_sim_rate_hz": MIN_INTEGRATED_SIM_RATE_HZ}), flush=True)


if __name__ == "__main__":
    main()
