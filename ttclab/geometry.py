"""TTC geometry: lifting, relative motion, closest point of approach, time to collision, motion primitive.

Conventions (docs/conventions.md, pinned by ``tests/test_geometry.py``):

* camera axes are OpenCV's: x right, y down, z forward; units are metres and seconds;
* ``r`` is a point's position relative to the *current* camera, in the current camera's axes;
* ``v`` is its velocity relative to the camera in the same axes (approaching the camera ⇒ ``v_z < 0``);
* the ground plane of the motion primitive is the camera x–z plane (a level camera).

Every function is vectorised over a leading batch axis ``(..., 3)``; none loops over points in Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

__all__ = [
    "GeometryConfig",
    "angular_size",
    "closest_point_of_approach",
    "expansion_ttc",
    "landmark_trajectories",
    "least_squares_fit",
    "least_squares_velocity",
    "lift_pixels",
    "motion_primitive",
    "project_points",
    "relative_positions_from_poses",
    "relative_trajectories",
    "simulate_depth_noise_ttc",
    "time_to_collision",
    "transform_points",
    "ttc_noise_first_order",
    "undistort_normalised",
    "velocity_standard_error",
    "undistort_pixels",
]


@dataclass(frozen=True)
class GeometryConfig:
    """Thresholds of the TTC decision (all configuration, never literals in code).

    Attributes:
        depth_cap_m: points farther than this (z in the current camera) are ignored.
        cpa_max_m: points whose closest point of approach is farther than this pose no risk.
        alarm_ttc_s: a frame "needs evasive action" when its minimum TTC is below this.
        tie_cpa_m: ground-plane CPA norm below which ``motion_primitive`` applies its tie rule.
    """

    depth_cap_m: float = 20.0
    cpa_max_m: float = 3.0
    alarm_ttc_s: float = 1.0
    tie_cpa_m: float = 0.05

    def __post_init__(self) -> None:
        for name in ("depth_cap_m", "cpa_max_m", "alarm_ttc_s"):
            v = getattr(self, name)
            if not v > 0:  # also catches NaN
                raise ValueError(f"GeometryConfig.{name}: expected a number > 0, got {v!r}")
        if not self.tie_cpa_m >= 0:
            raise ValueError(f"GeometryConfig.tie_cpa_m: expected a number >= 0, got {self.tie_cpa_m!r}")


def undistort_pixels(uv: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
    """Remove lens distortion from pixel coordinates (OpenCV radtan model).

    Args:
        uv: (N, 2) distorted pixel coordinates.
        K: (3, 3) intrinsics.
        dist: distortion coefficients (k1, k2, p1, p2[, k3]) or None / all-zero for a pinhole camera.

    Returns:
        (N, 2) undistorted pixel coordinates in the same K.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    if dist is None or not np.any(np.asarray(dist)) or len(uv) == 0:
        return uv.copy()
    xy = undistort_normalised(uv, K, dist)
    return xy * np.diag(K)[:2] + K[:2, 2]


# OpenCV's default 5 fixed-point iterations leave up to 0.1 px at the corners of strongly distorted
# lenses (TUM fr1); a tight criterion converges to ~1e-12 px
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)


