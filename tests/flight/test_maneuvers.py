"""Each maneuver reaches its targets on each aircraft (values measured from the truth)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from flight_cache import flown

from harness.frames import wrap_pi

AIRCRAFT = ["c172x", "global5000", "737", "f16", "j3cub"]
DEG = math.pi / 180


def _segments(result, kind):
    tr = result.truth
    for seg in result.segments:
        if seg["type"] == kind:
            yield seg, tr.loc[seg["t_start_s"]:seg["t_end_s"]]


def _mid(d, a=0.3, b=0.8):
    t0, t1 = d.index[0], d.index[-1]
    return d.loc[t0 + a * (t1 - t0):t0 + b * (t1 - t0)]


@pytest.fixture(scope="module", params=AIRCRAFT)
def acceptance(request):
    return request.param, flown("acceptance", request.param)


def test_every_maneuver_flown(acceptance):
    _, res = acceptance
    kinds = {s["type"] for s in res.segments}
    assert {"level", "turn", "climb", "descend", "doublet", "3211", "sideslip",
            "roller_coaster", "bank_to_bank", "accelerate", "decelerate",
            "windup_turn"} <= kinds
    assert all("t_end_s" in s for s in res.segments)


def test_every_target_met_and_envelope_kept(acceptance):
    """The grader (from the truth) finds no target missed and no envelope limit crossed."""
    name, res = acceptance
    assert res.misses == [], (name, res.misses)
    assert all(s["grades"]["met"] for s in res.segments)


def test_turns_bank_and_heading(acceptance):
    name, res = acceptance
    for seg, d in _segments(res, "turn"):
        tg = seg["targets"]
        steady = d[np.abs(d.roll_rad) > 0.8 * abs(tg["bank_rad"])]
        steady = _mid(steady, 0.25, 0.75)
        assert abs(np.median(steady.roll_rad) - tg["bank_rad"]) < 2 * DEG, name
        assert abs(wrap_pi(d.yaw_rad.iloc[-1] - tg["final_heading_rad"])) < 2 * DEG
        assert abs(d.alt_m.iloc[-1] - tg["alt_m"]) < 15.0


def test_climb_and_descent_reach_altitude(acceptance):
    _, res = acceptance
    for kind in ("climb", "descend"):
        for seg, d in _segments(res, kind):
            assert abs(d.alt_m.iloc[-1] - seg["targets"]["alt_m"]) < 15.0


def test_level_holds_altitude_and_heading(acceptance):
    _, res = acceptance
    for seg, d in _segments(res, "level"):
        tg = seg["targets"]
        d = d.iloc[len(d) // 4:]
        assert np.max(np.abs(d.alt_m - tg["alt_m"])) < 15.0
        assert np.max(np.abs(wrap_pi(d.yaw_rad - tg["heading_rad"]))) < 2 * DEG


def test_sideslip_held_at_steady_heading(acceptance):
    name, res = acceptance
    for seg, d in _segments(res, "sideslip"):
        tg = seg["targets"]
        t0 = seg["t_start_s"]
        st = d.loc[t0 + tg["steady_from_s"]:t0 + tg["steady_to_s"]]
        assert abs(np.median(st.beta_rad) - tg["beta_rad"]) < 1 * DEG, name
        assert np.max(np.abs(wrap_pi(st.yaw_rad - tg["heading_rad"]))) < 2 * DEG, name


def test_roller_coaster_load_factors(acceptance):
    name, res = acceptance
    for seg, d in _segments(res, "roller_coaster"):
        tg = seg["targets"]
        phases = [p for p in tg["phases"] if p[0] in ("pull", "push")]
        assert len(phases) >= 4
        for kind, a, b in phases:
            x = d.loc[a + 0.4 * (b - a):b - 0.2 * (b - a)].nz_g
            target = tg["nz_max_g"] if kind == "pull" else tg["nz_min_g"]
            assert abs(np.median(x) - target) < 0.1, (name, kind, np.median(x))


def test_windup_turn_tracks_load_factor(acceptance):
    name, res = acceptance
    for seg, d in _segments(res, "windup_turn"):
        tg = seg["targets"]
        t0, dur = tg["ramp_from_t_s"], tg["duration_s"]
        r = d.loc[t0 + 3.0:t0 + dur]
        cmd = tg["nz_start_g"] + (r.index - t0) / dur * (tg["nz_end_g"] - tg["nz_start_g"])
        assert np.sqrt(np.mean((r.nz_g - cmd) ** 2)) < 0.1, name


def test_bank_to_bank_reaches_both_banks(acceptance):
    _, res = acceptance
    for seg, d in _segments(res, "bank_to_bank"):
        bank = seg["targets"]["bank_rad"]
        for sign in (1, -1):
            held = d[sign * d.roll_rad > bank - 2 * DEG]
            assert len(held) > 0
            assert abs(np.median(sign * held.roll_rad) - bank) < 2 * DEG


def test_speed_changes_reach_airspeed(acceptance):
    _, res = acceptance
    for kind in ("accelerate", "decelerate"):
        for seg, d in _segments(res, kind):
            assert abs(d.cas_m_s.iloc[-1] - seg["targets"]["cas_m_s"]) < 0.6


def test_excitations_apply_their_inputs(acceptance):
    _, res = acceptance
    for kind, units in (("doublet", 2.0), ("3211", 7.0)):
        for seg, d in _segments(res, kind):
            tg = seg["targets"]
            col = {"elevator": "elevator_cmd_norm", "aileron": "aileron_cmd_norm",
                   "rudder": "rudder_cmd_norm"}[tg["axis"]]
            inp = d.loc[seg["t_start_s"]:seg["t_start_s"] + units * tg["pulse_s"] - 0.05][col]
            assert inp.max() - inp.min() == pytest.approx(2 * tg["amplitude_norm"], rel=0.1)


@pytest.mark.parametrize("aircraft", AIRCRAFT)
def test_waypoint_legs_captured(aircraft):
    res = flown("waypoints_short", aircraft)
    (seg, d), = _segments(res, "waypoints")
    caps = seg["targets"]["captures"]
    assert [c["index"] for c in caps] == [0, 1, 2]
    assert all(c["dist_m"] < 1000.0 for c in caps)


@pytest.mark.parametrize("aircraft", ["c172x", "global5000", "737"])
def test_hold_ground_and_takeoff(aircraft):
    res = flown("takeoff_short", aircraft)
    (seg, d), = _segments(res, "hold_ground")
    speed = np.sqrt(d.vn_m_s**2 + d.ve_m_s**2 + d.vd_m_s**2)
    assert speed.max() < 0.05, "stationary on the runway for alignment"
    assert d.on_ground.all()
    (seg, d), = _segments(res, "takeoff")
    assert d.on_ground.iloc[0] and not d.on_ground.iloc[-1]
    agl0 = res.truth.alt_m.iloc[0]
    assert d.alt_m.iloc[-1] - agl0 > seg["targets"]["climb_to_agl_m"] - 5.0
    # The jets steer with the nose wheel; JSBSim's c172x has no nose-wheel steering and
    # holds the centre line with differential braking until the rudder bites: 2 deg, the
    # heading tolerance.
    roll = d[d.on_ground]
    assert abs(wrap_pi(roll.yaw_rad - d.yaw_rad.iloc[0])).max() < 2 * DEG, "tracks the runway"
    assert abs(wrap_pi(d.yaw_rad.iloc[-1] - d.yaw_rad.iloc[0])) < 3 * DEG
