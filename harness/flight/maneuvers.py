"""The maneuver library: named entries usable from a profile, parameters in unit-suffixed keys.

Each maneuver turns the current FlightState into an autopilot Setpoint every control tick
and says when it is done. ``ctx`` carries the reference the next maneuver inherits (heading,
altitude, airspeed), so a level hold after a 90 deg turn holds the new heading.
"""
from __future__ import annotations

import math
from typing import Any, ClassVar

from harness.flight.autopilot import FlightState, Setpoint, wrap
from harness.units import POSITIVE, Param, Range

_BANK = Range(-math.radians(85.0), math.radians(85.0))  # beyond is a knife edge, not a turn
_CYCLES = Range(1, 1000)

DEG = math.pi / 180.0


class ManeuverTimeout(RuntimeError):
    """A maneuver did not reach its target within its time limit."""


class Maneuver:
    NAME: ClassVar[str] = ""
    DESCRIPTION: ClassVar[str] = ""
    PARAMS: ClassVar[list[Param]] = []
    GROUND: ClassVar[bool] = False  # True if the maneuver is flown on the ground

    def __init__(self, params: dict[str, Any], envelope: dict[str, float]):
        self.p = params
        self.env = envelope
        self.t0 = 0.0

    # hooks ------------------------------------------------------------------------------
    def start(self, s: FlightState, ctx: dict) -> None:
        self.t0 = s.t_s
        self.ctx = ctx
        self.heading = self.p.get("heading") if self.p.get("heading") is not None else ctx["heading"]
        self.alt = self.p.get("alt") if self.p.get("alt") is not None else ctx["alt"]
        self.cas = self.p.get("cas") if self.p.get("cas") is not None else ctx["cas"]

    def command(self, s: FlightState) -> Setpoint:
        raise NotImplementedError

    def done(self, s: FlightState) -> bool:
        raise NotImplementedError

    def finish(self, s: FlightState, ctx: dict) -> None:
        """Update the inherited reference when the maneuver ends."""
        ctx.update(heading=self.heading, alt=self.alt, cas=self.cas)

    def expected_duration_s(self) -> float:
        return 60.0

    def time_limit_s(self) -> float:
        return 3.0 * self.expected_duration_s() + 60.0

    def targets(self) -> dict:
        """Targets for the flight log (SI), used by tests and reports."""
        return {}

    def hold(self, **kw) -> Setpoint:
        base = dict(heading=self.heading, alt=self.alt, cas=self.cas)
        base.update(kw)
        return Setpoint(**base)

    def elapsed(self, s: FlightState) -> float:
        return s.t_s - self.t0

    def steady(self, s: FlightState) -> bool:
        """Back in steady level flight on the held references (wings level, heading within
        1 deg, vertical speed under 1 m/s, CAS within 1 m/s): the next maneuver starts clean."""
        return (abs(s.roll) < 2 * DEG and abs(s.p) < 2 * DEG and abs(s.vd) < 1.0
                and abs(wrap(self.heading - s.yaw)) < 1 * DEG and abs(s.cas - self.cas) < 1.0)

    def settled(self, ok: bool, s: FlightState, hold_s: float) -> bool:
        """True once ``ok`` has held continuously for ``hold_s`` seconds."""
        if not ok:
            self.t_ok = None
            return False
        if getattr(self, "t_ok", None) is None:
            self.t_ok = s.t_s
        return s.t_s - self.t_ok > hold_s


_HOLD_PARAMS = [
    Param("heading", "angle", doc="heading to hold (default: inherited)"),
    Param("alt", "length", doc="altitude to hold, ellipsoid (default: inherited)"),
    Param("cas", "speed", doc="calibrated airspeed to hold (default: inherited)"),
]


class HoldGround(Maneuver):
    NAME = "hold_ground"
    DESCRIPTION = "stationary on the runway, brakes set, engine idle (for alignment)"
    PARAMS = [Param("duration", "time", required=True)]
    GROUND = True

    def command(self, s):
        return Setpoint(aileron=0.0, elevator=0.0, rudder=0.0, throttle=0.0)

    def done(self, s):
        return self.elapsed(s) >= self.p["duration"]

    def finish(self, s, ctx):
        ctx.update(heading=s.yaw)

    def expected_duration_s(self):
        return self.p["duration"]

    def targets(self):
        return {"duration_s": self.p["duration"]}


