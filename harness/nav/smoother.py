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
from scipy.linalg import cho_factor, cho_solve

from harness import frames


def rts(x_prior, P_prior, x_post, P_post, Phi):
    """Smoothed (x_s, P_s) for epochs 0..J-1; Phi[k] maps epoch k-1 to k."""
    J = len(x_post)
    xs = x_post.copy()
    Ps = P_post.copy()
    for k in range(J - 2, -1, -1):
        cf = cho_factor(P_prior[k + 1], check_finite=False)
        A = cho_solve(cf, Phi[k + 1] @ P_post[k], check_finite=False).T
        xs[k] = x_post[k] + A @ (xs[k + 1] - x_prior[k + 1])
        Ps[k] = P_post[k] + A @ (Ps[k + 1] - P_prior[k + 1]) @ A.T
    return xs, 0.5 * (Ps + np.swapaxes(Ps, 1, 2))


def corrections(t, k_epoch, x_s, x_post, fb_mask) -> np.ndarray:
    """Smoothed error of every IMU sample relative to the strapdown output (N, n)."""
    n = x_s.shape[1]
    post = x_s - np.where(fb_mask, x_post, 0.0)      # at the epoch samples (post-feedback)
    out = np.zeros((len(t), n))
    k0 = k_epoch[0]
    out[:k0] = post[0]
    for j in range(len(k_epoch) - 1):
        a, b = k_epoch[j], k_epoch[j + 1]
        alpha = ((t[a:b] - t[a]) / (t[b] - t[a]))[:, None]
        out[a:b] = (1.0 - alpha) * post[j] + alpha * x_s[j + 1]
    out[k_epoch[-1]:] = post[-1]
    return out


def apply(C_eb, v_e, r_e, err) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Remove the errors (dr, dv, psi in columns 0..8) from a strapdown trajectory."""
    C = frames.rotvec_to_dcm(-err[:, 6:9]) @ C_eb
    return C, v_e - err[:, 3:6], r_e - err[:, 0:3]
