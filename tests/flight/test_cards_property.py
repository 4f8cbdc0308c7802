"""Property-based: random test cards from the maneuver library, inside each aircraft's
envelope, flown on every aircraft, meet their targets and never leave the envelope.

The cards are drawn by hypothesis (derandomized, fixed seed: the same cards every run).
Parameters are drawn inside limits derived from the aircraft's TOML:
- bank at most max_bank - 15 deg (the roll loop's overshoot margin plus gusts of the
  manoeuvre), and at most 60 deg;
- a wind-up turn's final load factor at most the level-turn load factor 1/cos(bank) at
  max_bank - 8 deg (above it the airspeed cannot be held inside the bank limit), and at most
  nz_max - 0.5 g;
- roller-coaster load factors between max(nz_min, 0.4) and min(nz_max, 1.6) g, so the
  pull-up stays clear of alpha_max at the start airspeed (1.6 g < (V/Vstall)^2 for every
  aircraft's start speed);
- airspeed changes inside [1.5 x stall, the lower of 1.25 x cruise and 0.9 x Vne] (1.5 x
  stall: the 737 and Global 5000 models reach their alpha_max in a climb at 1.35 x the
  TOML's stall speed, so lower speeds are not inside the envelope for a whole card).
The grader (harness.flight.grading) measures every achieved value from the truth.
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from harness.config import list_aircraft, load_aircraft, load_profile
from harness.flight.fly import FlightFailure, fly

AIRCRAFT = list_aircraft()
DEG = math.pi / 180
KT = 0.514444


def _limits(name: str) -> dict:
    env = load_aircraft(name).envelope
    bank_max = min(env["max_bank"] - 15 * DEG, 60 * DEG)
    nz_windup = min(1.0 / math.cos(env["max_bank"] - 8 * DEG), env["nz_max"] - 0.5)
    return {"bank_deg": bank_max / DEG, "nz_windup": nz_windup, "env": env}


def _maneuver(lim: dict):
    """One [[maneuver]] table (TOML text) drawn inside ``lim``."""
    bank = st.floats(10.0, lim["bank_deg"]).map(lambda x: round(x, 1))
    sign = st.sampled_from([-1, 1])
    env = lim["env"]
    cas_lo = 1.5 * env["stall_cas"] / KT
    cas_hi = min(1.25 * env["cruise_cas"], 0.9 * env["vne_cas"]) / KT
    return st.one_of(
        st.builds(lambda d: f'type = "level"\nduration_s = {d}', st.integers(5, 15)),
        st.builds(lambda b, h, s: f'type = "turn"\nbank_deg = {b}\nheading_change_deg = {s * h}',
                  bank, st.integers(30, 200), sign),
        st.builds(lambda a, s: f'type = "climb"\nalt_change_m = {s * a}',
                  st.integers(40, 200), sign),
        st.builds(lambda b: f'type = "bank_to_bank"\nbank_deg = {b}\ncycles = 1\nhold_s = 2',
                  bank),
        st.builds(lambda n, d, s: f'type = "windup_turn"\nnz_start_g = 1.1\nnz_end_g = {n}\n'
                  f'duration_s = {d}\ndirection = "{"right" if s > 0 else "left"}"',
                  st.floats(1.2, lim["nz_windup"]).map(lambda x: round(x, 2)),
                  st.integers(15, 25), sign),
        st.builds(lambda lo, hi: f'type = "roller_coaster"\nnz_min_g = {lo}\nnz_max_g = {hi}\n'
                  'cycles = 1',
                  st.floats(max(env["nz_min"], 0.4), 0.8).map(lambda x: round(x, 2)),
                  st.floats(1.2, min(env["nz_max"], 1.6)).map(lambda x: round(x, 2))),
        st.builds(lambda f: f'type = "sideslip"\nbeta_fraction_norm = {f}\nduration_s = 8\n'
                  'ramp_s = 6', st.floats(-0.5, 0.5).map(lambda x: round(x, 2))),
        st.builds(lambda v: f'type = "accelerate"\ncas_kt = {v}',
                  st.floats(cas_lo, cas_hi).map(lambda x: round(x, 1))),
        st.builds(lambda ax, a: f'type = "doublet"\naxis = "{ax}"\namplitude_norm = {a}',
                  st.sampled_from(["elevator", "aileron", "rudder"]),
                  st.floats(0.02, 0.06).map(lambda x: round(x, 3))),
    )


def _card(name: str, n: int):
    lim = _limits(name)
    return st.lists(_maneuver(lim), min_size=n, max_size=n)


def _fly_card(aircraft: str, maneuvers: list[str]):
    text = (f'name = "prop"\ndescription = "hypothesis card"\naircraft = "{aircraft}"\n'
            '[settings]\ntruth_rate_hz = 100\n[start]\nmode = "airborne"\nlat_deg = 61.0\n'
            'lon_deg = 10.0\nheading_deg = 270\n[[maneuver]]\ntype = "level"\nduration_s = 5\n'
            + "".join(f"[[maneuver]]\n{m}\n" for m in maneuvers))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "card.toml"
        path.write_text(text)
        prof = load_profile(str(path))
    return fly(prof, load_aircraft(aircraft)), text


def _check(aircraft: str, maneuvers: list[str]) -> None:
    try:
        res, text = _fly_card(aircraft, maneuvers)
    except FlightFailure as exc:
        pytest.fail(f"{aircraft}: {exc.kind}: {exc.reason}\ncard:\n" + "\n".join(maneuvers))
    assert res.misses == [], f"{aircraft}: " + "; ".join(res.misses) + "\ncard:\n" + text
    # The envelope once more, straight from the truth (airborne throughout).
    env, tr = load_aircraft(aircraft).envelope, res.truth
    assert env["nz_min"] <= tr.nz_g.min() and tr.nz_g.max() <= env["nz_max"]
    assert tr.cas_m_s.max() <= env["vne_cas"] and tr.alpha_rad.max() <= env["alpha_max"]
    assert np.abs(tr.roll_rad).max() <= env["max_bank"]


# No shrinking: each example is a flight; the failing card is printed whole instead.
_COMMON = dict(derandomize=True, deadline=None, database=None,
               phases=[Phase.explicit, Phase.generate],
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
_CI = settings(max_examples=6, **_COMMON)
_SLOW = settings(max_examples=25, **_COMMON)


@pytest.mark.parametrize("aircraft", AIRCRAFT)
@seed(14)
@_CI
@given(data=st.data())
def test_random_short_cards(aircraft, data):
    _check(aircraft, data.draw(_card(aircraft, 2)))


@pytest.mark.slow
@pytest.mark.parametrize("aircraft", AIRCRAFT)
@seed(1414)
@_SLOW
@given(data=st.data())
def test_random_cards_slow(aircraft, data):
    _check(aircraft, data.draw(_card(aircraft, 4)))