class Takeoff(Maneuver):
    NAME = "takeoff"
    DESCRIPTION = "takeoff roll, rotation and climb-out to a height above the runway"
    PARAMS = [Param("climb_to_agl", "length", default=150.0, range=POSITIVE),
              Param("rotate_cas", "speed"), Param("climb_cas", "speed")]
    GROUND = True

    def start(self, s, ctx):
        super().start(s, ctx)
        self.runway_heading = s.yaw
        self.heading = s.yaw
        self.rotate = self.p["rotate_cas"] or self.env["rotate_cas"]
        self.cas = self.p["climb_cas"] or self.env["climb_cas"]
        self.phase = "roll"
        self.t_rot = 0.0
        self.steer_kp = ctx["steer_kp"]

    def command(self, s):
        if self.phase == "roll" and s.cas >= self.rotate:
            self.phase, self.t_rot = "rotate", s.t_s
        if self.phase == "rotate" and not s.on_ground and s.agl_m > 15.0:
            self.phase = "climb"
        rudder = None
        if s.on_ground:
            # nose-wheel/rudder steering on the runway centre heading, with yaw-rate damping
            rudder = max(-1.0, min(1.0, -self.steer_kp * wrap(self.runway_heading - s.yaw)
                                   + 0.5 * self.steer_kp * s.r))
        if self.phase == "roll":
            # Differential braking holds the centre line while the rudder is still weak (a
            # pilot's toe brakes); faded out by 70 % of the rotation speed.
            brake = None
            if s.cas < 0.7 * self.rotate:
                err = wrap(self.runway_heading - s.yaw)
                brake = max(-0.5, min(0.5, 4.0 * err - 2.0 * s.r))
            return Setpoint(aileron=0.0, elevator=0.0, rudder=rudder, throttle=1.0,
                            brake_diff=brake)
        pitch = min(self.env["takeoff_pitch"], 2.5 * DEG * (s.t_s - self.t_rot))
        bank = 0.0 if s.on_ground else None
        return Setpoint(heading=self.runway_heading, bank=bank, pitch=pitch, rudder=rudder,
                        throttle=1.0, max_bank=10 * DEG)

    def done(self, s):
        return self.phase == "climb" and s.agl_m >= self.p["climb_to_agl"]

    def finish(self, s, ctx):
        ctx.update(heading=self.runway_heading, alt=s.alt_m, cas=self.cas, airborne=True)

    def expected_duration_s(self):
        return 60.0

    def targets(self):
        return {"climb_to_agl_m": self.p["climb_to_agl"], "rotate_cas_m_s": self.rotate}


class Climb(Maneuver):
    NAME = "climb"
    DESCRIPTION = "climb or descend to an altitude at a rate, heading and airspeed held"
    PARAMS = [Param("alt", "length", doc="target altitude (ellipsoid)"),
              Param("alt_change", "length", doc="or: change from the inherited altitude"),
              Param("rate", "speed", doc="climb/descent rate magnitude (default: 70% of max)",
                    range=POSITIVE),
              Param("heading", "angle"), Param("cas", "speed")]

    def start(self, s, ctx):
        super().start(s, ctx)
        if (self.p["alt"] is None) == (self.p["alt_change"] is None):
            raise ValueError(f"{self.NAME}: give exactly one of alt_<unit> and alt_change_<unit>")
        if self.p["alt_change"] is not None:
            self.alt = ctx["alt"] + self.p["alt_change"]
        if self.alt > self.env["ceiling"]:
            raise ValueError(f"{self.NAME}: target altitude {self.alt:.0f} m is above the "
                             f"ceiling {self.env['ceiling']:.0f} m")
        self.rate = abs(self.p["rate"] or 0.7 * self.env["max_climb_rate"])
        self.t_ok = None
        self.dh = abs(self.alt - s.alt_m)

    def command(self, s):
        # Airspeed first: when the throttle cannot hold the CAS, the climb rate is cut (to
        # 20 % at 5 m/s slow) rather than trading the speed margin to the stall.
        slow = self.cas - s.cas if -s.vd * (self.alt - s.alt_m) > 0.0 else 0.0
        rate = self.rate * min(max(1.0 - 0.16 * slow, 0.2), 1.0)
        return self.hold(climb_rate=rate, max_climb_rate=rate)

    def done(self, s):
        ok = abs(s.alt_m - self.alt) < 4.0 and abs(s.vd) < 1.0
        return self.settled(ok, s, 3.0)

    def expected_duration_s(self):
        return getattr(self, "dh", 300.0) / max(getattr(self, "rate", 5.0), 0.5) + 20.0

    def time_limit_s(self):
        return 2.5 * self.expected_duration_s() + 120.0

    def targets(self):
        return {"alt_m": self.alt, "rate_m_s": self.rate}


