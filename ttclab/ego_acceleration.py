"""The camera's acceleration over the BA window, removed from the relative trajectories before the line fit.

A least-squares line over the window's relative positions gives the *window-mean* velocity: with the window
of W frames spanning T seconds it is the velocity about T/2 ago. While the robot speeds up or brakes, the
instantaneous closing speed (what the TTC and its ground truth mean) differs from it by a·T/2: at 1 m/s² and a
5-frame window at 25 Hz, 0.08 m/s, 15 % of a walking start's 0.5 m/s. A robot that speeds up towards a
trunk is then warned late, one that brakes in front of a wall is warned when it no longer needs to be.

The camera's own acceleration is well determined: every static track shares it, and the bundle adjustment
estimates it jointly as the window's camera centres c(t_k). A quadratic least-squares fit per axis,
c(t) = c₀ + c₁ t + c₂ t² (t ≤ 0, t = 0 now), gives c₂; in the current camera's axes q = R_nᵀ c₂. Every
relative trajectory r(t) = R_nᵀ(p(t) − c(t)) (static landmarks, and points that move at a constant velocity
of their own) then becomes a line again after adding q t², r'(t) = r(t) + q t², whose slope is the
relative velocity *now*, −R_nᵀ c₁ + ṗ, and whose value at t = 0 is unchanged (t² = 0 there).

The optical expansion (:mod:`ttclab.expansion`) lags in the same way: with Z_k = Z_n + v_c x_k − q_z x_k²
(x_k = −t_k), its line through the origin of (x_k, s_k − 1) has the slope η − (q_z / Z_n) Σx³/Σx², so
:func:`expansion_correction` adds (q_z / Z_n) Σx³/Σx² back (depth enters only this small correction).

The quadratic term is used only when it is significant (|q_i| > k · SE(q_i), per axis): the derivative of a
5-point quadratic at its end has 3.5× the standard error of the line's slope, so at constant speed the line
is kept. The correction's own error enters each velocity's standard error (:func:`slope_of_t_squared`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["ego_acceleration", "expansion_correction", "remove_acceleration", "slope_of_t_squared"]


def ego_acceleration(
    t_s: np.ndarray, centres: np.ndarray, R_now: np.ndarray, k: float
) -> tuple[np.ndarray, np.ndarray]:
    """Half the camera's acceleration in the current camera's axes, where significant.

    Args:
        t_s: (W,) window times (s, ≤ 0; 0 = now).
        centres: (W, 3) camera centres in the bundle adjustment's world frame (m).
        R_now: (3, 3) current camera-to-world rotation.
        k: significance threshold: a component is kept when |q_i| > k · SE(q_i) (SE from the quadratic
            fit's residuals).

    Returns:
        (q (3,), se (3,)): q = R_nᵀ c₂ (m/s², half the acceleration; 0 where not significant) and its
        standard error (0 where q is 0). Zeros with fewer than 4 frames (no residual to judge a quadratic).
    """
    t = np.ascontiguousarray(t_s, np.float64).reshape(-1)
    c = np.ascontiguousarray(centres, np.float64).reshape(-1, 3)
    if len(t) < 4 or len(c) != len(t):
        return np.zeros(3), np.zeros(3)
    return _ego_acceleration(t, c, np.ascontiguousarray(R_now, np.float64), float(k))


@njit(cache=True, error_model="numpy")
def _ego_acceleration(t, c, R, k):
    """:func:`ego_acceleration` compiled: the normal equations of the quadratic (a 3 × 3 system shared by
    the three axes) in the scaled time u = t / span, which keeps them well conditioned."""
    W = len(t)
    q, se = np.zeros(3), np.zeros(3)
    span = t.max() - t.min()
    if not (span > 0) or not np.isfinite(c).all() or not np.isfinite(t).all():
        return q, se
    G = np.zeros((3, 3))
    b = np.zeros((3, 3))  # Aᵀ c, one column per axis
    for i in range(W):
        u = t[i] / span
        a = np.array([1.0, u, u * u])
        for p in range(3):
            for r in range(3):
                G[p, r] += a[p] * a[r]
                b[p, r] += a[p] * c[i, r]
    if abs(np.linalg.det(G)) < 1e-12:  # fewer than three distinct times
        return q, se
    cov = np.linalg.inv(G)
    coef = cov @ b  # (3 coefficients, 3 axes)
    rss = np.zeros(3)
    for i in range(W):
        u = t[i] / span
        for r in range(3):
            e = c[i, r] - (coef[0, r] + coef[1, r] * u + coef[2, r] * u * u)
            rss[r] += e * e
    c2 = coef[2] / span**2
    c2_se = np.sqrt(rss / (W - 3) * cov[2, 2]) / span**2
    for r in range(3):  # into the current camera's axes: q = R_nᵀ c₂, its error through |R_nᵀ|
        qr, sr = 0.0, 0.0
        for p in range(3):
            qr += R[p, r] * c2[p]
            sr += abs(R[p, r]) * c2_se[p]
        if abs(qr) > k * sr:
            q[r], se[r] = qr, sr
    return q, se


def remove_acceleration(r: np.ndarray, t_s: np.ndarray, q: np.ndarray) -> np.ndarray:
    """r'(t_k) = r(t_k) + q t_k²: relative trajectories (M, W, 3) without the camera's acceleration."""
    t = np.asarray(t_s, np.float64)
    return r + (t * t)[None, :, None] * np.asarray(q, np.float64)[None, None, :]


def slope_of_t_squared(t_s: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(M,) least-squares slope of t² over each track's sample times: how an error δq of the removed
    quadratic term moves that track's velocity (δv = −slope · δq, slope 0 below two samples)."""
    t = np.asarray(t_s, np.float64)[None, :]
    m = np.asarray(mask, bool)
    n = m.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        tm = np.where(m, t, 0.0).sum(axis=1) / n
        d = np.where(m, t - tm[:, None], 0.0)
        sxx = np.sum(d * d, axis=1)
        out = np.sum(d * t * t, axis=1) / sxx
    return np.where((n >= 2) & (sxx > 0), out, 0.0)


def expansion_correction(
    t_s: np.ndarray, observed: np.ndarray, depth_now_m: np.ndarray, q_z: float, q_se_z: float
) -> tuple[np.ndarray, np.ndarray]:
    """The lag of each track's optical-expansion η under the camera's acceleration, and its error.

    Args:
        t_s: (W,) window times (s, ≤ 0; the last is now).
        observed: (M, W) bool, frames where the track was seen (its group's samples, approximately).
        depth_now_m: (M,) current depth of the tracks (NaN: no correction).
        q_z, q_se_z: the forward component of :func:`ego_acceleration`'s q and its standard error.

    Returns:
        (Δη (M,), its standard error (M,)) to add to η (1/s); 0 where the track has no earlier sample or no
        depth.
    """
    x = -np.asarray(t_s, np.float64)[None, :]
    m = np.asarray(observed, bool) & (x > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        lever = np.where(m, x**3, 0.0).sum(axis=1) / np.where(m, x**2, 0.0).sum(axis=1)
        lever = np.where(m.any(axis=1), lever, 0.0) / np.asarray(depth_now_m, np.float64)
    lever = np.where(np.isfinite(lever), lever, 0.0)
    return lever * float(q_z), np.abs(lever) * float(q_se_z)
