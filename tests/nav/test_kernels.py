"""The compiled per-sample kernels agree with harness.frames' array functions."""
from __future__ import annotations

import numpy as np
import pytest

from harness import frames
from harness.nav import kernels
from harness.nav.free import NAV_COLS, nav_frame
from harness.nav.strapdown import InsTrajectory

RNG = np.random.default_rng(11)


@pytest.mark.parametrize("alt", [-400.0, 0.0, 1000.0, 12000.0, 50000.0])
def test_ecef_to_lla_matches_frames(alt):
    lat = RNG.uniform(-1.5, 1.5, 50)
    lon = RNG.uniform(-3.1, 3.1, 50)
    r = frames.lla_to_ecef(lat, lon, np.full(50, alt))
    for k in range(50):
        la, lo, h = kernels.ecef_to_lla(*r[k])
        assert abs(la - lat[k]) < 1e-12 and abs(lo - lon[k]) < 1e-12 and abs(h - alt) < 1e-6


def test_nav_frame_kernel_matches_the_array_functions():
    n = 200
    eul = RNG.uniform([-1.0, -0.5, -3.1], [1.0, 0.5, 3.1], (n, 3))
    lat, lon, alt = RNG.uniform(-1.2, 1.2, n), RNG.uniform(-3, 3, n), RNG.uniform(0, 9e3, n)
    C_en = frames.C_en(lat, lon)
    C_eb = C_en @ frames.euler_to_dcm(eul[:, 0], eul[:, 1], eul[:, 2])
    r = frames.lla_to_ecef(lat, lon, alt)
    v = RNG.normal(0, 100, (n, 3))
    w = RNG.normal(0, 0.3, (n, 3))
    f = RNG.normal(0, 5, (n, 3))
    lever = np.array([0.7, -0.2, 0.4])
    t = np.arange(n) * 0.01
    nav = nav_frame(InsTrajectory(t, C_eb, v, r), None, lever, w_ib_b=w, f_ib_b=f)
    assert list(nav.columns) == list(NAV_COLS)
    # reference with the array functions: CG = IMU point - lever
    w_ep = nav[["w_ib_b_x_rad_s", "w_ib_b_y_rad_s", "w_ib_b_z_rad_s"]].to_numpy()
    r_cg, v_cg = frames.lever_arm_point(C_eb, r, v, w_ep, -lever)
    la, lo, h = frames.ecef_to_lla(r_cg)
    assert np.allclose(nav.lat_rad, la, atol=1e-12) and np.allclose(nav.alt_m, h, atol=1e-6)
    v_n = np.einsum("nij,nj->ni", frames.C_ne(la, lo), v_cg)
    assert np.allclose(nav[["vn_m_s", "ve_m_s", "vd_m_s"]], v_n, atol=1e-9)
    C_nb = frames.C_ne(la, lo) @ C_eb
    q = frames.dcm_to_quat(C_nb)
    assert np.allclose(nav[["q_nb_w", "q_nb_x", "q_nb_y", "q_nb_z"]], q, atol=1e-12)
    ro, pi, ya = frames.dcm_to_euler(C_nb)
    assert np.allclose(nav.roll_rad, ro) and np.allclose(nav.pitch_rad, pi)
    assert np.allclose(nav.yaw_rad, ya)
    wdot = nav[["wdot_ib_b_x_rad_s2", "wdot_ib_b_y_rad_s2", "wdot_ib_b_z_rad_s2"]].to_numpy()
    f_ep = nav[["f_ib_b_x_m_s2", "f_ib_b_y_m_s2", "f_ib_b_z_m_s2"]].to_numpy()
    f_cg = f_ep - np.cross(wdot, lever) - np.cross(w_ep, np.cross(w_ep, lever))
    assert np.allclose(nav.nx_g * 9.80665, f_cg[:, 0]) and np.allclose(nav.nz_g * -9.80665, f_cg[:, 2])


def test_remove_errors_is_the_inverse_small_rotation():
    n = 20
    C = frames.rotvec_to_dcm(RNG.normal(0, 1, (n, 3)))
    err = RNG.normal(0, 1e-2, (n, 9))
    out = [np.empty_like(C), np.empty((n, 3)), np.empty((n, 3))]
    kernels.remove_errors(C, np.zeros((n, 3)), np.zeros((n, 3)), err, *out)
    assert np.allclose(out[0], frames.rotvec_to_dcm(-err[:, 6:9]) @ C, atol=1e-14)
    assert np.allclose(out[1], -err[:, 3:6]) and np.allclose(out[2], -err[:, 0:3])
