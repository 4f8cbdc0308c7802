"""WGS-84 Earth model: constants, radii of curvature, gravity and Earth/transport rates.

Frames and units follow :mod:`harness.conventions`: ``e`` is ECEF (WGS-84), ``n`` is local
North-East-Down, positions in metres, latitudes in radians, ``alt_m`` is the height above the
ellipsoid. Every function is pure and broadcasts over leading axes: latitudes may be scalars
or arrays of shape (N,), ECEF positions have shape (..., 3).

"Gravitation" (gamma) is the pure mass attraction; "gravity" (g) is gravitation minus the
centrifugal acceleration of the rotating Earth, i.e. the negative of what a stationary
accelerometer measures (Groves 2nd ed. §2.4.7).

References: P. D. Groves, *Principles of GNSS, Inertial, and Multisensor Integrated
Navigation Systems*, 2nd ed., 2013 (cited as "Groves"); NIMA TR8350.2 (WGS-84 definition).
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

# --------------------------------------------------------------------------------------
# WGS-84 defining and derived constants (NIMA TR8350.2, Groves §2.4.1)
# --------------------------------------------------------------------------------------
A_M = 6378137.0  # semi-major (equatorial) axis, m
F = 1.0 / 298.257223563  # flattening
B_M = A_M * (1.0 - F)  # semi-minor (polar) axis, m: b = a (1 - f)
E2 = F * (2.0 - F)  # first eccentricity squared: e^2 = 1 - b^2/a^2 = f (2 - f)
OMEGA_IE_RAD_S = 7.292115e-5  # Earth rotation rate w.r.t. inertial space, rad/s
GM_M3_S2 = 3.986004418e14  # Earth's gravitational constant mu, m^3/s^2
J2 = 1.082629821313e-3  # second zonal harmonic (unnormalised), WGS-84 / EGM96

# Somigliana normal gravity on the ellipsoid surface (TR8350.2 §4.2)
GAMMA_E = 9.7803253359  # at the equator, m/s^2
GAMMA_P = 9.8321849378  # at the poles, m/s^2
_K_SOMIGLIANA = (B_M * GAMMA_P) / (A_M * GAMMA_E) - 1.0  # k = b gamma_p / (a gamma_e) - 1
_M_GEODETIC = OMEGA_IE_RAD_S**2 * A_M**2 * B_M / GM_M3_S2  # m = w^2 a^2 b / mu

# --------------------------------------------------------------------------------------
# JSBSim's own Earth constants (FGInertia, feet), used by the truth generator
# --------------------------------------------------------------------------------------
_FT_TO_M = 0.3048  # exact; repeated here so this module has no dependency
JSBSIM_GM_FT3_S2 = 14.0764417572e15
JSBSIM_J2 = 1.08262982e-3
JSBSIM_A_FT = 20925646.32546
JSBSIM_B_FT = 20855486.5951
JSBSIM_OMEGA_RAD_S = 7.292115e-5


def _as_float(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def radii(lat_rad):
    """Radii of curvature (R_N, R_E) in metres at geodetic latitude ``lat_rad``.

    R_N is the meridian (north-south) radius, R_E the transverse / prime-vertical radius
    (Groves eqs 2.105 and 2.106):
        R_N = a (1 - e^2) / (1 - e^2 sin^2 L)^(3/2)
        R_E = a / sqrt(1 - e^2 sin^2 L)
    """
    s2 = np.sin(_as_float(lat_rad)) ** 2
    den = 1.0 - E2 * s2
    r_e = A_M / np.sqrt(den)
    r_n = A_M * (1.0 - E2) / den**1.5
    return r_n, r_e


def normal_gravity(lat_rad, alt_m=0.0):
    """Magnitude (m/s^2, positive, acting along +down) of WGS-84 normal gravity.

    Somigliana's closed formula on the ellipsoid (Groves eq 2.134):
        gamma_0 = gamma_e (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L),  k = b gamma_p/(a gamma_e) - 1
    with the second-order height correction (Groves eq 2.139; NIMA TR8350.2 ch. 4):
        g(h) = gamma_0 [1 - 2/a (1 + f + m - 2 f sin^2 L) h + 3 h^2 / a^2],  m = w^2 a^2 b / mu
    """
    s2 = np.sin(_as_float(lat_rad)) ** 2
    h = _as_float(alt_m)
    g0 = GAMMA_E * (1.0 + _K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)
    corr = 1.0 - 2.0 / A_M * (1.0 + F + _M_GEODETIC - 2.0 * F * s2) * h + 3.0 * h**2 / A_M**2
    return g0 * corr


def gravity_n(lat_rad, alt_m=0.0):
    """Gravity vector (m/s^2) resolved in NED, shape (..., 3).

    Down: :func:`normal_gravity`. North: the small deflection of the normal-gravity field
    above the ellipsoid, g_N ~= -8.08e-9 h sin(2L) m/s^2 with h in metres (Groves eq 2.140),
    i.e. about -8e-5 m/s^2 at 10 km and 45 deg. East is zero (the normal field is axisymmetric).
    """
    lat = _as_float(lat_rad)
    h = _as_float(alt_m)
    g_d = normal_gravity(lat, h)
    g_n = -8.08e-9 * h * np.sin(2.0 * lat)
    g_n, g_d = np.broadcast_arrays(g_n, g_d)
    return np.stack([g_n, np.zeros_like(g_d), g_d], axis=-1)


def gravitation_j2_e(r_e, gm=GM_M3_S2, j2=J2, a=A_M):
    """Gravitational acceleration gamma (m/s^2, no centrifugal term) in ECEF, shape (..., 3).

    Point mass plus the J2 zonal term (Groves §2.4.7, eq 2.142), with sin(phi) = z/r the
    sine of the geocentric latitude:
        gamma_x = -mu/r^2 [1 + 3/2 J2 (a/r)^2 (1 - 5 sin^2 phi)] x/r     (same for y)
        gamma_z = -mu/r^2 [1 + 3/2 J2 (a/r)^2 (3 - 5 sin^2 phi)] z/r
    ``r_e`` is the ECEF position in metres (must not be the Earth's centre).
    """
    r_e = _as_float(r_e)
    r = np.linalg.norm(r_e, axis=-1, keepdims=True)
    u = r_e / r  # unit position vector
    s2 = u[..., 2:3] ** 2  # sin^2(geocentric latitude)
    c = 1.5 * j2 * (a / r) ** 2
    factor = np.concatenate(
        [1.0 + c * (1.0 - 5.0 * s2), 1.0 + c * (1.0 - 5.0 * s2), 1.0 + c * (3.0 - 5.0 * s2)],
        axis=-1,
    )
    return -gm / r**2 * factor * u


def centrifugal_e(r_e, omega_rad_s=OMEGA_IE_RAD_S):
    """Centrifugal acceleration -Omega x (Omega x r) = w^2 [x, y, 0] in ECEF (m/s^2)."""
    r_e = _as_float(r_e)
    out = omega_rad_s**2 * r_e.copy()
    out[..., 2] = 0.0
    return out


def gravity_j2_e(r_e):
    """Gravity g = gamma - Omega_ie x (Omega_ie x r) in ECEF (m/s^2), J2 model (Groves §2.4.7)."""
    return gravitation_j2_e(r_e) + centrifugal_e(r_e)


def jsbsim_gravitation_e(r_e_m):
    """JSBSim's default J2 gravitation, input ECEF metres, output m/s^2, shape (..., 3).

    Same formula as :func:`gravitation_j2_e` with JSBSim's FGInertia constants converted
    from feet with 0.3048 m/ft (exact). No centrifugal term.
    """
    return gravitation_j2_e(
        r_e_m,
        gm=JSBSIM_GM_FT3_S2 * _FT_TO_M**3,
        j2=JSBSIM_J2,
        a=JSBSIM_A_FT * _FT_TO_M,
    )


def earth_rate_e():
    """Earth rotation vector w_ie resolved in ECEF: [0, 0, Omega] (rad/s)."""
    return np.array([0.0, 0.0, OMEGA_IE_RAD_S])


def earth_rate_n(lat_rad):
    """Earth rotation w_ie resolved in NED (rad/s), shape (..., 3) (Groves §5.4.1):
    w_ie^n = Omega [cos L, 0, -sin L].
    """
    lat = _as_float(lat_rad)
    c, s = np.cos(lat), np.sin(lat)
    return OMEGA_IE_RAD_S * np.stack([c, np.zeros_like(c), -s], axis=-1)


def transport_rate_n(lat_rad, alt_m, vn_m_s, ve_m_s):
    """Transport rate w_en^n (rad/s), shape (..., 3): turn rate of NED over the ellipsoid.

    Groves eq 5.44:
        w_en^n = [ v_E/(R_E + h), -v_N/(R_N + h), -v_E tan(L)/(R_E + h) ]
    Singular at the poles (tan L), as any NED mechanisation is.
    """
    lat = _as_float(lat_rad)
    h = _as_float(alt_m)
    vn = _as_float(vn_m_s)
    ve = _as_float(ve_m_s)
    r_n, r_e = radii(lat)
    w_n = ve / (r_e + h)
    w_e = -vn / (r_n + h)
    w_d = -ve * np.tan(lat) / (r_e + h)
    return np.stack(np.broadcast_arrays(w_n, w_e, w_d), axis=-1)


# --------------------------------------------------------------------------------------
# Named gravity models: r_e (m, ECEF) -> gravity g (m/s^2, ECEF), centrifugal included
# --------------------------------------------------------------------------------------
def _wgs84_normal_gravity_e(r_e):
    # Imported here: frames depends on this module's constants.
    from harness import frames

    lat, lon, alt = frames.ecef_to_lla(r_e)
    g_d = normal_gravity(lat, alt)
    down_e = frames.C_en(lat, lon)[..., :, 2]  # ellipsoid normal, pointing down, in ECEF
    return g_d[..., None] * down_e


def _jsbsim_gravity_e(r_e):
    return jsbsim_gravitation_e(r_e) + centrifugal_e(r_e, JSBSIM_OMEGA_RAD_S)


_GRAVITY_MODELS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "wgs84_normal": _wgs84_normal_gravity_e,
    "j2": gravity_j2_e,
    "jsbsim": _jsbsim_gravity_e,
}


def gravity_model(name: str) -> Callable[[np.ndarray], np.ndarray]:
    """Return a gravity function ``r_e_m (..., 3) -> g_e_m_s2 (..., 3)`` by name.

    Gravity here includes the centrifugal term, so a stationary accelerometer reads -g.
    Names: ``"wgs84_normal"`` (normal gravity magnitude along the ellipsoid normal),
    ``"j2"`` (WGS-84 J2 gravitation minus centrifugal), ``"jsbsim"`` (JSBSim's J2 constants).
    """
    try:
        return _GRAVITY_MODELS[name]
    except (KeyError, TypeError):
        valid = ", ".join(repr(k) for k in _GRAVITY_MODELS)
        raise ValueError(
            f"gravity model {name!r} is unknown; expected one of {valid}"
        ) from None


# --------------------------------------------------------------------------------------
# Geoid: EGM96 undulation N (height of the geoid above the WGS-84 ellipsoid), so that the
# height above mean sea level is H = h - N (h = alt_m, ellipsoidal).
# --------------------------------------------------------------------------------------
# The grid is NGA's EGM96 15-arcminute geoid-height grid in PROJ's GTX form
# (egm96_15.gtx), shipped by the PROJ data package (Debian/Ubuntu: ``proj-data``,
# /usr/share/proj). Nothing is downloaded at run time.
EGM96_GRID_NAME = "egm96_15.gtx"
_GRID_DIRS = ("/usr/share/proj", "/usr/local/share/proj")


def _grid_path():
    from pathlib import Path

    dirs = list(_GRID_DIRS)
    try:  # pyproj's own data folder, when pyproj is installed
        import pyproj.datadir

        dirs.insert(0, pyproj.datadir.get_data_dir())
    except ImportError:
        pass
    for d in dirs:
        for p in Path(d).glob(EGM96_GRID_NAME) if Path(d).is_dir() else ():
            return p
    raise FileNotFoundError(
        f"EGM96 geoid grid {EGM96_GRID_NAME} not found in {', '.join(dirs)}; install the "
        "PROJ data package (Debian/Ubuntu: apt-get install proj-data)")


def _load_gtx(path):
    """GTX grid: big-endian header (south lat, west lon, dlat, dlon in degrees as float64;
    rows, cols as int32), then rows x cols float32 heights, south row first."""
    raw = np.fromfile(path, dtype=np.uint8)
    lat0, lon0, dlat, dlon = raw[:32].view(">f8")
    rows, cols = (int(x) for x in raw[32:40].view(">i4"))
    grid = raw[40:40 + 4 * rows * cols].view(">f4").reshape(rows, cols).astype(np.float64)
    return float(lat0), float(lon0), float(dlat), float(dlon), grid


_GEOID_CACHE: dict = {}


def _egm96_grid():
    if "egm96" not in _GEOID_CACHE:
        _GEOID_CACHE["egm96"] = _load_gtx(_grid_path())
    return _GEOID_CACHE["egm96"]


def geoid_height_egm96(lat_rad, lon_rad):
    """EGM96 geoid undulation N (m) at geodetic latitude/longitude (radians), bilinear in
    the 15' grid (longitudes wrap; the poles are grid rows). Broadcasts over arrays; a
    scalar in gives a float out (the MAVLink builders call it per message)."""
    lat0, lon0, dlat, dlon, grid = _egm96_grid()
    if np.ndim(lat_rad) == 0 and np.ndim(lon_rad) == 0:
        return _geoid_scalar(float(lat_rad), float(lon_rad))
    y = (np.degrees(_as_float(lat_rad)) - lat0) / dlat
    x = np.mod(np.degrees(_as_float(lon_rad)) - lon0, 360.0) / dlon
    i = np.clip(np.floor(y).astype(np.int64), 0, grid.shape[0] - 2)
    j = np.floor(x).astype(np.int64) % grid.shape[1]
    j1 = (j + 1) % grid.shape[1]
    u, v = y - i, x - np.floor(x)
    out = ((1 - u) * ((1 - v) * grid[i, j] + v * grid[i, j1])
           + u * ((1 - v) * grid[i + 1, j] + v * grid[i + 1, j1]))
    return out if np.ndim(out) else float(out)


def _geoid_scalar(lat_rad: float, lon_rad: float) -> float:
    """The same bilinear interpolation in plain floats (about 20x faster per point)."""
    import math

    lat0, lon0, dlat, dlon, grid = _egm96_grid()
    rows, cols = grid.shape
    y = (math.degrees(lat_rad) - lat0) / dlat
    x = ((math.degrees(lon_rad) - lon0) % 360.0) / dlon
    i = min(max(int(math.floor(y)), 0), rows - 2)
    jf = math.floor(x)
    j, u, v = int(jf) % cols, y - i, x - jf
    j1 = (j + 1) % cols
    g = grid.item
    return ((1 - u) * ((1 - v) * g(i, j) + v * g(i, j1))
            + u * ((1 - v) * g(i + 1, j) + v * g(i + 1, j1)))


def msl_altitude_m(lat_rad, lon_rad, alt_m):
    """Height above mean sea level (the EGM96 geoid): H = h - N."""
    n = geoid_height_egm96(lat_rad, lon_rad)
    return alt_m - n if isinstance(n, float) and np.ndim(alt_m) == 0 else _as_float(alt_m) - n