class Descend(Climb):
    NAME = "descend"
    DESCRIPTION = "alias of climb, for readability of profiles"


class Level(Maneuver):
    NAME = "level"
    DESCRIPTION = "level hold for a duration (heading, altitude and airspeed held)"
    PARAMS = [Param("duration", "time", required=True)] + _HOLD_PARAMS

    def command(self, s):
        return self.hold()

    def done(self, s):
        return self.elapsed(s) >= self.p["duration"]

    def expected_duration_s(self):
        return self.p["duration"]

    def time_limit_s(self):
        return self.p["duration"] + 1.0

    def targets(self):
        return {"heading_rad": self.heading, "alt_m": self.alt, "cas_m_s": self.cas}


class Turn(Maneuver):
    NAME = "turn"
    DESCRIPTION = "level turn at a bank angle through a heading change (+ right, 360 allowed)"
    PARAMS = [Param("bank", "angle", required=True, range=_BANK),
              Param("heading_change", "angle", required=True, doc="signed, + = right"),
              Param("alt", "length"), Param("cas", "speed")]

    def start(self, s, ctx):
        super().start(s, ctx)
        self.sign = 1.0 if self.p["heading_change"] >= 0 else -1.0
        self.v_start = max(s.tas, 10.0)
        self.final = wrap(self.heading + self.p["heading_change"])
        self.turned = wrap(s.yaw - self.heading) * 0.0
        self.last_yaw = s.yaw
        self.rollout = False
        self.t_ok = None

    def command(self, s):
        self.turned += wrap(s.yaw - self.last_yaw)
        self.last_yaw = s.yaw
        remaining = abs(self.p["heading_change"]) - self.sign * self.turned
        rate = 9.80665 * math.tan(abs(self.p["bank"])) / max(s.tas, 10.0)
        if not self.rollout and remaining < rate * 3.0:
            self.rollout = True
        if self.rollout:
            return Setpoint(heading=self.final, alt=self.alt, cas=self.cas,
                            max_bank=abs(self.p["bank"]))
        return Setpoint(bank=self.sign * abs(self.p["bank"]), alt=self.alt, cas=self.cas)

    def done(self, s):
        ok = self.rollout and abs(wrap(self.final - s.yaw)) < 0.5 * DEG and abs(s.roll) < 2 * DEG
        return self.settled(ok, s, 2.0)

    def finish(self, s, ctx):
        self.heading = self.final
        super().finish(s, ctx)

    def expected_duration_s(self):
        v = getattr(self, "v_start", 60.0)  # TAS at the start once flown (60 m/s: a guess)
        rate = 9.80665 * math.tan(max(abs(self.p["bank"]), 5 * DEG)) / v
        return abs(self.p["heading_change"]) / rate + 15.0

    def targets(self):
        return {"bank_rad": self.sign * abs(self.p["bank"]), "final_heading_rad": self.final,
                "alt_m": self.alt}


class BankToBank(Maneuver):
    NAME = "bank_to_bank"
    DESCRIPTION = "rolls from one bank angle to the opposite, a number of cycles"
    PARAMS = [Param("bank", "angle", required=True, range=_BANK),
              Param("cycles", "count", default=2, range=_CYCLES),
              Param("hold", "time", default=3.0, doc="time held at each bank")]

    def start(self, s, ctx):
        super().start(s, ctx)
        self.seq = [(1 if i % 2 == 0 else -1) * abs(self.p["bank"])
                    for i in range(2 * self.p["cycles"])]
        self.i = 0
        self.t_hit = None

    def command(self, s):
        if self.i < len(self.seq):
            target = self.seq[self.i]
            if abs(s.roll - target) < 2 * DEG:
                self.t_hit = self.t_hit if self.t_hit is not None else s.t_s
                if s.t_s - self.t_hit >= self.p["hold"]:
                    self.i += 1
                    self.t_hit = None
                    if self.i == len(self.seq):
                        self.heading = s.yaw
            return Setpoint(bank=target, alt=self.alt, cas=self.cas)
        return self.hold()

    def done(self, s):
        return self.settled(self.i >= len(self.seq) and self.steady(s), s, 2.0)

    def expected_duration_s(self):
        return 2 * self.p["cycles"] * (self.p["hold"] + 6.0) + 10.0

    def targets(self):
        return {"bank_rad": abs(self.p["bank"]), "cycles": self.p["cycles"]}


