"""Certifiable scaled bundle adjustment (SBA) over a sliding window: the XM formulation.

Han & Yang, "Building Rome with Convex Optimization" (XM), arXiv:2502.04640. docs/sba.md is the
specification.

Size: the certified solver is one algorithm (Schur complement, Riemannian trust region on the product
manifold, rank staircase, certificate, rounding, robust outer loop) whose parts share private state; split
up, every part would import the others. The local baselines live in :mod:`ttclab.sba_local`.

Problem, for frames k = 1..N and tracks j (observations q_kj = lifted points, camera k)::

    min  Σ_kj w_kj ‖ s_k R_k q_kj + t_k − p_j ‖²  (+ λ Σ_{k≥2} (s_k² − 1)²)
    gauge  s_1 = 1, R_1 = I, t_1 = 0   (frame 1 = the oldest frame of the window)

With Y the 3N×r stack of blocks Y_k = (s_k R_k)ᵀ (r = 3 at the solution), t and p are linear in Y and
are eliminated in closed form (Schur complement), leaving tr(Yᵀ Q Y) with Q (3N×3N) ⪰ 0. The SDP
relaxation min tr(QX) s.t. X ⪰ 0, X_11 = I₃, X_kk = c_k I₃ is solved in low rank (Burer–Monteiro):
Y_1 has orthonormal rows, Y_k = s_k U_k (U_k orthonormal rows). On that manifold we run a Riemannian
trust-region method with the exact Riemannian Hessian in an orthonormal basis of the horizontal
tangent space (quotient by the symmetry Y → YO, O ∈ O(r); at r = 3 this is the gauge Y_1 fixed, 4(N − 1)
dimensions), so the trust-region subproblem is small and solved exactly by an eigen-decomposition
(Moré–Sorensen) — the second-order method of the issue, without truncated CG. The constraints
are quadratic, so the Riemannian Hessian is the projected Hessian of the Lagrangian
2 (Z ⊗ I_r) with Z = Q − blkdiag(Λ_k) — the same Z as the optimality certificate (Boumal, "An
introduction to optimization on smooth manifolds", 2023, §7.7). Global optimality: Z ⪰ 0 (λ_min(Z) ≥
−tol) with Λ_k = sym((QY)_k Y_kᵀ)/s_k² (traceless for k ≥ 2); if it fails, the rank is raised
(r → r + 1) and the solver escapes along the negative eigenvector of Z (the Riemannian staircase,
Boumal 2015). Recovery: top-3 eigenvectors of X = YYᵀ, global sign fixed by the determinants,
s_k = ‖B_k‖_F/√3, R_k = projection of B_k/s_k to SO(3), then t, p from the eliminated linear system.
When the staircase ends above rank 3 the rounded solution is refined at rank 3 and is reported as
certified only if it reaches the SDP bound (a tight relaxation); otherwise ``Certificate.suboptimality``
bounds how far from the global optimum it can be (this happens at extreme noise, e.g. 50 % depth noise
on 8 tracks, never on the windows of the pipeline in our tests). Initialisation: per-frame Umeyama
alignment to frame 1 on the shared tracks; the robust rounds are warm-started.

Scale prior: λ Σ_{k≥2} (s_k² − 1)² is quartic in Y but, with s_k² = tr(X_kk)/3, a convex quadratic of
X: the relaxation stays a convex program and is handled exactly. Its gradient adds
2λ(c_k − 1)/3 · I to block k of Q (the certificate uses this G = Q + blkdiag(…) in place of Q) and its
Hessian adds the rank-one scale term; both are in the trust-region model.

Weights (``SBAConfig.weights``): ``"inverse_depth_sq"`` (default) w = 1/d², the maximum-likelihood
weight when depth noise is proportional to depth (monocular depth, stereo at short range): every
observation's residual then counts relative to its depth, so far points do not dominate.
``"inverse_depth"`` (w = 1/d) and ``"uniform"`` (w = 1) are available for ablations. The robust loop's
residual threshold is on √w‖e‖ (so it is relative for ``inverse_depth_sq``, metres for ``uniform``).

Robust outer loop: solve, compute each track's weighted RMS residual, drop the tracks above
max(``outlier_threshold``, ``outlier_median_factor`` × median) (at most ``max_drop_fraction`` of the
inliers per round, worst first), re-solve warm-started, until nothing is dropped or
``robust_max_rounds`` is reached. Moving objects and bad depth are outliers of the static-world cost.

Compiled path: windows certified at rank 3 (the pipeline's) are solved by :mod:`ttclab.sba_kernel`, the
robust loop included; the Python solver here handles the rest (no estimate, the staircase) and is the
kernel's test reference (docs/sba.md §7).

Local baselines on exactly the same cost live in ``ttclab.sba_local``: ``solve_window_local`` (the full
problem with explicit landmarks, ``scipy.optimize.least_squares`` with the analytic sparse Jacobian) and
``solve_window_reduced`` (Levenberg–Marquardt on this module's reduced problem).

Length: this module is one solver (problem reduction, manifold, trust region, certificate, staircase,
robust loop); its parts share private state and notation, so it stays one file above ~600 lines.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from ttclab.sba_kernel import (
    DISCONNECTED,
    NEEDS_PYTHON,
    degeneracy_code,
    finite_mask,
    frame_major,
    landmarks,
    solve_rank3,
    solve_robust_rank3,
)

__all__ = [
    "Certificate",
    "SBAConfig",
    "SBAResult",
    "build_reduced_problem",
    "compare_to_poses",
    "observation_weights",
    "solve_window",
    "synthetic_window",
    "window_cost",
]


@dataclass(frozen=True)
class SBAConfig:
    """Scaled bundle adjustment settings.

    Attributes:
        scale_prior_lambda: λ of the scale prior λ Σ_{k≥2}(s_k² − 1)² (0 = off; use > 0 for metric depth).
        weights: observation weights, "inverse_depth_sq" | "inverse_depth" | "uniform" (module docstring).
        max_rank: highest Burer–Monteiro rank of the staircase (starts at 3).
        certificate_tol: the SDP solution is certified when λ_min(Z) ≥ −tol · λ_max(Q) (relative).
        gap_tol: and the relative duality gap ≤ this.
        max_iterations: trust-region iterations per rank.
        grad_tol: stop when ‖Riemannian gradient‖ ≤ grad_tol · λ_max(Q).
        robust_max_rounds: outlier-rejection rounds after the first solve (0 = no rejection).
        outlier_threshold: per-track weighted RMS residual √w‖e‖ above which a track may be dropped.
        outlier_median_factor: ... and above this multiple of the median track residual.
        max_drop_fraction: at most this fraction of the current inliers is dropped per round.
        min_tracks: fewer valid tracks (seen in ≥ 2 frames) than this ⇒ no estimate.
        degenerate_tol: relative singular-value threshold for collinear / disconnected windows.
    """

    scale_prior_lambda: float = 0.0
    weights: str = "inverse_depth_sq"
    max_rank: int = 6
    certificate_tol: float = 1e-7
    gap_tol: float = 1e-6
    max_iterations: int = 100
    grad_tol: float = 1e-11
    robust_max_rounds: int = 3
    outlier_threshold: float = 0.01
    outlier_median_factor: float = 4.0
    max_drop_fraction: float = 0.25
    min_tracks: int = 6
    degenerate_tol: float = 1e-6

    def __post_init__(self) -> None:
        if self.weights not in ("inverse_depth_sq", "inverse_depth", "uniform"):
            raise ValueError(
                "SBAConfig.weights must be 'inverse_depth_sq', 'inverse_depth' or 'uniform', "
                f"got {self.weights!r}"
            )
        if self.max_rank < 3:
            raise ValueError(f"SBAConfig.max_rank must be >= 3, got {self.max_rank}")
        if self.scale_prior_lambda < 0:
            raise ValueError(f"SBAConfig.scale_prior_lambda must be >= 0, got {self.scale_prior_lambda}")


@dataclass
class Certificate:
    """Global-optimality certificate of the SDP relaxation (and of the rounded solution when rank 3).

    Attributes:
        lambda_min: λ_min(Z), Z = G − blkdiag(Λ_k) (G = Q plus the scale-prior gradient).
        lambda_min_rel: λ_min(Z) / λ_max(Q).
        duality_gap: primal cost − dual bound (absolute, cost units).
        duality_gap_rel: the same relative to max(cost, ε) (ε = 3N·1e-12·λ_max(Q), the round-off level).
        certified: the returned rank-3 solution is globally optimal: the SDP solution is certified
            (λ_min_rel ≥ −certificate_tol and |gap| ≤ gap_tol · cost + ε) and the rank-3 solution's cost
            reaches the SDP bound (always true when the staircase stops at rank 3; false when the
            relaxation is not tight, e.g. at extreme noise: then ``suboptimality`` bounds the loss).
        sdp_bound: optimum of the SDP relaxation, a lower bound of the cost (NaN if not certified).
        suboptimality: cost of the returned solution − sdp_bound (≥ 0 up to round-off).
    """

    lambda_min: float
    lambda_min_rel: float
    duality_gap: float
    duality_gap_rel: float
    certified: bool
    sdp_bound: float = float("nan")
    suboptimality: float = float("nan")


@dataclass
class SBAResult:
    """Solution of one window (frames oldest → newest; gauge on frame 0).

    Attributes:
        s: (W,) per-frame scale (s[0] = 1).
        R: (W, 3, 3) rotations camera k → world (world = camera 0).
        t: (W, 3) translations camera k → world (camera centres), metres of frame 0.
        landmarks: (M, 3) landmark per track in the world frame (computed for every track with a valid
            observation, outliers included, from the final poses; NaN for tracks without one).
        cost: final cost on the inlier tracks (same definition as ``window_cost``).
        certificate: ``Certificate`` or None (local solver / no estimate).
        rank: Burer–Monteiro rank at which the solver stopped.
        inliers: (M,) bool, tracks used in the final solve.
        outliers: indices of the tracks rejected by the robust loop.
        reason: why there is no estimate (None when there is one).
        iterations: total trust-region (or least-squares) iterations.
        rounds: robust rounds run.
        method: "certified" | "local".
    """

    s: np.ndarray
    R: np.ndarray
    t: np.ndarray
    landmarks: np.ndarray
    cost: float
    certificate: Certificate | None
    rank: int
    inliers: np.ndarray
    outliers: np.ndarray
    reason: str | None = None
    iterations: int = 0
    rounds: int = 0
    method: str = "certified"
    history: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """An estimate exists (``reason`` is None)."""
        return self.reason is None

    @property
    def certified(self) -> bool:
        return self.certificate is not None and self.certificate.certified


def _no_estimate(W: int, M: int, reason: str, method: str = "certified") -> SBAResult:
    return SBAResult(
        s=np.full(W, np.nan),
        R=np.full((W, 3, 3), np.nan),
        t=np.full((W, 3), np.nan),
        landmarks=np.full((M, 3), np.nan),
        cost=float("nan"),
        certificate=None,
        rank=0,
        inliers=np.zeros(M, bool),
        outliers=np.zeros(0, np.int64),
        reason=reason,
        method=method,
    )


# ----------------------------------------------------------------------------- problem set-up
def observation_weights(points_cam: np.ndarray, mask: np.ndarray, scheme: str) -> np.ndarray:
    """Per-observation weights (M, W) of a weighting scheme (0 where masked out)."""
    z = np.where(mask, points_cam[..., 2], 1.0)
    if scheme == "uniform":
        w = np.ones_like(z)
    elif scheme == "inverse_depth":
        w = 1.0 / np.abs(z)
    elif scheme == "inverse_depth_sq":
        w = 1.0 / z**2
    else:
        raise ValueError(f"unknown weight scheme {scheme!r}")
    return np.where(mask, w, 0.0)


def _check_inputs(points_cam: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    points_cam = np.asarray(points_cam, dtype=np.float64)
    if points_cam.ndim != 3 or points_cam.shape[-1] != 3:
        raise ValueError(f"solve_window: points_cam must be (M, W, 3), got shape {points_cam.shape}")
    if mask is None:
        mask = np.all(np.isfinite(points_cam), axis=-1)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != points_cam.shape[:2]:
        raise ValueError(f"solve_window: mask shape {mask.shape} != points_cam shape {points_cam.shape[:2]}")
    return points_cam, finite_mask(np.ascontiguousarray(points_cam), np.ascontiguousarray(mask))


@dataclass
class _Reduced:
    """The eliminated problem: cost(Y) = tr(Yᵀ Q Y); t = T Y; p_j = Σ_k w q̃ Ỹ / D."""

    Q: np.ndarray  # (3N, 3N)
    Qt: np.ndarray  # (4N, 4N) before eliminating t
    Ltt_inv_Lty: np.ndarray  # (N-1, 3N)
    N: int


def build_reduced_problem(q: np.ndarray, w: np.ndarray) -> _Reduced:
    """Schur-complement reduction of the weighted camera–landmark problem (no loop over observations).

    The homogeneous form q̃ = [q; 1] stacks (Y_k; t_kᵀ) into a 4×3 block per frame, so the landmark
    elimination is one matrix product: Q̃ = blkdiag_k Σ_j w q̃q̃ᵀ − G diag(1/D) Gᵀ with G_kj = w_kj q̃_kj
    and D_j = Σ_k w_kj. The translations (t_1 = 0 removed) are eliminated next: Q = Q̃_yy − Q̃_yt
    Q̃_tt⁻¹ Q̃_ty.

    Args:
        q: (M, N, 3) lifted observations (any value where w = 0).
        w: (M, N) weights, 0 = no observation. Every track must have D_j > 0.

    Returns:
        the reduced problem (Q is 3N×3N, symmetric PSD).
    """
    qT = np.where(w[..., None] > 0, q, 0.0).transpose(1, 0, 2)
    return _build_reduced(np.ascontiguousarray(qT), np.ascontiguousarray(w.T))


def _build_reduced(qT: np.ndarray, wT: np.ndarray) -> _Reduced:
    """``build_reduced_problem`` on frame-major arrays qT (N, M, 3) (0 where unobserved), wT (N, M)."""
    N, M, _ = qT.shape
    qh = np.concatenate([qT, np.ones((N, M, 1))], axis=-1)  # (N, M, 4)
    wq = (wT[..., None] * qh).transpose(0, 2, 1)  # (N, 4, M)
    A = wq @ qh  # (N, 4, 4): Σ_j w q̃ q̃ᵀ per frame
    D = wT.sum(axis=0)
    G = wq.reshape(4 * N, M)  # rows (frame, coord)
    Qt = -(G / D) @ G.T
    idx = np.arange(N)
    Qt.reshape(N, 4, N, 4)[idx, :, idx, :] += A
    Qt = 0.5 * (Qt + Qt.T)
    yi = (4 * idx[:, None] + np.arange(3)).reshape(-1)
    ti = 4 * idx[1:] + 3
    Qyy = Qt[np.ix_(yi, yi)]
    if N == 1:
        return _Reduced(Q=Qyy, Qt=Qt, Ltt_inv_Lty=np.zeros((0, 3)), N=N)
    Ltt = Qt[np.ix_(ti, ti)]
    Lty = Qt[np.ix_(ti, yi)]
    sol = np.linalg.solve(Ltt, Lty)
    Q = Qyy - Lty.T @ sol
    return _Reduced(Q=0.5 * (Q + Q.T), Qt=Qt, Ltt_inv_Lty=sol, N=N)


def window_cost(
    points_cam: np.ndarray,
    mask: np.ndarray,
    s: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    landmarks: np.ndarray,
    conf: SBAConfig | None = None,
    weights: np.ndarray | None = None,
) -> float:
    """The SBA cost Σ w ‖s_k R_k q_kj + t_k − p_j‖² + λ Σ_{k≥1}(s_k² − 1)² of a given solution.

    Args:
        points_cam: (M, W, 3); mask: (M, W); s (W,); R (W, 3, 3); t (W, 3); landmarks (M, 3).
        conf: gives the weight scheme and λ; weights: optional explicit (M, W) weights.
    """
    conf = conf or SBAConfig()
    points_cam, mask = _check_inputs(points_cam, mask)
    w = observation_weights(points_cam, mask, conf.weights) if weights is None else np.where(mask, weights, 0)
    qT = np.where(mask[..., None], points_cam, 0.0).transpose(1, 0, 2)
    x = (s[:, None, None] * np.matmul(qT, R.transpose(0, 2, 1)) + t[:, None, :]).transpose(1, 0, 2)
    e = x - landmarks[:, None, :]
    cost = float(np.sum(w * np.sum(e * e, axis=-1)))
    return cost + conf.scale_prior_lambda * float(np.sum((s[1:] ** 2 - 1.0) ** 2))


# ----------------------------------------------------------------------------- manifold helpers
def _retract(Y: np.ndarray, N: int) -> np.ndarray:
    """Metric projection onto the manifold: block 0 → nearest orthonormal rows, block k → s·U."""
    r = Y.shape[1]
    B = Y.reshape(N, 3, r)
    U, sig, Vt = np.linalg.svd(B, full_matrices=False)
    P = U @ Vt
    scale = sig.mean(axis=1)
    scale[0] = 1.0
    return (P * scale[:, None, None]).reshape(3 * N, r)


# skew-symmetric generators, normalised so that ‖L_i U‖_F = 1 for U with orthonormal rows
_SKEW = np.array(
    [
        [[0, 0, 0], [0, 0, -1], [0, 1, 0]],
        [[0, 0, 1], [0, 0, 0], [-1, 0, 0]],
        [[0, -1, 0], [1, 0, 0], [0, 0, 0]],
    ],
    dtype=np.float64,
) / np.sqrt(2.0)


def _tangent_basis(Y: np.ndarray, N: int) -> np.ndarray:
    """Orthonormal basis (D, d) of the horizontal tangent space at Y (on the manifold), C order, D = 3N·r.

    Block k = s_k U_k (U_k orthonormal rows, U_⊥ the orthonormal complement rows): the tangent vectors
    are s_k Ω U_k (3, rotations), U_k (1, scale; not for block 0) and e_a u_⊥bᵀ (3(r − 3)), mutually
    orthogonal because U_k U_⊥ᵀ = 0 and tr(Ω) = 0.
    """
    r = Y.shape[1]
    Yb = Y.reshape(N, 3, r)
    s = np.sqrt(np.sum(Yb * Yb, axis=(1, 2)) / 3.0)
    U = Yb / s[:, None, None]
    if r == 3:
        # the symmetry Y → Y O is fixed by holding block 0 where it is (any Y_0 ∈ O(3) is reachable):
        # blocks 1.. keep their 3 rotation + 1 scale directions, an exact gauge-fixed chart
        V = np.concatenate([_SKEW @ U[1:, None], U[1:, None] / np.sqrt(3.0)], axis=1)  # (N-1, 4, 3, 3)
        E = np.zeros((N, 9, N - 1, 4))
        k = np.arange(N - 1)
        E[k + 1, :, k, :] = V.reshape(N - 1, 4, 9).transpose(0, 2, 1)
        return E.reshape(9 * N, 4 * (N - 1))
    vecs = [np.einsum("iab,kbr->kiar", _SKEW, U), (U / np.sqrt(3.0))[:, None]]
    if r > 3:
        Vt = np.linalg.svd(U, full_matrices=True)[2]  # (N, r, r); rows 3.. span the complement
        Up = Vt[:, 3:, :]  # (N, r-3, r)
        ext = np.einsum("ac,kbr->kabcr", np.eye(3), Up).reshape(N, 3 * (r - 3), 3, r)
        vecs.append(ext)
    V = np.concatenate(vecs, axis=1).reshape(N, -1, 3 * r)  # (N, nb, 3r)
    nb = V.shape[1]
    E = np.zeros((N, 3 * r, N, nb))
    idx = np.arange(N)
    E[idx, :, idx, :] = V.transpose(0, 2, 1)
    E = E.reshape(N * 3 * r, N * nb)
    E = np.delete(E, 3, axis=1)  # block 0 has no scale direction (s_0 = 1)
    # quotient by the symmetry Y → Y O (O ∈ O(r)): keep the horizontal space, orthogonal to the orbit
    # directions Y Ω (Ω ∈ so(r)); otherwise the Hessian is singular along the orbit
    gens = _so_generators(r)
    Vv = np.einsum("ic,gcd->idg", Y, gens).reshape(3 * N * r, -1)
    C = E.T @ Vv
    Uc, sc, _ = np.linalg.svd(C, full_matrices=True)
    rank = int(np.sum(sc > 1e-9 * max(sc[0], 1e-300))) if len(sc) else 0
    return E @ Uc[:, rank:]


_GEN_CACHE: dict[int, np.ndarray] = {}


def _so_generators(r: int) -> np.ndarray:
    """Orthonormal basis (r(r−1)/2, r, r) of so(r) (Frobenius norm 1)."""
    if r not in _GEN_CACHE:
        gens = []
        for a in range(r):
            for b in range(a + 1, r):
                g = np.zeros((r, r))
                g[a, b], g[b, a] = 1.0, -1.0
                gens.append(g / np.sqrt(2.0))
        _GEN_CACHE[r] = np.stack(gens)
    return _GEN_CACHE[r]


class _Objective:
    """f(Y) = tr(Yᵀ Q Y) + λ Σ_{k≥1} (‖Y_k‖²/3 − 1)² and its derivatives on the manifold."""

    def __init__(self, Q: np.ndarray, N: int, lam: float):
        self.Q, self.N, self.lam = Q, N, lam

    def c(self, Y: np.ndarray) -> np.ndarray:
        return np.sum(Y.reshape(self.N, -1) ** 2, axis=1) / 3.0

    def G(self, Y: np.ndarray) -> np.ndarray:
        """Gradient of the relaxed objective in X: Q + blkdiag(2λ(c_k − 1)/3 I) for k ≥ 1."""
        if self.lam == 0:
            return self.Q
        d = np.zeros(self.N)
        d[1:] = 2 * self.lam * (self.c(Y)[1:] - 1.0) / 3.0
        return self.Q + np.diag(np.repeat(d, 3))

    def value(self, Y: np.ndarray) -> float:
        f = float(np.sum(Y * (self.Q @ Y)))
        if self.lam:
            f += self.lam * float(np.sum((self.c(Y)[1:] - 1.0) ** 2))
        return f

    def multipliers(self, Y: np.ndarray, GY: np.ndarray) -> np.ndarray:
        """Λ_k = sym((GY)_k Y_kᵀ)/s_k², traceless for k ≥ 1 → (N, 3, 3)."""
        N, r = self.N, Y.shape[1]
        Yb, Gb = Y.reshape(N, 3, r), GY.reshape(N, 3, r)
        S = np.einsum("kar,kbr->kab", Gb, Yb)
        S = 0.5 * (S + S.transpose(0, 2, 1))
        c = self.c(Y)
        Lam = S / np.maximum(c, 1e-300)[:, None, None]
        tr = np.trace(Lam[1:], axis1=1, axis2=2)
        Lam[1:] -= (tr / 3.0)[:, None, None] * np.eye(3)
        return Lam

    def Z(self, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        G = self.G(Y)
        Lam = self.multipliers(Y, G @ Y)
        Z = G.copy()
        idx = np.arange(self.N)
        Z.reshape(self.N, 3, self.N, 3)[idx, :, idx, :] -= Lam
        return 0.5 * (Z + Z.T), Lam


def _tr_subproblem(g: np.ndarray, H: np.ndarray, delta: float) -> np.ndarray:
    """Exact solution of min gᵀη + ½ηᵀHη s.t. ‖η‖ ≤ Δ (Moré & Sorensen 1983, via eigen-decomposition)."""
    lam, V = np.linalg.eigh(H)
    a = V.T @ g
    lmin = lam[0]
    if lmin > 0:
        eta = -a / lam
        if np.linalg.norm(eta) <= delta:
            return V @ eta
    tiny = 1e-14 * max(abs(lam[-1]), 1e-300)

    def phi(mu: float) -> float:
        return np.linalg.norm(a / (lam + mu)) - delta

    lo = max(0.0, -lmin) + tiny
    if phi(lo) <= 0:  # hard case: g ⟂ the lowest eigenvector(s)
        mu = max(0.0, -lmin)
        denom = lam + mu
        coef = np.where(np.abs(denom) > tiny, -a / np.where(np.abs(denom) > tiny, denom, 1.0), 0.0)
        rest = delta**2 - float(coef @ coef)
        coef[0] += np.sqrt(max(rest, 0.0))
        return V @ coef
    hi = lo + np.linalg.norm(g) / delta + abs(lam[-1]) + 1.0
    while phi(hi) > 0:
        hi *= 2.0
    mu = brentq(phi, lo, hi, xtol=1e-14 * hi, rtol=1e-12)
    return V @ (-a / (lam + mu))


def _riemannian_tr(obj: _Objective, Y: np.ndarray, qscale: float, conf: SBAConfig) -> tuple[np.ndarray, int]:
    """Riemannian trust-region with exact Hessian on the scaled-Stiefel product manifold.

    Near the optimum the cost differences fall below the round-off of tr(YᵀQY) (≈ 1e-16 λ_max(Q));
    there Newton steps are accepted on the model decrease and the loop stops when the gradient no
    longer shrinks.
    """
    N, r = obj.N, Y.shape[1]
    f = obj.value(Y)
    delta = np.sqrt(3 * N)  # the typical block norm: a step of about one "rotation"
    gtol = conf.grad_tol * qscale
    eps_f = 1e-13 * qscale * 3 * N  # round-off level of the cost
    idx = np.arange(N)
    prev = None  # (Y, gn) of the last accepted round-off-level step
    it = 0
    for it in range(1, conf.max_iterations + 1):  # noqa: B007
        G = obj.G(Y)
        GY = G @ Y
        E = _tangent_basis(Y, N)
        g = E.T @ (2.0 * GY).reshape(-1)
        gn = float(np.linalg.norm(g))
        if gn <= gtol:
            break
        if prev is not None and gn >= prev[1]:
            Y = prev[0]  # round-off regime and the gradient stopped shrinking
            break
        Lam = obj.multipliers(Y, GY)
        Zm = G.copy()
        Zm.reshape(N, 3, N, 3)[idx, :, idx, :] -= Lam
        # Hessian quadratic form 2 tr(ξᵀ Z ξ) + (8λ/9) Σ ⟨Y_k, ξ_k⟩² on the tangent basis
        ZE = (Zm @ E.reshape(3 * N, -1)).reshape(3 * N * r, -1)
        H = 2.0 * (E.T @ ZE)
        if obj.lam:
            P = np.einsum("kc,kcd->kd", Y.reshape(N, 3 * r)[1:], E.reshape(N, 3 * r, -1)[1:])
            H += (8.0 * obj.lam / 9.0) * (P.T @ P)
        H = 0.5 * (H + H.T)
        eta = _tr_subproblem(g, H, delta)
        model = float(g @ eta + 0.5 * eta @ H @ eta)
        if not model < 0:
            break
        Yn = _retract(Y + (E @ eta).reshape(3 * N, r), N)
        fn = obj.value(Yn)
        if -model <= eps_f:
            prev = (Y, gn)
            Y, f = Yn, fn
            continue
        prev = None
        rho = (fn - f) / model
        en = float(np.linalg.norm(eta))
        if rho < 0.25:
            delta = 0.25 * en
        elif rho > 0.75 and en >= 0.99 * delta:
            delta = 2.0 * delta
        if rho > 1e-4:
            Y, f = Yn, fn
        if delta < 1e-14:
            break
    return Y, it


def _umeyama_init(qT: np.ndarray, wT: np.ndarray) -> np.ndarray:
    """Per-frame similarity to frame 0 on the tracks both see (Umeyama 1991), vectorised over frames.

    Args: qT (N, M, 3) (0 where unobserved), wT (N, M) weights.
    Returns Y (3N, 3) with blocks (s_k R_k)ᵀ; frames with < 3 shared tracks start at identity.
    """
    N = qT.shape[0]
    wc = np.sqrt(wT[:1] * wT)  # (N, M), 0 unless both frame 0 and frame k see the track
    sw = np.maximum(wc.sum(axis=1), 1e-300)
    q0 = qT[0]  # (M, 3)
    mu0 = (wc @ q0) / sw[:, None]  # (N, 3)
    muk = (wc[:, None, :] @ qT)[:, 0] / sw[:, None]  # (N, 3)
    # Σ w (q0 − μ0)(qk − μk)ᵀ = Σ w q0 qkᵀ − sw μ0 μkᵀ
    C = (q0.T[None] * wc[:, None, :]) @ qT - sw[:, None, None] * mu0[:, :, None] * muk[:, None, :]
    varb = np.einsum("nm,nm->n", wc, np.sum(qT * qT, axis=-1)) - sw * np.sum(muk * muk, axis=1)
    U, S, Vt = np.linalg.svd(C)
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    Dm = np.ones((N, 3))
    Dm[:, 2] = d
    Rk = U @ (Dm[..., None] * Vt)
    sk = np.sum(S * Dm, axis=1) / np.maximum(varb, 1e-300)
    Bk = sk[:, None, None] * Rk
    bad = ((wc > 0).sum(axis=1) < 3) | ~np.isfinite(Bk).all(axis=(1, 2)) | (sk <= 0)
    Bk[bad] = np.eye(3)
    Bk[0] = np.eye(3)
    return Bk.transpose(0, 2, 1).reshape(3 * N, 3)


def _round(Y: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Rank-3 rounding: top-3 eigenvectors of X = YYᵀ → (s (N,), R (N,3,3)) in the gauge of frame 0."""
    r = Y.shape[1]
    if r > 3:
        lam, V = np.linalg.eigh(Y @ Y.T)
        Y3 = V[:, -3:] * np.sqrt(np.maximum(lam[-3:], 0.0))
    else:
        Y3 = Y
    B = Y3.reshape(N, 3, 3).transpose(0, 2, 1)  # B_k = Y_kᵀ = s_k R_k
    if np.sum(np.sign(np.linalg.det(B))) < 0:  # global sign: X is blind to Y → −Y
        B = -B
    s = np.linalg.norm(B, axis=(1, 2)) / np.sqrt(3.0)
    U, _, Vt = np.linalg.svd(B)
    d = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 2] *= d[:, None]
    R = U @ Vt
    # gauge: world = camera 0 (B_k ← B_0⁻¹ B_k)
    R = R[0].T[None] @ R
    s = s / s[0]
    return s, R


