"""Fly a profile on an aircraft with JSBSim and the harness autopilot; return the Truth."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from harness import conventions as c
from harness.config import TURBULENCE_SEVERITY, AircraftConfig, Profile
from harness.flight.autopilot import Autopilot, FlightState
from harness.flight.grading import grade_segment, misses
from harness.flight.jsbsim_model import (INTEGRATORS_HIGH_ORDER, REC, RECORD_PROPS,
                                         RECORD_SCALE, JsbsimAircraft, StartCondition)
from harness.flight.maneuvers import MANEUVERS, Maneuver, ManeuverTimeout
from harness.flight.stepping import TickLog, TickPlan
from harness.flight.truth import TRUTH_INCREMENT_MODES, HighRateIntegrator, build_truth

_SETTLE_S = 5.0  # runway starts: seconds of settling on the gear before t_s = 0
# "integrated" truth: JSBSim's internal rate is the smallest multiple of the truth rate at
# or above this, so the increments integrate the motion at >= 1 kHz.
MIN_INTEGRATED_SIM_RATE_HZ = 1000.0


def sim_substeps(truth_rate_hz: float, setting: int, truth_increments: str) -> int:
    """JSBSim steps per truth sample: the profile's sim_substeps, raised in the integrated
    mode until truth_rate * substeps >= MIN_INTEGRATED_SIM_RATE_HZ."""
    if truth_increments not in TRUTH_INCREMENT_MODES:
        raise ValueError(f"--truth-increments {truth_increments!r}: choose one of "
                         f"{', '.join(TRUTH_INCREMENT_MODES)}")
    sub = int(setting)
    if truth_increments == "integrated":
        sub = max(sub, math.ceil(MIN_INTEGRATED_SIM_RATE_HZ / truth_rate_hz - 1e-9))
    return sub


class FlightFailure(RuntimeError):
    """The flight failed part-way; ``partial`` holds the truth flown until then."""

    def __init__(self, reason: str, partial: "FlightResult | None", kind: str = "physical"):
        super().__init__(reason)
        self.reason = reason
        self.partial = partial
        self.kind = kind  # "envelope", "physical", "timeout" or "input"


@dataclass
class FlightResult:
    truth: pd.DataFrame
    segments: list[dict] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def misses(self) -> list[str]:
        """Targets or envelope limits not met (advisory targets excluded), one line each."""
        return misses(self.segments)


def build_maneuvers(profile: Profile, aircraft: AircraftConfig) -> list[Maneuver]:
    env = dict(aircraft.envelope)
    env["takeoff_pitch"] = aircraft.start["takeoff_pitch"]
    out = []
    for spec in profile.maneuvers:
        cls = MANEUVERS[spec.type]
        p = spec.params
        bank = p.get("bank")
        if bank is not None and abs(bank) > env["max_bank"] + 1e-9:
            raise ValueError(f"{spec.where}: bank {math.degrees(bank):.0f} deg exceeds "
                             f"{aircraft.name}'s max_bank {math.degrees(env['max_bank']):.0f} deg")
        alt = p.get("alt")
        if alt is not None and alt > env["ceiling"]:
            raise ValueError(f"{spec.where}: altitude {alt:.0f} m is above {aircraft.name}'s "
                             f"ceiling {env['ceiling']:.0f} m")
        if spec.type == "takeoff" and profile.start["mode"] != "runway":
            raise ValueError(f"{spec.where}: takeoff needs a runway start")
        out.append(cls(dict(p), env))
    return out


class _Recorder:
    """Preallocated chunks of recorded rows; never grows a DataFrame per step.

    ``first_chunk``: the rows of the first block (default ``chunk``). A batch flight sizes
    it for the whole expected flight, so that :meth:`arrays` (``final``) hands that block
    out as it is instead of concatenating: a copy of an hour's rows is 250 MB of fresh
    memory (2 s of CPU on this VM with numpy's huge-page advice, which harness/__init__.py
    switches off; still ~0.1 s and the memory without it). Rows never written are never touched, so an
    over-estimate costs address space only."""

    def __init__(self, n_cols: int, chunk: int = 60_000, first_chunk: int | None = None):
        self.n_cols, self.chunk = n_cols, chunk
        self.first_chunk = int(first_chunk or chunk)
        self.blocks: list[np.ndarray] = []
        self.man: list[np.ndarray] = []
        self.k = self.cap = 0

    def new_block(self) -> None:
        n = self.chunk if self.blocks else self.first_chunk
        self.blocks.append(np.empty((n, self.n_cols)))
        self.man.append(np.empty(n, dtype=np.int32))
        self.k, self.cap = 0, n

    def row(self, maneuver_index: int) -> np.ndarray:
        if self.k == self.cap:
            self.new_block()
        self.man[-1][self.k] = maneuver_index
        r = self.blocks[-1][self.k]
        self.k += 1
        return r

    def write(self, x: np.ndarray, maneuver_index: int) -> None:
        """Append rows ``x`` (n, n_cols; JSBSim units; a control tick's samples), crossing
        into new blocks exactly where :meth:`row` would."""
        self.write_rows(x, np.broadcast_to(maneuver_index, (len(x),)))

    def write_rows(self, x: np.ndarray, maneuver: np.ndarray) -> None:
        """:meth:`write` with a maneuver index per row (a batch of ticks)."""
        pos = 0
        while pos < len(x):
            if self.k == self.cap:
                self.new_block()
            n = min(self.cap - self.k, len(x) - pos)
            self.blocks[-1][self.k:self.k + n] = x[pos:pos + n]
            self.man[-1][self.k:self.k + n] = maneuver[pos:pos + n]
            self.k += n
            pos += n

    def last(self) -> np.ndarray:
        return self.blocks[-1][self.k - 1]

    def restart_from_last(self) -> None:
        """Forget every row but the last (live flights: the rows were handed out); the
        last one stays as the next chunk's first row (its differences need it)."""
        last, last_man = self.blocks[-1][self.k - 1].copy(), self.man[-1][self.k - 1]
        self.blocks, self.man = [], []
        self.new_block()
        self.blocks[-1][0] = last
        self.man[-1][0] = last_man
        self.k = 1

    def arrays(self, final: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(rows in SI, maneuver index per row). ``final`` (no row is written after it):
        a single block is scaled in place and handed out without a copy."""
        if not self.blocks:
            return np.empty((0, self.n_cols)), np.empty(0, dtype=np.int32)
        if final and len(self.blocks) == 1:
            raw, man = self.blocks[0][: self.k], self.man[0][: self.k]
        else:
            raw = np.concatenate(self.blocks[:-1] + [self.blocks[-1][: self.k]])
            man = np.concatenate(self.man[:-1] + [self.man[-1][: self.k]])
        raw *= RECORD_SCALE
        return raw, man


# The recorded properties the controllers see, in FlightState's field order (after t_s).
_STATE_PROPS = ("position/lat-geod-rad", "position/long-gc-rad", "position/geod-alt-ft",
                "position/h-agl-ft", "velocities/v-north-fps", "velocities/v-east-fps",
                "velocities/v-down-fps", "attitude/phi-rad", "attitude/theta-rad",
                "attitude/psi-rad", "velocities/pi-rad_sec", "velocities/qi-rad_sec",
                "velocities/ri-rad_sec", "velocities/vc-fps", "velocities/vtrue-fps",
                "aero/alpha-rad", "aero/beta-rad")
_STATE_FIELDS = ("lat_rad", "lon_rad", "alt_m", "agl_m", "vn", "ve", "vd", "roll", "pitch",
                 "yaw", "p", "q", "r", "cas", "tas", "alpha", "beta")
_STATE_IDX = tuple(REC[n] for n in _STATE_PROPS)
_STATE_SCALE = tuple(float(RECORD_SCALE[i]) for i in _STATE_IDX)
_FBZ, _MASS, _WOW = REC["forces/fbz-total-lbs"], REC["inertia/mass-slugs"], REC["gear/wow"]
_FBZ_SCALE, _MASS_SCALE = float(RECORD_SCALE[_FBZ]), float(RECORD_SCALE[_MASS])


def _state(t_s: float, r: list) -> FlightState:
    """The FlightState of one recorded row ``r`` already in SI (row * RECORD_SCALE)."""
    return FlightState(t_s=t_s, **{k: r[i] for k, i in zip(_STATE_FIELDS, _STATE_IDX)},
                       nz_g=-r[_FBZ] / r[_MASS] / c.G0_M_S2, on_ground=r[_WOW] > 0.5)


# FlightState built positionally when its fields are (t_s, these 17, nz_g, on_ground), the
# cheaper call; by keyword otherwise (the dataclass is the autopilot's and may change).
_STATE_POSITIONAL = tuple(f.name for f in dataclasses.fields(FlightState)) == (
    ("t_s",) + _STATE_FIELDS + ("nz_g", "on_ground"))
_STATE_IDX_A = np.array(_STATE_IDX)
_STATE_SCALE_A = np.array(_STATE_SCALE)


def _state_index(plan) -> np.ndarray:
    """Where in a tick's flat values (TickPlan.fly_flat) _state_flat finds its inputs: the
    last sample's 17 state properties, then its total z force, mass and weight on wheels."""
    last = np.asarray(plan.rec_idx)[-1]
    return np.concatenate([last[_STATE_IDX_A], last[[_FBZ, _MASS, _WOW]]])


def _state_flat(t_s: float, v: np.ndarray, idx: np.ndarray) -> FlightState:
    """:func:`_state` of the tick's last sample, read from the flat values ``v`` (JSBSim
    units) at ``idx`` (:func:`_state_index`): only the used values scaled (the same
    products as row * RECORD_SCALE)."""
    r = v[idx]
    vals = (r[:17] * _STATE_SCALE_A).tolist()
    nz = -float(r[17] * _FBZ_SCALE) / float(r[18] * _MASS_SCALE) / c.G0_M_S2
    if _STATE_POSITIONAL:
        return FlightState(t_s, *vals, nz, bool(r[19] > 0.5))
    return FlightState(t_s=t_s, **dict(zip(_STATE_FIELDS, vals)), nz_g=nz,
                       on_ground=bool(r[19] > 0.5))


def _check_envelope(s: FlightState, env: dict, airborne: bool) -> str | None:
    """The envelope guard: the aircraft's limits (TOML [envelope]), checked every tick."""
    if s.cas > env["vne_cas"]:
        return f"CAS {s.cas:.1f} m/s above Vne/Vmo {env['vne_cas']:.1f} m/s"
    if not airborne:
        return None
    if not env["nz_min"] <= s.nz_g <= env["nz_max"]:
        return (f"load factor {s.nz_g:.2f} g outside [{env['nz_min']:g}, {env['nz_max']:g}] g")
    if abs(s.roll) > env["max_bank"]:
        return (f"bank {math.degrees(s.roll):.1f} deg beyond max_bank "
                f"{math.degrees(env['max_bank']):.0f} deg")
    return None


def _check_physical(s: FlightState, env: dict, airborne: bool, stall_t: list) -> str | None:
    isfinite = math.isfinite
    if not (isfinite(s.alt_m) and isfinite(s.vn) and isfinite(s.roll) and isfinite(s.pitch)
            and isfinite(s.cas)):
        return "the simulation produced NaN/inf values"
    if airborne:
        if s.agl_m < 0.5 or s.on_ground:
            return f"ground impact at t = {s.t_s:.2f} s (height above ground {s.agl_m:.1f} m)"
        if s.alpha > env["alpha_max"] or s.cas < 0.9 * env["stall_cas"]:
            stall_t[0] = stall_t[0] if stall_t[0] is not None else s.t_s
            if s.t_s - stall_t[0] > 1.0:
                return (f"stall at t = {stall_t[0]:.2f} s (alpha {math.degrees(s.alpha):.1f} deg, "
                        f"CAS {s.cas:.1f} m/s)")
        else:
            stall_t[0] = None
    return None


_VIBRATION_STREAM = 0x564942  # "VIB": the mount vibration's own random stream


def _mount_vibration(aircraft: AircraftConfig, seed: int, h_s: float, wanted: bool | None):
    """The aircraft's MountVibration, or None (no active [vibration] table, or ``wanted``
    False, or None with the table's ``enabled = false``); its noise comes from
    SeedSequence((seed, "VIB")) so that it never shifts another stream."""
    spec = aircraft.vibration
    if wanted and (spec is None or not spec.active):
        raise ValueError(f"--vibration: {aircraft.path} has no [vibration] table with a "
                         "non-zero amplitude")
    if spec is None or not spec.active or not (spec.enabled if wanted is None else wanted):
        return None
    from harness.flight.vibration import MountVibration  # scipy.signal: only when used
    rng = np.random.default_rng(np.random.SeedSequence((int(seed), _VIBRATION_STREAM)))
    return MountVibration(spec, rng, h_s)


def _shaft_hz(aircraft: AircraftConfig, rpm_log):
    """t -> shaft frequency (Hz): the [vibration] table's fixed shaft_hz, or engine 0's RPM
    logged once per control tick, linearly interpolated."""
    spec = aircraft.vibration
    if spec is not None and spec.shaft_hz > 0.0:
        return lambda t: np.full(np.shape(t), spec.shaft_hz)
    return lambda t: np.interp(t, rpm_log[0], rpm_log[1]) / 60.0


def fly(profile: Profile, aircraft: AircraftConfig, truth_rate_hz: float | None = None,
        seed: int | None = None, progress: bool = False,
        truth_increments: str = "integrated", vibration: bool | None = None) -> FlightResult:
    """Fly ``profile`` on ``aircraft``; raise FlightFailure (with the partial truth) if the
    flight fails physically, ValueError for bad input, TrimError if JSBSim cannot trim.

    ``truth_increments``: "integrated" (JSBSim at >= 1 kHz, increments integrated from its
    body rate and specific force) or "inverted" (JSBSim at the truth rate, increments solved
    from the sampled trajectory; faster). See harness.flight.truth. ``vibration``: apply the
    aircraft's [vibration] table at the mount (integrated mode only; None = the table's
    ``enabled``). See harness.flight.vibration."""
    gen = _fly_gen(profile, aircraft, truth_rate_hz, seed, progress, truth_increments,
                   vibration, None)
    try:
        next(gen)  # without chunks the generator never yields
    except StopIteration as stop:
        return stop.value
    raise RuntimeError("fly: the batch flight yielded a chunk")


def fly_chunks(profile: Profile, aircraft: AircraftConfig, chunk_s: float,
               truth_rate_hz: float | None = None, seed: int | None = None,
               vibration: bool | None = None, first_chunk_s: float | None = None):
    """The flight of :func:`fly` ("integrated" truth) handed out as it is flown: yields
    Truth frames of consecutive rows, a new one after every control tick that completes
    ``chunk_s`` seconds of truth (the last one at the end), each row exactly the row
    :func:`fly` gives (the rows are dropped once handed out, so memory stays bounded).
    Returns (StopIteration value) a FlightResult with the segments and an empty truth (no
    grading: that needs the whole truth). A physical failure yields the rows flown so far,
    then raises FlightFailure with ``partial`` None. ``first_chunk_s``: a shorter first
    chunk (a live stream's first position), default ``chunk_s``."""
    for v in (chunk_s, first_chunk_s if first_chunk_s is not None else chunk_s):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"chunk_s {v!r}: expected seconds > 0")
    return (yield from _fly_gen(profile, aircraft, truth_rate_hz, seed, False, "integrated",
                                vibration, chunk_s, first_chunk_s))


def _expected_rows(maneuvers, rate: float) -> int:
    """Truth rows to reserve for a batch flight: 1.5 times the maneuvers' expected
    duration plus two minutes (a longer flight continues in 60,000-row blocks)."""
    return int(rate * (1.5 * sum(m.expected_duration_s() for m in maneuvers) + 120.0)) + 1


def _fly_gen(profile, aircraft, truth_rate_hz, seed, progress, truth_increments, vibration,
             chunk_s, first_chunk_s=None):
    """The flight loop of :func:`fly` / :func:`fly_chunks` (``chunk_s`` None: batch)."""
    import time

    from tqdm import tqdm

    wall0 = time.perf_counter()
    settings = profile.settings
    rate = float(truth_rate_hz or settings["truth_rate"])
    sub = sim_substeps(rate, settings["sim_substeps"], truth_increments)
    if vibration and truth_increments != "integrated":
        raise ValueError("--vibration needs --truth-increments integrated (it is applied at "
                         "JSBSim's internal rate)")
    dt_truth = 1.0 / rate
    ctrl_every = max(1, int(round(rate * sub / settings["control_rate"])))
    if ctrl_every % sub:
        ctrl_every = sub * max(1, round(ctrl_every / sub))  # a tick ends on a truth sample
    seed = int(settings["seed"] if seed is None else seed)
    maneuvers = build_maneuvers(profile, aircraft)

    ac = JsbsimAircraft(aircraft.jsbsim_model, dt_truth / sub,
                        INTEGRATORS_HIGH_ORDER if truth_increments == "integrated" else None)
    env = profile.environment
    wn, we, wd = profile.wind_ned_m_s
    ac.set_environment(wn, we, wd, 0, seed + 1, env["turbulence_wind"])
    st = profile.start
    on_ground = st["mode"] == "runway"
    alt0 = st["alt"] if st["alt"] is not None else aircraft.start["alt"]
    start = StartCondition(st["lat"], st["lon"], alt0, st["heading"],
                           st["cas"] or aircraft.start["cas"], on_ground,
                           terrain_alt_m=alt0 if on_ground else 0.0,
                           flaps_norm=aircraft.start["takeoff_flaps"] if on_ground else 0.0)
    ac.initialise(start)
    buf = np.zeros(len(RECORD_PROPS))
    if on_ground:
        ac.fdm["ic/h-agl-ft"] = aircraft.start["ground_cg_height"] / c.FT_TO_M
        ac.fdm.run_ic()
        ac.fdm["propulsion/set-running"] = -1
        ac.set_brakes(1.0)
        for _ in range(int(_SETTLE_S / ac.dt_s)):
            ac.set_controls(0.0, 0.0, 0.0, 0.0)
            ac.step()
    # Turbulence is switched on after the trim (JSBSim cannot trim in gusts).
    ac.set_environment(wn, we, wd, TURBULENCE_SEVERITY[env["turbulence"]], seed + 1,
                       env["turbulence_wind"])
    ap = Autopilot(aircraft.gains, aircraft.envelope, ctrl_every * ac.dt_s)
    ap.reset(0.0, 0.0, 0.0, ac.throttle(), 0.0)
    ac.read_raw(buf)
    s = _state(0.0, (buf * RECORD_SCALE).tolist())
    # Seed the loops with the trimmed surfaces so the first maneuver starts without a bump.
    ap.reset(buf[REC["fcs/elevator-cmd-norm"]], buf[REC["fcs/aileron-cmd-norm"]],
             buf[REC["fcs/rudder-cmd-norm"]], ac.throttle(), s.pitch)
    ctx = {"heading": s.yaw, "alt": s.alt_m, "cas": s.cas if not on_ground else 0.0,
           "steer_kp": aircraft.gains["steer_kp"], "last_controls": ap.last,
           "gains": aircraft.gains, "dt_s": ap.dt, "throttle": lambda: ap.last[3]}

    hri, rpm_log = None, ([0.0], [ac.engine_rpm()])
    if truth_increments == "integrated":
        vib = _mount_vibration(aircraft, seed, ac.dt_s, vibration)
        hri = HighRateIntegrator(sub, ac.dt_s, aircraft.imu_lever_arm_b_m, vibration=vib,
                                 shaft_hz=_shaft_hz(aircraft, rpm_log),
                                 expected_intervals=0 if chunk_s else _expected_rows(
                                     maneuvers, rate))
        hri.mass_kg = buf[REC["inertia/mass-slugs"]] * RECORD_SCALE[REC["inertia/mass-slugs"]]
        hri.row()[:] = [g() for g in ac.high_rate_getters]
    plan = TickPlan(ac.fdm.run, ctrl_every // sub, sub,
                    ac.high_rate_getters if hri is not None else None, ac._getters)
    state_idx = _state_index(plan)
    # the tick's rows go to the integrator and recorder in batches of 100 ticks (2 s at
    # 50 Hz); with mount vibration every tick (its block reduction uses the current mass)
    log = TickLog(plan, 1 if hri is not None and hri.vibration is not None else 100)
    # live: a chunk's rows (plus a tick) per block instead of 60,000 (bounded memory)
    rec = (_Recorder(len(RECORD_PROPS), int(round(chunk_s * rate)) + ctrl_every // sub + 2)
           if chunk_s else _Recorder(len(RECORD_PROPS), first_chunk=_expected_rows(
               maneuvers, rate)))
    names = [f"{i:02d}:{m.NAME}" for i, m in enumerate(maneuvers)]
    segments: list[dict] = []
    k = 0  # truth sample counter; t_s = k * dt_truth
    next_bar = int(rate)
    row = rec.row(0)
    row[:] = buf
    airborne = not on_ground
    stall_t = [None]
    total = sum(m.expected_duration_s() for m in maneuvers)
    bar = tqdm(total=round(total), unit="sim s", disable=not progress, leave=False,
               desc=f"fly {profile.name} / {aircraft.name}")

    chunk_k = int(round(chunk_s * rate)) if chunk_s else 0
    next_chunk = max(int(round((first_chunk_s or chunk_s or 0) * rate)), 1)
    taken = [0]  # taken: truth index of the recorder's row 0

    def take_chunk() -> pd.DataFrame:
        """The rows recorded since the last chunk (live flights), built like result()'s;
        the previous chunk's last row is built again for the differences, then dropped."""
        log.flush(hri, rec)
        raw, man = rec.arrays()
        k0 = taken[0]
        integ = None
        if hri is not None:
            z = np.zeros((1, 3))
            integ = tuple(np.concatenate([z, a]) for a in hri.take())
        t = np.arange(k0, k0 + len(raw)) * dt_truth
        truth = build_truth(t, raw, man, names, aircraft.imu_lever_arm_b_m, integ)
        rec.restart_from_last()
        taken[0] = k0 + len(raw) - 1
        return truth.iloc[1:] if k0 > 0 else truth

    def result() -> FlightResult:
        log.flush(hri, rec)
        raw, man = rec.arrays(final=True)
        t = np.arange(len(raw)) * dt_truth
        integ = hri.finish() if hri is not None else None
        truth = build_truth(t, raw, man, names, aircraft.imu_lever_arm_b_m, integ)
        for seg, m in zip(segments, maneuvers):
            if "t_end_s" in seg:  # graded from the truth, not from the controllers
                seg["grades"] = grade_segment(seg, truth, aircraft.envelope,
                                              bool(m.p.get("advisory")), m.GROUND)
        return FlightResult(truth, segments, time.perf_counter() - wall0)

    try:
        for i, m in enumerate(maneuvers):
            m.start(s, ctx)
            seg = {"index": i, "type": m.NAME, "label": names[i], "t_start_s": s.t_s}
            segments.append(seg)
            limit = m.time_limit_s()
            controls = ap.last
            while not m.done(s):
                if s.t_s - seg["t_start_s"] > limit:
                    raise ManeuverTimeout(
                        f"maneuver #{i + 1} '{m.NAME}' did not reach its target within "
                        f"{limit:.0f} s on {aircraft.name}")
                # One control tick: command, then fly ctrl_every JSBSim steps, recording
                # every sub-th step as a truth sample.
                sp = m.command(s)
                controls = ap.update(s, sp, ac.qbar_pa())
                if sp.brake_diff is not None:
                    ac.set_brakes_lr(max(0.0, -sp.brake_diff), max(0.0, sp.brake_diff))
                else:
                    ac.set_brakes(1.0 if m.NAME == "hold_ground" else 0.0)
                ac.set_controls(*controls)
                v = plan.fly_flat()
                k += plan.n_samples
                log.add(v, i, hri, rec)
                s = _state_flat(k * dt_truth, v, state_idx)
                if hri is not None and hri.vibration is not None:
                    rpm_log[0].append(s.t_s)
                    rpm_log[1].append(ac.engine_rpm())
                    hri.mass_kg = rec.last()[REC["inertia/mass-slugs"]] * RECORD_SCALE[
                        REC["inertia/mass-slugs"]]
                if k >= next_bar:
                    bar.update(1)
                    next_bar += int(rate)
                if not airborne and not m.GROUND:
                    airborne = True
                if m.NAME == "takeoff" and s.agl_m > 20.0:
                    airborne = True
                    if aircraft.start["retractable_gear"]:
                        ac.set_gear(False)
                why = _check_physical(s, aircraft.envelope, airborne and not m.GROUND, stall_t)
                if why:
                    raise FlightFailure(f"{why} during maneuver #{i + 1} '{m.NAME}'", None)
                why = _check_envelope(s, aircraft.envelope, airborne and not m.GROUND)
                if why:
                    raise FlightFailure(f"envelope: {why} at t = {s.t_s:.2f} s during "
                                        f"maneuver #{i + 1} '{m.NAME}'", None, "envelope")
                if chunk_k and k >= next_chunk:
                    yield take_chunk()
                    next_chunk = k + chunk_k
            ctx["last_controls"] = ap.trim_estimate()
            m.finish(s, ctx)
            seg["t_end_s"] = s.t_s
            seg["targets"] = m.targets()
    except (FlightFailure, ManeuverTimeout, ValueError) as exc:
        bar.close()
        kind = (exc.kind if isinstance(exc, FlightFailure) else
                "timeout" if isinstance(exc, ManeuverTimeout) else "input")
        if chunk_k:
            if k > taken[0]:
                yield take_chunk()
            raise FlightFailure(str(exc), None, kind) from exc
        raise FlightFailure(str(exc), result(), kind) from exc
    bar.close()
    if chunk_k:
        if k > taken[0] or k == 0:
            yield take_chunk()
        return FlightResult(pd.DataFrame(), segments, time.perf_counter() - wall0)
    return result()
