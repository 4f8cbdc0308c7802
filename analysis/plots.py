"""Plots people would rather look at than tables (matplotlib, no display needed)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402


def truth_figure(truth: pd.DataFrame, title: str):
    """Ground track (east/north from start), altitude and airspeed, attitude, load factor."""
    t = truth.index.to_numpy()
    lat0, lon0 = truth["lat_rad"].iloc[0], truth["lon_rad"].iloc[0]
    north = (truth["lat_rad"] - lat0).to_numpy() * 6378137.0
    east = (truth["lon_rad"] - lon0).to_numpy() * 6378137.0 * np.cos(lat0)
    fig = plt.figure(figsize=(12, 8), constrained_layout=True)
    gs = fig.add_gridspec(3, 2)
    ax = fig.add_subplot(gs[:, 0])
    ax.plot(east / 1000, north / 1000, lw=1.2)
    ax.plot(east[0] / 1000, north[0] / 1000, "go", label="start")
    ax.plot(east[-1] / 1000, north[-1] / 1000, "rs", label="end")
    ax.set_xlabel("east [km]")
    ax.set_ylabel("north [km]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("ground track")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    a1 = fig.add_subplot(gs[0, 1])
    from harness.earth import msl_altitude_m

    msl = msl_altitude_m(truth["lat_rad"].to_numpy(), truth["lon_rad"].to_numpy(),
                         truth["alt_m"].to_numpy())
    a1.plot(t, msl, label="altitude MSL (EGM96)")
    a1.plot(t, truth["alt_m"], lw=0.6, ls="--", color="0.5", label="ellipsoid height")
    a1.set_ylabel("altitude [m]")
    a1.legend(loc="lower left", fontsize=8)
    a1b = a1.twinx()
    a1b.plot(t, truth["cas_m_s"] / 0.514444, color="C1", lw=0.8)
    a1b.set_ylabel("CAS [kt]", color="C1")
    a1.grid(alpha=0.3)
    a2 = fig.add_subplot(gs[1, 1], sharex=a1)
    for col, name in (("roll_rad", "roll"), ("pitch_rad", "pitch"), ("beta_rad", "sideslip")):
        a2.plot(t, np.degrees(truth[col]), lw=0.8, label=name)
    a2.set_ylabel("angle [deg]")
    a2.legend(loc="upper right", ncol=3, fontsize=8)
    a2.grid(alpha=0.3)
    a3 = fig.add_subplot(gs[2, 1], sharex=a1)
    a3.plot(t, truth["nz_g"], lw=0.8, label="n_z")
    a3.plot(t, np.degrees(np.unwrap(truth["yaw_rad"])) / 100.0, lw=0.8, label="heading / 100 [deg]")
    a3.set_ylabel("load factor [g]")
    a3.set_xlabel("t [s]")
    a3.legend(loc="upper right", fontsize=8)
    a3.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def error_figure(err: pd.DataFrame, title: str):
    """Navigation error vs time per axis: position NED, velocity NED, attitude."""
    t = err.index.to_numpy()
    fig, axs = plt.subplots(3, 1, figsize=(11, 8), sharex=True, constrained_layout=True)
    for col, lab in (("north_m", "north"), ("east_m", "east"), ("down_m", "down"), ("h_m", "horizontal")):
        axs[0].plot(t, err[col], lw=0.9, label=lab)
    axs[0].set_ylabel("position error [m]")
    for col, lab in (("vn_m_s", "v north"), ("ve_m_s", "v east"), ("vd_m_s", "v down")):
        axs[1].plot(t, err[col], lw=0.9, label=lab)
    axs[1].set_ylabel("velocity error [m/s]")
    for col, lab in (("roll_rad", "roll"), ("pitch_rad", "pitch"), ("yaw_rad", "yaw")):
        axs[2].plot(t, np.degrees(err[col]), lw=0.9, label=lab)
    axs[2].set_ylabel("attitude error [deg]")
    axs[2].set_xlabel("t [s]")
    for a in axs:
        a.legend(loc="upper left", fontsize=8, ncol=4)
        a.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def track_figure(truth: pd.DataFrame, nav: pd.DataFrame, title: str,
                 labels: tuple[str, str] = ("truth", "estimate")):
    """Ground track, truth (or the given comparison track) vs estimate, east/north in km
    from the start."""
    lat0, lon0 = truth["lat_rad"].iloc[0], truth["lon_rad"].iloc[0]
    fig, ax = plt.subplots(figsize=(7, 7), constrained_layout=True)
    for df, lab, st in ((truth, labels[0], "-"), (nav, labels[1], "--")):
        n = (df["lat_rad"] - lat0) * 6378137.0 / 1000
        e = (df["lon_rad"] - lon0) * 6378137.0 * np.cos(lat0) / 1000
        ax.plot(e, n, st, lw=1.1, label=lab)
    ax.set_xlabel("east [km]")
    ax.set_ylabel("north [km]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return fig


def filter_figure(err: pd.DataFrame, sigma: pd.DataFrame, err_s: pd.DataFrame | None, title: str):
    """Filter errors per axis with the filter's own +-3 sigma envelope (consistency at a
    glance), and the smoothed errors: position NED, velocity NED, attitude (NED small angles)."""
    names = (("north", "east", "down"), ("v north", "v east", "v down"),
             ("tilt about north", "tilt about east", "heading (about down)"))
    rows = ((("north_m", "sigma_n_m"), ("east_m", "sigma_e_m"), ("down_m", "sigma_d_m")),
            (("vn_m_s", "sigma_vn_m_s"), ("ve_m_s", "sigma_ve_m_s"), ("vd_m_s", "sigma_vd_m_s")),
            (("psi_n_rad", "sigma_psi_n_rad"), ("psi_e_rad", "sigma_psi_e_rad"),
             ("psi_d_rad", "sigma_psi_d_rad")))
    units = ("m", "m/s", "deg")
    fig, axs = plt.subplots(3, 3, figsize=(14, 9), sharex=True, constrained_layout=True)
    ts = sigma.index.to_numpy()
    for i, row in enumerate(rows):
        for j, (ec, sc) in enumerate(row):
            ax = axs[i, j]
            k = 180.0 / np.pi if i == 2 else 1.0
            ax.plot(err.index, err[ec] * k, lw=0.8, label="filter")
            if err_s is not None:
                ax.plot(err_s.index, err_s[ec] * k, lw=0.8, label="smoothed")
            ax.fill_between(ts, -3 * sigma[sc] * k, 3 * sigma[sc] * k, color="0.5", alpha=0.25,
                            label="±3σ (filter)")
            ax.set_title(f"{names[i][j]} error [{units[i]}]", fontsize=9)
            ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=8, loc="upper right")
    for ax in axs[2]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title)
    return fig
