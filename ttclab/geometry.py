"""TTC geometry: lifting, relative motion, closest point of approach, time to collision, motion primitive.

Conventions (DESIGN.md §3, pinned by ``tests/test_geometry_conventions.py``):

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

__all__ = [
    "GeometryConfig",
    "closest_point_of_approach",
    "least_squares_velocity",
    "lift_pixels",
    "motion_primitive",
    "project_points",
    "time_to_collision",
    "transform_points",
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
    out = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, np.asarray(dist, dtype=np.float64), P=K)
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
            p = points[front] / z[front, None]
            uv[front] = (p @ K.T)[:, :2]
        else:
            proj, _ = cv2.projectPoints(
                points[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, np.asarray(dist, np.float64)
            )
            uv[front] = proj.reshape(-1, 2)
    return uv, z


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4×4 rigid transform to (N, 3) points (``T @ [p; 1]``)."""
    points = np.asarray(points, dtype=np.float64)
    return points @ T[:3, :3].T + T[:3, 3]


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
    t = np.asarray(t_s, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    if mask is None:
        mask = np.all(np.isfinite(r), axis=-1)
    w = mask.astype(np.float64)
    n = w.sum(axis=1)
    rz = np.where(mask[..., None], r, 0.0)
    t_mean = (w * t).sum(axis=1) / np.maximum(n, 1)
    dt = (t[None, :] - t_mean[:, None]) * w
    r_mean = rz.sum(axis=1) / np.maximum(n, 1)[:, None]
    sxx = (dt**2).sum(axis=1)
    sxy = np.einsum("mn,mnc->mc", dt, rz - r_mean[:, None, :] * w[..., None])
    with np.errstate(invalid="ignore", divide="ignore"):
        v = sxy / sxx[:, None]
    v[(n < 2) | (sxx <= 1e-18)] = np.nan
    return v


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
    g = np.stack([cpa[..., 0], cpa[..., 2]], axis=-1)
    norm = np.linalg.norm(g, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = -g / norm
    tie = norm[..., 0] < tie_cpa_m
    m = np.where(tie[..., None], np.array([1.0, 0.0]), m)
    return np.where(np.isnan(g).any(axis=-1, keepdims=True), np.nan, m)