def _recover_translations(red: _Reduced, qT: np.ndarray, wT: np.ndarray, s, R):
    """t (N, 3), landmarks p (M, 3) and residuals² (N, M) given the blocks B_k = s_k R_k."""
    N = red.N
    Y = (s[:, None, None] * R).transpose(0, 2, 1).reshape(3 * N, 3)
    t = np.zeros((N, 3))
    if N > 1:
        t[1:] = -red.Ltt_inv_Lty @ Y
    p, res_sq = _landmarks(qT, wT, s, R, t)
    return t, p, res_sq


def _landmarks(qT: np.ndarray, wT: np.ndarray, s, R, t) -> tuple[np.ndarray, np.ndarray]:
    """Optimal landmarks for given poses (weighted means of s_k R_k q + t_k) and squared residuals (N, M)."""
    return landmarks(*(np.ascontiguousarray(a, dtype=np.float64) for a in (qT, wT, s, R, t)))[:2]


def _degenerate_reason(qT: np.ndarray, wT: np.ndarray, conf: SBAConfig) -> str | None:
    N, M, _ = qT.shape
    if N < 2:
        return f"window has {N} frame(s): nothing to align (need >= 2)"
    if M < conf.min_tracks:
        return f"{M} tracks observed in >= 2 frames, need >= {conf.min_tracks}"
    seen = wT > 0
    per_frame = seen.sum(axis=1)
    if np.any(per_frame == 0):
        return f"frame(s) {np.flatnonzero(per_frame == 0).tolist()} of the window have no observations"
    if np.any(per_frame < 3):
        return f"frame(s) {np.flatnonzero(per_frame < 3).tolist()} have < 3 observations"
    # collinear / coincident points in a frame leave its rotation undetermined
    ww = seen.astype(np.float64)
    mu = (ww[:, None, :] @ qT)[:, 0] / per_frame[:, None]  # (N, 3); qT is 0 where unseen
    C = (qT.transpose(0, 2, 1) @ qT) - per_frame[:, None, None] * mu[:, :, None] * mu[:, None, :]
    sv = np.linalg.svd(C, compute_uv=False)
    if np.any(sv[:, 1] <= conf.degenerate_tol * np.maximum(sv[:, 0], 1e-300)):
        bad = np.flatnonzero(sv[:, 1] <= conf.degenerate_tol * np.maximum(sv[:, 0], 1e-300))
        return f"points of frame(s) {bad.tolist()} are collinear or coincident: rotation not determined"
    return None


