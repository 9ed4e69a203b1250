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

__all__ = [
    "ReprojectionConfig",
    "fuse_centres",
    "path_roughness",
    "refine_translations",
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
    """

    iterations: int = 2
    huber_px: float = 2.0
    min_points: int = 8
    max_shift_rel: float = 0.2
    fuse: bool = True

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
    R = np.asarray(R, np.float64)
    use = (mask & np.isfinite(rays).all(axis=2) & np.isfinite(landmarks).all(axis=1)[:, None]).T  # (W, M)
    # frame-first layout (W, M, 3): the per-frame sums below are batched matrix products
    b = np.ones((W, M, 3))
    b[..., :2] = np.nan_to_num(rays).transpose(1, 0, 2)
    b /= np.sqrt(np.einsum("wmi,wmi->wm", b, b))[..., None]  # unit rays
    p = np.nan_to_num(landmarks)
    pk = p[None] @ R  # (W, M, 3): R_kᵀ p_j, the landmarks in camera k's axes
    bp = np.einsum("wmi,wmi->wm", b, pk)
    c = np.asarray(c0, np.float64).copy()
    thr = conf.huber_px / focal_px
    refined = np.zeros(W, bool)
    eye = np.eye(3)
    # in camera k's axes (P = I − b̂b̂ᵀ, y = R_kᵀ(p − c_k)): Σ w P y = 0 ⇔ (R_k S_k R_kᵀ) c_k = R_k Σ w P R_kᵀ p
    for _ in range(conf.iterations):
        y = pk - (c[:, None, :] @ R)  # (W, M, 3)
        z = y[..., 2]
        ok = use & (z > 1e-3)
        zs = np.where(ok, z, 1.0)
        by = np.einsum("wmi,wmi->wm", b, y)
        ang = np.sqrt(np.maximum(np.einsum("wmi,wmi->wm", y, y) - by * by, 0.0)) / zs
        w = np.where(ok, np.minimum(1.0, thr / np.maximum(ang, 1e-12)) / (zs * zs), 0.0)  # (W, M)
        wb = w[..., None] * b
        S = w.sum(axis=1)[:, None, None] * eye - wb.transpose(0, 2, 1) @ b
        rhs = (w[:, None, :] @ pk)[:, 0] - (bp[:, None, :] @ wb)[:, 0]  # (W, 3)
        ev = np.linalg.eigvalsh(S)  # S is symmetric positive semi-definite; a flat one is degenerate
        good = (ok.sum(axis=1) >= conf.min_points) & (ev[:, 0] > 1e-8 * np.maximum(ev[:, -1], 1e-300))
        if not good.any():
            break
        c_new = c.copy()
        ck = np.linalg.solve(S[good], rhs[good][..., None])[..., 0]  # R_kᵀ c_k
        c_new[good] = np.einsum("wab,wb->wa", R[good], ck)
        c, refined = c_new, good
    seen = use.any(axis=0)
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
        a copy of ``sba`` with ``t`` replaced by the bearings' centres, blended with the SBA's by their
        roughness when ``conf.fuse`` (frames that could not be refined keep the BA's centre).
    """
    if not sba.ok:
        return sba
    conf = conf or ReprojectionConfig()
    M, W, _ = uv.shape
    flat = np.asarray(uv, np.float64).reshape(-1, 2)
    ok = np.isfinite(flat).all(axis=1)
    rays = np.full_like(flat, np.nan)
    if ok.any():
        rays[ok] = undistort_normalised(flat[ok], K, dist)
    use = np.asarray(mask, bool) & np.asarray(sba.inliers, bool)[:, None]
    c, _ = resect_translations(rays.reshape(M, W, 2), use, sba.landmarks, sba.R, sba.t, float(K[0, 0]), conf)
    if conf.fuse:
        c = fuse_centres(sba.t, c)
    return replace(sba, t=c)


def path_roughness(centres: np.ndarray) -> float:
    """Mean squared deviation (m²) of a window's camera centres from their least-squares straight line."""
    c = np.asarray(centres, np.float64)
    W = len(c)
    if W < 3:
        return float("nan")
    k = np.arange(W, dtype=np.float64) - (W - 1) / 2.0
    cc = c - c.mean(axis=0)
    slope = k @ cc / float(k @ k)
    return float(np.sum((cc - np.outer(k, slope)) ** 2) / (W - 2))


def fuse_centres(c_depth: np.ndarray, c_bearing: np.ndarray) -> np.ndarray:
    """Blend the SBA's (depth) and the bearings' camera centres by the inverse of their roughness.

    Over a window of a few tens of milliseconds the camera moves on a nearly straight line, so a
    sequence's scatter about its line measures that estimate's per-frame noise: exact depth gives a smooth
    SBA path (the SBA's centres are kept), a jittering depth scale a rough one (the bearings take over),
    and keypoint noise at low resolution a rough bearing path. c = c_d + α (c_b − c_d), α = r_d / (r_d + r_b).
    """
    rd, rb = path_roughness(c_depth), path_roughness(c_bearing)
    if not (np.isfinite(rd) and np.isfinite(rb)) or rd + rb <= 0:
        return np.asarray(c_bearing, np.float64)
    alpha = rd / (rd + rb)
    return np.asarray(c_depth, np.float64) + alpha * (np.asarray(c_bearing) - np.asarray(c_depth))
