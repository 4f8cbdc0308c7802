"""``navigate(scheme, truth, sensors, aircraft, ...)``: run one navigation scheme.

``truth`` is used only by ``init="truth"`` (the controlled-experiment start); the filters
never see it otherwise.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd

from harness import conventions as c
from harness import earth, frames
from harness.nav import coupling as couplings
from harness.nav import smoother
from harness.nav.error_model import StateLayout
from harness.nav.filter import FilterOptions, FilterPass, NumericalFailure, forward
from harness.nav.free import InitialErrors, nav_frame, run_free, truth_initial_state
from harness.nav.schemes import SIGMA_COLS, NavResult, check_scheme
from harness.nav.strapdown import InsTrajectory

INIT_MODES = ("truth", "gnss", "ground")


def navigate(scheme, truth, sensors, aircraft, init: str = "truth",
             errors: InitialErrors | None = None, gravity: str = "jsbsim",
             options: FilterOptions | None = None) -> NavResult:
    """The NavResult of ``scheme`` (a name in harness.nav.coupling.COUPLINGS, or a
    Coupling instance) over the emulated sensors."""
    cp = couplings.make(check_scheme(scheme) if isinstance(scheme, str) else scheme)
    if init not in INIT_MODES:
        raise ValueError(f"init {init!r} unknown; choose one of {', '.join(INIT_MODES)}")
    _check_needs(cp, sensors)
    lever = aircraft.imu_lever_arm_b_m
    if not cp.filtered:
        if init == "ground":
            filt = [n for n, k in couplings.COUPLINGS.items() if k.filtered]
            raise ValueError(f"init 'ground' needs a filter scheme ({' or '.join(filt)}): "
                             "the fine alignment runs in the filter")
        nav = run_free(truth, sensors.imu, lever, errors or InitialErrors(), gravity=gravity,
                       init=init, fixes=sensors.gnss, antenna_b_m=aircraft.gnss_antenna_b_m)
        return NavResult(cp.name, nav)
    opts = options or FilterOptions()
    start, align = _start(init, truth, sensors, aircraft, errors, opts)
    if "zupt_sigma_m_s" in align:  # the fine alignment's ZUPT noise, from the record
        opts = dataclasses.replace(opts, zupt_sigma_m_s=align["zupt_sigma_m_s"])
    try:
        fp = forward(cp, sensors.imu, sensors, aircraft, start, opts, gravity)
        return _outputs(cp.name, fp, sensors, aircraft, opts, align)
    except np.linalg.LinAlgError as exc:  # a ValueError subclass: never report it as input
        raise NumericalFailure(f"scheme {cp.name!r}, init {init!r}: numerical failure in "
                               f"the filter or smoother ({exc}); this is not an input "
                               "error") from exc


_STREAMS = {"imu": "imu", "gnss": "gnss", "gnss_raw": "gnss_raw", "receiver": "receiver"}


def _check_needs(cp, sensors) -> None:
    """Every sensor stream the scheme reads is present."""
    for need in sorted(cp.needs):
        if getattr(sensors, _STREAMS.get(need, need), None) is None:
            raise ValueError(f"scheme {cp.name!r} needs the {need!r} sensor stream, which "
                             "this run does not have; choose a scheme that uses what the "
                             "log records")


# ------------------------------------------------------------------------------ start
def _draw_errors(seed: int, unc) -> InitialErrors:
    from harness.sensors.streams import sensor_rngs

    rng = sensor_rngs(seed)["nav_init"]
    z = rng.standard_normal(9)
    return InitialErrors(tuple(z[0:3] * unc.pos_m), tuple(z[3:6] * unc.vel_m_s),
                         (z[6] * unc.tilt_rad, z[7] * unc.tilt_rad, z[8] * unc.heading_rad))


def _start(init, truth, sensors, aircraft, errors, opts: FilterOptions):
    """(k0, C_eb, v_e, r_e, unc, heading_known) and an alignment record."""
    from harness.nav.filter import InitialUncertainty

    imu = sensors.imu
    t = imu.index.to_numpy(dtype=float)
    lever = np.asarray(aircraft.imu_lever_arm_b_m, float)
    unc = opts.init_sigma
    if init == "truth":
        if errors is None:
            errors = _draw_errors(sensors.seed, unc) if opts.draw_init_errors else InitialErrors()
        C, v, r = truth_initial_state(truth, float(t[0]), lever, errors)
        return (0, C, v, r, unc, True), {"mode": "truth", "errors": {
            "pos_n_m": list(errors.pos_n_m), "vel_n_m_s": list(errors.vel_n_m_s),
            "att_rad": list(errors.att_rad)}}
    if errors is not None and errors != InitialErrors():
        raise ValueError(f"initial errors apply to init 'truth' only, not {init!r}")
    fixes = sensors.gnss
    ok = fixes[fixes.fix_type >= 3]
    if init == "gnss":
        from harness.nav.alignment import airborne_init

        a = airborne_init(fixes, aircraft.gnss_antenna_b_m)
        t_fix = float(ok.index[0])
        k0 = int(np.searchsorted(t, t_fix - 1e-9))
        r = a.r_e + a.C_eb @ lever  # CG -> IMU
        u = InitialUncertainty(a.pos_sigma_m, a.vel_sigma_m_s, a.tilt_sigma_rad, a.yaw_sigma_rad)
        return (k0, a.C_eb, a.v_e, r, u, True), {"mode": "gnss", "t_s": t[k0]}
    # ground: coarse alignment, then the filter with zero-velocity updates
    from harness.nav.alignment import coarse_align

    if opts.align_s <= opts.coarse_align_s:
        raise ValueError(f"init 'ground': the stationary time align_s = {opts.align_s} s must "
                         f"exceed the coarse alignment ({opts.coarse_align_s} s); give the "
                         "profile's time on the ground with --align-s")
    k0 = int(np.searchsorted(t, t[0] + opts.coarse_align_s - 1e-9))
    k_settle = int(np.searchsorted(t, t[0] + opts.settle_s - 1e-9))
    if k0 - k_settle < 10:
        raise ValueError(f"init 'ground': coarse_align_s ({opts.coarse_align_s} s) must exceed "
                         f"settle_s ({opts.settle_s} s) by a few seconds")
    before = ok[ok.index <= t[k0]]
    if before.empty:
        raise ValueError("init 'ground': no GNSS fix during the coarse alignment")
    fx = before.iloc[-1]
    # the filter takes the coarse gyrocompass heading whenever it is within its linear range
    # (e.g. tactical: ~9 deg); only a class good enough to gyrocompass to 2 deg keeps it
    # on take-off, the others are reset to the GNSS track once rolling
    from harness.nav.alignment import MAX_GYROCOMPASS_SIGMA_RAD

    if opts.align_model not in ("sway", "rigid"):
        raise ValueError(f"FilterOptions.align_model = {opts.align_model!r}; choose 'sway' "
                         "or 'rigid'")
    sway = opts.align_model == "sway"
    al = coarse_align(imu.iloc[k_settle:k0 + 1], fx.lat_rad, sensors.imu_spec,
                      external_heading_rad=0.0, external_heading_sigma_rad=math.radians(60.0),
                      max_sigma_rad=math.radians(20.0), rocking=sway)
    # whether the class can gyrocompass is the sensor's property (its bias and ARW over
    # the window); the rocking allowance only widens the fine alignment's starting sigma
    from harness.nav.alignment import expected_heading_sigma

    spec = sensors.imu_spec
    capable = expected_heading_sigma(spec.gyro_bias_rad_s, spec.arw_rad_s_rt_hz, fx.lat_rad,
                                     float(t[k0] - t[k_settle]))
    heading_known = al.gyrocompassed and capable <= MAX_GYROCOMPASS_SIGMA_RAD
    C_en = frames.C_en(fx.lat_rad, fx.lon_rad)
    C = C_en @ frames.euler_to_dcm(al.roll_rad, al.pitch_rad, al.yaw_rad)
    lev_ant = np.asarray(aircraft.gnss_antenna_b_m, float) - lever
    r = frames.lla_to_ecef(fx.lat_rad, fx.lon_rad, fx.alt_m) - C @ lev_ant
    w_h = earth.OMEGA_IE_RAD_S * math.cos(fx.lat_rad) if heading_known else 0.0
    u = InitialUncertainty(float(fx.sigma_n_m), 0.05, max(al.tilt_sigma_rad, 1e-4),
                           al.yaw_sigma_rad,
                           levelled_C_nb=tuple(map(tuple, C_en.T @ C)),
                           gyrocompass_w_h_rad_s=w_h)
    rec = {"mode": "ground", "gyrocompassed": bool(heading_known), "note": al.note,
           "coarse_roll_deg": math.degrees(al.roll_rad), "coarse_pitch_deg": math.degrees(al.pitch_rad),
           "coarse_yaw_deg": math.degrees(al.yaw_rad),
           "yaw_sigma_deg": math.degrees(al.yaw_sigma_rad), "t_s": t[k0]}
    if sway:
        from harness.nav.alignment import sway_velocity_sigma

        rec["zupt_sigma_m_s"] = sway_velocity_sigma(imu.iloc[k_settle:k0 + 1], sensors.imu_spec)
    return (k0, C, np.zeros(3), r, u, heading_known), rec


# ------------------------------------------------------------------------------ outputs
def _rates(ins, imu):
    """Corrected interval-mean rate and specific force per sample (row 0: the IMU's)."""
    dt = ins.dt.copy()
    dt[0] = np.inf
    w = ins.dth_c / dt[:, None]
    f = ins.dv_c / dt[:, None]
    w[0] = c.vec(imu.iloc[[0]], c.RATE_COLS)[0]
    f[0] = c.vec(imu.iloc[[0]], c.SPECIFIC_FORCE_COLS)[0]
    return w, f


def _nav_cov(P, C_ne):
    """9x9 covariance of (NED position, NED velocity, NED small-angle attitude)."""
    J = len(P)
    M = np.zeros((J, 9, 9))
    for i in range(3):
        M[:, 3 * i:3 * i + 3, 3 * i:3 * i + 3] = C_ne
    nav = StateLayout.NAV
    return M @ P[:, nav, nav] @ np.swapaxes(M, 1, 2)


def _euler_cov(Ppsi_n, C_nb):
    """Covariance of (roll, pitch, yaw) errors from that of psi_n (NED small angles):
    psi_n = E d(euler), E = [e_roll, e_pitch, e_yaw] (rotation axes in NED)."""
    roll, pitch, yaw = frames.dcm_to_euler(C_nb)
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    E = np.zeros((len(yaw), 3, 3))
    E[:, :, 0] = np.stack([cy * cp, sy * cp, -sp], -1)
    E[:, :, 1] = np.stack([-sy, cy, np.zeros_like(sy)], -1)
    E[:, 2, 2] = 1.0
    Ei = np.linalg.inv(E)
    return Ei @ Ppsi_n @ np.swapaxes(Ei, 1, 2)


def _sigma_frame(fp: FilterPass, P) -> tuple[pd.DataFrame, np.ndarray]:
    ins = fp.ins
    k = fp.k_epoch
    lat, lon, _ = frames.ecef_to_lla(ins.r_out[k])
    C_ne = frames.C_ne(lat, lon)
    cov = _nav_cov(P, C_ne)
    C_nb = C_ne @ ins.C_out[k]
    lay = fp.layout  # cov is ordered like the layout's NAV block: POS, VEL, ATT
    ceul = _euler_cov(cov[:, lay.ATT, lay.ATT], C_nb)
    d = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0, None))
    de = np.sqrt(np.clip(np.diagonal(ceul, axis1=1, axis2=2), 0, None))
    db = np.sqrt(np.clip(np.diagonal(P[:, lay.BIAS, lay.BIAS], axis1=1, axis2=2), 0, None))
    vals = np.concatenate([d[:, lay.POS], d[:, lay.VEL], de, db], axis=1)
    df = pd.DataFrame(vals, columns=list(SIGMA_COLS), index=pd.Index(fp.t_epoch, name=c.INDEX))
    for name, col in zip(("sigma_psi_n_rad", "sigma_psi_e_rad", "sigma_psi_d_rad"),
                         d[:, lay.ATT].T):
        df[name] = col
    full = np.sqrt(np.clip(np.diagonal(P, axis1=1, axis2=2), 0, None))
    if lay.scale_factors:
        for name, col in zip(("sigma_sax", "sigma_say", "sigma_saz", "sigma_sgx",
                              "sigma_sgy", "sigma_sgz"), full[:, lay.SCALE].T):
            df[name] = col
    for name, col in fp.coupling.sigma_columns(lay, full).items():
        df[name] = col
    return df, cov


