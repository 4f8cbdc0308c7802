"""Tests for harness.earth: reference values from the WGS-84 definition (NIMA TR8350.2) and
Groves, Principles of GNSS, Inertial, and Multisensor Integrated Navigation Systems, 2nd ed."""
import numpy as np
import pytest

from harness import earth, frames

DEG = np.pi / 180.0
GRAVITY_EXACT_M_S2 = 1e-9  # the formula reproduces its own defining constants
LENGTH_EXACT_M = 1e-6  # radii are closed-form; 1e-6 m is float64 noise at 6.4e6 m
RATE_EXACT_RAD_S = 1e-18


# --------------------------------------------------------------------------------------
# Constants
# --------------------------------------------------------------------------------------
def test_derived_constants():
    # TR8350.2 table 3.3: b = 6356752.3142 m, e^2 = 6.69437999014e-3
    assert earth.B_M == pytest.approx(6356752.3142, abs=1e-4)
    assert earth.E2 == pytest.approx(6.69437999014e-3, abs=1e-14)


def test_jsbsim_constants_match_wgs84_in_si():
    ft = 0.3048
    assert earth.JSBSIM_A_FT * ft == pytest.approx(earth.A_M, abs=1e-3)  # metres
    assert earth.JSBSIM_B_FT * ft == pytest.approx(earth.B_M, abs=1e-3)  # metres
    assert earth.JSBSIM_GM_FT3_S2 * ft**3 == pytest.approx(earth.GM_M3_S2, rel=1e-12)
    assert earth.JSBSIM_J2 == pytest.approx(earth.J2, rel=1e-8)
    assert earth.JSBSIM_OMEGA_RAD_S == earth.OMEGA_IE_RAD_S


# --------------------------------------------------------------------------------------
# Radii of curvature
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "lat_deg, r_n_expected, r_e_expected",
    [
        (0.0, earth.A_M * (1 - earth.E2), earth.A_M),  # equator
        (90.0, earth.A_M**2 / earth.B_M, earth.A_M**2 / earth.B_M),  # pole: both a^2/b
        (-90.0, earth.A_M**2 / earth.B_M, earth.A_M**2 / earth.B_M),
    ],
)
def test_radii_reference_points(lat_deg, r_n_expected, r_e_expected):
    r_n, r_e = earth.radii(lat_deg * DEG)
    assert r_n == pytest.approx(r_n_expected, abs=LENGTH_EXACT_M)
    assert r_e == pytest.approx(r_e_expected, abs=LENGTH_EXACT_M)


def test_radii_vectorized_and_ordered():
    lat = np.linspace(-np.pi / 2, np.pi / 2, 181)
    r_n, r_e = earth.radii(lat)
    assert r_n.shape == r_e.shape == lat.shape
    assert np.all(r_n <= r_e + LENGTH_EXACT_M)  # meridian radius never exceeds transverse


# --------------------------------------------------------------------------------------
# Normal gravity
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "lat_deg, expected_m_s2",
    [(0.0, 9.7803253359), (90.0, 9.8321849378), (-90.0, 9.8321849378)],
)
def test_normal_gravity_defining_values(lat_deg, expected_m_s2):
    assert earth.normal_gravity(lat_deg * DEG) == pytest.approx(
        expected_m_s2, abs=GRAVITY_EXACT_M_S2
    )


def test_normal_gravity_mid_latitude():
    # Somigliana written out independently at 45 deg (TR8350.2 eq. 4-1).
    a, b, ge, gp, e2 = earth.A_M, earth.B_M, earth.GAMMA_E, earth.GAMMA_P, earth.E2
    s2 = np.sin(45 * DEG) ** 2
    expected = (a * ge * (1 - s2) + b * gp * s2) / np.sqrt(a**2 * (1 - s2) + b**2 * s2)
    assert earth.normal_gravity(45 * DEG) == pytest.approx(expected, abs=GRAVITY_EXACT_M_S2)
    # Same value from the closed form with TR8350.2's published Somigliana constant k; our k is
    # derived from the rounded gamma_e, gamma_p, so it agrees to ~1e-11 (3e-11 m/s^2 in gamma)
    k = 0.00193185265241
    gamma_45 = 9.7803253359 * (1 + k * s2) / np.sqrt(1 - e2 * s2)
    assert earth._K_SOMIGLIANA == pytest.approx(k, abs=1e-10)
    assert expected == pytest.approx(gamma_45, abs=1e-10)
    assert 9.8061 < expected < 9.8063  # between equator and pole, near the 45 deg tables