class _Excitation(Maneuver):
    """Open-loop surface input on one axis on top of the trimmed surface, other loops engaged."""

    PARAMS = [Param("axis", "text", required=True, choices=("elevator", "aileron", "rudder")),
              Param("amplitude", "norm", default=0.1, doc="surface command amplitude"),
              Param("pulse", "time", default=1.0, doc="unit pulse length"),
              Param("recovery", "time", default=10.0, doc="loops-engaged time after the input")]
    PATTERN: ClassVar[list[tuple[float, float]]] = []  # (units of pulse, sign)

    def start(self, s, ctx):
        super().start(s, ctx)
        self.base = ctx["last_controls"]
        edges, t = [], 0.0
        for units, sign in self.PATTERN:
            edges.append((t, t + units * self.p["pulse"], sign))
            t += units * self.p["pulse"]
        self.edges, self.t_input = edges, t

    def _input(self, s) -> float | None:
        te = self.elapsed(s)
        for a, b, sign in self.edges:
            if a <= te < b:
                return sign * self.p["amplitude"]
        return None

    def command(self, s):
        u = self._input(s)
        sp = self.hold()
        if u is None:
            return sp
        axis = self.p["axis"]
        if axis == "elevator":
            sp.elevator = self.base[0] + u
        elif axis == "aileron":
            sp.aileron = self.base[1] + u
        else:
            sp.rudder = self.base[2] + u
            sp.aileron = None
        return sp

    def done(self, s):
        return (self.elapsed(s) >= self.t_input + self.p["recovery"]
                and self.settled(self.steady(s), s, 1.0))

    def expected_duration_s(self):
        return sum(u for u, _ in self.PATTERN) * self.p["pulse"] + self.p["recovery"]

    def time_limit_s(self):
        return self.expected_duration_s() + 60.0

    def targets(self):
        return {"axis": self.p["axis"], "amplitude_norm": self.p["amplitude"],
                "pulse_s": self.p["pulse"]}


class Doublet(_Excitation):
    NAME = "doublet"
    DESCRIPTION = "doublet on elevator, aileron or rudder (+A, -A for one pulse each)"
    PATTERN = [(1.0, 1.0), (1.0, -1.0)]


class Input3211(_Excitation):
    NAME = "3211"
    DESCRIPTION = "3-2-1-1 multistep on elevator, aileron or rudder"
    PATTERN = [(3.0, 1.0), (2.0, -1.0), (1.0, 1.0), (1.0, -1.0)]


class Sideslip(Maneuver):
    NAME = "sideslip"
    DESCRIPTION = "steady-heading sideslip: rudder holds the sideslip, bank holds the heading"
    PARAMS = [Param("beta", "angle", doc="sideslip to hold (+ = wind from the right)"),
              Param("beta_fraction", "norm", doc="or: signed fraction of the aircraft's "
                    "max_beta (one card for every aircraft)"),
              Param("duration", "time", default=20.0), Param("ramp", "time", default=8.0)]

    def start(self, s, ctx):
        super().start(s, ctx)
        if (self.p["beta"] is None) == (self.p["beta_fraction"] is None):
            raise ValueError(f"{self.NAME}: give exactly one of beta_<unit> and "
                             "beta_fraction_norm")
        if self.p["beta"] is None:
            if not -1.0 <= self.p["beta_fraction"] <= 1.0:
                raise ValueError(f"sideslip: beta_fraction_norm = {self.p['beta_fraction']} "
                                 "outside [-1, 1]")
            self.p["beta"] = self.p["beta_fraction"] * self.env["max_beta"]
        if abs(self.p["beta"]) > self.env["max_beta"]:
            raise ValueError(f"sideslip: beta {self.p['beta'] / DEG:.1f} deg exceeds the "
                             f"aircraft's max_beta {self.env['max_beta'] / DEG:.1f} deg")

    def _beta_cmd(self, s):
        te, ramp, dur = self.elapsed(s), self.p["ramp"], self.p["duration"]
        frac = min(te / ramp, 1.0) if te < ramp + dur else max(0.0, 1.0 - (te - ramp - dur) / ramp)
        return frac * self.p["beta"]

    def command(self, s):
        return self.hold(beta=self._beta_cmd(s), max_bank=25 * DEG)

    def done(self, s):
        return self.elapsed(s) >= 2 * self.p["ramp"] + self.p["duration"] + 5.0

    def expected_duration_s(self):
        return 2 * self.p["ramp"] + self.p["duration"] + 5.0

    def time_limit_s(self):
        return self.expected_duration_s() + 1.0

    def targets(self):
        return {"beta_rad": self.p["beta"], "heading_rad": self.heading,
                "steady_from_s": self.p["ramp"] + min(10.0, 0.5 * self.p["duration"]),
                "steady_to_s": self.p["ramp"] + self.p["duration"]}


