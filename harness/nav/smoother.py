"""Rauch-Tung-Striebel smoother over a stored closed-loop filter pass.

With feedback, the filter's prior at epoch k+1 is not Phi x_k^+ but Phi applied to x_k^+
with the fed-back states zeroed (the correction went into the strapdown). Writing the
smoothed error relative to the *pre-feedback* nominal state at each epoch, the RTS
recursion (Rauch, Tung & Striebel 1965; Groves 2nd ed. 3.4.2) reads
    A_k   = P_k^+ Phi_{k+1}^T (P_{k+1}^-)^-1
    x_k^s = x_k^+ + A_k (x_{k+1}^s - x_{k+1}^-)
    P_k^s = P_k^+ + A_k (P_{k+1}^s - P_{k+1}^-) A_k^T
with x_{k+1}^- the stored (feedback-aware) prior: the open-loop recursion with the stored
quantities. Relative to the *post-feedback* nominal (what the strapdown output holds at
the epoch), the smoothed error is x_k^s minus the fed-back part of x_k^+. Between epochs
the correction is interpolated linearly in time from the post-feedback value at k to the
pre-feedback value at k+1 (the strapdown runs continuously between them).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dpotrf as _potrf, dpotrs as _potrs

from harness.nav import kernels


def rts(x_prior, P_prior, x_post, P_post, Phi):
    """Smoothed (x_s, P_s) for epochs 0..J-1; Phi[k] maps epoch k-1 to k."""
    J = len(x_post)
    xs = x_post.copy()
    Ps = P_post.copy()
    for k in range(J - 2, -1, -1):
        A = _gain(P_prior[k + 1], Phi[k + 1] @ P_post[k])
        xs[k] = x_post[k] + A @ (xs[k + 1] - x_prior[k + 1])
        Ps[k] = P_post[k] + A @ (Ps[k + 1] - P_prior[k + 1]) @ A.T
    return xs, 0.5 * (Ps + np.swapaxes(Ps, 1, 2))


def _gain(P_pred, PhiP) -> np.ndarray:
    """A = P^+ Phi^T (P^-)^-1 by Cholesky; a prior that is not numerically positive
    definite (a state the filter is certain of) is solved on its eigen-decomposition with
    the non-positive eigenvalues set to a floor relative to the largest (pseudo-inverse
    on the certain directions: no correction flows through them)."""
    # LAPACK potrf / potrs directly: what cho_factor / cho_solve call, without their
    # per-call argument handling (one call per epoch; same routines, same numbers)
    c, info = _potrf(P_pred, lower=False, clean=False, overwrite_a=False)
    if info == 0:
        x, info = _potrs(c, PhiP, lower=False, overwrite_b=False)
        if info == 0:
            return x.T
    w, V = np.linalg.eigh(0.5 * (P_pred + P_pred.T))
    tol = max(float(w[-1]), 0.0) * P_pred.shape[0] * np.finfo(float).eps
    inv_w = np.where(w > tol, 1.0 / np.where(w > tol, w, 1.0), 0.0)
    return ((V * inv_w) @ V.T @ PhiP).T


def corrections(t, k_epoch, x_s, x_post, fb_mask) -> np.ndarray:
    """Smoothed error of every IMU sample relative to the strapdown output (N, n)."""
    post = x_s - np.where(fb_mask, x_post, 0.0)      # at the epoch samples (post-feedback)
    out = np.empty((len(t), x_s.shape[1]))
    kernels.interpolate_corrections(np.asarray(t, float), np.asarray(k_epoch, np.int64),
                                    np.ascontiguousarray(post),
                                    np.ascontiguousarray(x_s[1:]), out)
    return out


def apply(C_eb, v_e, r_e, err) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Remove the errors (the INS core's POS, VEL, ATT states of err) from a strapdown
    trajectory."""
    C, v, r = np.empty_like(C_eb), np.empty_like(v_e), np.empty_like(r_e)
    kernels.remove_errors(np.ascontiguousarray(C_eb), np.ascontiguousarray(v_e),
                          np.ascontiguousarray(r_e), np.ascontiguousarray(err), C, v, r)
    return C, v, r
