"""Obstacles that leave the field of view: the last alarmed obstacle, carried on for a few frames.

Why: an obstacle passed at close range (a trunk 0.3–0.5 m beside the path) leaves the image while it is
still within the CPA limit with a TTC below 1 s, and the robot must not turn into it. The ground truth
sees it longer too: on M3ED (and the synthetic scenes) its depth camera is the left event camera, beside
the RGB camera, with a wider view on one side. Nothing in the current image can raise that alarm.

What: the front point of the obstacle that raised the last alarm (its position r and relative velocity v
in the camera's axes, ``FrameDecision.front``) is moved on with a constant relative velocity and the
camera's rotation between frames, r ← R_relᵀ (r + v Δt), v ← R_relᵀ v (R_rel: the current camera's axes
in the previous camera's, from the bundle adjustment). While the moved point lies outside the image, in
front of the camera, within the CPA limit, and the memory is at most ``max_age_s`` old, a frame without an
alarm of its own takes the remembered one: TTC = the obstacle's TTC when last seen, scaled by how the
point's TTC has changed since, P(TTC < 1 s) from it with the obstacle's η standard error, the primitive
away from the moved point's CPA. Anything else (the point back in view, behind the camera, too old, no
rotation to move it with) forgets it: an obstacle in view is decided by what the image shows.

Measured (``benchmarks/bench_accuracy.py --quick --seeds 2 3 --configs default default-memory``): it trades
precision for recall about one to one (sensor depth, true-motion labels: P 0.95 → 0.88, R 0.86 → 0.90),
because the ground truth's camera sees obstacles passed on its own side longer and those passed on the
other side no longer than the RGB camera; so it is an option (``decision.memory.enabled``), off in both
presets. A robot that must not turn into what it has just passed may still want it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.special import ndtr

from ttclab.geometry import (
    GeometryConfig,
    closest_point_of_approach,
    motion_primitive,
    project_points,
    time_to_collision,
)

__all__ = ["ObstacleMemory", "ObstacleMemoryConfig"]


@dataclass(frozen=True)
class ObstacleMemoryConfig:
    """Settings of the obstacle memory (module docstring).

    Attributes:
        enabled: carry the last alarmed obstacle on once it has left the image (off in ``paper``).
        max_age_s: for at most this long after it was last seen (s).
    """

    enabled: bool = False
    max_age_s: float = 0.12

    def __post_init__(self) -> None:
        if not self.max_age_s > 0:
            raise ValueError(f"ObstacleMemoryConfig.max_age_s must be > 0, got {self.max_age_s}")


class ObstacleMemory:
    """The remembered obstacle of one sequence (state carried from frame to frame)."""

    def __init__(self, conf: ObstacleMemoryConfig) -> None:
        self.conf = conf
        self.clear()

    def clear(self) -> None:
        self.ts_us = -1  # time of the state below (-1: nothing remembered)
        self.age_s = 0.0
        self.position = np.full(3, np.nan)  # the front point, current camera axes (m)
        self.velocity = np.full(3, np.nan)  # its relative velocity (m/s)
        self.ttc_seen_s = np.nan  # the obstacle's TTC when last seen
        self.point_ttc_seen_s = np.nan  # the front point's own TTC then
        self.sigma = np.nan  # the obstacle's η standard error (1/s)

    @property
    def active(self) -> bool:
        return self.ts_us >= 0

    def step(
        self,
        dec,
        R_rel: np.ndarray | None,
        K: np.ndarray,
        image_size: tuple[int, int],
        geometry: GeometryConfig,
        alarm_probability: float,
    ):
        """The frame's decision, with the remembered obstacle's alarm where it has none of its own.

        Args:
            dec: the frame's ``FrameDecision`` (obstacle rule).
            R_rel: (3, 3) the current camera's axes in the previous frame's camera (``R_prevᵀ R_now`` of
                the bundle adjustment's camera-to-world rotations), or None (no rotation: forget).
            K: (3, 3) intrinsics; image_size: (W, H) pixels.
            geometry: the CPA limit, alarm TTC and tie rule.
            alarm_probability: the memory alarms when its P(TTC < alarm TTC) exceeds this (the obstacle
                rule's ``obstacles.alarm_probability``).

        Returns:
            ``dec`` (its own alarm, or nothing remembered) or a copy whose alarm, TTC, P(TTC < T) and
            primitive are the remembered obstacle's (``remembered`` True, no chosen track).
        """
        if dec.alarm and dec.has_estimate and dec.front is not None and dec.obstacles is not None:
            b = dec.obstacles.best
            self.ts_us, self.age_s = int(dec.ts_us), 0.0
            self.position, self.velocity = (np.asarray(a, np.float64).copy() for a in dec.front)
            self.ttc_seen_s = float(dec.obstacles.ttc_s[b])
            self.point_ttc_seen_s = float(time_to_collision(self.position[None], self.velocity[None])[0])
            self.sigma = float(dec.obstacles.sigma[b])
            return dec
        if not self.active:
            return dec
        dt = 1e-6 * (int(dec.ts_us) - self.ts_us)
        if R_rel is None or not dt > 0 or not dec.has_estimate:
            self.clear()
            return dec
        self.position = (self.position + self.velocity * dt) @ R_rel  # R_relᵀ (r + v Δt), row-wise
        self.velocity = self.velocity @ R_rel
        self.ts_us, self.age_s = int(dec.ts_us), self.age_s + dt
        r, v = self.position, self.velocity
        cpa = closest_point_of_approach(r[None], v[None])[0][0]
        point_ttc = float(time_to_collision(r[None], v[None])[0])
        W, H = image_size
        u, w = project_points(r[None], K)[0][0]  # pinhole: a distortion model folds far-off points back in
        out_of_view = bool(r[2] > 0 and not (0 <= u < W and 0 <= w < H))
        alive = (
            out_of_view
            and self.age_s <= self.conf.max_age_s + 1e-9
            and np.linalg.norm(cpa) <= geometry.cpa_max_m
            and np.isfinite(point_ttc)
            and point_ttc > 0
            and np.isfinite(self.point_ttc_seen_s)
            and self.point_ttc_seen_s > 0  # (a front point that was not closing itself: nothing to scale)
        )
        if not alive:
            self.clear()
            return dec
        ttc = self.ttc_seen_s * point_ttc / self.point_ttc_seen_s
        p = float(ndtr((1.0 / ttc - 1.0 / geometry.alarm_ttc_s) / max(self.sigma, 1e-9)))
        if dec.alarm or not p > alarm_probability:
            return dec
        return replace(
            dec,
            min_ttc_s=float(ttc),
            chosen_track_id=-1,
            primitive=motion_primitive(cpa, geometry.tie_cpa_m),
            alarm=True,
            p_alarm=p,
            remembered=True,
        )

    def state_dict(self) -> dict[str, np.ndarray]:
        """The state as arrays (the pipeline's data-only checkpoint)."""
        scalars = [self.ts_us, self.age_s, self.ttc_seen_s, self.point_ttc_seen_s, self.sigma]
        return {"scalars": np.asarray(scalars, np.float64), "position": self.position.copy(),
                "velocity": self.velocity.copy()}  # fmt: skip

    def load_state_dict(self, d: dict[str, np.ndarray]) -> None:
        s = np.asarray(d["scalars"], np.float64)
        if s.shape != (5,) or np.shape(d["position"]) != (3,) or np.shape(d["velocity"]) != (3,):
            raise ValueError("ObstacleMemory state: expected scalars (5,), position (3,), velocity (3,)")
        self.ts_us, self.age_s = int(s[0]), float(s[1])
        self.ttc_seen_s, self.point_ttc_seen_s, self.sigma = (float(x) for x in s[2:])
        self.position = np.asarray(d["position"], np.float64).copy()
        self.velocity = np.asarray(d["velocity"], np.float64).copy()