class RollerCoaster(Maneuver):
    NAME = "roller_coaster"
    DESCRIPTION = "pushover-pullup cycles between two load factors"
    PARAMS = [Param("nz_min", "load_factor", required=True),
              Param("nz_max", "load_factor", required=True),
              Param("cycles", "count", default=2, range=_CYCLES),
              Param("gamma_limit", "angle", default=10 * DEG, doc="flight-path angle at which "
                    "the load factor is reversed"),
              Param("min_phase", "time", default=3.0, doc="shortest push or pull, so the load "
                    "factor settles on its target even on a slow aircraft")]

    def start(self, s, ctx):
        super().start(s, ctx)
        for key in ("nz_min", "nz_max"):
            if not self.env["nz_min"] <= self.p[key] <= self.env["nz_max"]:
                raise ValueError(f"roller_coaster: {key}_g = {self.p[key]} outside the "
                                 f"aircraft's envelope [{self.env['nz_min']}, {self.env['nz_max']}]")
        self.phases = ["pull", "push"] * self.p["cycles"] + ["level"]
        self.i = 0
        self.phase_log: list[tuple[str, float, float]] = []
        self.t_phase = s.t_s
        self.recover_t = None

    def command(self, s):
        if self.i >= len(self.phases):
            return self.hold()
        phase = self.phases[self.i]
        lim = self.p["gamma_limit"]
        # A phase lasts min_phase unless the flight path reaches twice the limit first.
        long_enough = (s.t_s - self.t_phase >= self.p["min_phase"] or phase == "level"
                       or abs(s.gamma) > 2.0 * lim)
        switch = long_enough and ((phase == "pull" and s.gamma > lim)
                                  or (phase == "push" and s.gamma < -lim)
                                  or (phase == "level" and s.gamma > 0.0))
        if switch:
            self.phase_log.append((phase, self.t_phase, s.t_s))
            self.t_phase = s.t_s
            self.i += 1
            if self.i == len(self.phases):
                self.recover_t = s.t_s
        if self.i >= len(self.phases):
            return self.hold()
        phase = self.phases[self.i]
        nz = self.p["nz_min"] if phase == "push" else self.p["nz_max"]
        return Setpoint(nz_g=nz, heading=self.heading, cas=self.cas)

    def done(self, s):
        return (self.recover_t is not None and s.t_s - self.recover_t > 5.0
                and self.settled(self.steady(s), s, 2.0))

    def expected_duration_s(self):
        return 12.0 * self.p["cycles"] + 30.0

    def targets(self):
        return {"nz_min_g": self.p["nz_min"], "nz_max_g": self.p["nz_max"],
                "phases": [list(x) for x in getattr(self, "phase_log", [])]}