def _states_frame(fp: FilterPass, x) -> pd.DataFrame:
    """Estimated sensor errors per epoch: totals b_hat + residual estimate."""
    lay = fp.layout
    b = fp.bias.copy()  # columns: b_a, b_g, s_a, s_g (FilterPass.bias)
    b[:, 0:6] += x[:, lay.BIAS]
    if lay.scale_factors:
        b[:, 6:12] += x[:, lay.SCALE]
    cols = {}
    for i, ax in enumerate("xyz"):
        cols[f"accel_bias_{ax}_m_s2"] = b[:, i]
        cols[f"gyro_bias_{ax}_rad_s"] = b[:, 3 + i]
        if lay.scale_factors:
            cols[f"accel_scale_{ax}"] = b[:, 6 + i]
            cols[f"gyro_scale_{ax}"] = b[:, 9 + i]
    cols.update(fp.coupling.state_columns(lay, x))
    return pd.DataFrame(cols, index=pd.Index(fp.t_epoch, name=c.INDEX))


def _outputs(scheme, fp: FilterPass, sensors, aircraft, opts, align) -> NavResult:
    ins = fp.ins
    lever = aircraft.imu_lever_arm_b_m
    k0 = fp.k_epoch[0]
    sl = slice(k0, None)
    imu = sensors.imu
    w, f = _rates(ins, imu)
    tr = InsTrajectory(ins.t[sl], ins.C_out[sl], ins.v_out[sl], ins.r_out[sl])
    week0, tow0 = sensors.gnss_config.start_gps_week, sensors.gnss_config.start_tow_s
    nav = nav_frame(tr, None, lever, week0, tow0, w_ib_b=w[sl], f_ib_b=f[sl])
    # smoother
    xs, Ps = smoother.rts(fp.x_prior, fp.P_prior, fp.x_post, fp.P_post, fp.Phi)
    err = smoother.corrections(ins.t, fp.k_epoch, xs, fp.x_post, fp.layout.feedback_mask)[sl]
    C_s, v_s, r_s = smoother.apply(ins.C_out[sl], ins.v_out[sl], ins.r_out[sl], err)
    nav_s = nav_frame(InsTrajectory(ins.t[sl], C_s, v_s, r_s), None, lever, week0, tow0,
                      w_ib_b=w[sl] - err[:, StateLayout.BG], f_ib_b=f[sl] - err[:, StateLayout.BA])
    sigma, cov = _sigma_frame(fp, fp.P_post)
    sigma_s, cov_s = _sigma_frame(fp, Ps)
    innov = fp.innovations.frame()
    info = dict(fp.info)
    gnss = {k: info.pop(k) for k in ("fixes_used", "rejected", "accepted", "rejected_frac",
                                     "rejected_by_kind", "downweighted",
                                     "downweighted_by_kind", "clock_initialised_s")}
    div = {k: info.pop(k) for k in ("non_pd_events", "rejected_runs")}
    div["diverged"] = bool(div["non_pd_events"] or div["rejected_runs"])
    div["inflations"] = len(div["rejected_runs"])
    filt = {"states": fp.layout.n, "scale_factors": opts.scale_factors,
            "cov_rate_hz": opts.cov_rate_hz, "gate_prob": opts.gate_prob,
            "robust": opts.robust, "reject_prob": opts.reject_prob,
            "max_rejected_run": opts.max_rejected_run,
            "epochs": info.pop("epochs"), "heading_resets": info.pop("heading_resets")}
    filt["constraints"] = info.pop("constraints", {})
    return NavResult(scheme, nav, nav_s, sigma, sigma_s, innov, _states_frame(fp, fp.x_post),
                     {"gnss": gnss, "divergence": div, "filter": filt, "alignment": align,
                      **({"adaptive": info.pop("adaptive")} if "adaptive" in info else {}),
                      **getattr(fp.coupling, "extra_info", dict)()},
                     covariance={"t_s": fp.t_epoch, "filtered": cov, "smoothed": cov_s},
                     frames=getattr(fp.coupling, "extra_frames", dict)())