@pytest.mark.parametrize("lat_deg", [0.0, 30.0, 45.0, 60.0, 90.0])
def test_free_air_gradient(lat_deg):
    # Near the surface gravity drops by ~3.086e-6 m/s^2 per metre of height (free-air
    # gradient 0.3086 mGal/m); it varies ~0.5 % with latitude, hence the 1 % band.
    h = 100.0
    grad = (earth.normal_gravity(lat_deg * DEG, h) - earth.normal_gravity(lat_deg * DEG)) / h
    assert -grad == pytest.approx(3.086e-6, rel=0.01)


def test_gravity_n_components():
    lat = np.array([0.0, 45.0, 90.0]) * DEG
    alt = np.array([0.0, 10000.0, 5000.0])
    g = earth.gravity_n(lat, alt)
    assert g.shape == (3, 3)
    np.testing.assert_allclose(g[:, 2], earth.normal_gravity(lat, alt), atol=GRAVITY_EXACT_M_S2)
    np.testing.assert_array_equal(g[:, 1], 0.0)
    # Groves eq 2.140: north term -8.08e-9 h sin 2L (m/s^2), zero on the ellipsoid / equator / pole
    assert g[0, 0] == 0.0
    assert g[1, 0] == pytest.approx(-8.08e-5, rel=1e-9)
    assert abs(g[2, 0]) < 1e-15


@pytest.mark.parametrize("lat_deg", [30.0, 45.0, 60.0])
def test_gravity_n_north_gradient_matches_j2_field(lat_deg):
    # Independent check of the eq 2.140 north term: the J2 field's north component changes
    # with height at -8.08e-9 sin(2L) per metre to within 2 % (J4 and higher are omitted).
    lat, lon = lat_deg * DEG, 0.3
    g0 = frames.ecef_to_ned_vel(lat, lon, earth.gravity_j2_e(frames.lla_to_ecef(lat, lon, 0.0)))
    g1 = frames.ecef_to_ned_vel(lat, lon, earth.gravity_j2_e(frames.lla_to_ecef(lat, lon, 1e4)))
    slope_j2 = (g1[0] - g0[0]) / 1e4
    slope_model = (earth.gravity_n(lat, 1e4)[0] - earth.gravity_n(lat, 0.0)[0]) / 1e4
    assert slope_model == pytest.approx(slope_j2, rel=0.02)


# --------------------------------------------------------------------------------------
# J2 gravitation / gravity
# --------------------------------------------------------------------------------------
# J2-only versus the full normal field: the normal field implied by WGS-84 also contains J4
# and higher zonal terms (J4 ~ -2.4e-6), worth ~1e-4 m/s^2 at the surface. Observed differences
# are 4.4e-5 m/s^2 (equator) and 1.2e-4 m/s^2 (pole); 2e-4 m/s^2 bounds both.
J2_VS_NORMAL_M_S2 = 2e-4


@pytest.mark.parametrize("lat_deg, expected_m_s2", [(0.0, 9.780), (90.0, 9.832), (-90.0, 9.832)])
def test_j2_gravity_magnitude_at_surface(lat_deg, expected_m_s2):
    r_e = frames.lla_to_ecef(lat_deg * DEG, 0.7, 0.0)
    g = np.linalg.norm(earth.gravity_j2_e(r_e))
    assert g == pytest.approx(expected_m_s2, abs=1e-3)
    assert g == pytest.approx(earth.normal_gravity(lat_deg * DEG), abs=J2_VS_NORMAL_M_S2)


