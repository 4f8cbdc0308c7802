"""Grading a flown profile against its card, from the truth alone.

Every achieved value here is measured from the Truth DataFrame (load factor from the specific
force at the CG, bank and heading from the attitude, CAS, altitude and sideslip from the
truth columns). Nothing is read from the autopilot or from a maneuver's internal state except
*what was asked* (the targets a maneuver logs) and *when* it was asked (its start/end times
and, for the roller coaster and the wind-up turn, the time windows of its phases). A
controller that believes it met its target but did not is therefore caught.

Each grade is a dict ``{quantity, target, achieved, tolerance, met, advisory}`` in SI; a
maneuver's ``envelope`` grades check the aircraft's limits (nz, Vne, alpha, bank) over the
whole segment. Tolerances are the issue's piloting tolerances (see TOLERANCES).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import pandas as pd

DEG = math.pi / 180.0

TOLERANCES = {
    "nz_g": 0.1,            # load factor in steady/ramped phases
    "bank_rad": 2 * DEG,    # steady bank
    "heading_rad": 2 * DEG,  # held or captured heading
    "alt_m": 15.0,          # held or captured altitude
    "cas_m_s": 2.0,         # held or captured airspeed
    "windup_cas_m_s": 3.0,  # airspeed held during a wind-up turn
    "beta_rad": 1 * DEG,    # steady sideslip
}


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _grade(quantity: str, target: float, achieved: float, tol: float,
           advisory: bool, upper_only: bool = False, lower_only: bool = False) -> dict:
    """One graded quantity. ``upper_only``/``lower_only``: only exceeding the target above /
    falling below it is a miss (limits)."""
    err = achieved - target
    if quantity.endswith("heading_rad"):
        err = float(_wrap(err))
    met = (bool(err <= tol) if upper_only else bool(-err <= tol) if lower_only
           else bool(abs(err) <= tol))
    return {"quantity": quantity, "target": float(target), "achieved": float(achieved),
            "tolerance": float(tol), "met": met and math.isfinite(achieved),
            "advisory": bool(advisory)}


def _window(d: pd.DataFrame, a: float, b: float) -> pd.DataFrame:
    """Rows of ``d`` between fractions a and b of its time span."""
    t0, t1 = d.index[0], d.index[-1]
    return d.loc[t0 + a * (t1 - t0):t0 + b * (t1 - t0)]


def _level(d, tg, adv):
    h = _window(d, 0.25, 1.0)
    return [_grade("max_alt_dev_m", 0.0, np.max(np.abs(h.alt_m - tg["alt_m"])),
                   TOLERANCES["alt_m"], adv, True),
            _grade("max_heading_dev_rad", 0.0,
                   np.max(np.abs(_wrap(h.yaw_rad - tg["heading_rad"]))),
                   TOLERANCES["heading_rad"], adv, True),
            _grade("max_cas_dev_m_s", 0.0, np.max(np.abs(h.cas_m_s - tg["cas_m_s"])),
                   TOLERANCES["cas_m_s"], adv, True)]


def _turn(d, tg, adv):
    bank = tg["bank_rad"]
    steady = d[np.abs(d.roll_rad) > 0.8 * abs(bank)]
    achieved = np.median(_window(steady, 0.25, 0.75).roll_rad) if len(steady) > 10 else 0.0
    return [_grade("bank_rad", bank, achieved, TOLERANCES["bank_rad"], adv),
            _grade("bank_overshoot_rad", abs(bank), np.max(np.abs(d.roll_rad)),
                   TOLERANCES["bank_rad"], adv, True),
            _grade("final_heading_rad", tg["final_heading_rad"], d.yaw_rad.iloc[-1],
                   TOLERANCES["heading_rad"], adv),
            _grade("max_alt_dev_m", 0.0, np.max(np.abs(d.alt_m - tg["alt_m"])),
                   TOLERANCES["alt_m"], adv, True)]


def _climb(d, tg, adv):
    return [_grade("final_alt_m", tg["alt_m"], d.alt_m.iloc[-1], TOLERANCES["alt_m"], adv)]


def _speed(d, tg, adv):
    return [_grade("final_cas_m_s", tg["cas_m_s"], d.cas_m_s.iloc[-1], TOLERANCES["cas_m_s"],
                   adv),
            _grade("max_alt_dev_m", 0.0, np.max(np.abs(d.alt_m - tg["alt_m"])),
                   TOLERANCES["alt_m"], adv, True)]


def _bank_to_bank(d, tg, adv):
    bank = tg["bank_rad"]
    out = []
    for sign, name in ((1, "right"), (-1, "left")):
        held = d[sign * d.roll_rad > bank - TOLERANCES["bank_rad"]]
        achieved = np.median(sign * held.roll_rad) if len(held) else np.max(sign * d.roll_rad)
        out.append(_grade(f"bank_{name}_rad", bank, achieved, TOLERANCES["bank_rad"], adv))
    out.append(_grade("bank_overshoot_rad", bank, np.max(np.abs(d.roll_rad)),
                      TOLERANCES["bank_rad"], adv, True))
    return out


def _sideslip(d, tg, adv):
    t0 = d.index[0]
    st = d.loc[t0 + tg["steady_from_s"]:t0 + tg["steady_to_s"]]
    if len(st) == 0:
        return [_grade("beta_rad", tg["beta_rad"], np.nan, TOLERANCES["beta_rad"], adv)]
    return [_grade("beta_rad", tg["beta_rad"], np.median(st.beta_rad), TOLERANCES["beta_rad"],
                   adv),
            _grade("max_heading_dev_rad", 0.0,
                   np.max(np.abs(_wrap(st.yaw_rad - tg["heading_rad"]))),
                   TOLERANCES["heading_rad"], adv, True)]


def _roller_coaster(d, tg, adv):
    out = []
    for kind, a, b in (p for p in tg["phases"] if p[0] in ("pull", "push")):
        x = d.loc[a + 0.4 * (b - a):b - 0.2 * (b - a)].nz_g
        target = tg["nz_max_g"] if kind == "pull" else tg["nz_min_g"]
        out.append(_grade(f"{kind}_nz_g", target, np.median(x) if len(x) else np.nan,
                          TOLERANCES["nz_g"], adv))
    return out


def _windup(d, tg, adv):
    t0, dur = tg["ramp_from_t_s"], tg["duration_s"]
    if t0 is None:
        return [_grade("final_nz_g", tg["nz_end_g"], np.nan, TOLERANCES["nz_g"], adv)]
    ramp = d.loc[t0:t0 + dur]
    # The load factor reached at the end of the ramp: a straight line fitted to the last
    # 2 s of the ramp, taken at its end (the plain mean of those 2 s would read a perfectly
    # flown ramp low by rate x 1 s, 0.11 g for a 1.1 -> 3 g ramp over 17 s).
    end = d.loc[t0 + dur - 2.0:t0 + dur]
    final = (np.polyval(np.polyfit(end.index - (t0 + dur), end.nz_g, 1), 0.0)
             if len(end) > 2 else np.nan)
    track = ramp.loc[t0 + 3.0:]
    cmd = tg["nz_start_g"] + (track.index - t0) / dur * (tg["nz_end_g"] - tg["nz_start_g"])
    cas0 = tg.get("cas_m_s", ramp.cas_m_s.iloc[0])
    return [_grade("final_nz_g", tg["nz_end_g"], final, TOLERANCES["nz_g"], adv),
            _grade("nz_tracking_rms_g", 0.0, np.sqrt(np.mean((track.nz_g - cmd) ** 2)),
                   TOLERANCES["nz_g"], adv, True),
            _grade("max_cas_dev_m_s", 0.0, np.max(np.abs(ramp.cas_m_s - cas0)),
                   TOLERANCES["windup_cas_m_s"], adv, True)]


def _takeoff(d, tg, adv):
    rwy = d.yaw_rad.iloc[0]
    roll = d[d.on_ground]
    climbed = d.alt_m.iloc[-1] - d.alt_m.iloc[0]
    return [_grade("height_climbed_m", tg["climb_to_agl_m"], climbed, TOLERANCES["alt_m"], adv),
            _grade("max_runway_heading_dev_rad", 0.0,
                   np.max(np.abs(_wrap(roll.yaw_rad - rwy))) if len(roll) else 0.0,
                   TOLERANCES["heading_rad"], adv, True)]


def _hold_ground(d, tg, adv):
    speed = np.sqrt(d.vn_m_s ** 2 + d.ve_m_s ** 2 + d.vd_m_s ** 2)
    # 5 cm/s: an alignment on the runway assumes the aircraft is at rest.
    return [_grade("max_speed_m_s", 0.0, np.max(speed), 0.05, adv, True)]


def _waypoints(d, tg, adv):
    out = []  # closest approach on a sphere of the WGS84 equatorial radius (ample for 1 km)
    for i, (la, lo, h) in enumerate(tg["points"]):
        dn = (np.radians(la) - d.lat_rad) * 6378137.0
        de = _wrap(np.radians(lo) - d.lon_rad) * 6378137.0 * np.cos(d.lat_rad)
        out.append(_grade(f"waypoint_{i}_closest_m", 0.0, np.min(np.hypot(dn, de)),
                          tg["capture_radius_m"], adv, True))
    return out


GRADERS: dict[str, Callable] = {
    "level": _level, "turn": _turn, "climb": _climb, "descend": _climb,
    "accelerate": _speed, "decelerate": _speed, "bank_to_bank": _bank_to_bank,
    "sideslip": _sideslip, "roller_coaster": _roller_coaster, "windup_turn": _windup,
    "takeoff": _takeoff, "hold_ground": _hold_ground, "waypoints": _waypoints,
}


def envelope_grades(d: pd.DataFrame, env: dict, airborne: bool) -> list[dict]:
    """The aircraft's limits over a segment (never advisory)."""
    out = [_grade("max_cas_m_s", env["vne_cas"], np.max(d.cas_m_s), 0.0, False, True)]
    if airborne:
        out += [_grade("max_nz_g", env["nz_max"], np.max(d.nz_g), 0.0, False, True),
                _grade("min_nz_g", env["nz_min"], np.min(d.nz_g), 0.0, False, lower_only=True),
                _grade("max_alpha_rad", env["alpha_max"], np.max(d.alpha_rad), 0.0, False, True),
                _grade("max_bank_rad", env["max_bank"], np.max(np.abs(d.roll_rad)), 0.0,
                       False, True)]
    return out


