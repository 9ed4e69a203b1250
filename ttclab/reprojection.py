"""Camera translations from the keypoints' bearings: a motion-only refinement after the scaled BA.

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
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ttclab.geometry import undistort_normalised
from ttclab.sba import SBAResult

__all__ = ["ReprojectionConfig", "refine_translations", "resect_translations"]


@dataclass(frozen=True)
class ReprojectionConfig:
    """Settings of the translation refinement.

    Attributes:
        iterations: reweighting iterations (depths z_jk and Huber weights).
        huber_px: Huber threshold of the reprojection distance, in pixels.
        min_points: a frame with fewer usable observations keeps the BA's translation.
        max_shift_rel: a refined centre that moves more than this fraction of the median landmark depth
            from the BA's is not trusted (the BA's is kept): a guard against a degenerate configuration.
    """

    iterations: int = 3
    huber_px: float = 2.0
    min_points: int = 8
    max_shift_rel: float = 0.2

    def __post_init__(self) -> None:
        if self.iterations < 1 or self.min_points < 3:
            raise ValueError("ReprojectionConfig: iterations >= 1 and min_points >= 3")
        if not (self.huber_px > 0 and self.max_shift_rel > 0):
            raise ValueError("ReprojectionConfig: huber_px and max_shift_rel must be > 0")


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
    M, W, _ = rays.shape
    b = np.concatenate([np.nan_to_num(rays), np.ones((M, W, 1))], axis=2)  # (M, W, 3)
    b /= np.linalg.norm(b, axis=2, keepdims=True)
    use = mask & np.isfinite(rays).all(axis=2) & np.isfinite(landmarks).all(axis=1)[:, None]
    P = np.eye(3)[None, None] - b[..., :, None] * b[..., None, :]  # (M, W, 3, 3) ray-orthogonal projector
    # the projector in world axes: R_k P R_kᵀ (the residual P R_kᵀ (p − c) has the same norm in world axes)
    Pw = np.einsum("wab,mwbc,wdc->mwad", R, P, R)
    p = np.nan_to_num(landmarks)
    c = np.asarray(c0, np.float64).copy()
    thr = conf.huber_px / focal_px
    refined = np.zeros(W, bool)
    for _ in range(conf.iterations):
        d = p[:, None, :] - c[None]  # (M, W, 3)
        z = np.einsum("mwa,wab->mwb", d, R)[..., 2]  # depth in camera k: (R_kᵀ d)_z
        ok = use & (z > 1e-3)
        r = np.einsum("mwab,mwb->mwa", Pw, d)
        ang = np.linalg.norm(r, axis=2) / np.where(ok, z, 1.0)
        w = np.where(ok, np.minimum(1.0, thr / np.maximum(ang, 1e-12)) / np.where(ok, z, 1.0) ** 2, 0.0)
        A = np.einsum("mw,mwab->wab", w, Pw)
        rhs = np.einsum("mw,mwab,mb->wa", w, Pw, p)
        n_ok = ok.sum(axis=0)
        good = (n_ok >= conf.min_points) & (np.linalg.cond(A) < 1e8)
        if not good.any():
            break
        c_new = c.copy()
        c_new[good] = np.linalg.solve(A[good], rhs[good][..., None])[..., 0]
        c, refined = c_new, good
    seen = use.any(axis=1)
    depth_scale = float(np.median(np.linalg.norm(p[seen] - c0[-1], axis=1))) if seen.any() else 0.0
    moved = np.linalg.norm(c - c0, axis=1) > conf.max_shift_rel * max(depth_scale, 1e-3)
    c[moved] = c0[moved]
    return c, refined & ~moved


def refine_translations(
    sba: SBAResult,
    uv: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray | None = None,
    conf: ReprojectionConfig | None = None,
) -> SBAResult:
    """The BA result with its camera centres re-estimated from the inlier tracks' bearings.

    Args:
        sba: a BA solution of the window (returned unchanged when it has no estimate).
        uv: (M, W, 2) pixel observations of the window's tracks (NaN where missing).
        mask: (M, W) valid observations (the window's mask).
        K: (3, 3) intrinsics; dist: distortion coefficients or None.
        conf: settings.

    Returns:
        a copy of ``sba`` with ``t`` replaced (frames that could not be refined keep the BA's centre).
    """
    if not sba.ok:
        return sba
    M, W, _ = uv.shape
    flat = np.asarray(uv, np.float64).reshape(-1, 2)
    ok = np.isfinite(flat).all(axis=1)
    rays = np.full_like(flat, np.nan)
    if ok.any():
        rays[ok] = undistort_normalised(flat[ok], K, dist)
    use = np.asarray(mask, bool) & np.asarray(sba.inliers, bool)[:, None]
    c, _ = resect_translations(rays.reshape(M, W, 2), use, sba.landmarks, sba.R, sba.t, float(K[0, 0]), conf)
    return replace(sba, t=c)