def test_j2_gravitation_point_mass_limit():
    # With J2 = 0 the model is -mu r / |r|^3 exactly.
    r_e = np.array([[7e6, 1e6, -2e6], [0.0, 0.0, 6.4e6]])
    r = np.linalg.norm(r_e, axis=-1, keepdims=True)
    expected = -earth.GM_M3_S2 * r_e / r**3
    np.testing.assert_allclose(earth.gravitation_j2_e(r_e, j2=0.0), expected, rtol=1e-14)


def test_j2_gravity_adds_centrifugal():
    r_e = frames.lla_to_ecef(0.0, 0.0, 0.0)
    diff = earth.gravity_j2_e(r_e) - earth.gravitation_j2_e(r_e)
    # -Omega x (Omega x r) at the equator points outward with magnitude w^2 a = 0.0339 m/s^2
    np.testing.assert_allclose(diff, [earth.OMEGA_IE_RAD_S**2 * earth.A_M, 0, 0], atol=1e-15)


def test_jsbsim_gravitation_agrees_with_wgs84_j2():
    rng = np.random.default_rng(1)
    lat = rng.uniform(-np.pi / 2, np.pi / 2, 200)
    lon = rng.uniform(-np.pi, np.pi, 200)
    alt = rng.uniform(-100.0, 40000.0, 200)
    r_e = frames.lla_to_ecef(lat, lon, alt)
    # constants agree to ~4e-13 (GM) and ~1e-11 (J2) relative, so 1e-6 m/s^2 is generous
    np.testing.assert_allclose(
        earth.jsbsim_gravitation_e(r_e), earth.gravitation_j2_e(r_e), rtol=0, atol=1e-6
    )


# --------------------------------------------------------------------------------------
# Named gravity models
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["wgs84_normal", "j2", "jsbsim"])
def test_gravity_models_agree_near_surface(name):
    rng = np.random.default_rng(2)
    lat = rng.uniform(-np.pi / 2, np.pi / 2, 50)
    lon = rng.uniform(-np.pi, np.pi, 50)
    alt = rng.uniform(0.0, 12000.0, 50)
    r_e = frames.lla_to_ecef(lat, lon, alt)
    g_e = earth.gravity_model(name)(r_e)
    assert g_e.shape == (50, 3)
    g_n = frames.ecef_to_ned_vel(lat, lon, g_e)
    # down component ~ normal gravity (J2-only differs by < 2e-4 m/s^2, see above);
    # horizontal < 2e-4 m/s^2 (deflection of J2 field + eq 2.140 height term at 12 km)
    np.testing.assert_allclose(g_n[:, 2], earth.normal_gravity(lat, alt), atol=J2_VS_NORMAL_M_S2)
    assert np.all(np.abs(g_n[:, :2]) < 2e-4)


def test_wgs84_normal_model_is_along_ellipsoid_normal():
    lat, lon, alt = 0.6, -1.2, 3000.0
    g_e = earth.gravity_model("wgs84_normal")(frames.lla_to_ecef(lat, lon, alt))
    g_n = frames.ecef_to_ned_vel(lat, lon, g_e)
    np.testing.assert_allclose(g_n, [0.0, 0.0, earth.normal_gravity(lat, alt)], atol=1e-12)


def test_gravity_model_unknown_name():
    with pytest.raises(ValueError, match="wgs84_normal.*j2.*jsbsim"):
        earth.gravity_model("egm2008")


# --------------------------------------------------------------------------------------
# Earth and transport rates
# --------------------------------------------------------------------------------------
def test_earth_rate_e():
    np.testing.assert_array_equal(earth.earth_rate_e(), [0.0, 0.0, 7.292115e-5])


@pytest.mark.parametrize(
    "lat_deg, expected",
    [
        (0.0, [7.292115e-5, 0.0, 0.0]),
        (90.0, [0.0, 0.0, -7.292115e-5]),
        (-90.0, [0.0, 0.0, 7.292115e-5]),
    ],
)
def test_earth_rate_n(lat_deg, expected):
    np.testing.assert_allclose(earth.earth_rate_n(lat_deg * DEG), expected, atol=RATE_EXACT_RAD_S)


def test_earth_rate_n_vectorized_magnitude():
    lat = np.linspace(-1.5, 1.5, 7)
    w = earth.earth_rate_n(lat)
    assert w.shape == (7, 3)
    np.testing.assert_allclose(np.linalg.norm(w, axis=-1), earth.OMEGA_IE_RAD_S, rtol=1e-15)