def undistort_normalised(uv: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
    """Undistorted normalised image coordinates (x_u, y_u) of distorted pixels, iterated to convergence.

    Args:
        uv: (N, 2) distorted pixel coordinates.
        K: (3, 3) intrinsics.
        dist: distortion coefficients (k1, k2, p1, p2[, k3]) or None.

    Returns:
        (N, 2) normalised coordinates; the ray of pixel i is (x_u, y_u, 1).
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    if dist is None or not np.any(np.asarray(dist)) or len(uv) == 0:
        return (uv - K[:2, 2]) / np.diag(K)[:2]
    out = cv2.undistortPoints(
        uv.reshape(-1, 1, 2), K, np.asarray(dist, dtype=np.float64), None, None, None, _UNDISTORT_CRITERIA
    )
    return out.reshape(-1, 2)


def lift_pixels(
    uv: np.ndarray, depth_m: np.ndarray, K: np.ndarray, dist: np.ndarray | None = None
) -> np.ndarray:
    """Back-project pixels with z-depth into camera coordinates: q = d · K⁻¹ [u v 1]ᵀ.

    Args:
        uv: (N, 2) pixel coordinates (distorted if ``dist`` is given).
        depth_m: (N,) z-depth in metres (not range along the ray).
        K: (3, 3) intrinsics.
        dist: optional distortion coefficients; pixels are undistorted first.

    Returns:
        (N, 3) points in the camera frame (OpenCV axes).
    """
    uv = undistort_pixels(uv, K, dist)
    depth_m = np.asarray(depth_m, dtype=np.float64).reshape(-1)
    if len(depth_m) != len(uv):
        raise ValueError(f"lift_pixels: {len(uv)} pixels but {len(depth_m)} depths")
    x = (uv[:, 0] - K[0, 2]) / K[0, 0]
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    return np.stack([x * depth_m, y * depth_m, depth_m], axis=-1)


def project_points(
    points: np.ndarray, K: np.ndarray, dist: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points to pixels.

    Args:
        points: (N, 3) camera-frame points.
        K: (3, 3) intrinsics.
        dist: optional distortion coefficients (applied as OpenCV does).

    Returns:
        uv (N, 2) pixels and z (N,) depths; points with z ≤ 0 get NaN pixels.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    z = points[:, 2]
    uv = np.full((len(points), 2), np.nan)
    front = z > 1e-9
    if front.any():
        if dist is None or not np.any(np.asarray(dist)):
            p = points[front]
            uv[front, 0] = K[0, 0] * p[:, 0] / p[:, 2] + K[0, 1] * p[:, 1] / p[:, 2] + K[0, 2]
            uv[front, 1] = K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]
        else:
            proj, _ = cv2.projectPoints(
                points[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, np.asarray(dist, np.float64)
            )
            uv[front] = proj.reshape(-1, 2)
    return uv, z


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4×4 rigid transform to (N, 3) points (``T @ [p; 1]``)."""
    points = np.asarray(points, dtype=np.float64)
    R = T[:3, :3]
    # column arithmetic: a BLAS matmul with an inner dimension of 3 is ~8x slower here
    return points[..., 0:1] * R[:, 0] + points[..., 1:2] * R[:, 1] + points[..., 2:3] * R[:, 2] + T[:3, 3]


def _ls_moments(t_s: np.ndarray, r: np.ndarray, mask: np.ndarray | None):
    """Per-track centred samples of a masked least-squares line fit.

    Returns:
        w (M, N) sample weights (0/1), n (M,) sample counts, dt (M, N) centred times (0 where masked),
        rc (M, N, 3) centred positions (0 where masked), sxx (M,) Σ dt².
    """
    t = np.asarray(t_s, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    if mask is None:
        mask = np.all(np.isfinite(r), axis=-1)
    w = mask.astype(np.float64)
    n = w.sum(axis=1)
    rz = np.where(mask[..., None], r, 0.0)
    t_mean = (w * t).sum(axis=1) / np.maximum(n, 1)
    r_mean = _sum_samples(rz) / np.maximum(n, 1)[:, None]
    dt = (t[None, :] - t_mean[:, None]) * w
    rc = (rz - r_mean[:, None, :]) * w[..., None]
    return w, n, dt, rc, (dt**2).sum(axis=1)


def _sum_samples(a: np.ndarray) -> np.ndarray:
    """``a.sum(axis=1)`` of an (M, N, 3) array as N slice additions: numpy's order (0 + a_0 + a_1 + …) for
    this axis, without its per-element loop overhead over the 3 components."""
    if a.shape[1] == 0:
        return a.sum(axis=1)
    out = a[:, 0] + 0.0
    for k in range(1, a.shape[1]):
        out += a[:, k]
    return out


def least_squares_velocity(t_s: np.ndarray, r: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Slope of the ordinary least-squares line through (t_k, r_k), per track.

    Args:
        t_s: (N,) window timestamps in seconds (real timestamps, not frame counts).
        r: (M, N, 3) relative positions of M tracks at the N window times.
        mask: optional (M, N) bool, which samples each track has; tracks with < 2 samples or no time
            spread get NaN.

    Returns:
        (M, 3) velocities in m/s.
    """
    return _slope(*_ls_moments(t_s, r, mask))


def least_squares_fit(
    t_s: np.ndarray, r: np.ndarray, mask: np.ndarray | None = None, min_samples: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`least_squares_velocity` and :func:`velocity_standard_error` from one pass over the samples.

    Args:
        t_s: (N,) window timestamps in seconds.
        r: (M, N, 3) relative positions.
        mask: optional (M, N) bool, which samples each track has.
        min_samples: tracks with fewer samples get NaN velocities (and standard errors).

    Returns:
        v (M, 3) in m/s and its standard errors se (M, 3) (NaN with fewer than 3 samples).
    """
    t = np.asarray(t_s, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    if mask is None:
        mask = np.all(np.isfinite(r), axis=-1)
    if r.ndim != 3 or r.shape[2] != 3 or mask.shape != r.shape[:2] or t.shape != r.shape[1:2]:
        raise ValueError(f"least_squares_fit: expected t_s (N,), r (M, N, 3), mask (M, N); got {t.shape}, "
                         f"{r.shape}, {np.shape(mask)}")  # fmt: skip
    return _ls_fit_kernel(t, np.ascontiguousarray(r), np.ascontiguousarray(mask, dtype=np.bool_), min_samples)


@njit(cache=True, error_model="numpy")
def _ls_fit_kernel(t, r, mask, min_samples):
    """:func:`least_squares_fit` per track in one pass over its samples (the moments of :func:`_ls_moments`,
    the slope of :func:`_slope`, the error of :func:`_slope_error`)."""
    M, N = mask.shape
    v = np.full((M, 3), np.nan)
    se = np.full((M, 3), np.nan)
    dt = np.empty(N)
    for m in range(M):
        n = 0
        ts = 0.0
        rs0 = rs1 = rs2 = 0.0
        for k in range(N):
            if mask[m, k]:
                n += 1
                ts += t[k]
                rs0 += r[m, k, 0]
                rs1 += r[m, k, 1]
                rs2 += r[m, k, 2]
        if n < 2 or n < min_samples:
            continue
        tm, rm0, rm1, rm2 = ts / n, rs0 / n, rs1 / n, rs2 / n
        sxx = sxy0 = sxy1 = sxy2 = 0.0
        for k in range(N):
            if mask[m, k]:
                dt[k] = t[k] - tm
                sxx += dt[k] * dt[k]
                sxy0 += dt[k] * (r[m, k, 0] - rm0)
                sxy1 += dt[k] * (r[m, k, 1] - rm1)
                sxy2 += dt[k] * (r[m, k, 2] - rm2)
        if sxx <= 1e-18:
            continue
        v0, v1, v2 = sxy0 / sxx, sxy1 / sxx, sxy2 / sxx
        v[m, 0], v[m, 1], v[m, 2] = v0, v1, v2
        if n < 3:
            continue
        q0 = q1 = q2 = 0.0
        for k in range(N):
            if mask[m, k]:
                e0 = r[m, k, 0] - rm0 - v0 * dt[k]
                e1 = r[m, k, 1] - rm1 - v1 * dt[k]
                e2 = r[m, k, 2] - rm2 - v2 * dt[k]
                q0 += e0 * e0
                q1 += e1 * e1
                q2 += e2 * e2
        se[m, 0] = np.sqrt(q0 / (n - 2) / sxx)
        se[m, 1] = np.sqrt(q1 / (n - 2) / sxx)
        se[m, 2] = np.sqrt(q2 / (n - 2) / sxx)
    return v, se


def _slope(w, n, dt, rc, sxx) -> np.ndarray:
    """(M, 3) least-squares slopes from :func:`_ls_moments`."""
    sxy = np.einsum("mn,mnc->mc", dt, rc)
    with np.errstate(invalid="ignore", divide="ignore"):
        v = sxy / sxx[:, None]
    v[(n < 2) | (sxx <= 1e-18)] = np.nan
    return v


def so3_exp(rotvec: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors (rad) → (N, 3, 3) rotation matrices (Rodrigues' formula)."""
    v = np.asarray(rotvec, np.float64)
    th = np.linalg.norm(v, axis=1)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    bb = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / (ths * ths))
    Kx = np.zeros((len(v), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    Kx = Kx - Kx.transpose(0, 2, 1)
    return np.eye(3) + a[:, None, None] * Kx + bb[:, None, None] * (Kx @ Kx)


def so3_log(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices → (N, 3) rotation vectors (rad), the inverse of :func:`so3_exp`."""
    R = np.asarray(R, np.float64)
    vee = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    th = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    s = np.sin(th)
    # θ / (2 sin θ) → 1/2 at θ → 0; near π the skew part vanishes and the axis is read from R + I instead
    scale = np.where(th < 1e-6, 0.5 + th**2 / 12.0, th / (2.0 * np.where(s > 1e-12, s, 1.0)))
    out = scale[:, None] * vee
    near_pi = th > np.pi - 1e-3
    if near_pi.any():
        from scipy.spatial.transform import Rotation

        out[near_pi] = Rotation.from_matrix(R[near_pi]).as_rotvec()
    return out


def closest_point_of_approach(r: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point of approach of a point moving at constant relative velocity.

    τ* = max(0, −r·v / |v|²), cpa = r + v τ*. A static or receding point has τ* = 0 (its CPA is
    where it is now).

    Args:
        r: (..., 3) current relative positions.
        v: (..., 3) relative velocities.

    Returns:
        cpa (..., 3) and tau_s (...,).
    """
    r = np.asarray(r, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    vv = np.sum(v * v, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = np.where(vv > 1e-18, -np.sum(r * v, axis=-1) / vv, 0.0)
    tau = np.maximum(tau, 0.0)
    return r + v * tau[..., None], tau


def time_to_collision(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """TTC = r_z / max(−v_z, 0): finite only for points in front of the camera that approach it.

    Args:
        r: (..., 3) current relative positions.
        v: (..., 3) relative velocities.

    Returns:
        (...,) TTC in seconds; ``inf`` for points that are not approaching (or behind the camera),
        NaN where the inputs are NaN.
    """
    r = np.asarray(r, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    closing = np.maximum(-v[..., 2], 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where((closing > 0) & (r[..., 2] > 0), r[..., 2] / closing, np.inf)
    nan = np.isnan(r[..., 2]) | np.isnan(v[..., 2])
    return np.where(nan, np.nan, ttc)


def motion_primitive(cpa: np.ndarray, tie_cpa_m: float = 0.05) -> np.ndarray:
    """Unit ground-plane motion away from the closest point of approach: m = −(cpa_x, cpa_z)/|·|.

    Tie rule: when the CPA lies (nearly) on the camera centre in the ground plane
    (|(cpa_x, cpa_z)| < ``tie_cpa_m``, e.g. a head-on approach) "away" has no direction; the
    primitive then sidesteps to the right, m = (1, 0): a fixed convention instead of a noise-driven
    sign. Predictions and ground truth use the same rule.

    Args:
        cpa: (..., 3) closest points of approach in the current camera frame.
        tie_cpa_m: ground-plane CPA norm below which the tie rule applies.

    Returns:
        (..., 2) unit vectors (m_x, m_z); NaN where cpa is NaN.
    """
    cpa = np.asarray(cpa, dtype=np.float64)
    if cpa.shape == (3,):  # one CPA (the frame's primitive): the same arithmetic without array overhead
        gx, gz = float(cpa[0]), float(cpa[2])
        if np.isnan(gx) or np.isnan(gz):
            return np.full(2, np.nan)
        n = float(np.sqrt(gx * gx + gz * gz))
        return np.array([1.0, 0.0]) if n < tie_cpa_m else np.array([-gx / n, -gz / n])
    g = np.stack([cpa[..., 0], cpa[..., 2]], axis=-1)
    norm = np.linalg.norm(g, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = -g / norm
    tie = norm[..., 0] < tie_cpa_m
    m = np.where(tie[..., None], np.array([1.0, 0.0]), m)
    return np.where(np.isnan(g).any(axis=-1, keepdims=True), np.nan, m)


# ----------------------------------------------------------------------------- relative trajectories
def relative_trajectories(
    points_cam: np.ndarray, s: np.ndarray, R: np.ndarray, ref: int = -1
) -> np.ndarray:
    """Per-observation relative trajectories r(t_k) = R_nᵀ R_k s_k q_k of all tracks (docs/conventions.md).

    Translation cancels: the camera centre is where the camera is, so only the de-rotation into the
    current camera's axes and the per-frame depth scale of the bundle adjustment are applied.

    Args:
        points_cam: (M, W, 3) lifted points q_k of M tracks in each frame's camera (NaN = missing).
        s: (W,) per-frame scales.
        R: (W, 3, 3) rotations camera k → world.
        ref: index of the current frame n (default: the last).

    Returns:
        (M, W, 3) positions relative to the camera at each t_k, in the axes of camera ``ref``.
    """
    points_cam = np.asarray(points_cam, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    A = (R[ref].T[None] @ R) * s[:, None, None]  # R_nᵀ R_k s_k, (W, 3, 3)
    # batched matmul over frames (much faster than einsum here): (W, M, 3) @ (W, 3, 3)
    return np.matmul(points_cam.transpose(1, 0, 2), A.transpose(0, 2, 1)).transpose(1, 0, 2)


def landmark_trajectories(
    landmarks: np.ndarray, s: np.ndarray, R: np.ndarray, t: np.ndarray, ref: int | None = -1
) -> np.ndarray:
    """Relative trajectories of static landmarks: the position of p_j relative to each camera centre.

    Args:
        landmarks: (M, 3) landmark positions in the world frame of the bundle adjustment.
        s, R, t: (W,), (W, 3, 3), (W, 3) camera k → world similarity (t_k = camera centre).
        ref: axes of the result: the index of the current frame n for r(t_k) = R_nᵀ(p − t_k)
            (rotation-compensated), or ``None`` for each frame's own camera axes and scale,
            R_kᵀ(p − t_k)/s_k (what a camera-frame, paper-literal regression sees).

    Returns:
        (M, W, 3) relative positions.
    """
    landmarks = np.asarray(landmarks, dtype=np.float64)
    d = landmarks[:, None, :] - np.asarray(t, dtype=np.float64)[None]  # (M, W, 3)
    if ref is None:
        own = np.matmul(d.transpose(1, 0, 2), np.asarray(R, dtype=np.float64)).transpose(1, 0, 2)  # R_kᵀ d
        return own / np.asarray(s, dtype=np.float64)[None, :, None]
    # d @ R_n as one 2D product: numpy's batched matmul over (M, W) is several times slower
    return np.matmul(d.reshape(-1, 3), np.asarray(R, dtype=np.float64)[ref]).reshape(d.shape)


def relative_positions_from_poses(
    points_w: np.ndarray, world_T_cam: np.ndarray, compensate_rotation: bool = True, ref: int = -1
) -> np.ndarray:
    """Positions of world points relative to a moving camera, given its poses (teaching / tests).

    Args:
        points_w: (P, 3) or (P, W, 3) world points (a (P, W, 3) array gives moving points).
        world_T_cam: (W, 4, 4) camera poses (maps camera points into the world).
        compensate_rotation: True: r(t_k) = R_nᵀ(x(t_k) − c_k), in the current camera's axes
            (docs/conventions.md); False: R_kᵀ(x(t_k) − c_k), each frame's own camera axes, which turns camera
            rotation into apparent motion.
        ref: the current frame n.

    Returns:
        (P, W, 3) relative positions.
    """
    world_T_cam = np.asarray(world_T_cam, dtype=np.float64)
    x = np.asarray(points_w, dtype=np.float64)
    if x.ndim == 2:
        x = np.broadcast_to(x[:, None, :], (len(x), len(world_T_cam), 3))
    d = x - world_T_cam[None, :, :3, 3]
    if compensate_rotation:
        return d @ world_T_cam[ref, :3, :3]
    return np.einsum("kba,pkb->pka", world_T_cam[:, :3, :3], d)


def angular_size(radius_m: np.ndarray, distance_m: np.ndarray) -> np.ndarray:
    """Visual angle θ = 2 atan(radius / distance) of a sphere/disc (radians)."""
    return 2.0 * np.arctan2(np.asarray(radius_m, dtype=np.float64), np.asarray(distance_m, dtype=np.float64))


def expansion_ttc(theta: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Lee's τ = θ / θ̇ from a sampled visual angle (Lee 1976), θ̇ by central differences.

    For a small object approaching at constant speed, τ equals the time to contact Z/(−Ż) without
    knowing either the size or the distance.

    Args:
        theta: (T,) visual angle samples (radians).
        t_s: (T,) sample times in seconds.

    Returns:
        (T,) τ in seconds (``inf`` where the angle is not growing).
    """
    theta = np.asarray(theta, dtype=np.float64)
    rate = np.gradient(theta, np.asarray(t_s, dtype=np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(rate > 0, theta / rate, np.inf)


def simulate_depth_noise_ttc(
    depth_m: float,
    speed_mps: float,
    sigma_rel: float,
    window: int = 5,
    fps: float = 25.0,
    n_samples: int = 2000,
    seed: int = 0,
) -> np.ndarray:
    """Monte-Carlo TTC of a head-on point whose depth samples carry relative Gaussian noise.

    The point is at ``depth_m`` now and approaches at ``speed_mps``; each of the ``window`` depth
    samples is multiplied by (1 + σ ε). Velocity is the least-squares slope over the window, TTC =
    r_z / max(−v_z, 0) as in the pipeline. The true TTC is depth_m / speed_mps. The slope of an OLS
    line over W samples at spacing Δt has standard deviation σ_z √(12 / (W (W² − 1))) / Δt, so a short
    window turns small depth noise into large TTC noise.

    Returns:
        (n_samples,) TTC samples in seconds (``inf`` where the noisy track does not approach).
    """
    rng = np.random.default_rng(seed)
    t = (np.arange(window) - (window - 1)) / fps
    z_true = depth_m - speed_mps * t  # t ≤ 0: the point was farther in the past
    z = z_true[None, :] * (1.0 + sigma_rel * rng.standard_normal((n_samples, window)))
    r = np.zeros((n_samples, window, 3))
    r[..., 2] = z
    v = least_squares_velocity(t, r)
    return time_to_collision(r[:, -1], v)


def ttc_noise_first_order(
    depth_m: float, speed_mps: float, sigma_rel: float, window: int = 5, fps: float = 25.0
) -> float:
    """First-order relative standard deviation of TTC = Z / (−Ż) under relative depth noise.

    The OLS slope over W samples Δt = 1/fps apart has σ_v = σ_Z √(12 / (W(W² − 1))) / Δt with
    σ_Z = σ_rel · Z; then σ_TTC / TTC ≈ √(σ_rel² + (σ_v / v)²). The second term dominates: it grows
    with depth and shrinks with W^1.5, which is why a minimum track length matters.

    Returns:
        relative standard deviation (unitless); meaningful while it is well below 1.
    """
    if window < 2:
        return float("inf")
    sigma_v = sigma_rel * depth_m * np.sqrt(12.0 / (window * (window**2 - 1))) * fps
    return float(np.hypot(sigma_rel, sigma_v / speed_mps))


def velocity_standard_error(
    t_s: np.ndarray, r: np.ndarray, v: np.ndarray, mask: np.ndarray | None = None
) -> np.ndarray:
    """Standard error of the least-squares slope, per track and axis: σ̂ / √Sxx, σ̂² = RSS / (n − 2).

    Args:
        t_s: (N,) window timestamps in seconds.
        r: (M, N, 3) relative positions.
        v: (M, 3) slopes from :func:`least_squares_velocity` on the same samples.
        mask: optional (M, N) bool, which samples each track has.

    Returns:
        (M, 3) standard errors in m/s; NaN for tracks with fewer than 3 samples (no residual left).
    """
    return _slope_error(v, *_ls_moments(t_s, r, mask))


def _slope_error(v, w, n, dt, rc, sxx) -> np.ndarray:
    """(M, 3) standard errors of the slopes ``v`` from :func:`_ls_moments`."""
    resid = (rc - np.asarray(v, dtype=np.float64)[:, None, :] * dt[..., None]) * w[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma2 = _sum_samples(resid**2) / (n - 2)[:, None]
        se = np.sqrt(sigma2 / sxx[:, None])
    se[(n < 3) | (sxx <= 1e-18)] = np.nan
    return se