def _solve_once(
    qT: np.ndarray, wT: np.ndarray, conf: SBAConfig, Y0: np.ndarray | None
) -> tuple[dict | None, str | None]:
    """One certified solve on the given tracks (frame-major, all valid, each seen in ≥ 2 frames): the
    compiled rank-3 path (:mod:`ttclab.sba_kernel`), or the Python solver where rank 3 is not certified."""
    N, M, _ = qT.shape
    qc, wc = np.ascontiguousarray(qT), np.ascontiguousarray(wT)
    if degeneracy_code(qc, wc, conf.min_tracks, conf.degenerate_tol):
        return None, _degenerate_reason(qT, wT, conf)
    warm = Y0 is not None
    status, certified, s, R, t, Y3, iters, lmin, gap, f, qscale = solve_rank3(
        qc, wc, np.ascontiguousarray(Y0) if warm else np.zeros((3 * N, 3)), warm, conf.scale_prior_lambda,
        conf.grad_tol, conf.max_iterations, conf.certificate_tol, conf.gap_tol, conf.degenerate_tol,
    )  # fmt: skip
    if status == DISCONNECTED:
        return None, "camera–landmark graph of the window is disconnected"
    if not certified and conf.max_rank > 3:
        # the staircase, on the caller's arrays: at extreme noise its path depends on round-off, and so on
        # the memory layout that BLAS sees
        return _solve_once_reference(qT, wT, conf, Y0)
    eps_f = 1e-12 * qscale * 3 * N
    cert = Certificate(
        lambda_min=lmin, lambda_min_rel=lmin / qscale, duality_gap=gap,
        duality_gap_rel=abs(gap) / max(abs(f), eps_f), certified=bool(certified),
        sdp_bound=f if certified else float("nan"), suboptimality=0.0 if certified else float("nan"),
    )  # fmt: skip
    return dict(s=s, R=R, t=t, cert=cert, rank=3, iters=int(iters), Y=Y3), None


