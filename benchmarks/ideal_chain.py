"""Ideal-IMU chain error of the integrated truth: the acceptance flight (c172x), ideal
increments through the free strapdown from the true initial state, at several IMU rates.

For each truth rate (JSBSim at the smallest multiple >= 1 kHz) the IMU rates that divide it
are run by summing the truth increments (what an ideal integrating IMU at that rate
outputs). Prints one JSON line per (truth rate, IMU rate): horizontal and down position
error, attitude error and velocity error at 600 s.
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from harness import conventions as c
from harness import frames
from harness.config import load_aircraft, load_profile
from harness.flight.fly import fly, sim_substeps
from harness.nav.lever import truth_at_imu
from harness.nav.strapdown import integrate


def chain_errors(tr, lever, every: int, t_end_s: float = 600.0) -> dict:
    tr = tr.loc[:t_end_s]
    C, v, r = truth_at_imu(tr, lever)
    n = (len(tr) - 1) // every
    idx = np.arange(n + 1) * every
    dth, dv = c.vec(tr, c.DTHETA_COLS), c.vec(tr, c.DV_COLS)
    s_th, s_v = np.zeros((n + 1, 3)), np.zeros((n + 1, 3))
    s_th[1:] = dth[1:n * every + 1].reshape(n, every, 3).sum(axis=1)
    s_v[1:] = dv[1:n * every + 1].reshape(n, every, 3).sum(axis=1)
    t = tr.index.to_numpy()[idx]
    ins = integrate(t, s_th, s_v, C[0], v[0], r[0])
    rr = r[idx]
    lat, lon, _ = frames.ecef_to_lla(rr[-1])
    d_n = frames.C_ne(lat, lon) @ (ins.r_e[-1] - rr[-1])
    att = frames.dcm_to_rotvec(C[idx][-1].T @ ins.C_eb[-1])
    return {"t_s": round(float(t[-1]), 3), "horizontal_m": float(np.hypot(d_n[0], d_n[1])),
            "down_m": float(d_n[2]), "attitude_rad": float(np.linalg.norm(att)),
            "velocity_m_s": float(np.linalg.norm(ins.v_e[-1] - v[idx][-1]))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--profile", default="acceptance")
    ap.add_argument("--aircraft", default="c172x")
    ap.add_argument("--truth-rates", default="200,400")
    args = ap.parse_args()
    prof, ac = load_profile(args.profile), load_aircraft(args.aircraft)
    for rate in (float(x) for x in args.truth_rates.split(",")):
        tr = fly(prof, ac, truth_rate_hz=rate).truth
        sim_hz = rate * sim_substeps(rate, prof.settings["sim_substeps"], "integrated")
        for every in (1, 2, 4):
            out = {"truth_rate_hz": rate, "jsbsim_rate_hz": sim_hz, "imu_rate_hz": rate / every}
            out.update(chain_errors(tr, ac.imu_lever_arm_b_m, every))
            print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
