"""Pure builders: one epoch of harness rows (SI, harness column names) -> a MAVLink message.

Every scaling follows the field units of MAVLink's common.xml / ardupilotmega.xml (as
shipped with pymavlink): ``degE7`` = degrees x 1e7 (int32), ``mm``, ``cm/s``, ``cdeg``
(centidegrees), ``hPa``, ``cdegC``, ``us`` / ``ms`` since boot. "Boot" is the run's
``t_s = 0``. Integers are rounded to nearest (so lat/lon are within 0.5e-7 deg, altitudes
within 0.5 mm) and clipped to the field's range. Rows are any ``Mapping[str, float]``
(a pandas Series works, and so does :class:`harness.telemetry.timeline.Row`).

Altitudes: the MSL (AMSL) fields (GLOBAL_POSITION_INT.alt, HOME_POSITION.altitude,
GPS_RAW_INT.alt, VFR_HUD.alt) carry the height above the EGM96 geoid, H = h - N
(:func:`harness.earth.msl_altitude_m`); GPS_RAW_INT.alt_ellipsoid and SIM_STATE.alt carry
the height above the WGS-84 ellipsoid (``alt_m``); ``relative_alt`` is relative to home
(the first navigation epoch).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from harness import __version__
from harness.earth import msl_altitude_m

SYSTEM_ID = 1
COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1
UINT16_MAX = 65535
#: ArduPilot's default innovation gates (EK3_VEL_I_GATE etc. = 500 -> 5 sigma): the test
#: ratios sent to the ground station are normalised innovations divided by this gate.
GATE_SIGMA = 5.0
#: GPS epoch (1980-01-06) as Unix time, and the GPS-UTC offset in force since 2017.
GPS_EPOCH_UNIX_S = 315964800
GPS_UTC_LEAP_S = 18
# ISA sea level (ICAO Doc 7488): pressure, speed of sound, temperature, lapse rate
P0_PA = 101325.0
A0_M_S = 340.294
T0_K = 288.15
LAPSE_K_M = 0.0065

Row = Mapping[str, float]


# ------------------------------------------------------------------------------ scaling
def _clip(x: int, lo: int, hi: int) -> int:
    return lo if x < lo else hi if x > hi else x


def deg_e7(rad: float) -> int:
    """Radians -> int32 degrees x 1e7 (rounded)."""
    return _clip(int(round(math.degrees(rad) * 1e7)), -2**31, 2**31 - 1)


def mm(m: float) -> int:
    return _clip(int(round(m * 1000.0)), -2**31, 2**31 - 1)


def cm_s_int16(v_m_s: float) -> int:
    return _clip(int(round(v_m_s * 100.0)), -32768, 32767)


def cdeg_heading(rad: float) -> int:
    """Heading in radians -> uint16 centidegrees in [0, 35999]."""
    return int(round((math.degrees(rad) % 360.0) * 100.0)) % 36000


def boot_ms(t_s: float) -> int:
    return _clip(int(round(t_s * 1000.0)), 0, 2**32 - 1)


def boot_us(t_s: float) -> int:
    return max(int(round(t_s * 1e6)), 0)


def gps_to_unix_usec(gps_week: float, gps_tow_s: float) -> int:
    """GPS week / time of week -> Unix microseconds (UTC, current leap-second offset)."""
    return int(round((GPS_EPOCH_UNIX_S + gps_week * 604800.0 + gps_tow_s - GPS_UTC_LEAP_S)
                     * 1e6))


def impact_pressure_pa(cas_m_s: float) -> float:
    """Pitot-static differential pressure from calibrated airspeed (subsonic, St Venant):
    qc = p0 [(1 + 0.2 (V_c / a0)^2)^3.5 - 1]."""
    return P0_PA * ((1.0 + 0.2 * (cas_m_s / A0_M_S) ** 2) ** 3.5 - 1.0)


def isa_temperature_c(alt_pressure_m: float) -> float:
    """ISA temperature at a pressure altitude (troposphere, isothermal above 11 km)."""
    return T0_K - LAPSE_K_M * min(alt_pressure_m, 11000.0) - 273.15


# ------------------------------------------------------------------------------ vehicle
def heartbeat(active: bool) -> mav.MAVLink_message:
    """Fixed-wing, generic autopilot. While the run is being computed: BOOT, disarmed; while
    the timeline plays: ACTIVE, armed, auto (the harness's autopilot flies it)."""
    base = (mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
            | mav.MAV_MODE_FLAG_AUTO_ENABLED) if active else 0
    state = mav.MAV_STATE_ACTIVE if active else mav.MAV_STATE_BOOT
    return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_GENERIC,
                                         base, 0, state, 3)


SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_GPS
           | mav.MAV_SYS_STATUS_AHRS)


def sys_status(imu: Row | None, fix: Row | None, errors_comm: int) -> mav.MAVLink_message:
    """Sensors present: gyro, accel, (truth) air data, GPS, AHRS; gyro/accel unhealthy while
    saturated, GPS unhealthy without a 3-D fix. No battery model (unknown values). No fence
    either, but its health bit is set ("not breached"), as ArduPilot does, so that ground
    stations do not announce a breach."""
    health = SENSORS | mav.MAV_SYS_STATUS_GEOFENCE
    if imu is None or imu["gyro_saturated"]:
        health &= ~mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    if imu is None or imu["accel_saturated"]:
        health &= ~mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    if fix is None or fix["fix_type"] < 3:
        health &= ~mav.MAV_SYS_STATUS_SENSOR_GPS
    return mav.MAVLink_sys_status_message(SENSORS, SENSORS, health, 0, UINT16_MAX, -1, -1, 0,
                                          _clip(int(errors_comm), 0, UINT16_MAX), 0, 0, 0, 0)


def system_time(nav: Row) -> mav.MAVLink_message:
    """UTC of the simulated flight (from the navigation's GPS time) and time since boot."""
    return mav.MAVLink_system_time_message(gps_to_unix_usec(nav["gps_week"], nav["gps_tow_s"]),
                                           boot_ms(nav["t_s"]))


def autopilot_version() -> mav.MAVLink_message:
    """Capabilities: MAVLink 2, float parameters (integers C-cast to float), mission
    protocol (always empty), COMMAND_INT; no MAVLink FTP."""
    caps = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
    parts = [int(p) if p.isdigit() else 0 for p in (__version__.split(".") + ["0", "0"])[:3]]
    sw = (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | mav.FIRMWARE_VERSION_TYPE_DEV
    return mav.MAVLink_autopilot_version_message(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                 0, 0, 0, [0] * 18)


def extended_sys_state(truth: Row) -> mav.MAVLink_message:
    """Landed state from the truth's weight on wheels (``on_ground``): ON_GROUND before the
    takeoff and after the landing, IN_AIR otherwise; not a VTOL (state undefined)."""
    landed = (mav.MAV_LANDED_STATE_ON_GROUND if truth["on_ground"]
              else mav.MAV_LANDED_STATE_IN_AIR)
    return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, landed)


def mission_current() -> mav.MAVLink_message:
    """The (always empty) mission: item 0 of 0, no mission loaded."""
    return mav.MAVLink_mission_current_message(0, 0, mav.MISSION_STATE_NO_MISSION, 0)


def statustext(text: str, severity: int = mav.MAV_SEVERITY_INFO) -> mav.MAVLink_message:
    return mav.MAVLink_statustext_message(severity, text[:50].encode("ascii", "replace"))


# ------------------------------------------------------------------------------ estimate
def attitude(nav: Row) -> mav.MAVLink_message:
    """Euler 3-2-1 (rad) and inertial body rates w_ib_b (rad/s) of the estimate."""
    return mav.MAVLink_attitude_message(
        boot_ms(nav["t_s"]), nav["roll_rad"], nav["pitch_rad"], nav["yaw_rad"],
        nav["w_ib_b_x_rad_s"], nav["w_ib_b_y_rad_s"], nav["w_ib_b_z_rad_s"])


def attitude_quaternion(nav: Row) -> mav.MAVLink_message:
    """q_nb scalar first (MAVLink's q1..q4 = w, x, y, z, body to NED)."""
    return mav.MAVLink_attitude_quaternion_message(
        boot_ms(nav["t_s"]), nav["q_nb_w"], nav["q_nb_x"], nav["q_nb_y"], nav["q_nb_z"],
        nav["w_ib_b_x_rad_s"], nav["w_ib_b_y_rad_s"], nav["w_ib_b_z_rad_s"], [0.0] * 4)


