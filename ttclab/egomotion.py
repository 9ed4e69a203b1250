"""Per-frame sanity check of the bundle adjustment's ego-rotation against the image matches.

The scaled BA (``ttclab.sba``) estimates the window's rotations from the lifted points, i.e. from depth. When
depth or the association breaks (fast rotation, blur, depth edges), the rotation can be wrong while the BA
still certifies its own optimum; every de-rotated trajectory then carries a false closing speed. An
independent estimate of the rotation between the last two frames comes from the 2D matches alone:

* ``"homography"``: for points far compared with the translation (or any points when the camera only
  rotates) the matches obey x_prev ∝ H x_cur with H = K R K⁻¹; RANSAC's homography in normalised
  (undistorted) coordinates, scaled to det 1 and projected to SO(3), is R. With per-keypoint depths the fit
  uses the far points only (``far_quantile``).
* ``"essential"``: the essential matrix + ``cv2.recoverPose`` rotation (needs translation: degenerate for a
  purely rotating camera, where the homography is the right model).

The check compares that rotation with the BA's relative rotation of the same two frames; a disagreement
above ``max_disagreement_deg`` makes the frame a defined "no estimate" (reason ``"ego-motion-check"``).

Defaults, and how they were chosen (issue 9 part 6; default preset, sensor depth, the window tracks' last
two observations as the matches): the homography's own rotation error against the truth is ≤ 1.9° on a
synthetic forest walk (ttclab synth ``forest`` seed 1, 1 m/s with gait, exact depth: translation parallax of
near trunks; the BA's error there is ≤ 0.2°), ≤ 0.8° on TUM fr1/xyz and median 0.5° / p95 1.5° on fr1/rpy
(mocap truth), where the BA's error reaches 4.7°. ``max_disagreement_deg`` = 3° clears the synthetic walk
and fr1/xyz on every frame, and flags 2 of the 56 fr1/rpy frames (one with a BA rotation 4.7° off the mocap).
``far_quantile`` = 0 (all points): on fr1/rpy the far half is worse (p95 4.6°: fewer, blurred points).

Measured effect on the TUM false alarms: none. On every alarm frame of fr1/xyz (11) and fr1/rpy (4) the BA's
rotation is within 0.2–1.2° of the mocap; those alarms come from keypoints on depth edges
(``ttclab.tracking.sample_depth(mode="edge-aware")``). The check is a safety net for frames whose
ego-motion breaks.

Conventions: ``R_sba_rel`` maps current-camera vectors into the previous camera's axes,
R_sba_rel = R_{n−1}ᵀ R_n with the BA's ``R`` (camera k → window frame 0), so that for a static far point
x_prev ∝ R_sba_rel x_cur.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ttclab.geometry import undistort_normalised

__all__ = ["EgomotionCheckConfig", "check_rotation", "relative_rotation", "rotation_angle_deg"]


@dataclass(frozen=True)
class EgomotionCheckConfig:
    """Settings of :func:`check_rotation`.

    Attributes:
        method: ``"homography"`` (default; right for rotation-dominant motion) or ``"essential"``.
        max_disagreement_deg: the BA rotation may differ from the image rotation by at most this angle.
        ransac_px: RANSAC inlier threshold in pixels (converted with the focal length).
        min_matches: fewer matches (after the far-point selection) ⇒ not checked (``ok`` stays True).
        min_inlier_fraction: a RANSAC model with fewer inliers is not trusted ⇒ not checked.
        far_quantile: with depths, use the points at or beyond this depth quantile (0 = all points).
        min_far_points: ... but at least this many points (the farthest ones).
        max_parallax_frac: with depths and the BA's translation between the two frames, the check is not
            run when the translation parallax of the points used, |Δc| / (10th percentile of their depths)
            (radians), exceeds
            this fraction of ``max_disagreement_deg``: the homography then mixes the translation into its
            rotation (H = R + t nᵀ / d of a near surface) and a correct BA would be flagged (a wall or a
            trunk filling the view at close range).
        seed: OpenCV's RNG seed before RANSAC (deterministic results).
    """

    method: str = "homography"
    max_disagreement_deg: float = 3.0
    ransac_px: float = 2.0
    min_matches: int = 12
    min_inlier_fraction: float = 0.3
    far_quantile: float = 0.0
    min_far_points: int = 20
    max_parallax_frac: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in ("homography", "essential"):
            raise ValueError(
                f"EgomotionCheckConfig.method must be 'homography' or 'essential', got {self.method!r}"
            )
        if not self.max_disagreement_deg > 0:
            raise ValueError(
                f"EgomotionCheckConfig.max_disagreement_deg must be > 0, got {self.max_disagreement_deg}"
            )
        if not 0.0 <= self.far_quantile < 1.0:
            raise ValueError(f"EgomotionCheckConfig.far_quantile must be in [0, 1), got {self.far_quantile}")
        if self.min_matches < 5:
            raise ValueError(f"EgomotionCheckConfig.min_matches must be >= 5, got {self.min_matches}")


def rotation_angle_deg(R: np.ndarray) -> float:
    """Rotation angle of a 3×3 rotation matrix in degrees."""
    R = np.asarray(R, np.float64)
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def relative_rotation(R: np.ndarray, prev: int = -2, cur: int = -1) -> np.ndarray:
    """R_prevᵀ R_cur from per-frame rotations (W, 3, 3) camera k → common frame (e.g. ``SBAResult.R``)."""
    R = np.asarray(R, np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or R.shape[0] < 2:
        raise ValueError(f"relative_rotation: expected (W >= 2, 3, 3) rotations, got shape {R.shape}")
    return R[prev].T @ R[cur]


def _project_so3(M: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _not_checked(reason: str, n: int) -> tuple[bool, dict]:
    return True, dict(checked=False, reason=reason, n_matches=n, disagreement_deg=np.nan,
                      image_rotation_deg=np.nan, sba_rotation_deg=np.nan, inlier_fraction=np.nan,
                      R_image=None)  # fmt: skip


def check_rotation(
    uv_prev: np.ndarray,
    uv_cur: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray | None,
    R_sba_rel: np.ndarray,
    conf: EgomotionCheckConfig | None = None,
    depth_m: np.ndarray | None = None,
    translation_m: float | None = None,
) -> tuple[bool, dict]:
    """Does the BA's rotation between two frames agree with the rotation the matches imply?

    Args:
        uv_prev: (N, 2) pixels in the previous frame (rows with NaN are ignored).
        uv_cur: (N, 2) the same points in the current frame.
        K: (3, 3) intrinsics; dist: distortion coefficients (OpenCV radtan) or None.
        R_sba_rel: (3, 3) the BA's rotation current camera → previous camera (module docstring).
        conf: settings.
        depth_m: optional (N,) depth of the points in the current frame: the homography uses the far ones.
        translation_m: optional distance between the two camera centres (the BA's), in the depth's units:
            with ``depth_m``, too much translation parallax means "not checked" (``max_parallax_frac``).

    Returns:
        (ok, detail): ok is False only when the check ran and the rotations disagree by more than
        ``conf.max_disagreement_deg``. detail: checked (bool), reason (why not checked / "disagree" / None),
        n_matches, disagreement_deg, image_rotation_deg, sba_rotation_deg, inlier_fraction, R_image (3, 3)
        or None.
    """
    conf = conf or EgomotionCheckConfig()
    uv_prev = np.asarray(uv_prev, np.float64).reshape(-1, 2)
    uv_cur = np.asarray(uv_cur, np.float64).reshape(-1, 2)
    if uv_prev.shape != uv_cur.shape:
        raise ValueError(f"check_rotation: uv_prev {uv_prev.shape} and uv_cur {uv_cur.shape} differ")
    R_sba_rel = np.asarray(R_sba_rel, np.float64)
    if R_sba_rel.shape != (3, 3):
        raise ValueError(f"check_rotation: R_sba_rel must be (3, 3), got {R_sba_rel.shape}")
    if not np.isfinite(R_sba_rel).all():
        return _not_checked("no BA rotation", len(uv_cur))
    ok = np.isfinite(uv_prev).all(axis=1) & np.isfinite(uv_cur).all(axis=1)
    if depth_m is not None:
        depth_m = np.asarray(depth_m, np.float64).reshape(-1)
        if depth_m.shape != (len(uv_cur),):
            raise ValueError(f"check_rotation: depth_m has shape {depth_m.shape}, expected ({len(uv_cur)},)")
        ok &= np.isfinite(depth_m) & (depth_m > 0)
        idx = np.flatnonzero(ok)
        if conf.far_quantile > 0 and len(idx) > conf.min_far_points:
            d = depth_m[idx]
            thr = min(np.quantile(d, conf.far_quantile), np.sort(d)[-conf.min_far_points])
            idx = idx[d >= thr]
    else:
        idx = np.flatnonzero(ok)
    if len(idx) < conf.min_matches:
        return _not_checked(f"{len(idx)} matches < min_matches {conf.min_matches}", len(idx))
    if depth_m is not None and translation_m is not None and np.isfinite(translation_m):
        # the nearest points bend the homography most: their parallax decides (10th depth percentile)
        parallax_deg = float(np.degrees(translation_m / np.quantile(depth_m[idx], 0.1)))
        if parallax_deg > conf.max_parallax_frac * conf.max_disagreement_deg:
            return _not_checked(f"translation parallax {parallax_deg:.1f}° > "
                                f"{conf.max_parallax_frac} × max_disagreement_deg", len(idx))  # fmt: skip
    xp = undistort_normalised(uv_prev[idx], np.asarray(K, np.float64), dist)
    xc = undistort_normalised(uv_cur[idx], np.asarray(K, np.float64), dist)
    f = float(np.mean(np.asarray(K, np.float64)[[0, 1], [0, 1]]))
    thr_n = conf.ransac_px / f
    cv2.setRNGSeed(int(conf.seed))
    if conf.method == "homography":
        H, inl = cv2.findHomography(xc, xp, cv2.RANSAC, thr_n, maxIters=2000, confidence=0.999)
        if H is None or not np.isfinite(H).all() or abs(np.linalg.det(H)) < 1e-12:
            return _not_checked("no homography", len(idx))
        H = H / np.cbrt(np.linalg.det(H))
        R_img = _project_so3(H)
    else:
        E, inl = cv2.findEssentialMat(xc, xp, np.eye(3), method=cv2.RANSAC, prob=0.999, threshold=thr_n)
        if E is None or E.shape != (3, 3):
            return _not_checked("no essential matrix", len(idx))
        # recoverPose: x2 ~ R x1 + t with points1 = current, points2 = previous -> R maps current -> previous
        # (its mask also drops points failing the cheirality test: the inlier fraction is RANSAC's)
        _, R_img, _, _ = cv2.recoverPose(E, xc, xp, np.eye(3), mask=inl.copy())
    frac = float(np.mean(np.asarray(inl).reshape(-1) > 0)) if inl is not None else 0.0
    if frac < conf.min_inlier_fraction:
        return _not_checked(f"RANSAC inlier fraction {frac:.2f} < {conf.min_inlier_fraction}", len(idx))
    dis = rotation_angle_deg(R_img.T @ R_sba_rel)
    agree = dis <= conf.max_disagreement_deg
    return agree, dict(
        checked=True, reason=None if agree else "disagree", n_matches=len(idx), disagreement_deg=dis,
        image_rotation_deg=rotation_angle_deg(R_img), sba_rotation_deg=rotation_angle_deg(R_sba_rel),
        inlier_fraction=frac, R_image=R_img,
    )  # fmt: skip