class WindupTurn(Maneuver):
    NAME = "windup_turn"
    DESCRIPTION = ("wind-up turn: load factor ramped up at constant airspeed, altitude traded "
                   "(throttle held, or raised up to the TOML's windup_throttle_max_norm)")
    PARAMS = [Param("nz_start", "load_factor", default=1.2),
              Param("nz_end", "load_factor", required=True),
              Param("duration", "time", default=30.0),
              Param("direction", "text", default="right", choices=("left", "right"))]

    GAMMA_LP_S = 0.5  # s, see _gamma_lp

    def start(self, s, ctx):
        super().start(s, ctx)
        if self.p["nz_end"] > self.env["nz_max"]:
            raise ValueError(f"windup_turn: nz_end_g = {self.p['nz_end']} exceeds the "
                             f"aircraft's nz_max {self.env['nz_max']}")
        if not 1.0 <= self.p["nz_start"] <= self.p["nz_end"]:
            raise ValueError(f"windup_turn: need 1 <= nz_start_g <= nz_end_g, got "
                             f"{self.p['nz_start']} and {self.p['nz_end']}")
        self.sign = 1.0 if self.p["direction"] == "right" else -1.0
        self.ramp_t0 = None
        self.t_end = None
        self.i_gamma = 0.0
        self.v_prev, self.vdot = None, 0.0
        self.gamma_f = None
        self.throttle = None
        self.recovered = False

    def nz_cmd(self, s) -> float:
        te = s.t_s - self.ramp_t0
        frac = min(max(te / self.p["duration"], 0.0), 1.0)
        return self.p["nz_start"] + frac * (self.p["nz_end"] - self.p["nz_start"])

    def _bank(self, s, nz_c: float) -> tuple[float, float]:
        """(bank, load factor) for the commanded load factor, holding the airspeed by the
        flight path.

        Vertical balance of a turn (Stevens & Lewis, ch. 2): V gamma_dot / g = nz cos(phi)
        - cos(gamma). Airspeed is held at constant throttle by the flight-path angle (too slow:
        descend), gamma_c from a PI on the CAS error; gamma is driven to gamma_c at a rate
        gamma_dot = k (gamma_c - gamma), giving cos(phi) = (cos(gamma) + V gamma_dot / g) / nz.
        """
        g, dt = self.ctx["gains"], self.ctx["dt_s"]
        gamma = self._gamma_lp(s.gamma, dt)
        err = s.cas - self.cas  # m/s, positive = too fast -> climb
        self.i_gamma = min(max(self.i_gamma + g["windup_gamma_ki"] * err * dt, -0.5), 0.3)
        gamma_c = min(max(self._gamma_ff(s, g["windup_gamma_ff"], dt)
                          + g["windup_gamma_kp"] * err + self.i_gamma, -0.6), 0.3)
        gdot = g["windup_gamma_rate"] * (gamma_c - gamma)
        # The pull (g) is bounded, and near the entry's 1.1 g more tightly: there the bank
        # from cos(phi) = vertical / nz moves 2 rad per g of vertical, so the full 0.3 g
        # rolled a fast aircraft (the F-16 at 180 m/s) back and forth through 15 deg.
        lim = 0.3 * min(1.0, max(nz_c - 1.0, 0.1) / 0.5)
        pull = min(max(max(s.tas, 10.0) * gdot / 9.80665, -lim), lim)
        vertical = math.cos(gamma) + pull
        # A 5 deg margin under the envelope's bank for the roll loop's tracking error (the
        # c172x overbanks 3 deg past a steady 57 deg command while its load factor rises). At
        # that bank the load factor is capped where the airspeed can still be held: the
        # card's nz is then not reached, and the grading records the miss.
        bank_lim = self.env["max_bank"] - 5 * DEG
        nz = min(nz_c, vertical / math.cos(bank_lim))
        return math.acos(min(max(vertical / nz, 0.0), 1.0)), nz

    def _gamma_lp(self, gamma: float, dt: float) -> float:
        """The flight path the bank is computed from, low-passed over GAMMA_LP_S. On the raw
        angle the bank command closed a loop at the control rate: aileron -> normal force
        (the F-16's flaperons: 0.04 of aileron moved nz by 0.4 g within a tick) -> vertical
        speed -> gamma -> bank -> commanded roll rate -> aileron, with a gain near 1 at
        25 Hz (the F-16 chattered +/-0.4 g through 1.1-1.2 g wind-ups: tracking RMS 0.10-0.18 g).
        The flight path itself moves at a fraction of a degree per second."""
        if self.gamma_f is None:
            self.gamma_f = gamma
        self.gamma_f += (gamma - self.gamma_f) * dt / (self.GAMMA_LP_S + dt)
        return self.gamma_f

    def _throttle(self, s) -> float:
        """The throttle during the ramp. With ``windup_throttle_max_norm`` 0 (the default) it
        stays where the entry left it (the card's constant throttle). With it, the throttle
        rises on the airspeed error (a PI with the speed loop's gains, started at the entry
        throttle) up to that maximum (the F-16: 1.0, full afterburner; its FCS doubles the
        command and runs the augmentation above 1): the drag of the load factor is met by
        thrust while there is thrust, and by the flight path (the nose drops) beyond.
        A fixed maximum from the entry instead would ask the F-16 in afterburner, whose
        excess thrust at 1.1 g is about half its weight, for a 30 deg climb."""
        g, dt = self.ctx["gains"], self.ctx["dt_s"]
        top = min(g.get("windup_throttle_max_norm", 0.0), 1.0)
        if top <= 0.0:
            return self.throttle
        err = self.cas - s.cas  # m/s, positive = too slow -> more thrust
        raw = self.i_throttle + g["speed_kp"] * err
        if 0.0 < raw < top or (raw >= top) == (err < 0.0):  # no wind-up at the stops
            self.i_throttle = min(max(self.i_throttle + g["speed_ki"] * err * dt, 0.0), top)
        return min(max(self.i_throttle + g["speed_kp"] * err, 0.0), top)

    def _gamma_ff(self, s, gain: float, dt: float) -> float:
        """Feedforward of the airspeed hold (``windup_gamma_ff`` x): the flight path at which
        the airspeed would stop changing. Along the path dV/dt = f_path - g sin(gamma), so
        with the same thrust and drag sin(gamma_0) = sin(gamma) + (dV/dt) / g, dV/dt from
        the TAS low-passed over 1 s. It anticipates the drag rising with the load factor
        (737 at 1.9 g: airspeed held to 1.0 m/s instead of 2.0); 0 on the F-16, whose
        roll/load-factor coupling it sets oscillating."""
        if self.v_prev is not None:
            self.vdot += ((s.tas - self.v_prev) / dt - self.vdot) * min(dt / 1.0, 1.0)
        self.v_prev = s.tas
        sin0 = min(max(math.sin(s.gamma) + self.vdot / 9.80665, -0.5), 0.5)
        return gain * math.asin(sin0)

    def command(self, s):
        entry_bank = math.acos(min(1.0 / self.p["nz_start"], 1.0))
        if self.ramp_t0 is None:  # roll into the entry bank with the attitude loops
            if abs(s.roll - self.sign * entry_bank) < 2 * DEG and abs(s.p) < 1 * DEG:
                self.ramp_t0 = s.t_s
                self.throttle = self.i_throttle = self.ctx["throttle"]()
                self.entry_cas = s.cas
                self.bank_c = entry_bank
            return Setpoint(bank=self.sign * entry_bank, alt=self.alt, cas=self.cas)
        if self.t_end is None and s.t_s - self.ramp_t0 >= self.p["duration"]:
            self.t_end = s.t_s
        if self.t_end is not None:
            return self._recover(s)
        bank, nz = self._bank(s, self.nz_cmd(s))
        self.throttle = self._throttle(s)
        # The bank moves at most 10 deg/s here: the ramp needs a few deg/s, and a faster
        # bank (the F-16's 30 deg/s command rate) let the flight-path loop roll it back and
        # forth through the entry.
        step = 10 * DEG * self.ctx["dt_s"]
        self.bank_c = bank = min(max(bank, self.bank_c - step), self.bank_c + step)
        return Setpoint(bank=self.sign * bank, nz_g=nz, throttle=self.throttle)

    def _recover(self, s):
        """Roll out keeping the vertical balance (nz = cos(gamma) / cos(phi)) so the load
        factor falls with the bank instead of spiking, then hold the new altitude."""
        if not self.recovered and abs(s.roll) < 5 * DEG:
            self.recovered = True
            self.heading, self.alt = s.yaw, s.alt_m
        if self.recovered:
            return self.hold()
        nz = min(max(math.cos(s.gamma) / math.cos(s.roll), 1.0), self.p["nz_end"])
        return Setpoint(bank=0.0, nz_g=nz, throttle=self.throttle)

    def done(self, s):
        return (self.t_end is not None and self.recovered and s.t_s - self.t_end > 10.0
                and self.settled(self.steady(s), s, 2.0))

    def expected_duration_s(self):
        return self.p["duration"] + 25.0

    def targets(self):
        return {"nz_start_g": self.p["nz_start"], "nz_end_g": self.p["nz_end"],
                "ramp_from_t_s": self.ramp_t0, "duration_s": self.p["duration"],
                "cas_m_s": self.cas}