def prepare() -> None:
    """Load now what the builders load at their first call (the EGM96 geoid grid of the
    MSL altitudes, 8 MB read from the PROJ data): called while the vehicle boots, so the
    first paced event does not wait for it (it made the live test's second event 0.3-0.46 s
    late on a busy machine)."""
    msl_altitude_m(0.0, 0.0, 0.0)


def _msl(row: Row) -> float:
    """Height above mean sea level (EGM96 geoid) of a row with lat/lon/alt (ellipsoid)."""
    return float(msl_altitude_m(row["lat_rad"], row["lon_rad"], row["alt_m"]))


def global_position_int(nav: Row, home_alt_m: float) -> mav.MAVLink_message:
    """lat/lon degE7, alt mm (MSL, EGM96), relative_alt mm above home, NED velocity cm/s
    (vz positive down), hdg = yaw in cdeg."""
    return mav.MAVLink_global_position_int_message(
        boot_ms(nav["t_s"]), deg_e7(nav["lat_rad"]), deg_e7(nav["lon_rad"]), mm(_msl(nav)),
        mm(nav["alt_m"] - home_alt_m), cm_s_int16(nav["vn_m_s"]), cm_s_int16(nav["ve_m_s"]),
        cm_s_int16(nav["vd_m_s"]), cdeg_heading(nav["yaw_rad"]))


def home_position(home: Row) -> mav.MAVLink_message:
    """Home = the first navigation epoch; local frame origin at home, so x = y = z = 0;
    altitude MSL (EGM96)."""
    return mav.MAVLink_home_position_message(
        deg_e7(home["lat_rad"]), deg_e7(home["lon_rad"]), mm(_msl(home)), 0.0, 0.0, 0.0,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, boot_us(home["t_s"]))


# ------------------------------------------------------------------------------ truth
def vfr_hud(truth: Row) -> mav.MAVLink_message:
    """From the truth: airspeed = CAS (m/s), ground speed (m/s), heading (deg 0..359),
    throttle command (%), altitude (m, MSL, EGM96), climb rate = -vd (m/s)."""
    gs = math.hypot(truth["vn_m_s"], truth["ve_m_s"])
    heading = int(round(math.degrees(truth["yaw_rad"]) % 360.0)) % 360
    throttle = _clip(int(round(truth["throttle_cmd_norm"] * 100.0)), 0, 100)
    return mav.MAVLink_vfr_hud_message(truth["cas_m_s"], gs, heading, throttle, _msl(truth),
                                       -truth["vd_m_s"])


def scaled_pressure(truth: Row) -> mav.MAVLink_message:
    """Truth air data (no barometer emulator yet): static pressure hPa, impact pressure from
    CAS hPa, ISA temperature at the pressure altitude cdegC."""
    temp = int(round(isa_temperature_c(truth["alt_pressure_m"]) * 100.0))
    return mav.MAVLink_scaled_pressure_message(
        boot_ms(truth["t_s"]), truth["p_static_pa"] / 100.0,
        impact_pressure_pa(truth["cas_m_s"]) / 100.0, temp, 0)


def sim_state(truth: Row) -> mav.MAVLink_message:
    """The truth (what the ground station overlays on the estimate): quaternion, Euler (rad),
    specific force (m/s^2) and inertial body rate (rad/s) at the IMU point, position (deg
    float32 and degE7), ellipsoid height (m), NED velocity (m/s); std devs 0 (exact)."""
    return mav.MAVLink_sim_state_message(
        truth["q_nb_w"], truth["q_nb_x"], truth["q_nb_y"], truth["q_nb_z"],
        truth["roll_rad"], truth["pitch_rad"], truth["yaw_rad"],
        truth["f_ib_b_x_m_s2"], truth["f_ib_b_y_m_s2"], truth["f_ib_b_z_m_s2"],
        truth["w_ib_b_x_rad_s"], truth["w_ib_b_y_rad_s"], truth["w_ib_b_z_rad_s"],
        math.degrees(truth["lat_rad"]), math.degrees(truth["lon_rad"]), truth["alt_m"],
        0.0, 0.0, truth["vn_m_s"], truth["ve_m_s"], truth["vd_m_s"],
        deg_e7(truth["lat_rad"]), deg_e7(truth["lon_rad"]))


