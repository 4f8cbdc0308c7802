"""Benchmark: fly a profile (cruise_1h on c172x) and report the x real time of JSBSim alone
at the integrated mode's internal rate, of `fly` (integrated) and of `fly --truth-increments
inverted`, and their ratio (issue 14: at most 1.3; inverted at least 200x).

The measurement is harness.flight.speed.fly_speed, also `harness bench --stage fly_speed`;
this script runs it on any profile/aircraft and prints one JSON line.
"""
from __future__ import annotations

import argparse
import json

from harness.config import load_aircraft, load_profile
from harness.flight.fly import fly
from harness.flight.speed import fly_speed


def warm_up(ac) -> None:
    """One minute of level flight in both modes before the timed runs: imports and every
    numba kernel either mode uses loaded from the cache (about a second per mode in a
    fresh process), so that neither timed flight pays them."""
    import tempfile
    from pathlib import Path

    from harness.bench import QUICK_PROFILE

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench_quick.toml"
        path.write_text(QUICK_PROFILE)
        short = load_profile(str(path))
    for mode in ("integrated", "inverted"):
        fly(short, ac, truth_increments=mode)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="cruise_1h")
    ap.add_argument("--aircraft", default="c172x")
    ap.add_argument("--truth-rate-hz", type=float, default=200.0)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    prof, ac = load_profile(args.profile), load_aircraft(args.aircraft)
    warm_up(ac)
    print(json.dumps({"stage": "fly_speed", **fly_speed(prof, ac, args.truth_rate_hz,
                                                        args.repeat)}), flush=True)


if __name__ == "__main__":
    main()