class Accelerate(Maneuver):
    NAME = "accelerate"
    DESCRIPTION = "level acceleration or deceleration to a calibrated airspeed"
    PARAMS = [Param("cas", "speed", doc="target airspeed"),
              Param("cas_change", "speed", doc="or: change from the inherited airspeed"),
              Param("alt", "length"), Param("heading", "angle")]

    def start(self, s, ctx):
        super().start(s, ctx)
        if (self.p["cas"] is None) == (self.p["cas_change"] is None):
            raise ValueError(f"{self.NAME}: give exactly one of cas_<unit> and cas_change_<unit>")
        if self.p["cas_change"] is not None:
            self.cas = ctx["cas"] + self.p["cas_change"]
        lo = 1.25 * self.env["stall_cas"]
        hi = min(1.3 * self.env["cruise_cas"], 0.95 * self.env["vne_cas"])
        if not lo <= self.cas <= hi:
            raise ValueError(f"{self.NAME}: cas {self.cas:.1f} m/s outside [{lo:.1f}, {hi:.1f}] "
                             "m/s (1.25 x stall to the lower of 1.3 x cruise and 0.95 x Vne)")
        self.t_ok = None
        self.cas_ref = s.cas

    # The airspeed reference moves to the target at most this fast (m/s^2, 0.3 g): the F-16
    # in full afterburner gained 8 m/s^2 from 100 m/s and, as the lift grew with V^2 faster
    # than the attitude loop lowered the nose, climbed 21 m off its altitude (15 m allowed).
    RATE_M_S2 = 3.0

    def command(self, s):
        step = self.RATE_M_S2 * self.ctx["dt_s"]
        self.cas_ref = min(max(self.cas, self.cas_ref - step), self.cas_ref + step)
        return self.hold(cas=self.cas_ref)

    def done(self, s):
        ok = abs(s.cas - self.cas) < 0.5
        return self.settled(ok, s, 3.0)

    def expected_duration_s(self):
        return 60.0

    def targets(self):
        return {"cas_m_s": self.cas, "alt_m": self.alt}