# ------------------------------------------------------------------------------ sensors
HIGHRES_FIELDS = (0x003F  # x/y/z acc and gyro
                  | 0x0200 | 0x0400 | 0x0800 | 0x1000)  # abs/diff pressure, p-alt, temperature


def highres_imu(imu: Row, truth: Row) -> mav.MAVLink_message:
    """The emulated IMU sample (errors included): specific force m/s^2 and angular rate
    rad/s, interval means over the IMU's own sample interval. No magnetometer (fields 0, not
    flagged). Pressures / pressure altitude / temperature from the truth air data."""
    return mav.MAVLink_highres_imu_message(
        boot_us(imu["t_s"]), imu["f_ib_b_x_m_s2"], imu["f_ib_b_y_m_s2"], imu["f_ib_b_z_m_s2"],
        imu["w_ib_b_x_rad_s"], imu["w_ib_b_y_rad_s"], imu["w_ib_b_z_rad_s"], 0.0, 0.0, 0.0,
        truth["p_static_pa"] / 100.0, impact_pressure_pa(truth["cas_m_s"]) / 100.0,
        truth["alt_pressure_m"], isa_temperature_c(truth["alt_pressure_m"]), HIGHRES_FIELDS, 0)


def _finite(x: float) -> bool:
    return x == x and abs(x) != math.inf


def gps_raw_int(fix: Row) -> mav.MAVLink_message:
    """One receiver fix. time_usec = time of validity since boot; fix_type 3 (3-D) or 1 (no
    fix); alt = MSL height (EGM96) and alt_ellipsoid = ellipsoid height (mm); eph/epv = HDOP/VDOP x 100; vel =
    ground speed cm/s; cog cdeg; h_acc = sqrt(sigma_n^2 + sigma_e^2) mm; v_acc = sigma_d mm;
    vel_acc = horizontal speed 1-sigma (along track) mm/s; hdg_acc = course 1-sigma degE5."""
    sats = int(fix["num_sats"]) if _finite(fix["num_sats"]) else 255
    t_us = boot_us(fix["t_s"])
    if fix["fix_type"] < 3 or not _finite(fix["lat_rad"]):
        return mav.MAVLink_gps_raw_int_message(t_us, mav.GPS_FIX_TYPE_NO_FIX, 0, 0, 0,
                                               UINT16_MAX, UINT16_MAX, UINT16_MAX, UINT16_MAX,
                                               _clip(sats, 0, 255), 0, 0, 0, 0, 0, 0)
    vn, ve = fix["vn_m_s"], fix["ve_m_s"]
    gs = math.hypot(vn, ve)
    if gs > 1e-6:  # per-axis sigmas projected on the track direction
        s_gs = math.sqrt((vn * fix["sigma_vn_m_s"]) ** 2 + (ve * fix["sigma_ve_m_s"]) ** 2) / gs
    else:
        s_gs = math.hypot(fix["sigma_vn_m_s"], fix["sigma_ve_m_s"])
    cog = cdeg_heading(math.atan2(ve, vn)) if gs > 0.1 else UINT16_MAX
    hdg_acc = (min(int(round(math.degrees(s_gs / gs) * 1e5)), 180 * 10**5) if gs > 0.1
               else 0)

    def dop(x):
        return _clip(int(round(x * 100.0)), 0, UINT16_MAX - 1) if _finite(x) else UINT16_MAX
    return mav.MAVLink_gps_raw_int_message(
        t_us, mav.GPS_FIX_TYPE_3D_FIX, deg_e7(fix["lat_rad"]), deg_e7(fix["lon_rad"]),
        mm(_msl(fix)), dop(fix["hdop"]), dop(fix["vdop"]),
        _clip(int(round(gs * 100.0)), 0, UINT16_MAX - 1), cog, _clip(sats, 0, 255),
        mm(fix["alt_m"]), int(round(math.hypot(fix["sigma_n_m"], fix["sigma_e_m"]) * 1000)),
        int(round(fix["sigma_d_m"] * 1000)), int(round(s_gs * 1000)), hdg_acc, 0)