def _solve_once_reference(
    qT: np.ndarray, wT: np.ndarray, conf: SBAConfig, Y0: np.ndarray | None
) -> tuple[dict | None, str | None]:
    """One certified solve in Python, the Riemannian staircase included (the reference of the kernel)."""
    N, M, _ = qT.shape
    reason = _degenerate_reason(qT, wT, conf)
    if reason:
        return None, reason
    red = _build_reduced(qT, wT)
    Ltt = red.Qt[np.ix_(4 * np.arange(1, N) + 3, 4 * np.arange(1, N) + 3)]
    ev = np.linalg.eigvalsh(Ltt)
    if ev[0] <= conf.degenerate_tol * ev[-1]:
        return None, "camera–landmark graph of the window is disconnected"
    Q = red.Q
    qeig = np.linalg.eigvalsh(Q)
    qscale = max(float(qeig[-1]), 1e-300)
    obj = _Objective(Q, N, conf.scale_prior_lambda)
    Y = _retract(_umeyama_init(qT, wT) if Y0 is None else Y0, N)
    iters = 0
    r = 3
    while True:
        Y, it = _riemannian_tr(obj, Y, qscale, conf)
        iters += it
        Z, Lam = obj.Z(Y)
        zeig, zvec = np.linalg.eigh(Z)
        lmin = float(zeig[0])
        f = obj.value(Y)
        # dual bound of the relaxation linearised at X = YYᵀ: F(X) − ⟨G, X⟩ + tr(Λ_1)
        G = obj.G(Y)
        gap = float(np.sum(Y * (G @ Y)) - np.trace(Lam[0]))
        eps_f = 1e-12 * qscale * 3 * N  # round-off level of tr(YᵀQY)
        gap_rel = abs(gap) / max(abs(f), eps_f)
        certified = lmin >= -conf.certificate_tol * qscale and abs(gap) <= conf.gap_tol * abs(f) + eps_f
        if certified or r >= conf.max_rank:
            break
        # Riemannian staircase: add a column and escape along the negative curvature direction
        r += 1
        v = zvec[:, 0]
        Yr = np.concatenate([Y, np.zeros((3 * N, 1))], axis=1)
        step = np.zeros_like(Yr)
        step[:, -1] = v
        best = None
        for alpha in np.sqrt(3 * N) * 0.5 ** np.arange(0, 20):
            Yc = _retract(Yr + alpha * step, N)
            fc = obj.value(Yc)
            if fc < f:
                best = Yc
                break
        Y = best if best is not None else _retract(Yr + 1e-3 * step, N)
    sdp_certified = bool(certified)
    bound = f if sdp_certified else float("nan")  # the SDP optimum bounds the original problem below
    if r > 3:
        # rounding of a rank > 3 SDP solution, then a rank-3 refinement on the original problem; it is
        # globally optimal only if it reaches the SDP bound (a tight relaxation)
        s0, R0 = _round(Y, N)
        Y3 = _retract((s0[:, None, None] * R0).transpose(0, 2, 1).reshape(3 * N, 3), N)
        Y, it = _riemannian_tr(obj, Y3, qscale, conf)
        iters += it
    f3 = obj.value(Y)
    eps_f = 1e-12 * qscale * 3 * N
    subopt = f3 - bound if sdp_certified else float("nan")
    tight = sdp_certified and subopt <= conf.gap_tol * abs(f3) + eps_f
    cert = Certificate(
        lambda_min=lmin, lambda_min_rel=lmin / qscale, duality_gap=gap, duality_gap_rel=gap_rel,
        certified=bool(tight), sdp_bound=bound, suboptimality=subopt,
    )  # fmt: skip
    s, R = _round(Y, N)
    Y3 = (s[:, None, None] * R).transpose(0, 2, 1).reshape(3 * N, 3)
    t = np.zeros((N, 3))
    t[1:] = -red.Ltt_inv_Lty @ Y3
    return dict(s=s, R=R, t=t, cert=cert, rank=r, iters=iters, Y=Y3), None


