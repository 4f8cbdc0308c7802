"""The harness's own flight controllers (SI), driving JSBSim's normalised control inputs.

Cascade:
    heading --PI--> bank command --PID--> aileron
    altitude --P--> climb-rate command --PI on flight-path angle--> pitch command --PID--> elevator
    load factor --PID--> elevator (replaces the pitch loop when a maneuver commands g)
    airspeed --PI--> throttle
    sideslip --PI--> rudder, plus a washed-out yaw-rate damper.
Surface gains are scheduled with dynamic pressure (gain * qbar_ref / qbar), so one set of
gains per aircraft holds across its speed range. Sign conventions are JSBSim's: positive
elevator pitches the nose down, positive aileron rolls right, positive rudder yaws left.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from harness.conventions import G0_M_S2


_HEADING_BANK = math.radians(30.0)
_ALPHA_MARGIN = math.radians(3.0)  # alpha protection starts this far below alpha_max  # default bank limit of the heading loop


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


# math.radians of the loops' literal angles, computed once (the same floats)
_RAD_0_5 = math.radians(0.5)
_RAD_1 = math.radians(1.0)
_RAD_15 = math.radians(15.0)
_RAD_M20 = math.radians(-20.0)
_RAD_25 = math.radians(25.0)


def wrap(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@dataclass
class FlightState:
    """What the controllers see each control tick (SI, NED/body)."""

    t_s: float
    lat_rad: float
    lon_rad: float
    alt_m: float
    agl_m: float
    vn: float
    ve: float
    vd: float
    roll: float
    pitch: float
    yaw: float
    p: float
    q: float
    r: float
    cas: float
    tas: float
    alpha: float
    beta: float
    nz_g: float
    on_ground: bool

    @property
    def gamma(self) -> float:
        """Flight-path angle (rad, positive climbing)."""
        vh = math.hypot(self.vn, self.ve)
        return math.atan2(-self.vd, max(vh, 1e-3))

    @property
    def track(self) -> float:
        return math.atan2(self.ve, self.vn)


@dataclass
class Setpoint:
    """A maneuver's request for one control tick. ``None`` leaves that loop to its default.

    Lateral: ``aileron`` (direct) > ``bank`` > ``heading``.
    Longitudinal: ``elevator`` (direct) > ``nz_g`` > ``pitch`` > ``climb_rate``/``alt``.
    Speed: ``throttle`` (direct) > ``cas``. Directional: ``rudder`` (direct) > ``beta``.
    ``*_delta`` are added to the loop outputs (doublets with the loops engaged).
    """

    heading: float | None = None
    bank: float | None = None
    aileron: float | None = None
    alt: float | None = None
    climb_rate: float | None = None
    pitch: float | None = None
    nz_g: float | None = None
    elevator: float | None = None
    cas: float | None = None
    throttle: float | None = None
    beta: float = 0.0
    rudder: float | None = None
    max_bank: float | None = None
    max_climb_rate: float | None = None
    brake_diff: float | None = None  # runway only: + brakes the right wheel, - the left


class Autopilot:
    """PID cascade with anti-windup; ``update`` returns (elevator, aileron, rudder, throttle)."""

    def __init__(self, gains: dict[str, float], envelope: dict[str, float], dt_s: float):
        self.g = gains
        self.env = envelope
        self.dt = dt_s
        self.reset(0.0, 0.0, 0.0, 0.5, 0.0)

    def reset(self, elevator: float, aileron: float, rudder: float, throttle: float,
              pitch: float) -> None:
        """Seed the integrators so the loops start from the current (trimmed) controls."""
        self.i_pitch = elevator
        self.i_roll = aileron
        self.i_beta = rudder
        self.i_speed = throttle
        self.i_vs = pitch
        self.i_nz = elevator
        self.i_heading = 0.0
        self.bank_c = 0.0
        self.bank_rate_c = 0.0
        self.r_lp = 0.0
        self.pitch_cmd = pitch
        self.nz_c_prev = None
        self.last = (elevator, aileron, rudder, throttle)

    def trim_estimate(self) -> tuple[float, float, float, float]:
        """The loops' integrators: the surfaces that hold the present condition, without the
        proportional and damping terms of a transient (the base of open-loop inputs)."""
        return (self.i_pitch, self.i_roll, self.i_beta, self.i_speed)

    def sync_pitch(self, pitch: float, elevator: float) -> None:
        """Hand over from a direct/nz mode to the attitude loops without a bump."""
        self.i_vs = pitch
        self.i_pitch = elevator

    def _sched(self, qbar_pa: float) -> float:
        x = self.g["qbar_ref_pa"] / (1.0 if 1.0 > qbar_pa else qbar_pa)  # max(qbar, 1)
        return 0.25 if x < 0.25 else 4.0 if x > 4.0 else x

    # ------------------------------------------------------------------ loops
    def _bank_cmd(self, s: FlightState, sp: Setpoint) -> float:
        """The bank command, rate-limited to the aircraft's bank_rate_deg_s so a step in
        bank is flown as a ramp the roll loop can follow without overshoot."""
        raw = self._bank_raw(s, sp)
        step = math.radians(self.g["bank_rate_deg_s"]) * self.dt
        new = _clamp(raw, self.bank_c - step, self.bank_c + step)
        self.bank_rate_c = (new - self.bank_c) / self.dt
        self.bank_c = new
        return new

    def _bank_raw(self, s: FlightState, sp: Setpoint) -> float:
        if sp.bank is not None:
            max_bank = sp.max_bank if sp.max_bank is not None else self.env["max_bank"]
            return _clamp(sp.bank, -max_bank, max_bank)
        # Heading changes are flown at a normal bank, not at the envelope's limit.
        max_bank = sp.max_bank if sp.max_bank is not None else min(self.env["max_bank"],
                                                                   _HEADING_BANK)
        if sp.heading is None:
            self.i_heading = 0.0
            return 0.0
        err = wrap(sp.heading - s.yaw)
        raw = self.g["heading_kp"] * err + self.i_heading
        if abs(raw) < max_bank and abs(err) < _RAD_15:
            self.i_heading += self.g["heading_ki"] * err * self.dt
        return _clamp(raw, -max_bank, max_bank)

    def _aileron(self, s: FlightState, sp: Setpoint, k: float) -> float:
        if sp.aileron is not None:  # direct input: the integrator keeps its trim value
            self.bank_c, self.bank_rate_c = s.roll, 0.0
            return sp.aileron
        err = _clamp(self._bank_cmd(s, sp) - s.roll, -0.6, 0.6)
        # Integrate only once the roll has (nearly) stopped: no wind-up during the roll-in,
        # which would carry the bank through the target; a bank stuck short of it is pulled in.
        near = abs(err) < 0.08 and abs(s.p - self.bank_rate_c) < _RAD_1
        stuck = abs(s.p) < _RAD_1 and abs(self.bank_rate_c) < _RAD_0_5
        if near or stuck:
            self.i_roll = _clamp(self.i_roll + k * self.g["roll_ki"] * _clamp(err, -0.08, 0.08)
                                 * self.dt, -0.5, 0.5)
        # Rate damping about the commanded roll rate: a ramped bank command is followed
        # without lag, so the integrator does not wind up on the way and overshoot.
        return _clamp(k * (self.g["roll_kp"] * err - self.g["roll_kd"] * (s.p - self.bank_rate_c)
                           + self._turn_aileron()) + self.i_roll, -1.0, 1.0)

    def _turn_aileron(self) -> float:
        """Feedforward of the aileron a steady turn needs (``roll_turn_ff``, per unit of
        tan(bank) at qbar_ref; 0: off). In a turn the yaw rate r = g tan(phi) / V gives a
        rolling moment C_l_r r b / (2 V) (the outer wing is faster: overbanking), held by
        aileron delta_a = -(C_l_r / C_l_da) b g tan(phi) / (2 V^2), i.e. proportional to
        tan(phi) / qbar at a given density, the 1/qbar schedule of the other gains (Etkin &
        Reid, lateral trim in a turn). The integrator, frozen during the roll-in so it does
        not wind up, could not supply it in time: the c172x held 47.1 deg for 45."""
        return self.g.get("roll_turn_ff", 0.0) * math.tan(_clamp(self.bank_c, -1.3, 1.3))

    def _pitch_cmd(self, s: FlightState, sp: Setpoint) -> float:
        if sp.pitch is not None:
            self.i_vs = sp.pitch
            return sp.pitch
        rate_max = sp.max_climb_rate or self.env["max_climb_rate"]
        if sp.climb_rate is not None and sp.alt is None:
            hdot_c = sp.climb_rate
        else:
            alt = sp.alt if sp.alt is not None else s.alt_m
            hdot_c = _clamp(self.g["alt_kp"] * (alt - s.alt_m), -rate_max, rate_max)
            if sp.climb_rate is not None:
                # Fly the requested rate until the altitude loop asks for less.
                hdot_c = math.copysign(min(abs(hdot_c), abs(sp.climb_rate)), hdot_c)
        v = max(s.tas, 10.0)
        err = _clamp((hdot_c - (-s.vd)) / v, -0.2, 0.2)  # flight-path-angle error, rad
        self.i_vs = _clamp(self.i_vs + self.g["vs_ki"] * err * self.dt, _RAD_M20, _RAD_25)
        return _clamp(self.i_vs + self.g["vs_kp"] * err, _RAD_M20, _RAD_25)

    def _nz_cmd_step(self, nz_c: float) -> float:
        """The change of a smoothly varying load-factor command since the last tick, for the
        feedforward: a type-1 loop tracks a ramp (a wind-up turn) with a lag of rate/(loop
        gain), 0.14 g on the 737 in a 0.05 g/s ramp. The integrator is moved by the elevator
        that the command change needs (``nz_ff``: elevator per g at qbar_ref, the slope of
        elevator against load factor measured in a wind-up, scheduled with 1/qbar like the
        other surface gains). Only ramps are fed forward: at most 0.5 g/s, so a step (the
        roller coaster's reversals) is left to the feedback loop."""
        prev, self.nz_c_prev = self.nz_c_prev, nz_c
        if prev is None:
            return 0.0
        lim = 0.5 * self.dt
        return _clamp(nz_c - prev, -lim, lim)

    def _elevator(self, s: FlightState, sp: Setpoint, k: float) -> float:
        g = self.g
        if sp.elevator is not None:  # direct input: the integrators keep their trim values
            self.nz_c_prev = None
            return sp.elevator
        alpha_lim = self.env["alpha_max"] - _ALPHA_MARGIN
        if sp.nz_g is not None:
            nz_c = sp.nz_g
            if s.alpha > alpha_lim:  # alpha protection: no more pull than now
                nz_c = min(nz_c, s.nz_g - 2.0 * (s.alpha - alpha_lim))
            err = _clamp(nz_c - s.nz_g, -1.0, 1.0)
            if self.nz_c_prev is None:
                # Hand-over into the load-factor loop: the integrator starts at the elevator
                # in use, not at the pitch loop's integrator (the difference, that loop's
                # proportional and damping terms, jumped the surface and gave the F-16 a
                # -0.3 g / +2.2 g transient at the start of a wind-up ramp). Its own
                # proportional term still acts at once (a roller coaster's pull).
                self.i_nz = self.last[0]
            self.i_nz = _clamp(self.i_nz - k * g["nz_ki"] * err * self.dt
                               - k * g.get("nz_ff", 0.0) * self._nz_cmd_step(sp.nz_g), -1.0, 1.0)
            out = self.i_nz - k * (g["nz_kp"] * err - g["nz_kd"] * s.q)
            self.sync_pitch(s.pitch, self.i_nz)
            return _clamp(out, -1.0, 1.0)
        self.nz_c_prev = None
        theta_c = self._pitch_cmd(s, sp)
        if s.alpha > alpha_lim:  # alpha protection: lower the nose by the excess alpha
            theta_c = min(theta_c, s.pitch - (s.alpha - alpha_lim))
            self.i_vs = min(self.i_vs, theta_c)
        self.pitch_cmd = theta_c
        # In a banked turn the nose must keep rising at q = g tan(phi) sin(phi) / V.
        q_turn = G0_M_S2 * math.sin(s.roll) * math.tan(_clamp(s.roll, -1.3, 1.3)) / max(s.tas, 10.0)
        err = _clamp(theta_c - s.pitch, -0.3, 0.3)
        self.i_pitch = _clamp(self.i_pitch - k * g["pitch_ki"] * err * self.dt, -1.0, 1.0)
        self.i_nz = self.i_pitch
        return _clamp(self.i_pitch - k * (g["pitch_kp"] * err - g["pitch_kd"] * (s.q - q_turn)),
                      -1.0, 1.0)

    def _throttle(self, s: FlightState, sp: Setpoint) -> float:
        if sp.throttle is not None:
            self.i_speed = sp.throttle
            return sp.throttle
        if sp.cas is None:
            return self.i_speed
        err = _clamp(sp.cas - s.cas, -15.0, 15.0)
        raw = self.i_speed + self.g["speed_kp"] * err
        if 0.0 < raw < 1.0 or (raw >= 1.0 and err < 0) or (raw <= 0.0 and err > 0):
            self.i_speed = _clamp(self.i_speed + self.g["speed_ki"] * err * self.dt, 0.0, 1.0)
        return _clamp(self.i_speed + self.g["speed_kp"] * err, 0.0, 1.0)

    def _rudder(self, s: FlightState, sp: Setpoint, k: float) -> float:
        tau = 2.0  # s, washout of the yaw damper so steady turns are not opposed
        self.r_lp += (s.r - self.r_lp) * self.dt / tau
        if sp.rudder is not None:  # direct input: the integrator keeps its trim value
            return sp.rudder
        err = _clamp(sp.beta - s.beta, -0.2, 0.2)
        self.i_beta = _clamp(self.i_beta + k * self.g["beta_ki"] * err * self.dt, -0.8, 0.8)
        out = self.i_beta + k * (self.g["beta_kp"] * err + self.g["yaw_damper"] * (s.r - self.r_lp))
        return _clamp(out, -1.0, 1.0)

    def update(self, s: FlightState, sp: Setpoint, qbar_pa: float) -> tuple[float, float, float, float]:
        k = self._sched(qbar_pa)
        out = (self._elevator(s, sp, k), self._aileron(s, sp, k), self._rudder(s, sp, k),
               self._throttle(s, sp))
        self.last = out
        return out
