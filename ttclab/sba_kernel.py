"""The rank-3 path of the certified scaled bundle adjustment (:mod:`ttclab.sba`) as one compiled kernel.

The pipeline's windows are certified at rank 3 (the relaxation is tight), and there the solver's cost is
the Python overhead of many small array operations. :func:`solve_rank3` runs that path end to end in
numba: the Schur-complement reduction, the Umeyama start (or a warm start), the Riemannian trust region
with the exact Hessian in the gauge-fixed chart, the optimality certificate and the rounding. It follows
:func:`ttclab.sba._solve_once_reference` step for step, with the same tolerances; the results agree to
round-off (``tests/test_sba_kernel.py``). A window it cannot certify at rank 3 goes back to the Python
solver, which climbs the Riemannian staircase.

Size: one compiled solver (reduction, start, trust region, certificate, rounding, robust loop) whose parts
call only each other and share the block layout of Y; split up, each part would import the others.

Shapes: N frames, M tracks; qT (N, M, 3) lifted points (0 where unobserved), wT (N, M) weights (0 = no
observation); Y (3N, 3) the stack of blocks Y_k = (s_k R_k)ᵀ.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ttclab.jit_linalg import cholesky_solve, svd3, sym_eig

__all__ = ["degeneracy_code", "solve_rank3"]

# solve_rank3 status
OK, DISCONNECTED = 0, 1  # solve_rank3
NEEDS_PYTHON = 1  # solve_robust_rank3: the Python loop decides
_INV_SQRT2 = 1.0 / np.sqrt(2.0)
_INV_SQRT3 = 1.0 / np.sqrt(3.0)


@njit(cache=True, error_model="numpy")
def _det3(A):
    return (
        A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
        - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
        + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
    )


@njit(cache=True, error_model="numpy")
def _mm3(A, B):
    C = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            C[a, b] = A[a, 0] * B[0, b] + A[a, 1] * B[1, b] + A[a, 2] * B[2, b]
    return C


@njit(cache=True, error_model="numpy")
def degeneracy_code(qT, wT, min_tracks, tol):
    """0 if the window can be solved, else the first failed check of ``ttclab.sba._degenerate_reason``
    (1 < 2 frames, 2 too few tracks, 3 a frame without observations, 4 a frame with < 3, 5 collinear)."""
    N, M = wT.shape
    if N < 2:
        return 1
    if M < min_tracks:
        return 2
    code = 0
    for k in range(N):
        n = 0
        for j in range(M):
            if wT[k, j] > 0:
                n += 1
        if n == 0:
            return 3
        if n < 3:
            code = 4
    if code:
        return code
    for k in range(N):
        n = 0
        mu = np.zeros(3)
        for j in range(M):
            if wT[k, j] > 0:
                n += 1
                for a in range(3):
                    mu[a] += qT[k, j, a]
        for a in range(3):
            mu[a] /= n
        C = np.zeros((3, 3))
        for j in range(M):
            for a in range(3):
                for b in range(3):
                    C[a, b] += qT[k, j, a] * qT[k, j, b]  # qT is 0 where unseen, as in the Python check
        for a in range(3):
            for b in range(3):
                C[a, b] -= n * mu[a] * mu[b]
        S = svd3(C)[1]
        if S[1] <= tol * max(S[0], 1e-300):
            return 5
    return 0


@njit(cache=True, error_model="numpy")
def _reduce(qT, wT):
    """Schur complement (``ttclab.sba._build_reduced``): Q (3N, 3N), Ltt (N−1, N−1), Lty (N−1, 3N)."""
    N, M = wT.shape
    Gs = np.empty((4 * N, M))  # G_kj = w_kj q̃_kj, rows (frame, coordinate), divided by D_j
    GT = np.empty((M, 4 * N))  # Gᵀ
    A = np.zeros((N, 4, 4))  # Σ_j w q̃ q̃ᵀ per frame
    for j in range(M):
        D = 0.0
        for k in range(N):
            D += wT[k, j]
        for k in range(N):
            w = wT[k, j]
            q0, q1, q2 = qT[k, j, 0], qT[k, j, 1], qT[k, j, 2]
            g0, g1, g2 = w * q0, w * q1, w * q2
            GT[j, 4 * k], GT[j, 4 * k + 1], GT[j, 4 * k + 2], GT[j, 4 * k + 3] = g0, g1, g2, w
            Gs[4 * k, j], Gs[4 * k + 1, j], Gs[4 * k + 2, j], Gs[4 * k + 3, j] = g0 / D, g1 / D, g2 / D, w / D
            A[k, 0, 0] += g0 * q0
            A[k, 0, 1] += g0 * q1
            A[k, 0, 2] += g0 * q2
            A[k, 0, 3] += g0
            A[k, 1, 1] += g1 * q1
            A[k, 1, 2] += g1 * q2
            A[k, 1, 3] += g1
            A[k, 2, 2] += g2 * q2
            A[k, 2, 3] += g2
            A[k, 3, 3] += w
    Qt = -np.dot(Gs, GT)
    for k in range(N):
        for a in range(4):
            for b in range(a, 4):
                Qt[4 * k + a, 4 * k + b] += A[k, a, b]
                if b != a:
                    Qt[4 * k + b, 4 * k + a] += A[k, a, b]
    Qt = 0.5 * (Qt + Qt.T)
    Qyy = np.empty((3 * N, 3 * N))
    for k in range(N):
        for a in range(3):
            for m in range(N):
                for b in range(3):
                    Qyy[3 * k + a, 3 * m + b] = Qt[4 * k + a, 4 * m + b]
    Ltt = np.empty((N - 1, N - 1))
    Lty = np.empty((N - 1, 3 * N))
    for i in range(N - 1):
        for m in range(N - 1):
            Ltt[i, m] = Qt[4 * (i + 1) + 3, 4 * (m + 1) + 3]
        for m in range(N):
            for b in range(3):
                Lty[i, 3 * m + b] = Qt[4 * (i + 1) + 3, 4 * m + b]
    return Qyy, Ltt, Lty


@njit(cache=True, error_model="numpy")
def _umeyama(qT, wT):
    """Per-frame similarity to frame 0 on the shared tracks (``ttclab.sba._umeyama_init``) → Y (3N, 3)."""
    N, M = wT.shape
    Y = np.zeros((3 * N, 3))
    for a in range(3):
        Y[a, a] = 1.0
    for k in range(1, N):
        sw = 0.0
        n = 0
        mu0 = np.zeros(3)
        muk = np.zeros(3)
        for j in range(M):
            wc = np.sqrt(wT[0, j] * wT[k, j])
            if wc > 0:
                n += 1
            sw += wc
            for a in range(3):
                mu0[a] += wc * qT[0, j, a]
                muk[a] += wc * qT[k, j, a]
        sw = max(sw, 1e-300)
        for a in range(3):
            mu0[a] /= sw
            muk[a] /= sw
        C = np.zeros((3, 3))
        varb = 0.0
        for j in range(M):
            wc = np.sqrt(wT[0, j] * wT[k, j])
            for a in range(3):
                varb += wc * qT[k, j, a] * qT[k, j, a]
                for b in range(3):
                    C[a, b] += wc * qT[0, j, a] * qT[k, j, b]
        for a in range(3):
            varb -= sw * muk[a] * muk[a]
            for b in range(3):
                C[a, b] -= sw * mu0[a] * muk[b]
        U, S, Vt = svd3(C)
        d = 1.0 if _det3(_mm3(U, Vt)) >= 0 else -1.0
        sk = (S[0] + S[1] + d * S[2]) / max(varb, 1e-300)
        B = np.empty((3, 3))
        finite = True
        for a in range(3):
            for b in range(3):
                B[a, b] = sk * (U[a, 0] * Vt[0, b] + U[a, 1] * Vt[1, b] + d * U[a, 2] * Vt[2, b])
                finite = finite and np.isfinite(B[a, b])
        if n < 3 or not finite or sk <= 0:
            for a in range(3):
                Y[3 * k + a, a] = 1.0
            continue
        for a in range(3):
            for b in range(3):
                Y[3 * k + a, b] = B[b, a]
    return Y


@njit(cache=True, error_model="numpy")
def _retract(Y, N):
    """Metric projection onto the manifold: block 0 → nearest orthonormal rows, block k → s·U."""
    out = np.empty_like(Y)
    for k in range(N):
        U, S, Vt = svd3(np.ascontiguousarray(Y[3 * k : 3 * k + 3]))
        scale = 1.0 if k == 0 else (S[0] + S[1] + S[2]) / 3.0
        for a in range(3):
            for b in range(3):
                out[3 * k + a, b] = scale * (U[a, 0] * Vt[0, b] + U[a, 1] * Vt[1, b] + U[a, 2] * Vt[2, b])
    return out


@njit(cache=True, error_model="numpy")
def _block_c(Y, N):
    """c_k = ‖Y_k‖²_F / 3 (= s_k²)."""
    c = np.zeros(N)
    for k in range(N):
        for a in range(3):
            for b in range(3):
                c[k] += Y[3 * k + a, b] * Y[3 * k + a, b]
        c[k] /= 3.0
    return c


@njit(cache=True, error_model="numpy")
def _gradient_matrix(Q, Y, N, lam):
    """G = Q + blkdiag(2λ(c_k − 1)/3 I) for k ≥ 1 (the relaxed objective's gradient in X)."""
    G = Q.copy()
    if lam != 0.0:
        c = _block_c(Y, N)
        for k in range(1, N):
            for a in range(3):
                G[3 * k + a, 3 * k + a] += 2.0 * lam * (c[k] - 1.0) / 3.0
    return G


@njit(cache=True, error_model="numpy")
def _value(Q, Y, N, lam):
    """f(Y) = tr(Yᵀ Q Y) + λ Σ_{k≥1} (c_k − 1)²."""
    n = 3 * N
    f = 0.0
    for a in range(n):
        for c in range(3):
            acc = 0.0
            for b in range(n):
                acc += Q[a, b] * Y[b, c]
            f += Y[a, c] * acc
    if lam != 0.0:
        cc = _block_c(Y, N)
        for k in range(1, N):
            f += lam * (cc[k] - 1.0) ** 2
    return f


@njit(cache=True, error_model="numpy")
def _multipliers(Y, GY, N):
    """Λ_k = sym((GY)_k Y_kᵀ)/s_k², traceless for k ≥ 1 → (N, 3, 3)."""
    c = _block_c(Y, N)
    Lam = np.zeros((N, 3, 3))
    for k in range(N):
        for a in range(3):
            for b in range(3):
                sab = 0.0
                sba = 0.0
                for r in range(3):
                    sab += GY[3 * k + a, r] * Y[3 * k + b, r]
                    sba += GY[3 * k + b, r] * Y[3 * k + a, r]
                Lam[k, a, b] = 0.5 * (sab + sba) / max(c[k], 1e-300)
        if k >= 1:
            tr = (Lam[k, 0, 0] + Lam[k, 1, 1] + Lam[k, 2, 2]) / 3.0
            for a in range(3):
                Lam[k, a, a] -= tr
    return Lam


@njit(cache=True, error_model="numpy")
def _tangent_vectors(Y, N):
    """The gauge-fixed orthonormal tangent basis at rank 3: for block k ≥ 1 (column 4(k−1) + j) the 3 × 3
    block Ω_j U_k (j < 3, rotations) or U_k/√3 (j = 3, scale), U_k = Y_k/s_k → (N−1, 4, 3, 3)."""
    V = np.empty((N - 1, 4, 3, 3))
    c = _block_c(Y, N)
    for k in range(1, N):
        s = np.sqrt(c[k])
        for col in range(3):
            u0, u1, u2 = Y[3 * k, col] / s, Y[3 * k + 1, col] / s, Y[3 * k + 2, col] / s
            # Ω_j U with Ω_j the skew generators of ttclab.sba._SKEW (Frobenius norm 1), then U/√3
            h0, h1, h2 = u0 * _INV_SQRT2, u1 * _INV_SQRT2, u2 * _INV_SQRT2
            V[k - 1, 0, 0, col], V[k - 1, 0, 1, col], V[k - 1, 0, 2, col] = 0.0, -h2, h1
            V[k - 1, 1, 0, col], V[k - 1, 1, 1, col], V[k - 1, 1, 2, col] = h2, 0.0, -h0
            V[k - 1, 2, 0, col], V[k - 1, 2, 1, col], V[k - 1, 2, 2, col] = -h1, h0, 0.0
            V[k - 1, 3, 0, col], V[k - 1, 3, 1, col], V[k - 1, 3, 2, col] = (
                u0 * _INV_SQRT3, u1 * _INV_SQRT3, u2 * _INV_SQRT3,
            )  # fmt: skip
    return V


@njit(cache=True, error_model="numpy")
def _tangent_coordinates(V, X, N):
    """⟨ξ_m, X⟩ of a (3N, 3) matrix X with every tangent basis vector ξ_m (:func:`_tangent_vectors`)."""
    out = np.zeros(4 * (N - 1))
    for k in range(1, N):
        for j in range(4):
            acc = 0.0
            for a in range(3):
                for c in range(3):
                    acc += V[k - 1, j, a, c] * X[3 * k + a, c]
            out[4 * (k - 1) + j] = acc
    return out


@njit(cache=True, error_model="numpy")
def _secular_root(a, lam, delta, lo, hi):
    """μ in [lo, hi] with ‖a / (λ + μ)‖ = Δ: Newton on 1/Δ − 1/‖η(μ)‖, which is concave and increasing, so
    the iterates from the left end rise monotonically to the root (Moré & Sorensen 1983)."""
    mu = lo
    for _ in range(100):
        n2 = 0.0
        s3 = 0.0
        for i in range(len(a)):
            d = lam[i] + mu
            n2 += a[i] * a[i] / (d * d)
            s3 += a[i] * a[i] / (d * d * d)
        nrm = np.sqrt(n2)
        step = (nrm - delta) * n2 / (delta * s3)
        new = min(max(mu + step, lo), hi)
        if abs(new - mu) <= 1e-15 * max(abs(new), 1e-300) or new == mu:
            return new
        mu = new
    return mu


@njit(cache=True, error_model="numpy")
def _tr_subproblem(g, H, delta):
    """Exact solution of min gᵀη + ½ηᵀHη s.t. ‖η‖ ≤ Δ (as ``ttclab.sba._tr_subproblem``)."""
    d = len(g)
    lam, V = sym_eig(H)
    a = V.T @ g
    lmin = lam[0]
    if lmin > 0:
        eta = -a / lam
        if np.sqrt(np.sum(eta * eta)) <= delta:
            return V @ eta
    tiny = 1e-14 * max(abs(lam[d - 1]), 1e-300)
    lo = max(0.0, -lmin) + tiny
    if np.sqrt(np.sum((a / (lam + lo)) ** 2)) - delta <= 0:  # hard case: g ⟂ the lowest eigenvector(s)
        mu = max(0.0, -lmin)
        coef = np.zeros(d)
        for i in range(d):
            den = lam[i] + mu
            if abs(den) > tiny:
                coef[i] = -a[i] / den
        coef[0] += np.sqrt(max(delta * delta - np.sum(coef * coef), 0.0))
        return V @ coef
    hi = lo + np.sqrt(np.sum(g * g)) / delta + abs(lam[d - 1]) + 1.0
    while np.sqrt(np.sum((a / (lam + hi)) ** 2)) - delta > 0:
        hi *= 2.0
    mu = _secular_root(a, lam, delta, lo, hi)
    return V @ (-a / (lam + mu))


@njit(cache=True, error_model="numpy")
def _trust_region(Q, Y, N, lam, qscale, grad_tol, max_iterations):
    """Riemannian trust region at rank 3 (``ttclab.sba._riemannian_tr``, same steps and stopping rules)."""
    n = 3 * N
    d = 4 * (N - 1)
    f = _value(Q, Y, N, lam)
    delta = np.sqrt(3.0 * N)
    gtol = grad_tol * qscale
    eps_f = 1e-13 * qscale * 3 * N
    have_prev = False
    prev_Y = Y
    prev_gn = 0.0
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007
        G = _gradient_matrix(Q, Y, N, lam)
        GY = G @ Y
        V = _tangent_vectors(Y, N)
        g = 2.0 * _tangent_coordinates(V, GY, N)
        gn = np.sqrt(np.sum(g * g))
        if gn <= gtol:
            break
        if have_prev and gn >= prev_gn:
            Y = prev_Y  # round-off regime and the gradient stopped shrinking
            break
        Lam = _multipliers(Y, GY, N)
        Zm = G.copy()
        for k in range(N):
            for a in range(3):
                for b in range(3):
                    Zm[3 * k + a, 3 * k + b] -= Lam[k, a, b]
        # H_mn = 2 tr(ξ_mᵀ Zm ξ_n) + (8λ/9) ⟨Y_k, ξ_m⟩⟨Y_k, ξ_n⟩ (same block k)
        ZV = np.zeros((d, n, 3))  # Zm ξ_n
        for kn in range(1, N):
            for jn in range(4):
                col = 4 * (kn - 1) + jn
                for a in range(n):
                    for c in range(3):
                        acc = 0.0
                        for b in range(3):
                            acc += Zm[a, 3 * kn + b] * V[kn - 1, jn, b, c]
                        ZV[col, a, c] = acc
        H = np.empty((d, d))
        for km in range(1, N):
            for jm in range(4):
                m = 4 * (km - 1) + jm
                for col in range(d):
                    acc = 0.0
                    for a in range(3):
                        for c in range(3):
                            acc += V[km - 1, jm, a, c] * ZV[col, 3 * km + a, c]
                    H[m, col] = 2.0 * acc
        if lam != 0.0:
            P = _tangent_coordinates(V, Y, N)
            for k in range(1, N):
                for i in range(4 * (k - 1), 4 * k):
                    for j in range(4 * (k - 1), 4 * k):
                        H[i, j] += (8.0 * lam / 9.0) * P[i] * P[j]
        H = 0.5 * (H + H.T)
        eta = _tr_subproblem(g, H, delta)
        model = np.dot(g, eta) + 0.5 * np.dot(eta, H @ eta)
        if not model < 0:
            break
        Ys = Y.copy()
        for k in range(1, N):
            for j in range(4):
                e = eta[4 * (k - 1) + j]
                for a in range(3):
                    for c in range(3):
                        Ys[3 * k + a, c] += e * V[k - 1, j, a, c]
        Yn = _retract(Ys, N)
        fn = _value(Q, Yn, N, lam)
        if -model <= eps_f:
            have_prev, prev_Y, prev_gn = True, Y, gn
            Y, f = Yn, fn
            continue
        have_prev = False
        rho = (fn - f) / model
        en = np.sqrt(np.sum(eta * eta))
        if rho < 0.25:
            delta = 0.25 * en
        elif rho > 0.75 and en >= 0.99 * delta:
            delta = 2.0 * delta
        if rho > 1e-4:
            Y, f = Yn, fn
        if delta < 1e-14:
            break
    return Y, it


@njit(cache=True, error_model="numpy")
def _round(Y, N):
    """Rank-3 rounding in the gauge of frame 0 (``ttclab.sba._round`` at r = 3) → s (N,), R (N, 3, 3)."""
    B = np.empty((N, 3, 3))
    sign = 0.0
    for k in range(N):
        for a in range(3):
            for b in range(3):
                B[k, a, b] = Y[3 * k + b, a]
        sign += np.sign(_det3(B[k]))
    if sign < 0:  # X = YYᵀ is blind to Y → −Y
        B = -B
    s = np.empty(N)
    R = np.empty((N, 3, 3))
    for k in range(N):
        s[k] = np.sqrt(np.sum(B[k] * B[k]) / 3.0)
        U, _, Vt = svd3(B[k])
        if _det3(_mm3(U, Vt)) < 0:
            U[:, 2] = -U[:, 2]
        R[k] = _mm3(U, Vt)
    R0t = np.ascontiguousarray(R[0].T)
    for k in range(N):
        R[k] = _mm3(R0t, R[k])
    return s / s[0], R


@njit(cache=True, error_model="numpy")
def solve_rank3(qT, wT, Y0, warm, lam, grad_tol, max_iterations, certificate_tol, gap_tol, degenerate_tol):
    """One certified solve at rank 3 (``ttclab.sba._solve_once_reference`` without the staircase).

    Args:
        qT: (N, M, 3) lifted points, 0 where unobserved; wT: (N, M) weights. The window must pass
            :func:`degeneracy_code` (every track seen in ≥ 2 frames).
        Y0: (3N, 3) start, used when ``warm`` (else the Umeyama start).
        lam, grad_tol, max_iterations, certificate_tol, gap_tol, degenerate_tol: as ``SBAConfig``.

    Returns:
        (status, certified, s (N,), R (N, 3, 3), t (N, 3), Y (3N, 3), iterations, λ_min(Z), duality gap,
        cost f, λ_max(Q)); status 1 = disconnected camera–landmark graph (nothing else is set).
    """
    N = wT.shape[0]
    Q, Ltt, Lty = _reduce(qT, wT)
    s = np.ones(N)
    R = np.zeros((N, 3, 3))
    t = np.zeros((N, 3))
    Y = np.zeros((3 * N, 3))
    ev = sym_eig(Ltt)[0]
    if ev[0] <= degenerate_tol * ev[N - 2]:
        return DISCONNECTED, False, s, R, t, Y, 0, 0.0, 0.0, 0.0, 0.0
    sol = cholesky_solve(Ltt, Lty)
    Q = Q - Lty.T @ sol
    Q = 0.5 * (Q + Q.T)
    qeig = sym_eig(Q)[0]
    qscale = max(qeig[3 * N - 1], 1e-300)
    Y = _retract(Y0 if warm else _umeyama(qT, wT), N)
    Y, iters = _trust_region(Q, Y, N, lam, qscale, grad_tol, max_iterations)
    G = _gradient_matrix(Q, Y, N, lam)
    GY = G @ Y
    Lam = _multipliers(Y, GY, N)
    Z = G.copy()
    for k in range(N):
        for a in range(3):
            for b in range(3):
                Z[3 * k + a, 3 * k + b] -= Lam[k, a, b]
    Z = 0.5 * (Z + Z.T)
    lmin = sym_eig(Z)[0][0]
    f = _value(Q, Y, N, lam)
    gap = np.sum(Y * GY) - (Lam[0, 0, 0] + Lam[0, 1, 1] + Lam[0, 2, 2])
    eps_f = 1e-12 * qscale * 3 * N
    certified = lmin >= -certificate_tol * qscale and abs(gap) <= gap_tol * abs(f) + eps_f
    s, R = _round(Y, N)
    Y3 = np.empty((3 * N, 3))
    for k in range(N):
        for a in range(3):
            for b in range(3):
                Y3[3 * k + a, b] = s[k] * R[k, b, a]
    t[1:] = -(sol @ Y3)
    return OK, certified, s, R, t, Y3, iters, lmin, gap, f, qscale


@njit(cache=True, error_model="numpy")
def finite_mask(points_cam, mask):
    """mask & every coordinate finite → (M, W) bool."""
    M, W = mask.shape
    out = np.empty((M, W), np.bool_)
    for j in range(M):
        for k in range(W):
            out[j, k] = (
                mask[j, k] and np.isfinite(points_cam[j, k, 0]) and np.isfinite(points_cam[j, k, 1])
                and np.isfinite(points_cam[j, k, 2])
            )  # fmt: skip
    return out


@njit(cache=True, error_model="numpy")
def frame_major(points_cam, mask, w):
    """Frame-major copies of a window: qT (W, M, 3), 0 where masked out, and wT (W, M)."""
    M, W = mask.shape
    qT = np.zeros((W, M, 3))
    wT = np.empty((W, M))
    for j in range(M):
        for k in range(W):
            wT[k, j] = w[j, k]
            if mask[j, k]:
                for a in range(3):
                    qT[k, j, a] = points_cam[j, k, a]
    return qT, wT


@njit(cache=True, error_model="numpy")
def landmarks(qT, wT, s, R, t):
    """Optimal landmarks for given poses (weighted means of s_k R_k q + t_k) → p (M, 3) (NaN for a track
    without observations), squared residuals (N, M) and each track's weighted sum Σ_k w ‖e‖² (M,) over its
    observations."""
    N, M = wT.shape
    x = np.empty((N, M, 3))
    for k in range(N):
        for j in range(M):
            for a in range(3):
                x[k, j, a] = (
                    s[k] * (R[k, a, 0] * qT[k, j, 0] + R[k, a, 1] * qT[k, j, 1] + R[k, a, 2] * qT[k, j, 2])
                    + t[k, a]
                )
    p = np.zeros((M, 3))
    res_sq = np.empty((N, M))
    wres = np.zeros(M)
    for j in range(M):
        D = 0.0
        for k in range(N):
            D += wT[k, j]
            for a in range(3):
                p[j, a] += wT[k, j] * x[k, j, a]
        for a in range(3):
            p[j, a] = p[j, a] / D if D > 0 else np.nan
        for k in range(N):
            e0, e1, e2 = x[k, j, 0] - p[j, 0], x[k, j, 1] - p[j, 1], x[k, j, 2] - p[j, 2]
            res_sq[k, j] = e0 * e0 + e1 * e1 + e2 * e2
            if wT[k, j] > 0:
                wres[j] += wT[k, j] * res_sq[k, j]
    return p, res_sq, wres


@njit(cache=True, error_model="numpy")
def solve_robust_rank3(
    qT, wT, usable, nobs, Y0, warm, lam, grad_tol, max_iterations, certificate_tol, gap_tol, degenerate_tol,
    min_tracks, robust_max_rounds, outlier_threshold, outlier_median_factor, max_drop_fraction,
):  # fmt: skip
    """The robust outer loop of ``ttclab.sba.solve_window`` on the rank-3 kernel: solve, drop the worst
    tracks, re-solve warm-started.

    Returns (status, s, R, t, landmarks (M, 3), inliers (M,), certified, λ_min(Z), gap, f, λ_max(Q),
    iterations, rounds, per-round track counts, costs and certified flags (rounds + 1 of each)). status 1:
    the Python loop must decide (the first solve has no estimate, or a solve is not certified at rank 3
    and the staircase may climb); nothing else is set then.
    """
    N, M = wT.shape
    inl = usable.copy()
    n_hist = np.zeros(robust_max_rounds + 1, np.int64)
    cost_hist = np.zeros(robust_max_rounds + 1)
    cert_hist = np.zeros(robust_max_rounds + 1, np.bool_)
    have = False
    s = np.ones(N)
    R = np.zeros((N, 3, 3))
    t = np.zeros((N, 3))
    p = np.zeros((M, 3))
    sol_inl = inl.copy()
    certified, lmin, gap, f, qscale = False, 0.0, 0.0, 0.0, 0.0
    iters = 0
    rounds = 0
    Yw = Y0.copy()
    while True:
        idx = np.flatnonzero(inl)
        qs = np.ascontiguousarray(qT[:, idx])
        ws = np.ascontiguousarray(wT[:, idx])
        if degeneracy_code(qs, ws, min_tracks, degenerate_tol) != 0:
            if not have:
                return (
                    NEEDS_PYTHON, s, R, t, p, sol_inl, certified, lmin, gap, f, qscale, iters, rounds,
                    n_hist, cost_hist, cert_hist,
                )  # fmt: skip
            break  # dropping made the window degenerate: keep the previous solution and its inliers
        st, c_new, s_new, R_new, t_new, Y3, it, lmin_new, gap_new, f_new, qs_new = solve_rank3(
            qs, ws, Yw, warm, lam, grad_tol, max_iterations, certificate_tol, gap_tol, degenerate_tol
        )
        if st == DISCONNECTED and have:
            break
        if st == DISCONNECTED or not c_new:  # no estimate, or the staircase's turn
            return (
                NEEDS_PYTHON, s, R, t, p, sol_inl, certified, lmin, gap, f, qscale, iters, rounds,
                n_hist, cost_hist, cert_hist,
            )  # fmt: skip
        p_new, _, wres = landmarks(qT, wT, s_new, R_new, t_new)
        cost = 0.0
        for j in idx:
            cost += wres[j]
        prior = 0.0
        for k in range(1, N):
            prior += (s_new[k] ** 2 - 1.0) ** 2
        cost += lam * prior
        have = True
        s, R, t, p, sol_inl = s_new, R_new, t_new, p_new, inl.copy()
        certified, lmin, gap, f, qscale = c_new, lmin_new, gap_new, f_new, qs_new
        iters += it
        n_hist[rounds], cost_hist[rounds], cert_hist[rounds] = len(idx), cost, c_new
        if rounds >= robust_max_rounds:
            break
        rms = np.sqrt(wres / np.maximum(nobs, 1))
        thr = max(outlier_threshold, outlier_median_factor * np.median(rms[inl]))
        new_inl = usable & (rms <= thr)
        dropped = np.flatnonzero(inl & ~new_inl)
        max_drop = max(1, int(max_drop_fraction * len(idx)))
        if len(dropped) > max_drop:  # drop only the worst this round
            order = np.argsort(-rms[dropped], kind="mergesort")
            for i in order[max_drop:]:
                new_inl[dropped[i]] = True
        if np.array_equal(new_inl, inl):
            break
        inl = new_inl
        Yw = Y3
        warm = True
        rounds += 1
    return (
        OK, s, R, t, p, sol_inl, certified, lmin, gap, f, qscale, iters, rounds,
        n_hist, cost_hist, cert_hist,
    )  # fmt: skip