def _prepare(points_cam, mask, weights, conf: SBAConfig):
    """Checked inputs and the (M, W) observation weights (explicit ``weights`` or ``conf.weights``)."""
    points_cam, mask = _check_inputs(points_cam, mask)
    if weights is None:
        return points_cam, mask, observation_weights(points_cam, mask, conf.weights)
    return points_cam, mask, np.where(mask, np.asarray(weights, np.float64), 0.0)


def solve_window(
    points_cam: np.ndarray,
    mask: np.ndarray | None = None,
    conf: SBAConfig | None = None,
    weights: np.ndarray | None = None,
    *,
    init: tuple[np.ndarray, np.ndarray] | None = None,
) -> SBAResult:
    """Certified scaled bundle adjustment of one window, with robust rejection of outlier tracks.

    Args:
        points_cam: (M, W, 3) lifted observations q_kj per track and frame (camera frames, metres).
        mask: (M, W) bool, valid observations (default: finite points).
        conf: solver settings.
        weights: optional explicit (M, W) observation weights (override ``conf.weights``).
        init: optional start (s (W,), R (W, 3, 3)) of the first solve (default: per-frame Umeyama
            alignment to frame 0; ``ttclab.sba_local.start_poses`` builds the alternatives).

    Returns:
        ``SBAResult``. Windows that cannot be solved (fewer than ``min_tracks`` tracks, a frame without
        observations, collinear points, a single frame, a disconnected graph) return ``reason`` set and
        NaN poses; this function never raises on such data.
    """
    conf = conf or SBAConfig()
    points_cam, mask, w_all = _prepare(points_cam, mask, weights, conf)
    M, W, _ = points_cam.shape
    if not np.all(np.isfinite(w_all)) or np.any(w_all < 0):
        return _no_estimate(W, M, "non-finite or negative observation weights (zero depth?)")
    usable = (w_all > 0).sum(axis=1) >= 2
    # frame-major (W, M, 3) points and (W, M) weights
    qT, wT = frame_major(np.ascontiguousarray(points_cam), mask, np.ascontiguousarray(w_all))
    nobs = (wT > 0).sum(axis=0)
    Y0 = None
    if init is not None:
        s0, R0 = np.asarray(init[0], np.float64), np.asarray(init[1], np.float64)
        if s0.shape != (W,) or R0.shape != (W, 3, 3):
            raise ValueError(
                f"solve_window: init must be (s (W,), R (W, 3, 3)) with W = {W}, got {s0.shape}, {R0.shape}"
            )
        Y0 = np.ascontiguousarray((s0[:, None, None] * R0).transpose(0, 2, 1).reshape(3 * W, 3))
    if W >= 2:
        fast = _solve_compiled(qT, wT, usable, nobs, Y0, conf)
        if fast is not None:
            return fast
    return _robust_loop(qT, wT, usable, nobs, Y0, conf, _solve_once)


