"""Property-based: random test cards from the maneuver library, inside each aircraft's
envelope, flown on every aircraft, meet their targets and never leave the envelope.

The cards are drawn by hypothesis (derandomized, fixed seed: the same cards every run).
Parameters are drawn inside limits derived from the aircraft's TOML, and from the airspeed
the card flies at that point (the start CAS, then each `accelerate`'s):
- the load factor available before the alpha protection (3 deg under alpha_max) acts: lift
  is proportional to (alpha - alpha_0) qbar, so at CAS V, with stall_cas the 1 g stall at
  alpha_max and alpha_0 taken as 0 (conservative: cambered wings have alpha_0 < 0),
  nz_avail = (alpha_max - 3 deg) / alpha_max (V / stall_cas)^2; every maneuver's load
  factor (turns 1/cos(bank), wind-ups, pull-ups) stays 0.2 g (twice the tolerance) under it;
- bank at most max_bank - 15 deg (the roll loop's overshoot margin plus gusts of the
  manoeuvre), and at most 60 deg;
- a wind-up turn's final load factor at most the level-turn load factor 1/cos(bank) at
  max_bank - 8 deg (above it the airspeed cannot be held inside the bank limit), at most
  nz_max - 0.5 g;
- roller-coaster load factors between max(nz_min, 0.4) and min(nz_max, 1.6) g;
- airspeed changes inside [1.5 x stall, the lower of 1.25 x cruise and 0.9 x Vne].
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


ALPHA_MARGIN = 3 * DEG  # harness.flight.autopilot: the alpha protection's onset
NZ_MARGIN = 0.2  # g under the available load factor: twice the 0.1 g tolerance


def _limits(name: str) -> dict:
    ac = load_aircraft(name)
    env = ac.envelope
    bank_max = min(env["max_bank"] - 15 * DEG, 60 * DEG)
    nz_windup = min(1.0 / math.cos(env["max_bank"] - 8 * DEG), env["nz_max"] - 0.5)
    return {"bank_deg": bank_max / DEG, "nz_windup": nz_windup, "env": env,
            "cas0": ac.start["cas"]}


def nz_available(env: dict, cas_m_s: float) -> float:
    """Load factor at the alpha protection's onset at ``cas_m_s`` (module docstring)."""
    return (env["alpha_max"] - ALPHA_MARGIN) / env["alpha_max"] * (cas_m_s / env["stall_cas"]) ** 2


def _maneuver(lim: dict, cas: float):
    """One [[maneuver]] table (TOML text) drawn inside ``lim`` at CAS ``cas``, with the CAS
    it leaves the aircraft at: a strategy of (text, cas)."""
    env = lim["env"]
    nz_hi = nz_available(env, cas) - NZ_MARGIN
    bank_hi = min(lim["bank_deg"], math.degrees(math.acos(min(1.0, 1.0 / max(nz_hi, 1.0)))))
    bank = st.floats(10.0, max(bank_hi, 10.0)).map(lambda x: round(x, 1))
    sign = st.sampled_from([-1, 1])
    cas_lo = 1.5 * env["stall_cas"] / KT
    cas_hi = min(1.25 * env["cruise_cas"], 0.9 * env["vne_cas"]) / KT
    same = lambda text: (text, cas)  # noqa: E731
    options = [
        st.builds(lambda d: same(f'type = "level"\nduration_s = {d}'), st.integers(5, 15)),
        st.builds(lambda a, s: same(f'type = "climb"\nalt_change_m = {s * a}'),
                  st.integers(40, 200), sign),
        st.builds(lambda f: same(f'type = "sideslip"\nbeta_fraction_norm = {f}\n'
                                 'duration_s = 8\nramp_s = 6'),
                  st.floats(-0.5, 0.5).map(lambda x: round(x, 2))),
        st.builds(lambda v: (f'type = "accelerate"\ncas_kt = {v}', v * KT),
                  st.floats(cas_lo, cas_hi).map(lambda x: round(x, 1))),
        st.builds(lambda ax, a: same(f'type = "doublet"\naxis = "{ax}"\namplitude_norm = {a}'),
                  st.sampled_from(["elevator", "aileron", "rudder"]),
                  st.floats(0.02, 0.06).map(lambda x: round(x, 3))),
    ]
    if bank_hi >= 10.0:
        options += [
            st.builds(lambda b, h, s: same(f'type = "turn"\nbank_deg = {b}\n'
                                           f'heading_change_deg = {s * h}'),
                      bank, st.integers(30, 200), sign),
            st.builds(lambda b: same(f'type = "bank_to_bank"\nbank_deg = {b}\ncycles = 1\n'
                                     'hold_s = 2'), bank)]
    nz_w = min(lim["nz_windup"], nz_hi)
    if nz_w >= 1.2:
        options.append(st.builds(
            lambda n, d, s: same(f'type = "windup_turn"\nnz_start_g = 1.1\nnz_end_g = {n}\n'
                                 f'duration_s = {d}\ndirection = '
                                 f'"{"right" if s > 0 else "left"}"'),
            st.floats(1.2, nz_w).map(lambda x: math.floor(x * 100) / 100),
            st.integers(15, 25), sign))
    nz_rc = min(env["nz_max"], 1.6, nz_hi)
    if nz_rc >= 1.2:
        options.append(st.builds(
            lambda lo, hi: same(f'type = "roller_coaster"\nnz_min_g = {lo}\nnz_max_g = {hi}\n'
                                'cycles = 1'),
            st.floats(max(env["nz_min"], 0.4), 0.8).map(lambda x: round(x, 2)),
            st.floats(1.2, nz_rc).map(lambda x: math.floor(x * 100) / 100)))
    return st.one_of(options)


