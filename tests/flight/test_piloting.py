"""Piloting regressions from the slow random card set (issue 14, item 1): the maneuvers that
missed there, flown again and graded from the truth (harness.flight.grading), with the
physics behind each fix checked on the truth itself."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.flight.grading import TOLERANCES

sys.path.insert(0, str(Path(__file__).parent))
from test_cards_property import _fly_card  # noqa: E402

DEG = math.pi / 180


def _fly(aircraft: str, maneuvers: list[str]):
    """The card test's own card (a 5 s level leg, then ``maneuvers``), flown; the result."""
    return _fly_card(aircraft, maneuvers)[0]


@pytest.fixture(scope="module")
def f16_windup():
    return _fly("f16", ['type = "windup_turn"\nnz_start_g = 1.1\nnz_end_g = 3.6\n'
                        'duration_s = 20\ndirection = "left"'])


def test_f16_windup_to_3_6_g_at_constant_airspeed(f16_windup):
    """Was: 18.4 m/s of airspeed lost (seed 1414 set). The grader's verdict, and the truth's
    CAS over the ramp within the issue's 3 m/s of the entry's."""
    res = f16_windup
    assert res.misses == []
    seg = next(s for s in res.segments if s["type"] == "windup_turn")
    t0, dur = seg["targets"]["ramp_from_t_s"], seg["targets"]["duration_s"]
    ramp = res.truth.loc[t0:t0 + dur]
    assert np.max(np.abs(ramp.cas_m_s - seg["targets"]["cas_m_s"])) <= TOLERANCES["windup_cas_m_s"]
    assert ramp.nz_g.iloc[-200:].mean() > 3.3  # the load factor was reached, not capped


def test_f16_windup_has_no_control_rate_chatter():
    """Was: the wind-up's bank command, computed from the raw flight path, closed a loop at
    the 50 Hz control rate through the F-16's flaperon lift: nz alternated +/-0.4 g every
    tick. A ramp is smooth: nz minus its own 0.2 s running mean (which passes the
    0.12 g/s ramp and the 0.2-1 Hz of the maneuver) stays at the truth's turbulence-free
    noise level; the bound, half the 0.1 g tracking tolerance, leaves the grader's budget
    to the tracking error. A gentle 1.1 -> 1.2 g ramp, where it chattered (0.09 g of it
    before, 0.02 g now; tracking RMS 0.17 g, a miss)."""
    res = _fly("f16", ['type = "windup_turn"\nnz_start_g = 1.1\nnz_end_g = 1.2\n'
                       'duration_s = 20\ndirection = "left"'])
    assert res.misses == []
    seg = next(s for s in res.segments if s["type"] == "windup_turn")
    t0 = seg["targets"]["ramp_from_t_s"]
    nz = res.truth.loc[t0:t0 + seg["targets"]["duration_s"]].nz_g.to_numpy()
    smooth = np.convolve(nz, np.ones(21) / 21, mode="valid")
    chatter = nz[10:-10] - smooth
    assert np.sqrt(np.mean(chatter ** 2)) < 0.5 * TOLERANCES["nz_g"]


def test_c172x_holds_45_deg_bank():
    """Was: bank_to_bank at 45 deg held 47.1 deg (tolerance 2 deg) while its roll
    integrator, frozen during the roll-in, caught up with the overbanking of the turn.
    Graded from the truth: each held bank and the overshoot, then a 45 deg turn."""
    res = _fly("c172x", ['type = "bank_to_bank"\nbank_deg = 45.0\ncycles = 1\nhold_s = 2',
                         'type = "turn"\nbank_deg = 45\nheading_change_deg = 90'])
    assert res.misses == []
    assert np.max(np.abs(res.truth.roll_rad)) <= 45 * DEG + TOLERANCES["bank_rad"]
