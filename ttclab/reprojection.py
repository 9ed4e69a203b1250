"""Camera poses from the keypoints' bearings: a motion-only refinement after the scaled BA.

The scaled bundle adjustment (:mod:`ttclab.sba`) aligns each frame's lifted 3D points, so every camera
centre inherits that frame's depth error. Two depth errors are common to a whole frame and move the
centre along the viewing direction, where TTC is most sensitive: a per-frame scale error of the depth
(monocular networks' scale jitter; a forward shift εZ is indistinguishable from a scale 1 + ε when the
points are at similar depths) and a depth frame taken at another time than the RGB frame (TUM's Kinect:
up to ±19 ms, i.e. ±7 mm at 0.36 m/s, while the camera moves 12 mm per frame).

The bearings of the keypoints carry the same translation without either error. With the BA's rotations
R_k and landmarks p_j held fixed (the landmarks average the window's depth, so their errors are common to
all frames and cancel in the relative motion), each centre c_k minimises the squared angular distances of
the landmarks to their observed rays b_jk,

    Σ_j w_jk ‖P_jk R_kᵀ (p_j − c_k)‖² / z_jk²,     P_jk = I − b̂_jk b̂_jkᵀ,

a 3 × 3 linear system per frame (translation-only resection with known rotation; Hartley & Zisserman,
"Multiple View Geometry", 2nd ed., ch. 7 for resection). z_jk (the point's depth in camera k) and Huber
weights w_jk are updated for a few iterations.

With ``rotation`` the rotations are refined too (:func:`resect_poses`, a motion-only bundle adjustment on
the same residuals): a rotation error held fixed is absorbed by a sideways centre shift δ·z of far
points. With ``anchor="current"`` the landmarks are the current frame's lifted points and the earlier
poses start from the current one, so a BA pose broken by noisy depth at close range is not the start
(docs/sba.md §9).

Size: one stage (the two resection solvers, the information-weighted fusion with the BA's poses) with the
compiled kernels of its per-frame loops.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from ttclab.geometry import undistort_normalised
from ttclab.jit_linalg import cholesky_solve, rodrigues, rotation_log, well_conditioned
from ttclab.sba import SBAResult

__all__ = [
    "ReprojectionConfig",
    "depth_rotation_information",
    "fuse_centres",
    "fuse_rotations",
    "path_roughness",
    "refine_poses",
    "resect_poses",
    "resect_translations",
]


@dataclass(frozen=True)
class ReprojectionConfig:
    """Settings of the translation refinement.

    Attributes:
        iterations: reweighting iterations (depths z_jk and Huber weights).
        huber_px: Huber threshold of the reprojection distance, in pixels.
        min_points: a frame with fewer usable observations keeps the BA's translation.
        max_shift_rel: a refined centre that moves more than this fraction of the median landmark depth
            from the BA's is not trusted (the BA's is kept): a guard against a degenerate configuration.
        fuse: blend the bearings' centres with the SBA's by their path roughness (:func:`fuse_centres`);
            False: the bearings' centres replace the SBA's.
        rotation: refine each frame's rotation together with its centre (:func:`resect_poses`); False: the
            SBA's rotations are kept (:func:`resect_translations`).
        max_rotation_deg: (anchor "sba") a refined rotation further than this from the BA's is not trusted
            (the frame keeps the BA's pose).
        anchor: the landmarks the poses are resected against (with ``rotation``): "sba" — the BA's
            landmarks, starting from the BA's poses; "current" — the current frame's lifted points,
            every earlier pose starting from the current one, so a broken BA pose (few tracks close to a
            surface, where noisy depth leaves the 3D–3D rotation tens of degrees off) is not the start.
        max_window_rotation_deg: (anchor "current") a frame whose resected rotation is further than this
            from the current one, or whose median residual exceeds ``huber_px``, keeps the BA's pose.
        pixel_sigma_px: keypoint noise of the bearings (the information of their rotation, with which it
            is fused with the BA's: :func:`fuse_rotations`).
    """

    iterations: int = 2
    huber_px: float = 2.0
    min_points: int = 8
    max_shift_rel: float = 0.2
    fuse: bool = True
    rotation: bool = False
    max_rotation_deg: float = 3.0
    anchor: str = "sba"
    max_window_rotation_deg: float = 30.0
    pixel_sigma_px: float = 1.0

    def __post_init__(self) -> None:
        if self.iterations < 1 or self.min_points < 3:
            raise ValueError("ReprojectionConfig: iterations >= 1 and min_points >= 3")
        if not (self.huber_px > 0 and self.max_shift_rel > 0 and self.max_rotation_deg > 0
                and self.max_window_rotation_deg > 0 and self.pixel_sigma_px > 0):
            raise ValueError(
                "ReprojectionConfig: huber_px, max_shift_rel, max_rotation_deg, max_window_rotation_deg and "
                "pixel_sigma_px must be > 0"
            )
        if self.anchor not in ("sba", "current"):
            raise ValueError(f"ReprojectionConfig.anchor must be 'sba' or 'current', got {self.anchor!r}")


def resect_translations(
    rays: np.ndarray,
    mask: np.ndarray,
    landmarks: np.ndarray,
    R: np.ndarray,
    c0: np.ndarray,
    focal_px: float,
    conf: ReprojectionConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Camera centres from bearings to known landmarks with known rotations (module docstring).

    Per frame k, ``iterations`` reweighted solves of (Σ w P) R_kᵀ c_k = Σ w P R_kᵀ p (P = I − b̂ b̂ᵀ, the
    unit ray b̂; y = R_kᵀ (p − c_k): Σ w P y = 0), with Huber weights w = min(1, thr / angle) / z². A frame
    whose system is too small (``min_points``) or flat (eigenvalue ratio ≤ 1e-8) stops there unrefined.

    Args:
        rays: (M, W, 2) undistorted normalised observations (NaN where missing).
        mask: (M, W) bool, observations to use (static landmarks only).
        landmarks: (M, 3) landmark positions in the world frame.
        R: (W, 3, 3) camera-to-world rotations.
        c0: (W, 3) initial camera centres (the BA's).
        focal_px: focal length in pixels (sets the Huber threshold in normalised units).
        conf: settings.

    Returns:
        (c (W, 3) refined centres, refined (W,) bool: frames whose centre was refined; the others keep
        ``c0``).
    """
    conf = conf or ReprojectionConfig()
    rays, use, p = _kernel_inputs(rays, mask, landmarks)
    c0 = np.asarray(c0, np.float64)
    c, refined = _resect_translations_kernel(
        rays, use, p, np.ascontiguousarray(R, np.float64), c0.copy(), conf.huber_px / focal_px,
        conf.min_points, conf.iterations,
    )  # fmt: skip
    moved = _undo_large_shifts(rays, use, p, c0, c, conf.max_shift_rel)
    return c, refined & ~moved


@njit(cache=True, error_model="numpy")
def _undo_large_shifts(rays, use, p, c0, c, max_shift_rel):
    """Frames whose centre moved by more than ``max_shift_rel`` times the median range of the seen
    landmarks from the current BA centre get ``c0`` back (in place); returns them (W,) bool."""
    M, W, _ = rays.shape
    rng = np.empty(M)
    n = 0
    for j in range(M):
        for k in range(W):
            if _usable(rays, use, p, j, k):
                d0, d1, d2 = p[j, 0] - c0[W - 1, 0], p[j, 1] - c0[W - 1, 1], p[j, 2] - c0[W - 1, 2]
                rng[n] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                n += 1
                break
    depth_scale = np.median(rng[:n]) if n else 0.0
    thr = max_shift_rel * max(depth_scale, 1e-3)
    moved = np.zeros(W, np.bool_)
    for k in range(W):
        d0, d1, d2 = c[k, 0] - c0[k, 0], c[k, 1] - c0[k, 1], c[k, 2] - c0[k, 2]
        if np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) > thr:
            moved[k] = True
            c[k, 0], c[k, 1], c[k, 2] = c0[k, 0], c0[k, 1], c0[k, 2]
    return moved


def _kernel_inputs(rays: np.ndarray, mask: np.ndarray, landmarks: np.ndarray):
    """(M, W, 2) rays, (M, W) mask and (M, 3) landmarks as C-contiguous arrays (the kernels skip
    observations that are masked out or not finite, :func:`_usable`)."""
    return (np.ascontiguousarray(rays, np.float64), np.ascontiguousarray(mask, np.bool_),
            np.ascontiguousarray(landmarks, np.float64))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _usable(rays, use, p, j, k):
    """Observation (track j, frame k) is masked in and finite, and so is its landmark."""
    return (use[j, k] and np.isfinite(rays[j, k, 0]) and np.isfinite(rays[j, k, 1])
            and np.isfinite(p[j, 0]) and np.isfinite(p[j, 1]) and np.isfinite(p[j, 2]))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _unit_rays(rays, use, p, k, ok, b):
    """Frame k's usable observations (into ``ok`` (M,)) and their unit rays b̂ (into ``b`` (M, 3)), once
    per frame instead of once per iteration."""
    for j in range(len(ok)):
        ok[j] = _usable(rays, use, p, j, k)
        if ok[j]:
            x, y = rays[j, k, 0], rays[j, k, 1]
            nrm = np.sqrt(x * x + y * y + 1.0)
            b[j, 0], b[j, 1], b[j, 2] = x / nrm, y / nrm, 1.0 / nrm


@njit(cache=True, error_model="numpy")
def _resect_translations_kernel(rays, use, p, R, c, thr, min_points, iterations):
    """:func:`resect_translations` in place on ``c``; returns it and the refined frames."""
    M, W, _ = rays.shape
    refined = np.zeros(W, np.bool_)
    S = np.empty((3, 3))
    rhs = np.empty((3, 1))
    ok = np.empty(M, np.bool_)
    b = np.empty((M, 3))
    for k in range(W):
        _unit_rays(rays, use, p, k, ok, b)
        Rk = R[k]
        ck0 = Rk[0, 0] * c[k, 0] + Rk[1, 0] * c[k, 1] + Rk[2, 0] * c[k, 2]  # R_kᵀ c_k
        ck1 = Rk[0, 1] * c[k, 0] + Rk[1, 1] * c[k, 1] + Rk[2, 1] * c[k, 2]
        ck2 = Rk[0, 2] * c[k, 0] + Rk[1, 2] * c[k, 1] + Rk[2, 2] * c[k, 2]
        for _ in range(iterations):
            # S = Σ w (I − b̂ b̂ᵀ) (upper triangle), rhs = Σ w (p̃ − (b̂·p̃) b̂), p̃ = R_kᵀ p_j
            sw = s00 = s01 = s02 = s11 = s12 = s22 = r0 = r1 = r2 = 0.0
            n_ok = 0
            for j in range(M):
                if not ok[j]:
                    continue
                pj0, pj1, pj2 = p[j, 0], p[j, 1], p[j, 2]
                pk0 = Rk[0, 0] * pj0 + Rk[1, 0] * pj1 + Rk[2, 0] * pj2
                pk1 = Rk[0, 1] * pj0 + Rk[1, 1] * pj1 + Rk[2, 1] * pj2
                pk2 = Rk[0, 2] * pj0 + Rk[1, 2] * pj1 + Rk[2, 2] * pj2
                y0, y1, y2 = pk0 - ck0, pk1 - ck1, pk2 - ck2
                if y2 <= 1e-3:
                    continue
                b0, b1, b2 = b[j, 0], b[j, 1], b[j, 2]
                by = b0 * y0 + b1 * y1 + b2 * y2
                ang = np.sqrt(max(y0 * y0 + y1 * y1 + y2 * y2 - by * by, 0.0)) / y2
                w = min(1.0, thr / max(ang, 1e-12)) / (y2 * y2)
                bp = b0 * pk0 + b1 * pk1 + b2 * pk2
                r0 += w * (pk0 - bp * b0)
                r1 += w * (pk1 - bp * b1)
                r2 += w * (pk2 - bp * b2)
                sw += w
                s00 += w * b0 * b0
                s01 += w * b0 * b1
                s02 += w * b0 * b2
                s11 += w * b1 * b1
                s12 += w * b1 * b2
                s22 += w * b2 * b2
                n_ok += 1
            S[0, 0], S[1, 1], S[2, 2] = sw - s00, sw - s11, sw - s22
            S[0, 1] = S[1, 0] = -s01
            S[0, 2] = S[2, 0] = -s02
            S[1, 2] = S[2, 1] = -s12
            rhs[0, 0], rhs[1, 0], rhs[2, 0] = r0, r1, r2
            if n_ok < min_points or not well_conditioned(S, 1e-8):
                refined[k] = False
                break
            ck = cholesky_solve(S, rhs)  # R_kᵀ c_k
            ck0, ck1, ck2 = ck[0, 0], ck[1, 0], ck[2, 0]
            for i in range(3):
                c[k, i] = Rk[i, 0] * ck0 + Rk[i, 1] * ck1 + Rk[i, 2] * ck2
            refined[k] = True
    return c, refined


def resect_poses(
    rays: np.ndarray,
    mask: np.ndarray,
    landmarks: np.ndarray,
    R0: np.ndarray,
    c0: np.ndarray,
    focal_px: float,
    conf: ReprojectionConfig | None = None,
    frames: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Camera rotations and centres from bearings to known landmarks (motion-only bundle adjustment).

    Why: the SBA's rotations rest on 3D–3D alignment of noisy depths. A rotation error δ of a few tenths
    of a degree, held fixed, is absorbed by a sideways centre shift δ·z of the far points' depth z (tens of
    centimetres at 15 m); the bearings of far points fix the rotation to a fraction of a pixel instead,
    while near points fix the translation. Per frame k, Gauss–Newton on the angular residuals of
    :func:`resect_translations` over (δ_k, d_k), with R_k ← R_k Exp(δ_k) and c_k ← c_k + R_k d_k, and
    the Jacobian of y = R_kᵀ (p − c_k): ∂y/∂δ = [y]×, ∂y/∂d = −I (Triggs et al., "Bundle Adjustment — A
    Modern Synthesis", 1999, for the motion-only case of bundle adjustment). A frame whose normal
    equations are too small (``min_points``) or flat (eigenvalue ratio ≤ 1e-9) stops there unsolved.

    Args:
        rays: (M, W, 2) undistorted normalised observations (NaN where missing).
        mask: (M, W) bool, observations to use (static landmarks only).
        landmarks: (M, 3) landmark positions in the world frame.
        R0: (W, 3, 3) initial camera-to-world rotations.
        c0: (W, 3) initial camera centres.
        focal_px: focal length in pixels (sets the Huber threshold in normalised units).
        conf: settings (``iterations`` Gauss–Newton steps, ``huber_px``, ``min_points``).
        frames: (W,) bool, the frames to solve (default: all); the others are returned unsolved.

    Returns:
        (R (W, 3, 3), c (W, 3), solved (W,) bool, residual_px (W,) median angular residual in pixels,
        info_rot (W, 3, 3) the rotation's information in 1/rad², its centre marginalised, for
        ``pixel_sigma_px`` of keypoint noise; zero where not solved): frames that could not be solved keep
        ``R0``, ``c0`` (the caller's guards judge the others).
    """
    conf = conf or ReprojectionConfig()
    rays, use, p = _kernel_inputs(rays, mask, landmarks)
    R = np.array(R0, np.float64, order="C")
    c = np.array(c0, np.float64, order="C")
    todo = np.ones(len(R), np.bool_) if frames is None else np.asarray(frames, np.bool_)
    solved, ang, info_rot = _resect_poses_kernel(
        rays, use, p, R, c, conf.huber_px / focal_px, conf.min_points, conf.iterations, todo
    )
    resid_px = _finite_row_medians(ang) * focal_px  # inf where a frame has no residual
    R[~solved], c[~solved] = np.asarray(R0)[~solved], np.asarray(c0)[~solved]
    return R, c, solved, resid_px, info_rot * (focal_px / conf.pixel_sigma_px) ** 2


@njit(cache=True, error_model="numpy")
def _finite_row_medians(a):
    """(W,) median of each row's finite values of a (W, M) array (inf where a row has none)."""
    W, M = a.shape
    out = np.full(W, np.inf)
    buf = np.empty(M)
    for k in range(W):
        n = 0
        for j in range(M):
            if np.isfinite(a[k, j]):
                buf[n] = a[k, j]
                n += 1
        if n:
            out[k] = np.median(buf[:n])
    return out


@njit(cache=True, error_model="numpy")
def _resect_poses_kernel(rays, use, p, R, c, thr, min_points, iterations, frames):
    """:func:`resect_poses` in place on ``R``, ``c``.

    The residual is P y / z with P = I − b̂ b̂ᵀ (the landmark's angular offset from its ray; in any tangent
    basis (e1, e2) of the ray its Jacobian rows are (e_a × y, −e_a)). Summed over the basis, with
    q = y × b̂ the normal equations are
        H_δδ = Σ w (|y|² I − y yᵀ − q qᵀ),  H_δd = Σ w ([y]× − q b̂ᵀ),  H_dd = Σ w P,
        g_δ = Σ w (b̂·y) q,                  g_d = Σ w ((b̂·y) b̂ − y),
    with Huber weights w = min(1, thr / angle) / z². Returns solved (W,), the angular residuals (W, M) in
    rad after the last step (inf where not used or behind the camera) and the rotation's information
    (W, 3, 3) with the centre marginalised (Schur complement), for unit angular noise (zero where not
    solved).
    """
    M, W, _ = rays.shape
    solved = np.zeros(W, np.bool_)
    ang = np.full((W, M), np.inf)
    info_rot = np.zeros((W, 3, 3))
    H = np.empty((6, 6))
    g = np.empty((6, 1))
    Rn = np.empty((3, 3))
    ok = np.empty(M, np.bool_)
    b = np.empty((M, 3))
    for k in range(W):
        if not frames[k]:
            continue
        _unit_rays(rays, use, p, k, ok, b)
        n_ok = 0
        for it in range(iterations + 2):  # one step more than the translation-only solver: non-linear
            last = it == iterations + 1  # the last pass only evaluates the residuals of the final pose
            Rk = R[k]
            c0, c1, c2 = c[k, 0], c[k, 1], c[k, 2]
            # weighted sums (upper triangles of the symmetric blocks)
            syy = a00 = a01 = a02 = a11 = a12 = a22 = 0.0  # Σ w |y|², Σ w (y yᵀ + q qᵀ)
            e00 = e01 = e02 = e10 = e11 = e12 = e20 = e21 = e22 = 0.0  # Σ w q b̂ᵀ
            sy0 = sy1 = sy2 = 0.0  # Σ w y
            sw = d00 = d01 = d02 = d11 = d12 = d22 = 0.0  # Σ w, Σ w b̂ b̂ᵀ
            g0 = g1 = g2 = g3 = g4 = g5 = 0.0
            n_ok = 0
            for j in range(M):
                if not ok[j]:
                    continue
                v0, v1, v2 = p[j, 0] - c0, p[j, 1] - c1, p[j, 2] - c2
                y0 = Rk[0, 0] * v0 + Rk[1, 0] * v1 + Rk[2, 0] * v2
                y1 = Rk[0, 1] * v0 + Rk[1, 1] * v1 + Rk[2, 1] * v2
                y2 = Rk[0, 2] * v0 + Rk[1, 2] * v1 + Rk[2, 2] * v2
                if y2 <= 1e-3:
                    continue
                b0, b1, b2 = b[j, 0], b[j, 1], b[j, 2]
                q0 = y1 * b2 - y2 * b1
                q1 = y2 * b0 - y0 * b2
                q2 = y0 * b1 - y1 * b0
                a = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2) / y2
                ang[k, j] = a
                n_ok += 1
                if last:
                    continue
                w = min(1.0, thr / max(a, 1e-12)) / (y2 * y2)
                by = b0 * y0 + b1 * y1 + b2 * y2
                wy0, wy1, wy2, wq0, wq1, wq2 = w * y0, w * y1, w * y2, w * q0, w * q1, w * q2
                g0 += by * wq0
                g1 += by * wq1
                g2 += by * wq2
                g3 += w * by * b0 - wy0
                g4 += w * by * b1 - wy1
                g5 += w * by * b2 - wy2
                syy += wy0 * y0 + wy1 * y1 + wy2 * y2
                a00 += wy0 * y0 + wq0 * q0
                a01 += wy0 * y1 + wq0 * q1
                a02 += wy0 * y2 + wq0 * q2
                a11 += wy1 * y1 + wq1 * q1
                a12 += wy1 * y2 + wq1 * q2
                a22 += wy2 * y2 + wq2 * q2
                e00 += wq0 * b0
                e01 += wq0 * b1
                e02 += wq0 * b2
                e10 += wq1 * b0
                e11 += wq1 * b1
                e12 += wq1 * b2
                e20 += wq2 * b0
                e21 += wq2 * b1
                e22 += wq2 * b2
                sy0 += wy0
                sy1 += wy1
                sy2 += wy2
                sw += w
                d00 += w * b0 * b0
                d01 += w * b0 * b1
                d02 += w * b0 * b2
                d11 += w * b1 * b1
                d12 += w * b1 * b2
                d22 += w * b2 * b2
            if last:
                break
            # H_δδ = Σ w |y|² I − Σ w (y yᵀ + q qᵀ), H_δd = [Σ w y]× − Σ w q b̂ᵀ, H_dd = Σ w I − Σ w b̂ b̂ᵀ
            H[0, 0], H[1, 1], H[2, 2] = syy - a00, syy - a11, syy - a22
            H[0, 1] = H[1, 0] = -a01
            H[0, 2] = H[2, 0] = -a02
            H[1, 2] = H[2, 1] = -a12
            H[0, 3], H[0, 4], H[0, 5] = -e00, -sy2 - e01, sy1 - e02
            H[1, 3], H[1, 4], H[1, 5] = sy2 - e10, -e11, -sy0 - e12
            H[2, 3], H[2, 4], H[2, 5] = -sy1 - e20, sy0 - e21, -e22
            for i in range(3):
                for e in range(3):
                    H[3 + e, i] = H[i, 3 + e]
            H[3, 3], H[4, 4], H[5, 5] = sw - d00, sw - d11, sw - d22
            H[3, 4] = H[4, 3] = -d01
            H[3, 5] = H[5, 3] = -d02
            H[4, 5] = H[5, 4] = -d12
            g[0, 0], g[1, 0], g[2, 0], g[3, 0], g[4, 0], g[5, 0] = -g0, -g1, -g2, -g3, -g4, -g5
            if n_ok < min_points or not well_conditioned(H, 1e-9):
                solved[k] = False
                break
            step = cholesky_solve(H, g)
            for i in range(3):
                c[k, i] += Rk[i, 0] * step[3, 0] + Rk[i, 1] * step[4, 0] + Rk[i, 2] * step[5, 0]
            E = rodrigues(step[0, 0], step[1, 0], step[2, 0])
            for i in range(3):  # R_k ← R_k Exp(δ)
                for e in range(3):
                    Rn[i, e] = Rk[i, 0] * E[0, e] + Rk[i, 1] * E[1, e] + Rk[i, 2] * E[2, e]
            R[k] = Rn
            # the rotation's information with the centre marginalised: H_δδ − H_δd H_dd⁻¹ H_dδ
            X = cholesky_solve(H[3:, 3:].copy(), H[3:, :3].copy())
            for i in range(3):
                for e in range(3):
                    info_rot[k, i, e] = H[i, e] - (H[i, 3] * X[0, e] + H[i, 4] * X[1, e] + H[i, 5] * X[2, e])
            solved[k] = True
        if not solved[k]:
            info_rot[k] = 0.0
    return solved, ang, info_rot


def depth_rotation_information(points_cam: np.ndarray, use: np.ndarray, depth_rel_error: float) -> np.ndarray:
    """(W, 3, 3) information (1/rad²) of each frame's rotation from 3D–3D alignment of its lifted points.

    Each observation q_jk is taken as isotropically noisy with σ = ``depth_rel_error`` · z_jk in both the
    frame and the landmark (the BA's inverse-depth² weights assume the same), and the translation is
    marginalised: I_k = Σ_j w_j [q̃_jk]×ᵀ [q̃_jk]×, w_j = 1 / (2 σ²), q̃ = q − q̄_w. A flat, distant or
    sparse point set gives little information; exact depth (error → 0) gives a lot.
    """
    q = np.asarray(points_cam, np.float64)
    use = np.asarray(use, bool) & np.isfinite(q).all(axis=2)
    return _depth_rotation_information(q, use, max(depth_rel_error, 1e-6))


@njit(cache=True, error_model="numpy")
def _depth_rotation_information(q, use, depth_rel_error):
    """:func:`depth_rotation_information` on (M, W, 3) points and (M, W) usable observations."""
    M, W, _ = q.shape
    info = np.zeros((W, 3, 3))
    for k in range(W):
        ws = 0.0
        mu = np.zeros(3)
        for j in range(M):
            z = q[j, k, 2]
            if use[j, k] and z > 0:
                w = 0.5 / (depth_rel_error * z) ** 2
                ws += w
                for a in range(3):
                    mu[a] += w * q[j, k, a]
        if ws <= 0:
            continue
        mu /= ws
        # Σ w [q̃]×ᵀ[q̃]× = Σ w (|q̃|² I − q̃ q̃ᵀ), q̃ = q − q̄_w (a second pass: no cancellation)
        for j in range(M):
            z = q[j, k, 2]
            if not (use[j, k] and z > 0):
                continue
            w = 0.5 / (depth_rel_error * z) ** 2
            d0, d1, d2 = q[j, k, 0] - mu[0], q[j, k, 1] - mu[1], q[j, k, 2] - mu[2]
            info[k, 0, 0] += w * (d1 * d1 + d2 * d2)
            info[k, 1, 1] += w * (d0 * d0 + d2 * d2)
            info[k, 2, 2] += w * (d0 * d0 + d1 * d1)
            info[k, 0, 1] -= w * d0 * d1
            info[k, 0, 2] -= w * d0 * d2
            info[k, 1, 2] -= w * d1 * d2
        info[k, 1, 0], info[k, 2, 0], info[k, 2, 1] = info[k, 0, 1], info[k, 0, 2], info[k, 1, 2]
    return info


def fuse_rotations(R_depth: np.ndarray, R_bearing: np.ndarray, info_depth: np.ndarray,
                   info_bearing: np.ndarray) -> np.ndarray:
    """Information-weighted blend of the BA's and the bearings' rotations, per frame.

    With δ_b = Log(R_d,kᵀ R_b,k) in camera k's axes: R_k = R_d,k Exp((I_d + I_b)⁻¹ I_b δ_b), the
    minimum of the two Gaussian rotation errors' sum. Frames whose summed information is singular keep the
    bearings' rotation.
    """
    return _fuse_rotations_kernel(*(np.ascontiguousarray(a, np.float64)
                                    for a in (R_depth, R_bearing, info_depth, info_bearing)))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _fuse_rotations_kernel(Rd, Rb, Id, Ib):
    """:func:`fuse_rotations` on (W, 3, 3) stacks."""
    out = Rb.copy()
    D = np.empty((3, 3))
    T = np.empty((3, 3))
    rhs = np.empty((3, 1))
    for k in range(len(Rd)):
        for i in range(3):
            for e in range(3):
                D[i, e] = Rd[k, 0, i] * Rb[k, 0, e] + Rd[k, 1, i] * Rb[k, 1, e] + Rd[k, 2, i] * Rb[k, 2, e]
                T[i, e] = Id[k, i, e] + Ib[k, i, e]
        if not well_conditioned(T, 1e-9):
            continue
        delta = rotation_log(D)
        for i in range(3):
            rhs[i, 0] = Ib[k, i, 0] * delta[0] + Ib[k, i, 1] * delta[1] + Ib[k, i, 2] * delta[2]
        step = cholesky_solve(T, rhs)
        E = rodrigues(step[0, 0], step[1, 0], step[2, 0])
        for i in range(3):
            for e in range(3):
                out[k, i, e] = Rd[k, i, 0] * E[0, e] + Rd[k, i, 1] * E[1, e] + Rd[k, i, 2] * E[2, e]
    return out


@njit(cache=True, error_model="numpy")
def _rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """(W,) angles between two stacks of rotations (degrees): tr(Raᵀ Rb) = 1 + 2 cos θ."""
    out = np.empty(len(Ra))
    for k in range(len(Ra)):
        tr = 0.0
        for i in range(3):
            for e in range(3):
                tr += Ra[k, i, e] * Rb[k, i, e]
        out[k] = np.degrees(np.arccos(min(1.0, max(-1.0, (tr - 1.0) / 2.0))))
    return out


@njit(cache=True, error_model="numpy")
def _to_first_camera(R, c, landmarks):
    """Poses (W, 3, 3), (W, 3) and landmarks (M, 3) re-expressed with camera 0 as the world (R_0ᵀ R_k,
    R_0ᵀ (c_k − c_0), R_0ᵀ (p − c_0))."""
    R0, c0 = R[0].copy(), c[0].copy()
    R_out = np.empty_like(R)
    for k in range(len(R)):
        for i in range(3):
            for e in range(3):
                R_out[k, i, e] = R0[0, i] * R[k, 0, e] + R0[1, i] * R[k, 1, e] + R0[2, i] * R[k, 2, e]
    c_out = np.empty_like(c)
    for k in range(len(c)):
        for i in range(3):
            c_out[k, i] = (R0[0, i] * (c[k, 0] - c0[0]) + R0[1, i] * (c[k, 1] - c0[1])
                           + R0[2, i] * (c[k, 2] - c0[2]))  # fmt: skip
    p_out = np.empty_like(landmarks)
    for j in range(len(landmarks)):
        for i in range(3):
            p_out[j, i] = (R0[0, i] * (landmarks[j, 0] - c0[0]) + R0[1, i] * (landmarks[j, 1] - c0[1])
                           + R0[2, i] * (landmarks[j, 2] - c0[2]))  # fmt: skip
    return R_out, c_out, p_out


def refine_poses(
    sba: SBAResult,
    uv: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray | None = None,
    conf: ReprojectionConfig | None = None,
    points_cam: np.ndarray | None = None,
    depth_rel_error: float | None = None,
) -> SBAResult:
    """The BA result with its camera centres (and, with ``conf.rotation``, rotations) re-estimated from the
    inlier tracks' bearings.

    Args:
        sba: a BA solution of the window (returned unchanged when it has no estimate).
        uv: (M, W, 2) pixel observations of the window's tracks (NaN where missing).
        mask: (M, W) valid observations (the window's mask).
        K: (3, 3) intrinsics; dist: distortion coefficients or None.
        conf: settings.
        points_cam: (M, W, 3) the window's lifted points (camera axes); needed by ``anchor="current"``
            (without them the BA's landmarks are the anchor).
        depth_rel_error: the depth back-end's relative error (``ttclab.depth.relative_error``); with it the
            anchored rotations are fused with the BA's by their information (:func:`fuse_rotations`),
            without it the bearings' rotations are taken.

    Returns:
        a copy of ``sba`` with ``t`` replaced by the bearings' centres, blended with the SBA's by their
        roughness when ``conf.fuse`` (frames that could not be refined keep the BA's pose); with
        ``conf.rotation`` also ``R`` (and, anchored on the current frame, the landmarks of the tracks seen
        in it), expressed in the BA's gauge (world = camera 0).
    """
    if not sba.ok:
        return sba
    conf = conf or ReprojectionConfig()
    uv = np.asarray(uv, np.float64)
    M, W, _ = uv.shape
    if dist is None or not np.any(np.asarray(dist)):
        rays = (uv - K[:2, 2]) / np.diag(K)[:2]  # missing observations stay NaN
    else:
        flat = uv.reshape(-1, 2)
        ok = np.isfinite(flat).all(axis=1)
        rays = np.full_like(flat, np.nan)
        if ok.any():
            rays[ok] = undistort_normalised(flat[ok], K, dist)
        rays = rays.reshape(M, W, 2)
    use = np.asarray(mask, bool) & np.asarray(sba.inliers, bool)[:, None]
    f = float(K[0, 0])
    landmarks = sba.landmarks
    if conf.rotation and conf.anchor == "current" and points_cam is not None:
        # landmarks = the current frame's lifted points: their bearings are exact, their depth errors
        # only radial; every earlier pose is resected against them from the current pose (frames are
        # tens of milliseconds apart), so a broken BA pose is not the starting point
        q = np.asarray(points_cam, np.float64)[:, -1]
        here = use[:, -1] & np.isfinite(q).all(axis=1)
        landmarks = np.where(here[:, None], (sba.s[-1] * q) @ sba.R[-1].T + sba.t[-1], np.nan)
        R_init = np.broadcast_to(sba.R[-1], sba.R.shape).copy()
        c_init = np.broadcast_to(sba.t[-1], sba.t.shape).copy()
        anchored = use & here[:, None]
        # the current frame fits its own landmarks exactly: its pose is the BA's
        earlier = np.arange(W) < W - 1
        R, c, solved, resid, info_b = resect_poses(
            rays, anchored, landmarks, R_init, c_init, f, conf, frames=earlier
        )
        turn = _rotation_angle_deg(R_init, R)
        good = solved & (resid <= conf.huber_px) & (turn <= conf.max_window_rotation_deg)
        R[~good], c[~good] = sba.R[~good], sba.t[~good]
        if depth_rel_error is not None and good.any():
            # the BA's rotation where the depth fixes it better (exact depth, a flat wall), the bearings'
            # where they do (noisy depth, far points); then the centres that go with those rotations
            info_d = depth_rotation_information(points_cam, anchored, depth_rel_error)
            R[good] = fuse_rotations(sba.R[good], R[good], info_d[good], info_b[good])
            c_fit, fitted = resect_translations(rays, anchored, landmarks, R, c, f, conf)
            c[good & fitted] = c_fit[good & fitted]
        landmarks = np.where(here[:, None], landmarks, sba.landmarks)
    elif conf.rotation:
        R, c, solved, _, _ = resect_poses(rays, use, sba.landmarks, sba.R, sba.t, f, conf)
        seen = use.any(axis=1)
        ranges = np.linalg.norm(sba.landmarks[seen] - sba.t[-1], axis=1)
        depth_scale = float(np.median(ranges)) if len(ranges) else 0.0
        moved = np.linalg.norm(c - sba.t, axis=1) > conf.max_shift_rel * max(depth_scale, 1e-3)
        moved |= _rotation_angle_deg(sba.R, R) > conf.max_rotation_deg
        R[moved], c[moved] = sba.R[moved], sba.t[moved]
    else:
        R = sba.R
        c, _ = resect_translations(rays, use, sba.landmarks, sba.R, sba.t, float(K[0, 0]), conf)
    if conf.fuse:
        c = fuse_centres(sba.t, c)
    if not conf.rotation:
        return replace(sba, t=c)
    # back to the BA's gauge (world = camera 0): the refined frame 0 is no longer the identity
    R, c, landmarks = _to_first_camera(*(np.ascontiguousarray(a, np.float64) for a in (R, c, landmarks)))
    return replace(sba, R=R, t=c, landmarks=landmarks)


def path_roughness(centres: np.ndarray) -> float:
    """Mean squared deviation (m²) of a window's camera centres from their least-squares straight line."""
    return float(_path_roughness(np.ascontiguousarray(centres, np.float64)))


@njit(cache=True, error_model="numpy")
def _path_roughness(c):
    """:func:`path_roughness` of (W, 3) centres (NaN for W < 3): residuals of the line over k − k̄."""
    W = len(c)
    if W < 3:
        return np.nan
    kk = 0.0
    for k in range(W):
        kk += (k - (W - 1) / 2.0) ** 2
    total = 0.0
    for a in range(3):
        mean = 0.0
        for k in range(W):
            mean += c[k, a]
        mean /= W
        slope = 0.0
        for k in range(W):
            slope += (k - (W - 1) / 2.0) * (c[k, a] - mean)
        slope /= kk
        for k in range(W):
            r = c[k, a] - mean - (k - (W - 1) / 2.0) * slope
            total += r * r
    return total / (W - 2)


def fuse_centres(c_depth: np.ndarray, c_bearing: np.ndarray) -> np.ndarray:
    """Blend the SBA's (depth) and the bearings' camera centres by the inverse of their roughness.

    Over a window of a few tens of milliseconds the camera moves on a nearly straight line, so a
    sequence's scatter about its line measures that estimate's per-frame noise: exact depth gives a smooth
    SBA path (the SBA's centres are kept), a jittering depth scale a rough one (the bearings take over),
    and keypoint noise at low resolution a rough bearing path. c = c_d + α (c_b − c_d), α = r_d / (r_d + r_b).
    """
    cd, cb = np.ascontiguousarray(c_depth, np.float64), np.ascontiguousarray(c_bearing, np.float64)
    rd, rb = _path_roughness(cd), _path_roughness(cb)
    if not (np.isfinite(rd) and np.isfinite(rb)) or rd + rb <= 0:
        return cb.copy()
    return cd + rd / (rd + rb) * (cb - cd)