@pytest.mark.parametrize("alt_m", [0.0, 10000.0])
def test_transport_rate_due_east_at_equator(alt_m):
    ve = 250.0
    w = earth.transport_rate_n(0.0, alt_m, 0.0, ve)
    np.testing.assert_allclose(w, [ve / (earth.A_M + alt_m), 0.0, 0.0], atol=RATE_EXACT_RAD_S)


def test_transport_rate_due_north():
    lat, alt, vn = 0.8, 2000.0, 100.0
    r_n, _ = earth.radii(lat)
    w = earth.transport_rate_n(lat, alt, vn, 0.0)
    np.testing.assert_allclose(w, [0.0, -vn / (r_n + alt), 0.0], atol=RATE_EXACT_RAD_S)


def test_transport_rate_vectorized():
    lat = np.array([0.1, 0.5, -0.7])
    w = earth.transport_rate_n(lat, 100.0, np.array([10.0, 0.0, -5.0]), 50.0)
    assert w.shape == (3, 3)
    _, r_e = earth.radii(lat)
    np.testing.assert_allclose(w[:, 2], -50.0 * np.tan(lat) / (r_e + 100.0), rtol=1e-14)


# ---------------------------------------------------------------- EGM96 geoid
# NGA's EGM96 check points (geodetic lat, lon in degrees, geoid height N in metres, from the
# spherical-harmonic model to degree 360), as distributed with the 15-arcminute grid
# WW15MGH and its interpolation program INTPT (NIMA TR 8350.2 3rd ed. / EGM96 release).
EGM96_POINTS = [
    (38.6281550, 269.7791550, -31.628),
    (-14.6212170, 305.0211140, -2.969),
    (46.8743190, 102.4487290, -43.575),
    (-23.6174460, 133.8747120, 15.871),
    (38.6254730, 359.9995000, 50.066),
    (-0.4667440, 0.0023000, 17.329),
]


@pytest.mark.parametrize("lat_deg, lon_deg, n_m", EGM96_POINTS)
def test_egm96_geoid_height_at_published_points(lat_deg, lon_deg, n_m):
    """Bilinear interpolation in the 15' grid against the model's value. Tolerance: the
    bilinear error bound (d^2/8)(|N_yy| + |N_xx|) with d^2 N'' estimated by the largest
    second differences of the 4 x 4 grid nodes around the point, plus the 0.5 mm rounding
    of the published value (the grid nodes are the model to 1 mm)."""
    lat0, lon0, dlat, dlon, grid = earth._egm96_grid()
    i = int((lat_deg - lat0) // dlat)
    j = int(((lon_deg - lon0) % 360.0) // dlon)
    nodes = np.take(grid[i - 1:i + 3], np.arange(j - 1, j + 3) % grid.shape[1], axis=1)
    bound = (np.abs(np.diff(nodes, 2, axis=0)).max() + np.abs(np.diff(nodes, 2, axis=1)).max()) / 8
    n = earth.geoid_height_egm96(np.radians(lat_deg), np.radians(lon_deg))
    assert abs(n - n_m) <= bound + 5e-4, (n - n_m, bound)


def test_geoid_vector_and_scalar_paths_agree_and_msl_is_h_minus_n():
    lat = np.radians([45.0, -33.9, 89.99, -89.99, 0.0])
    lon = np.radians([6.0, 151.2, 10.0, -170.0, -179.999])
    n_vec = earth.geoid_height_egm96(lat, lon)
    n_sc = [earth.geoid_height_egm96(a, b) for a, b in zip(lat, lon)]
    np.testing.assert_allclose(n_vec, n_sc, rtol=0, atol=1e-9)
    # The geoid lies within -107 m (Indian Ocean low) .. +86 m (New Guinea high) of WGS-84.
    assert np.all((n_vec > -107.0) & (n_vec < 86.0))
    np.testing.assert_allclose(earth.msl_altitude_m(lat, lon, 1000.0), 1000.0 - n_vec)
