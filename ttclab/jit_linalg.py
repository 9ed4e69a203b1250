"""Small dense linear algebra (3 × 3, 6 × 6) for numba-compiled loops.

numba's ``np.linalg`` calls LAPACK through a generic wrapper that takes seconds to compile and allocates
on every call; the per-frame systems of the pose refinement (:mod:`ttclab.reprojection`) are 3 × 3 and
6 × 6, and the scaled bundle adjustment's (:mod:`ttclab.sba_kernel`) are 3 × 3 blocks and systems of a
few dozen unknowns, where a few lines of arithmetic are faster. Every function here is ``njit``-compiled
(cached) and callable from Python too.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "cholesky_solve",
    "eig_extremes",
    "rodrigues",
    "rotation_log",
    "svd3",
    "sym_eig",
    "well_conditioned",
]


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


@njit(cache=True, error_model="numpy")
def sym_eig(A):
    """Eigen-decomposition of a small symmetric matrix: eigenvalues (n,) ascending and the eigenvectors as the
    columns of V (n, n), A = V diag(w) Vᵀ.

    Householder reduction to tridiagonal form, then the implicit QL iteration with Wilkinson's shift (Bowdler,
    Martin, Reinsch & Wilkinson, "The QR and QL algorithms for symmetric matrices", Numer. Math. 1968; Golub &
    Van Loan, "Matrix Computations", 4th ed., §8.3), the rotations accumulated into V.
    """
    n = A.shape[0]
    a = A.copy()
    V = np.eye(n)
    v = np.empty(n)
    p = np.empty(n)
    for k in range(n - 2):  # H_k zeroes a[k+2:, k]; a ← H_k a H_k, V ← V H_k
        m = n - k - 1
        alpha = 0.0
        for i in range(m):
            alpha += a[k + 1 + i, k] * a[k + 1 + i, k]
        alpha = np.sqrt(alpha)
        if alpha == 0.0:
            continue
        if a[k + 1, k] > 0:
            alpha = -alpha
        for i in range(m):
            v[i] = a[k + 1 + i, k]
        v[0] -= alpha
        vv = 0.0
        for i in range(m):
            vv += v[i] * v[i]
        if vv == 0.0:
            continue
        beta = 2.0 / vv
        pv = 0.0
        for i in range(m):
            acc = 0.0
            for j in range(m):
                acc += a[k + 1 + i, k + 1 + j] * v[j]
            p[i] = beta * acc
            pv += p[i] * v[i]
        kk = 0.5 * beta * pv
        for i in range(m):
            p[i] -= kk * v[i]  # w = p − K v
        for i in range(m):
            for j in range(m):
                a[k + 1 + i, k + 1 + j] -= v[i] * p[j] + p[i] * v[j]
        a[k + 1, k] = a[k, k + 1] = alpha
        for i in range(1, m):
            a[k + 1 + i, k] = a[k, k + 1 + i] = 0.0
        for r in range(n):
            acc = 0.0
            for j in range(m):
                acc += V[r, k + 1 + j] * v[j]
            acc *= beta
            for j in range(m):
                V[r, k + 1 + j] -= acc * v[j]
    d = np.empty(n)
    e = np.zeros(n)
    for i in range(n):
        d[i] = a[i, i]
    for i in range(n - 1):
        e[i] = a[i + 1, i]
    for lo in range(n):
        for _ in range(60):
            m = lo
            while m < n - 1:
                if abs(e[m]) <= 2.2e-16 * (abs(d[m]) + abs(d[m + 1])):
                    break
                m += 1
            if m == lo:
                break
            g = (d[lo + 1] - d[lo]) / (2.0 * e[lo])
            r = np.hypot(g, 1.0)
            g = d[m] - d[lo] + e[lo] / (g + (r if g >= 0 else -r))
            s = 1.0
            c = 1.0
            pp = 0.0
            i = m - 1
            while i >= lo:
                f = s * e[i]
                b = c * e[i]
                r = np.hypot(f, g)
                e[i + 1] = r
                if r == 0.0:  # deflation inside the sweep
                    d[i + 1] -= pp
                    e[m] = 0.0
                    break
                s = f / r
                c = g / r
                g = d[i + 1] - pp
                r = (d[i] - g) * s + 2.0 * c * b
                pp = s * r
                d[i + 1] = g + pp
                g = c * r - b
                for row in range(n):
                    f = V[row, i + 1]
                    V[row, i + 1] = s * V[row, i] + c * f
                    V[row, i] = c * V[row, i] - s * f
                i -= 1
            if r == 0.0 and i >= lo:
                continue
            d[lo] -= pp
            e[lo] = g
            e[m] = 0.0
    order = np.argsort(d)
    ws = np.empty(n)
    Vs = np.empty((n, n))
    for j in range(n):
        ws[j] = d[order[j]]
        for i in range(n):
            Vs[i, j] = V[i, order[j]]
    return ws, Vs


@njit(cache=True, error_model="numpy")
def svd3(A):
    """Singular value decomposition of a 3 × 3 matrix by one-sided Jacobi rotations (Hestenes 1958; Demmel &
    Veselić 1992): A = U diag(S) Vt, S descending. Where A is rank-deficient the missing left vectors complete
    U to an orthonormal basis (their sign is arbitrary, as LAPACK's)."""
    W = A.copy()
    V = np.eye(3)
    for _ in range(30):
        rotated = False
        for p in range(2):
            for q in range(p + 1, 3):
                alpha = W[0, p] * W[0, p] + W[1, p] * W[1, p] + W[2, p] * W[2, p]
                beta = W[0, q] * W[0, q] + W[1, q] * W[1, q] + W[2, q] * W[2, q]
                gamma = W[0, p] * W[0, q] + W[1, p] * W[1, q] + W[2, p] * W[2, q]
                if abs(gamma) <= 1e-15 * np.sqrt(alpha * beta) or abs(gamma) < 1e-300:
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0 else -1.0) / (abs(zeta) + np.sqrt(1.0 + zeta * zeta))
                cs = 1.0 / np.sqrt(1.0 + t * t)
                sn = cs * t
                for i in range(3):
                    wp, wq = W[i, p], W[i, q]
                    W[i, p], W[i, q] = cs * wp - sn * wq, sn * wp + cs * wq
                    vp, vq = V[i, p], V[i, q]
                    V[i, p], V[i, q] = cs * vp - sn * vq, sn * vp + cs * vq
        if not rotated:
            break
    norms = np.empty(3)
    for j in range(3):
        norms[j] = np.sqrt(W[0, j] * W[0, j] + W[1, j] * W[1, j] + W[2, j] * W[2, j])
    order = np.argsort(-norms)
    S = np.empty(3)
    U = np.zeros((3, 3))
    Vt = np.empty((3, 3))
    for jj in range(3):
        j = order[jj]
        S[jj] = norms[j]
        for i in range(3):
            Vt[jj, i] = V[i, j]
    tiny = 1e-300 + 1e-15 * S[0]
    rank = 0
    for jj in range(3):
        if S[jj] > tiny:
            rank += 1
            for i in range(3):
                U[i, jj] = W[i, order[jj]] / S[jj]
    if rank == 0:
        U[0, 0] = 1.0
        rank = 1
    if rank == 1:  # any unit vector orthogonal to the first column
        k = 0
        for i in range(1, 3):
            if abs(U[i, 0]) < abs(U[k, 0]):
                k = i
        e = np.zeros(3)
        e[k] = 1.0
        d = e[0] * U[0, 0] + e[1] * U[1, 0] + e[2] * U[2, 0]
        nrm = 0.0
        for i in range(3):
            U[i, 1] = e[i] - d * U[i, 0]
            nrm += U[i, 1] * U[i, 1]
        for i in range(3):
            U[i, 1] /= np.sqrt(nrm)
    if rank <= 2:
        U[0, 2] = U[1, 0] * U[2, 1] - U[2, 0] * U[1, 1]
        U[1, 2] = U[2, 0] * U[0, 1] - U[0, 0] * U[2, 1]
        U[2, 2] = U[0, 0] * U[1, 1] - U[1, 0] * U[0, 1]
    return U, S, Vt