def _solve_compiled(qT, wT, usable, nobs, Y0, conf: SBAConfig) -> SBAResult | None:
    """The robust loop in compiled code (:func:`ttclab.sba_kernel.solve_robust_rank3`) when every solve is
    certified at rank 3; None where the Python loop must decide (no estimate, or the staircase)."""
    W, M = wT.shape
    warm = Y0 is not None
    (status, s, R, t, p, inl, certified, lmin, gap, f, qscale, iters, rounds, n_hist, cost_hist,
     cert_hist) = solve_robust_rank3(
        qT, wT, usable, nobs, Y0 if warm else np.zeros((3 * W, 3)), warm, conf.scale_prior_lambda,
        conf.grad_tol, conf.max_iterations, conf.certificate_tol, conf.gap_tol, conf.degenerate_tol,
        conf.min_tracks, conf.robust_max_rounds, conf.outlier_threshold, conf.outlier_median_factor,
        conf.max_drop_fraction,
    )  # fmt: skip
    if status == NEEDS_PYTHON:
        return None
    eps_f = 1e-12 * qscale * 3 * W
    cert = Certificate(
        lambda_min=lmin, lambda_min_rel=lmin / qscale, duality_gap=gap,
        duality_gap_rel=abs(gap) / max(abs(f), eps_f), certified=bool(certified), sdp_bound=f,
        suboptimality=0.0,
    )  # fmt: skip
    # the last round is unset where dropping made it degenerate
    history = [
        dict(round=r, n_tracks=int(n_hist[r]), cost=float(cost_hist[r]), certified=bool(cert_hist[r]))
        for r in range(rounds + 1 if n_hist[rounds] else rounds)
    ]
    return SBAResult(
        s=s, R=R, t=t, landmarks=p, cost=history[-1]["cost"], certificate=cert, rank=3,
        inliers=inl, outliers=np.flatnonzero(usable & ~inl), reason=None,
        iterations=int(iters), rounds=int(rounds), method="certified", history=history,
    )  # fmt: skip


