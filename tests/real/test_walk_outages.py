"""Issue 12 item 3 on real data: recovery after GNSS outages on walk_0827.

The walk's real ICM-20602-class IMU with fixes made from the RTK reference plus seeded white
noise of their stated sigma (1.5 m, 0.1 m/s per axis: benchmarks/peer_pyins.py, the
issue's car-test recipe), so every fix is consistent with the reference by construction.
After each outage (consumer IMU coasting in tight turns):
  - no returning fix row (position, velocity) is rejected in the 30 s after it;
  - the peak horizontal error in those 30 s is at most 1.2x the error at the outage's end
    (the issue's bound), the end taken before the first returning fix
    (peer_pyins.END_GUARD_S: the reference epochs sit 1 ms before the fixes').
Measured (seed 1): 30+15 s: end 11.95 m, peak after 1.72 m; 80+15 s: 6.32 m, 3.10 m;
40+60 s: 196 m, 1.83 m; no row rejected in any.
"""
from __future__ import annotations

import sys
from functools import lru_cache
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "importers"))
from importer_data import REPO, WALK, need  # noqa: E402

sys.path.insert(0, str(REPO / "benchmarks"))


@lru_cache(maxsize=None)
def _walk_with_outages(outages: tuple, seed: int = 1):
    import peer_pyins as B
    from harness import process_cli as pc
    from harness.importers import ImportOptions, load_log
    from harness.sensors.presets import load_imu_spec
    from harness.vehicle import load_vehicle

    need(WALK)
    vehicle = load_vehicle(str(REPO / "vehicles" / "handheld_walk_0827.toml"))
    log = load_log([str(WALK)], "auto", ImportOptions(vehicle=vehicle))
    ref = pc.retime_reference_velocity(pc.load_reference(WALK / "gnss_1730_sf.pos", log), log)
    fixes = B.noisy_fixes(log, ref, seed)
    nav, inn = B.run_ours(log, fixes, vehicle, load_imu_spec("icm20602"), ref, outages, False)
    return B.outage_numbers(B.horizontal(nav, ref, B.scoring_start(fixes)), outages), inn


def _check(outages):
    nums, inn = _walk_with_outages(outages)
    fix = inn[inn.kind.isin(["pos", "vel"])]
    for o in nums:
        end = o["start_s"] + o["duration_s"]
        after = fix[(fix.t_s >= end) & (fix.t_s < end + 30.0)]
        assert len(after) > 0
        assert after.accepted.all(), (o, after[~after.accepted])
        assert o["peak_after_m"] <= 1.2 * o["end_m"], o


def test_no_good_fix_rejected_after_15_s_outages_and_recovery_within_1p2x():
    _check(((30.0, 15.0), (80.0, 15.0)))


@pytest.mark.slow
def test_no_good_fix_rejected_after_a_60_s_outage_and_recovery_within_1p2x():
    _check(((40.0, 60.0),))
