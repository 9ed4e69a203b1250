"""Classical keypoint front-ends on OpenCV: ``orb`` and ``sift`` with ratio-test + mutual matching.

* ``orb`` — ORB (Rublee et al., ICCV 2011) + brute-force Hamming matching with Lowe's ratio test and a
  mutual (cross-check) filter; the paper's classical baseline.
* ``sift`` — SIFT (Lowe, IJCV 2004) + brute-force L2 matching with the same filters.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np

from ttclab.features.base import FeatureConfig, Features, FrontEnd, Matches, _ratio_mutual_match

__all__ = ["OrbFrontEnd", "SiftFrontEnd"]


def _cv_keypoints_to_features(
    kps, desc, image_rgb: np.ndarray, max_kp: int, desc_dim: int, dtype
) -> Features:
    h, w = image_rgb.shape[:2]
    if desc is None or len(kps) == 0:
        return Features(
            np.zeros((0, 2), np.float32),
            np.zeros((0, desc_dim), dtype),
            np.zeros(0, np.float32),
            (w, h),
            {"size": np.zeros(0, np.float32), "angle": np.zeros(0, np.float32)},
        )
    xy = np.array([k.pt for k in kps], np.float32).reshape(-1, 2)
    resp = np.array([k.response for k in kps], np.float32)
    size = np.array([k.size for k in kps], np.float32)
    angle = np.array([k.angle for k in kps], np.float32)
    order = np.argsort(-resp, kind="stable")[:max_kp]
    return Features(
        xy[order],
        np.ascontiguousarray(desc[order]),
        resp[order],
        (w, h),
        {"size": size[order], "angle": angle[order]},
    )


class OrbFrontEnd(FrontEnd):
    """ORB (oriented FAST + rotated BRIEF, Rublee et al. 2011) + Hamming ratio/mutual matching."""

    name = "orb"

    def __init__(self, conf: FeatureConfig):
        super().__init__(conf)
        self._orb = cv2.ORB_create(
            nfeatures=int(conf.max_keypoints), fastThreshold=int(conf.orb_fast_threshold),
            edgeThreshold=int(conf.orb_edge_threshold),
        )
        self._lock = threading.Lock()

    def _detect(self, image_rgb: np.ndarray, max_keypoints: int) -> Features:
        gray = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY)
        with self._lock:
            self._orb.setMaxFeatures(int(max_keypoints))
            kps, desc = self._orb.detectAndCompute(gray, None)
        return _cv_keypoints_to_features(kps, desc, image_rgb, int(max_keypoints), 32, np.uint8)

    def _match(self, f0: Features, f1: Features) -> Matches:
        return _ratio_mutual_match(
            f0.descriptors, f1.descriptors, cv2.NORM_HAMMING, self.conf.ratio, self.conf.cross_check
        )


class SiftFrontEnd(FrontEnd):
    """SIFT (Lowe 2004) + L2 ratio/mutual matching."""

    name = "sift"

    def __init__(self, conf: FeatureConfig):
        super().__init__(conf)
        self._sift = cv2.SIFT_create(
            nfeatures=int(conf.max_keypoints), contrastThreshold=float(conf.sift_contrast_threshold)
        )
        self._lock = threading.Lock()

    def _detect(self, image_rgb: np.ndarray, max_keypoints: int) -> Features:
        gray = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY)
        with self._lock:
            self._sift.setNFeatures(int(max_keypoints))
            kps, desc = self._sift.detectAndCompute(gray, None)
        return _cv_keypoints_to_features(kps, desc, image_rgb, int(max_keypoints), 128, np.float32)

    def _match(self, f0: Features, f1: Features) -> Matches:
        return _ratio_mutual_match(
            f0.descriptors.astype(np.float32),
            f1.descriptors.astype(np.float32),
            cv2.NORM_L2,
            self.conf.ratio,
            self.conf.cross_check,
        )