def _robust_loop(qT, wT, usable, nobs, Y0, conf: SBAConfig, solve_once) -> SBAResult:
    """The robust outer loop in Python around ``solve_once`` (the general path; the kernel's reference)."""
    W, M = wT.shape
    inl = usable.copy()
    sol, sol_inl, rounds, iters = None, None, 0, 0
    history = []
    while True:
        idx = np.flatnonzero(inl)
        new, reason = solve_once(qT[:, idx], wT[:, idx], conf, Y0)
        if new is None:
            if sol is None:
                return _no_estimate(W, M, reason)
            break  # dropping made the window degenerate: keep the previous solution and its inliers
        # landmarks and residuals of every usable track under these poses (rejected tracks may come back)
        p, _, wres = landmarks(qT, wT, new["s"], new["R"], new["t"])
        new["p"] = p
        new["cost"] = float(np.sum(wres[idx])) + conf.scale_prior_lambda * float(
            np.sum((new["s"][1:] ** 2 - 1.0) ** 2)
        )
        sol, sol_inl = new, inl.copy()
        iters += new["iters"]
        history.append(
            dict(round=rounds, n_tracks=len(idx), cost=new["cost"], certified=new["cert"].certified)
        )
        if rounds >= conf.robust_max_rounds:
            break
        rms = np.sqrt(wres / np.maximum(nobs, 1))
        thr = max(conf.outlier_threshold, conf.outlier_median_factor * float(np.median(rms[inl])))
        new_inl = usable & (rms <= thr)
        dropped = np.flatnonzero(inl & ~new_inl)
        max_drop = max(1, int(conf.max_drop_fraction * len(idx)))
        if len(dropped) > max_drop:  # drop only the worst this round
            new_inl[dropped[np.argsort(-rms[dropped])][max_drop:]] = True
        if np.array_equal(new_inl, inl):
            break
        inl = new_inl
        Y0 = new["Y"]
        rounds += 1
    s, R, t = sol["s"], sol["R"], sol["t"]
    # landmarks for every track from the final poses (outliers included, for inspection)
    p = sol["p"]
    p[nobs == 0] = np.nan
    return SBAResult(
        s=s, R=R, t=t, landmarks=p, cost=sol["cost"], certificate=sol["cert"], rank=sol["rank"],
        inliers=sol_inl, outliers=np.flatnonzero(usable & ~sol_inl), reason=None,
        iterations=iters, rounds=rounds, method="certified", history=history,
    )  # fmt: skip