# ------------------------------------------------------------------------------ filter
@dataclass(frozen=True)
class FilterSnapshot:
    """What the estimator says about itself at one time.

    ``sigma``: the latest row of sigma.parquet (1-sigma per state, SI) or None (free
    inertial). ``*_ratio``: the largest |innovation / sigma| of the latest measurement update
    per group (velocity-type: vel, rr, zupt; horizontal position: pos n/e and pr; vertical:
    pos d and pr), 0 when none. ``rejected``: that update rejected a measurement (gate).
    ``aided``: an accepted position-type measurement within the aiding timeout.
    """

    sigma: Row | None = None
    vel_ratio: float = 0.0
    pos_h_ratio: float = 0.0
    pos_v_ratio: float = 0.0
    rejected: bool = False
    aided: bool = False

    @property
    def has_filter(self) -> bool:
        return self.sigma is not None


def _estimator_flags(f: FilterSnapshot) -> int:
    base = (mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_VELOCITY_HORIZ
            | mav.ESTIMATOR_VELOCITY_VERT | mav.ESTIMATOR_PRED_POS_HORIZ_ABS)
    if not f.has_filter:
        return base  # unaided inertial: attitude, velocity, predicted position only
    base |= mav.ESTIMATOR_PRED_POS_HORIZ_REL
    if f.aided:
        base |= (mav.ESTIMATOR_POS_HORIZ_REL | mav.ESTIMATOR_POS_HORIZ_ABS
                 | mav.ESTIMATOR_POS_VERT_ABS)
    if f.rejected:
        base |= mav.ESTIMATOR_GPS_GLITCH
    return base


def _accuracies(f: FilterSnapshot) -> tuple[float, float]:
    if f.sigma is None:
        return 0.0, 0.0
    return math.hypot(f.sigma["sigma_n_m"], f.sigma["sigma_e_m"]), f.sigma["sigma_d_m"]


def estimator_status(t_s: float, f: FilterSnapshot) -> mav.MAVLink_message:
    """PX4's convention: test ratio = (innovation / (gate x sigma))^2, > 1 = rejected;
    accuracies = 1-sigma horizontal (sqrt(s_n^2 + s_e^2)) and vertical, m. Free inertial: no
    ratios and no accuracy (0), flags: attitude, velocity, predicted absolute position."""
    h, v = _accuracies(f)

    def tr(r):
        return (r / GATE_SIGMA) ** 2
    return mav.MAVLink_estimator_status_message(
        boot_us(t_s), _estimator_flags(f), tr(f.vel_ratio), tr(f.pos_h_ratio),
        tr(f.pos_v_ratio), 0.0, 0.0, 0.0, h, v)


def ekf_status_report(f: FilterSnapshot) -> mav.MAVLink_message:
    """ArduPilot's convention (what its ground stations colour at 0.5 / 0.8): the
    'variance' fields are sqrt test ratios |innovation| / (gate x sigma). Free inertial: the
    EKF_UNINITIALIZED flag (no Kalman filter runs) and zeros."""
    if not f.has_filter:
        return mav.MAVLink_ekf_status_report_message(mav.EKF_UNINITIALIZED, 0.0, 0.0, 0.0,
                                                     0.0, 0.0, 0.0)
    flags = (mav.EKF_ATTITUDE | mav.EKF_VELOCITY_HORIZ | mav.EKF_VELOCITY_VERT
             | mav.EKF_PRED_POS_HORIZ_REL | mav.EKF_PRED_POS_HORIZ_ABS)
    if f.aided:
        flags |= mav.EKF_POS_HORIZ_REL | mav.EKF_POS_HORIZ_ABS | mav.EKF_POS_VERT_ABS
    if f.rejected:
        flags |= mav.EKF_GPS_GLITCHING
    return mav.MAVLink_ekf_status_report_message(
        flags, f.vel_ratio / GATE_SIGMA, f.pos_h_ratio / GATE_SIGMA,
        f.pos_v_ratio / GATE_SIGMA, 0.0, 0.0, 0.0)