@st.composite
def _card(draw, name: str, n: int):
    lim = _limits(name)
    cas, out = lim["cas0"], []
    for _ in range(n):
        text, cas = draw(_maneuver(lim, cas))
        out.append(text)
    return out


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
SLOW_SEED, SLOW_CARDS = 1414, 25


@pytest.mark.parametrize("aircraft", AIRCRAFT)
@seed(14)
@_CI
@given(data=st.data())
def test_random_short_cards(aircraft, data):
    _check(aircraft, data.draw(_card(aircraft, 2)))


def _outcome(aircraft: str, maneuvers: list[str]) -> dict:
    """Fly one card and return every miss (graded from the truth) instead of stopping."""
    try:
        res, _ = _fly_card(aircraft, maneuvers)
    except FlightFailure as exc:
        return {"card": maneuvers, "misses": [f"{exc.kind}: {exc.reason}"]}
    out = list(res.misses)
    env, tr = load_aircraft(aircraft).envelope, res.truth
    if not (env["nz_min"] <= tr.nz_g.min() and tr.nz_g.max() <= env["nz_max"]
            and tr.cas_m_s.max() <= env["vne_cas"] and tr.alpha_rad.max() <= env["alpha_max"]
            and np.abs(tr.roll_rad).max() <= env["max_bank"]):
        out.append("envelope (truth check)")
    return {"card": maneuvers, "misses": out}


def card_report(aircraft: str, seed_: int = SLOW_SEED, n_cards: int = SLOW_CARDS,
                n_maneuvers: int = 4, path: str | None = None) -> list[dict]:
    """Fly the same random cards as the slow test (same seed, same strategy) and collect
    every card's misses (the seed report); written as JSON to ``path`` after each card."""
    import json

    report: list[dict] = []

    @seed(seed_)
    @settings(max_examples=n_cards, **_COMMON)
    @given(data=st.data())
    def run(data):
        report.append(_outcome(aircraft, data.draw(_card(aircraft, n_maneuvers))))
        if path:
            Path(path).write_text(json.dumps({"aircraft": aircraft, "seed": seed_,
                                              "cards": report}, indent=1))
    run()
    return report


@pytest.mark.slow
@pytest.mark.parametrize("aircraft", AIRCRAFT)
def test_random_cards_slow(aircraft):
    report = card_report(aircraft)
    bad = [r for r in report if r["misses"]]
    assert not bad, (f"{aircraft}: {len(bad)} of {len(report)} cards (seed {SLOW_SEED}) "
                     "missed:\n" + "\n".join("; ".join(r["misses"]) + "\ncard:\n"
                                              + "\n".join(r["card"]) for r in bad))


if __name__ == "__main__":  # seed report: python tests/flight/test_cards_property.py f16
    import sys

    rep = card_report(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else SLOW_SEED,
                      int(sys.argv[3]) if len(sys.argv) > 3 else SLOW_CARDS,
                      path=sys.argv[4] if len(sys.argv) > 4 else None)
    print(f"{sys.argv[1]}: {sum(not r['misses'] for r in rep)}/{len(rep)} cards met")
