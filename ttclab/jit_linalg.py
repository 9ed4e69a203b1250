"""Small dense linear algebra (3 × 3, 6 × 6) for numba-compiled loops.

numba's ``np.linalg`` calls LAPACK through a generic wrapper that takes seconds to compile and allocates
on every call; the per-frame systems of the pose refinement (:mod:`ttclab.reprojection`) are 3 × 3 and
6 × 6, where a few lines of arithmetic are faster. Every function here is ``njit``-compiled (cached) and
callable from Python too.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["cholesky_solve", "eig_extremes", "rodrigues", "rotation_log", "well_conditioned"]


@njit(cache=True, error_model="numpy")
def eig_extremes(A):
    """(smallest, largest) eigenvalue of a small symmetric matrix, by cyclic Jacobi rotations (Golub & Van
    Loan, "Matrix Computations", 4th ed., §8.5)."""
    n = A.shape[0]
    a = A.copy()
    for _ in range(60):
        off = 0.0
        total = 0.0
        for i in range(n):
            for j in range(n):
                total += a[i, j] * a[i, j]
                if i != j:
                    off += a[i, j] * a[i, j]
        if off <= 1e-32 * total:
            break
        for r in range(n - 1):
            for s in range(r + 1, n):
                ars = a[r, s]
                if abs(ars) < 1e-300:
                    continue
                # the rotation J(r, s, θ) that zeroes a[r, s]: t = tan θ, the smaller root of t² + 2τt − 1
                tau = (a[s, s] - a[r, r]) / (2.0 * ars)
                t = (1.0 if tau >= 0 else -1.0) / (abs(tau) + np.sqrt(1.0 + tau * tau))
                cs = 1.0 / np.sqrt(1.0 + t * t)
                sn = t * cs
                for i in range(n):  # A J
                    air, ais = a[i, r], a[i, s]
                    a[i, r], a[i, s] = cs * air - sn * ais, sn * air + cs * ais
                for i in range(n):  # Jᵀ (A J)
                    ari, asi = a[r, i], a[s, i]
                    a[r, i], a[s, i] = cs * ari - sn * asi, sn * ari + cs * asi
    lo = hi = a[0, 0]
    for i in range(1, n):
        lo, hi = min(lo, a[i, i]), max(hi, a[i, i])
    return lo, hi


@njit(cache=True, error_model="numpy")
def well_conditioned(A, rel):
    """A symmetric positive semi-definite system is solvable: its eigenvalue ratio exceeds ``rel``."""
    lo, hi = eig_extremes(A)
    return lo > rel * max(hi, 1e-300)


@njit(cache=True, error_model="numpy")
def cholesky_solve(A, B):
    """X = A⁻¹ B for a symmetric positive definite A (n, n) and B (n, m), by Cholesky A = L Lᵀ."""
    n, m = B.shape
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    X = B.copy()
    for col in range(m):
        for i in range(n):  # L z = b
            v = X[i, col]
            for k in range(i):
                v -= L[i, k] * X[k, col]
            X[i, col] = v / L[i, i]
        for i in range(n - 1, -1, -1):  # Lᵀ x = z
            v = X[i, col]
            for k in range(i + 1, n):
                v -= L[k, i] * X[k, col]
            X[i, col] = v / L[i, i]
    return X


@njit(cache=True, error_model="numpy")
def rodrigues(v0, v1, v2):
    """Rotation vector (rad) → (3, 3) rotation matrix (as :func:`ttclab.geometry.so3_exp`)."""
    th = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if th < 1e-8:
        a, bb = 1.0 - th * th / 6.0, 0.5 - th * th / 24.0
    else:
        a, bb = np.sin(th) / th, (1.0 - np.cos(th)) / (th * th)
    # I + a [v]× + b [v]×², with [v]×² = v vᵀ − |v|² I
    v = (v0, v1, v2)
    E = np.empty((3, 3))
    for i in range(3):
        for e in range(3):
            E[i, e] = bb * v[i] * v[e] + (1.0 - bb * th * th if i == e else 0.0)
    E[0, 1] -= a * v2
    E[1, 0] += a * v2
    E[0, 2] += a * v1
    E[2, 0] -= a * v1
    E[1, 2] -= a * v0
    E[2, 1] += a * v0
    return E


@njit(cache=True, error_model="numpy")
def rotation_log(R):
    """(3, 3) rotation matrix → rotation vector (rad), as :func:`ttclab.geometry.so3_log`: θ / (2 sin θ)
    times the skew part; near θ = π, where that vanishes, the axis is the largest column of the symmetric
    part (R + Rᵀ) / 2 − cos θ I = (1 − cos θ) a aᵀ."""
    v0, v1, v2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    cos_th = min(1.0, max(-1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0))
    th = np.arccos(cos_th)
    out = np.empty(3)
    if th > np.pi - 1e-3:
        # the axis up to sign from the symmetric part, the sign from the skew part (2 sin θ a)
        i = 0
        for j in range(1, 3):
            if R[j, j] > R[i, i]:
                i = j
        col = np.empty(3)
        for j in range(3):
            col[j] = 0.5 * (R[j, i] + R[i, j]) - (cos_th if i == j else 0.0)
        nrm = np.sqrt(col[0] * col[0] + col[1] * col[1] + col[2] * col[2])
        sgn = 1.0 if col[0] * v0 + col[1] * v1 + col[2] * v2 >= 0 else -1.0
        for j in range(3):
            out[j] = sgn * th * col[j] / nrm
        return out
    s = np.sin(th)
    scale = 0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * (s if s > 1e-12 else 1.0))
    out[0], out[1], out[2] = scale * v0, scale * v1, scale * v2
    return out