def grade_segment(seg: dict, truth: pd.DataFrame, env: dict, advisory: bool,
                  ground: bool) -> dict:
    """``{"targets": [...], "envelope": [...], "met": bool}`` for one flown segment."""
    d = truth.loc[seg["t_start_s"]:seg["t_end_s"]]
    grader = GRADERS.get(seg["type"])
    targets = grader(d, seg["targets"], advisory) if grader and len(d) > 2 else []
    envelope = envelope_grades(d, env, airborne=not ground and not d.on_ground.any())
    met = all(g["met"] or g["advisory"] for g in targets + envelope)
    return {"targets": targets, "envelope": envelope, "met": met}


def misses(segments: list[dict]) -> list[str]:
    """One line per non-advisory grade not met, for the run's report and exit code."""
    out = []
    for seg in segments:
        for g in seg.get("grades", {}).get("targets", []) + seg.get("grades", {}).get(
                "envelope", []):
            if not g["met"] and not g["advisory"]:
                out.append(f"{seg['label']} {g['quantity']}: achieved {_fmt(g, 'achieved')}, "
                           f"target {_fmt(g, 'target')} +/- {_fmt(g, 'tolerance')}")
    return out


def _fmt(g: dict, key: str) -> str:
    v = g[key]
    if g["quantity"].endswith("_rad"):
        return f"{math.degrees(v):.2f} deg"
    unit = g["quantity"].rsplit("_", 1)[-1] if "_" in g["quantity"] else ""
    return f"{v:.3f}" + (f" {unit}" if unit in ("g", "m") else " m/s" if
                         g["quantity"].endswith("m_s") else "")


def report_text(segments: list[dict]) -> str:
    """A plain-text table of every graded quantity (achieved vs target)."""
    lines = [f"{'maneuver':<22} {'quantity':<28} {'target':>14} {'achieved':>14} "
             f"{'tol':>10}  result"]
    for seg in segments:
        gr = seg.get("grades")
        if not gr:
            continue
        for g in gr["targets"] + gr["envelope"]:
            res = "ok" if g["met"] else ("advisory miss" if g["advisory"] else "MISS")
            lines.append(f"{seg['label']:<22} {g['quantity']:<28} {_fmt(g, 'target'):>14} "
                         f"{_fmt(g, 'achieved'):>14} {_fmt(g, 'tolerance'):>10}  {res}")
    return "\n".join(lines) + "\n"
