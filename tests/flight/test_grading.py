"""Grading from the truth: independent of the controllers, misses recorded, exit codes."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from flight_cache import flown

from harness.flight.grading import TOLERANCES, grade_segment, misses, report_text

HARNESS = [sys.executable, "-m", "harness.cli"]
DEG = math.pi / 180
ENV = {"vne_cas": 80.0, "nz_max": 3.8, "nz_min": -1.5, "alpha_max": 15 * DEG,
       "max_bank": 60 * DEG}

CARD = """name = "t"
description = "grading test card"
aircraft = "c172x"
[settings]
truth_rate_hz = 100
[start]
mode = "airborne"
lat_deg = 45.0
lon_deg = 6.0
heading_deg = 0
"""


def _synthetic_turn(bank_deg: float, n: int = 2001) -> pd.DataFrame:
    """A constant-bank segment built by hand: the grader sees only these columns."""
    t = np.linspace(0.0, 20.0, n)
    roll = np.full(n, bank_deg * DEG)
    roll[:200] = np.linspace(0.0, bank_deg * DEG, 200)
    return pd.DataFrame({"roll_rad": roll, "yaw_rad": np.linspace(0.0, 0.5, n),
                         "alt_m": np.full(n, 1000.0), "nz_g": 1 / np.cos(roll),
                         "cas_m_s": np.full(n, 50.0), "alpha_rad": np.full(n, 0.05),
                         "on_ground": np.zeros(n, bool)}, index=pd.Index(t, name="t_s"))


@pytest.mark.parametrize("bank_deg, met", [(30.0, True), (31.9, True), (32.5, False)])
def test_turn_graded_from_truth_columns(bank_deg, met):
    """A 30 deg turn card: a truth at 31.9 deg is within the 2 deg tolerance, 32.5 is not,
    whatever any controller believed."""
    d = _synthetic_turn(bank_deg)
    seg = {"type": "turn", "label": "00:turn", "t_start_s": 0.0, "t_end_s": 20.0,
           "targets": {"bank_rad": 30 * DEG, "final_heading_rad": 0.5, "alt_m": 1000.0}}
    g = grade_segment(seg, d, ENV, advisory=False, ground=False)
    bank = next(x for x in g["targets"] if x["quantity"] == "bank_rad")
    assert bank["achieved"] == pytest.approx(bank_deg * DEG)
    assert bank["met"] is met and g["met"] is met
    seg["grades"] = g
    assert bool(misses([seg])) is (not met)
    # the same miss marked advisory is reported but does not fail
    seg["grades"] = grade_segment(seg, d, ENV, advisory=True, ground=False)
    assert misses([seg]) == [] and ("advisory miss" in report_text([seg])) is (not met)


def test_envelope_grades_catch_a_limit():
    d = _synthetic_turn(30.0)
    d.loc[10.0:10.5, "nz_g"] = 3.9  # above nz_max 3.8
    seg = {"type": "level", "label": "00:level", "t_start_s": 0.0, "t_end_s": 20.0,
           "targets": {"heading_rad": 0.0, "alt_m": 1000.0, "cas_m_s": 50.0}}
    g = grade_segment(seg, d, ENV, advisory=True, ground=False)
    nz = next(x for x in g["envelope"] if x["quantity"] == "max_nz_g")
    assert not nz["met"] and not nz["advisory"], "the envelope is never advisory"


def test_grading_reads_the_truth_not_the_controller():
    """Shift the truth's load factor in a flown wind-up turn by 0.2 g (twice the tolerance):
    the grade must follow the truth, with the segment and targets unchanged."""
    res = flown("roller_coaster", "c172x")
    seg = next(s for s in res.segments if s["type"] == "windup_turn")
    ok = grade_segment(seg, res.truth, ENV | {"vne_cas": 81.0}, False, False)
    final = next(x for x in ok["targets"] if x["quantity"] == "final_nz_g")
    assert final["met"], final
    tampered = res.truth.copy()
    tampered["nz_g"] = tampered["nz_g"] + 2 * TOLERANCES["nz_g"]
    bad = grade_segment(seg, tampered, ENV | {"vne_cas": 81.0}, False, False)
    final_bad = next(x for x in bad["targets"] if x["quantity"] == "final_nz_g")
    assert final_bad["achieved"] == pytest.approx(final["achieved"] + 0.2)
    assert not final_bad["met"]


@pytest.mark.parametrize("lag_g, met", [(0.0, True), (0.09, True), (0.11, False)])
def test_windup_final_load_factor_is_the_ramp_end(lag_g, met):
    """A hand-built wind-up ramp 1.1 -> 3.0 g over 17 s (0.11 g/s), flown ``lag_g`` below
    the commanded line: the final load factor is read at the ramp's end, so a perfect ramp
    is graded exact (the mean of the last 2 s would read it 0.11 g low, a miss) and a
    lag is caught at the 0.1 g tolerance."""
    t = np.linspace(0.0, 25.0, 2501)
    nz = np.clip(1.1 + (t - 2.0) / 17.0 * 1.9, 1.1, 3.0) - lag_g
    d = pd.DataFrame({"nz_g": nz, "cas_m_s": np.full_like(t, 50.0), "roll_rad": 0.5 + 0 * t,
                      "alpha_rad": np.full_like(t, 0.05), "on_ground": np.zeros(t.size, bool)},
                     index=pd.Index(t, name="t_s"))
    seg = {"type": "windup_turn", "label": "00:windup_turn", "t_start_s": 0.0,
           "t_end_s": 25.0, "targets": {"nz_start_g": 1.1, "nz_end_g": 3.0,
                                        "ramp_from_t_s": 2.0, "duration_s": 17.0,
                                        "cas_m_s": 50.0}}
    g = grade_segment(seg, d, ENV, advisory=False, ground=False)
    final = next(x for x in g["targets"] if x["quantity"] == "final_nz_g")
    assert final["achieved"] == pytest.approx(3.0 - lag_g, abs=1e-9)
    assert final["met"] is met


def _write(tmp_path, text, name="card.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("advisory, rc", [(False, 4), (True, 0)])
def test_windup_to_3p8_g_miss_exits_4_unless_advisory(tmp_path, advisory, rc):
    """The c172x cannot hold 3.8 g at constant airspeed inside its 60 deg bank: the wind-up
    turn ends short, the miss is recorded in maneuvers.json and the run exits 4 (0 if the
    card marks the target advisory)."""
    text = (CARD + '[[maneuver]]\ntype = "level"\nduration_s = 5\n[[maneuver]]\n'
            'type = "windup_turn"\nnz_end_g = 3.8\nduration_s = 20\n'
            + ("advisory = true\n" if advisory else ""))
    out = tmp_path / "run"
    r = subprocess.run(HARNESS + ["fly", str(_write(tmp_path, text)), "--truth-only",
                                  "--quiet", "--out", str(out)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == rc, r.stderr
    segs = json.loads((out / "maneuvers.json").read_text())
    g = next(x for x in segs[1]["grades"]["targets"] if x["quantity"] == "final_nz_g")
    assert g["target"] == 3.8 and g["achieved"] < 3.7 and not g["met"]
    assert g["advisory"] is advisory
    assert "final_nz_g" in (out / "maneuvers.txt").read_text()
    if not advisory:
        fail = json.loads((out / "failure.json").read_text())
        assert fail["reason"] == "targets" and "final_nz_g" in fail["detail"][0]
    else:
        assert not (out / "failure.json").exists()


def test_envelope_guard_ends_the_run(tmp_path):
    """An open-loop pull past nz_max ends the flight with reason "envelope" within one
    control tick (20 ms at 50 Hz) of the first truth sample beyond the limit."""
    text = (CARD.replace("heading_deg = 0", "heading_deg = 0\ncas_kt = 120")
            + '[[maneuver]]\ntype = "level"\nduration_s = 5\n[[maneuver]]\ntype = "doublet"\n'
            'axis = "elevator"\namplitude_norm = -0.6\npulse_s = 1.5\n')
    out = tmp_path / "run"
    r = subprocess.run(HARNESS + ["fly", str(_write(tmp_path, text)), "--truth-only",
                                  "--quiet", "--out", str(out)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 4, r.stderr
    fail = json.loads((out / "failure.json").read_text())
    assert fail["reason"] == "envelope" and "load factor" in fail["detail"]
    tr = pd.read_parquet(out / "truth.parquet")
    t_first = tr.index[tr.nz_g > 3.8][0]
    assert tr.index[-1] - t_first <= 0.02 + 1e-9