class Decelerate(Accelerate):
    NAME = "decelerate"
    DESCRIPTION = "alias of accelerate"


class Waypoints(Maneuver):
    NAME = "waypoints"
    DESCRIPTION = "legs direct to a list of [lat_deg, lon_deg, alt_m] waypoints"
    PARAMS = [Param("points", "points", required=True),
              Param("capture_radius", "length", default=300.0, range=POSITIVE), Param("cas", "speed"),
              Param("max_bank", "angle", default=45 * DEG, doc="bank limit on the legs (at "
                    "most the aircraft's max_bank less 5 deg)")]

    def start(self, s, ctx):
        super().start(s, ctx)
        self.pts = [(la * DEG, lo * DEG, h) for la, lo, h in self.p["points"]]
        self.i = 0
        self.captures: list[dict] = []

    def _dist_bearing(self, s, wp):
        dn = (wp[0] - s.lat_rad) * 6378137.0
        de = wrap(wp[1] - s.lon_rad) * 6378137.0 * math.cos(s.lat_rad)
        return math.hypot(dn, de), math.atan2(de, dn)

    def command(self, s):
        if self.i >= len(self.pts):
            return self.hold()
        wp = self.pts[self.i]
        d, brg = self._dist_bearing(s, wp)
        if d < self.p["capture_radius"]:
            self.captures.append({"index": self.i, "t_s": s.t_s, "dist_m": d,
                                  "alt_err_m": s.alt_m - wp[2]})
            self.i += 1
            self.heading = s.yaw
            return self.command(s)
        bank = min(self.p["max_bank"], self.env["max_bank"] - 5 * DEG)
        radius = s.tas ** 2 / (9.80665 * math.tan(bank))  # level-turn radius at that bank
        if abs(wrap(brg - s.yaw)) > 60 * DEG and d < 2.0 * radius:
            # The waypoint is inside the turn circle: pursuing it would orbit it. Fly on
            # straight until it is far enough to turn onto it.
            self.alt = wp[2]
            return self.hold(heading=s.yaw, max_bank=bank)
        self.heading, self.alt = brg, wp[2]
        return self.hold(max_bank=bank)

    def done(self, s):
        return self.i >= len(self.pts) and self.settled(self.steady(s), s, 1.0)

    def expected_duration_s(self):
        return 120.0 * len(self.p["points"])

    def time_limit_s(self):
        return 600.0 * len(self.p["points"])

    def targets(self):
        return {"points": self.p["points"], "captures": getattr(self, "captures", []),
                "capture_radius_m": self.p["capture_radius"]}


MANEUVERS: dict[str, type[Maneuver]] = {
    cls.NAME: cls for cls in (HoldGround, Takeoff, Climb, Descend, Level, Turn, BankToBank,
                              Doublet, Input3211, Sideslip, RollerCoaster, WindupTurn,
                              Accelerate, Decelerate, Waypoints)
}