def synthetic_window(
    n_tracks: int = 200,
    n_frames: int = 5,
    noise_rel: float = 0.02,
    seed: int = 0,
    rot_sigma_rad: float = 0.05,
    trans_sigma_m: float = 0.3,
    scale_sigma: float = 0.05,
    missing: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """A random static-world window for benchmarks and demos (not used by the solver).

    Landmarks uniform in a 10 × 4 × (2..15) m box in front of frame 0; per-frame similarity
    (s_k, R_k, t_k) random around identity (frame 0 = world); observations q = R_kᵀ(p − t_k)/s_k times
    (1 + noise_rel·ε) (depth-proportional noise); ``missing`` = fraction of dropped observations
    (every track keeps ≥ 2).

    Returns:
        points_cam (M, N, 3), mask (M, N), truth dict (P, s, R, t).
    """
    rng = np.random.default_rng(seed)
    P = rng.uniform([-5, -2, 2], [5, 2, 15], (n_tracks, 3))
    R = Rotation.from_rotvec(rng.normal(0, rot_sigma_rad, (n_frames, 3))).as_matrix()
    R[0] = np.eye(3)
    t = rng.normal(0, trans_sigma_m, (n_frames, 3))
    t[0] = 0
    s = np.exp(rng.normal(0, scale_sigma, n_frames))
    s[0] = 1
    q = np.einsum("kba,mkb->mka", R, P[:, None, :] - t[None]) / s[None, :, None]
    q = q * (1 + noise_rel * rng.standard_normal((n_tracks, n_frames, 1)))
    mask = rng.random((n_tracks, n_frames)) >= missing
    first = rng.integers(0, n_frames, n_tracks)
    mask[np.arange(n_tracks), first] = True
    mask[np.arange(n_tracks), (first + rng.integers(1, n_frames, n_tracks)) % n_frames] = True
    return q, mask, dict(P=P, s=s, R=R, t=t)


def compare_to_poses(result: SBAResult, world_T_cam: np.ndarray) -> dict[str, np.ndarray]:
    """Errors of a window's solution against ground-truth camera poses (frame 0 = the window's first).

    The true similarity of frame k in the gauge of frame 0 is R = R_0ᵀ R_k, t = R_0ᵀ (c_k − c_0), and
    s = 1 when the depth is metric and exact.

    Args:
        result: ``solve_window`` output.
        world_T_cam: (W, 4, 4) true poses of the window's frames.

    Returns:
        rot_err_deg (W,), trans_err_m (W,), true_rot_deg (W,) (angle of the true R_0ᵀR_k), scale (W,).
    """
    T = np.asarray(world_T_cam, dtype=np.float64)
    if not result.ok:
        nan = np.full(len(T), np.nan)
        return dict(rot_err_deg=nan, trans_err_m=nan.copy(), true_rot_deg=nan.copy(), scale=nan.copy())
    R_true = np.einsum("ba,kbc->kac", T[0, :3, :3], T[:, :3, :3])
    t_true = (T[:, :3, 3] - T[0, :3, 3]) @ T[0, :3, :3]
    err = Rotation.from_matrix(np.einsum("kba,kbc->kac", R_true, result.R)).magnitude()
    return dict(
        rot_err_deg=np.degrees(err),
        trans_err_m=np.linalg.norm(result.t - t_true, axis=1),
        true_rot_deg=np.degrees(Rotation.from_matrix(R_true).magnitude()),
        scale=result.s.copy(),
    )
