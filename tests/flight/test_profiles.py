"""Every shipped profile flies on its default aircraft (and, slow, on every aircraft)."""
from __future__ import annotations

import pytest
from flight_cache import flown

from harness import conventions as c
from harness.config import list_aircraft, list_profiles, load_profile

FAST = [p for p in list_profiles() if p != "cruise_1h"]


@pytest.mark.parametrize("profile", FAST)
def test_profile_flies_on_default_aircraft(profile):
    prof = load_profile(profile)
    res = flown(profile, prof.aircraft)
    c.validate(res.truth, c.TRUTH_COLS, profile)
    assert len(res.segments) == len(prof.maneuvers)
    assert all("t_end_s" in s for s in res.segments)


@pytest.mark.slow
@pytest.mark.parametrize("aircraft", list_aircraft())
@pytest.mark.parametrize("profile", list_profiles())
def test_profile_flies_on_every_aircraft(profile, aircraft):
    prof = load_profile(profile)
    res = flown(profile, aircraft)
    assert all("t_end_s" in s for s in res.segments)
    if profile == "cruise_1h":
        assert res.truth.index[-1] > 3500.0


@pytest.mark.parametrize("aircraft", [pytest.param(a, marks=[] if a in ("c172x", "f16")
                                                   else [pytest.mark.slow])
                                      for a in list_aircraft()])
def test_issue_card_flown_within_targets(aircraft):
    """The issue's card (61 N westbound: climb, rudder 3211, sideslips both ways, wind-up
    turn to 1.8 g, pushover-pullup 0.5-1.5 g, 270 deg turn, descent) on every aircraft:
    every target met within its tolerance and the envelope kept, graded from the truth."""
    res = flown("test_card_61n", aircraft)
    assert res.misses == [], (aircraft, res.misses)
    kinds = [s["type"] for s in res.segments]
    assert kinds.count("sideslip") == 2 and "windup_turn" in kinds and "3211" in kinds
    windup = next(s for s in res.segments if s["type"] == "windup_turn")
    final = next(g for g in windup["grades"]["targets"] if g["quantity"] == "final_nz_g")
    assert final["target"] == 1.8 and abs(final["achieved"] - 1.8) <= 0.1
