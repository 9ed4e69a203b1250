"""The ``sensor`` depth back-end: the dataset's own depth in the RGB camera (the oracle).

M3ED / synthetic: the nearest ``depth_gt`` frame moved to the RGB frame's time with the ground-truth poses
(``seq.depth_points_at(i)``, static world, DESIGN §3) and splatted into the RGB image with a z-buffer
(nearest point wins per pixel), then optionally small holes filled. TUM: the Kinect depth PNG / 5000
associated with RGB frame i (registered to RGB: returned exactly as read).
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from ttclab.depth.base import (
    DepthBackend,
    DepthError,
    SensorDepthConfig,
    _image_hw,
    fill_small_holes,
    splat_depth,
)

__all__ = ["SensorDepth"]


class SensorDepth(DepthBackend):
    """The dataset's own depth in the RGB camera (the oracle); see the module docstring."""

    name = "sensor"

    def config_dict(self) -> dict:
        return {"name": self.name, **asdict(self.conf.sensor)}

    def _predict(self, seq, i: int) -> np.ndarray:
        sc = self.conf.sensor
        h, w = _image_hw(seq)
        if not getattr(seq, "has_depth_gt", False):
            raise DepthError(f"sequence {seq.name} ({seq.path}) has no depth ground truth: the 'sensor' "
                             "back-end needs <seq>_depth_gt.h5 (M3ED / synthetic) or depth/ PNGs (TUM)")
        if seq.kind == "tum":
            return self._tum(seq, i, (h, w), sc)
        pts = seq.depth_points_at(i, max_offset_us=sc.max_offset_us)
        if pts is None:
            return np.full((h, w), np.nan, np.float32)
        depth = splat_depth(pts, seq.K, seq.dist, (h, w))
        return fill_small_holes(depth, sc.fill_holes_px, sc.fill_min_neighbours)

    def moving_content_offset_us(self, seq, i: int) -> int:
        """M3ED / synthetic: the used depth frame's time minus the RGB frame's (its static world is moved to
        the RGB time, what moves on its own is where it was then); TUM: 0 (``ttclab.depth_sync``)."""
        if seq.kind == "tum" or not getattr(seq, "has_depth_gt", False):
            return 0
        _, dt_us = seq.nearest_depth(i)
        return int(dt_us) if abs(int(dt_us)) <= self.conf.sensor.max_offset_us else 0

    @staticmethod
    def _tum(seq, i: int, hw: tuple[int, int], sc: SensorDepthConfig) -> np.ndarray:
        depth_ts = np.asarray(seq.depth_ts_us, dtype=np.int64)
        if len(depth_ts) == 0:
            return np.full(hw, np.nan, np.float32)
        j = int(np.argmin(np.abs(depth_ts - int(seq.ts_us[i]))))
        if abs(int(depth_ts[j]) - int(seq.ts_us[i])) > sc.tum_max_offset_us:
            return np.full(hw, np.nan, np.float32)
        frame = seq.depth_gt(j)
        d = np.asarray(frame.depth_m, dtype=np.float32)
        registered = d.shape == hw and np.allclose(np.asarray(seq.rgb_T_depth), np.eye(4), atol=1e-9)
        if registered:  # TUM depth is registered to the RGB image: use it exactly as read
            return d
        return splat_depth(seq.depth_points_in_rgb(j), seq.K, seq.dist, hw)
