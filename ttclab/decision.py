"""Per-frame TTC decision from a track window: per-track TTC / CPA, the frame TTC and its motion primitive.

``ttc_for_window`` turns the eligible tracks of the current window into per-track relative
trajectories, least-squares velocities on the real timestamps, closest points of approach and TTCs,
and picks the minimum-TTC track and its motion primitive. Switches for ablations:

* ``lifting="per-observation"`` (default): each observation's own lifted point, de-rotated and scaled
  by the bundle adjustment, r(t_k) = R_nᵀ R_k s_k q_k. Safe for moving obstacles: an independently
  moving point keeps its own motion in the trajectory.
* ``lifting="static-landmark"``: the BA landmark p_j seen from each camera centre, r(t_k) =
  R_nᵀ(p_j − t_k) — what the paper's text implies ("velocity of the post-bundle-adjustment
  keypoints"). A static landmark can only move relative to the camera by the ego-motion, so an
  obstacle's own motion is lost (and it is flagged as an outlier by the robust BA anyway).
* ``frame="current"`` (default) expresses every r(t_k) in the current camera's axes (rotation
  compensated, DESIGN §3); ``frame="camera"`` keeps each sample in its own camera's axes (the paper-
  literal time derivative of depth, where camera rotation makes apparent motion).
* ``use_sba=False`` skips the bundle adjustment: raw lifted points q_k in their own camera frames.

Statuses per track: BA_OUTLIER (rejected by the robust BA and therefore skipped: static-landmark
lifting, or ``use_ba_outliers=False``), GROUND (excluded by a caller's mask, e.g.
``ttclab.traversable``), TOO_SHORT (fewer than ``min_samples`` valid samples or no time spread), NO_RISK
(|CPA| > cpa_max_m), RECEDING (not approaching, TTC = ∞), TTC_VALID and MIN_TTC (the chosen one).

Size: one decision chain (per-track motion and status, the hybrid lifting in one pass, the two frame rules)
that shares its statuses and intermediate arrays.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np
from numba import njit

from ttclab.depth_sync import correct_stale_depth
from ttclab.ego_acceleration import (
    ego_acceleration,
    expansion_correction,
    remove_acceleration,
    slope_of_t_squared,
)
from ttclab.expansion import ExpansionConfig, ExpansionResult
from ttclab.geometry import (
    GeometryConfig,
    _ls_fit_kernel,
    closest_point_of_approach,
    landmark_trajectories,
    motion_primitive,
    relative_trajectories,
)
from ttclab.obstacle_memory import ObstacleMemoryConfig
from ttclab.obstacles import (
    ObstacleConfig,
    Obstacles,
    ego_velocity,
    fuse_inverse_ttc,
    group_obstacles,
    inverse_ttc_from_depth,
    moving_bodies,
    nearer_side_cpa,
)
from ttclab.sba import SBAConfig, SBAResult, solve_window
from ttclab.track_filter import TrackFilterConfig
from ttclab.tracking import Status, TrackFrame, TrackWindow

__all__ = [
    "DecisionConfig",
    "FrameDecision",
    "decide_frame",
    "hybrid_ttc_for_window",
    "obstacle_rule",
    "substitute_filtered",
    "keypoint_status",
    "merge_decisions",
    "no_estimate",
    "select_frame_ttc",
    "track_trajectories",
    "ttc_for_window",
    "window_acceleration",
]


@dataclass(frozen=True)
class DecisionConfig:
    """Settings of the per-frame TTC decision.

    Attributes:
        geometry: thresholds (depth cap, CPA 3 m, alarm TTC 1 s, primitive tie rule).
        lifting: "per-observation" | "static-landmark" (module docstring).
        frame: "current" (rotation-compensated) | "camera" (each sample in its own camera axes).
        use_sba: run / use the scaled bundle adjustment (off: raw lifted points).
        min_samples: valid samples a track needs for a velocity (≥ 2).
        min_closing_mps: closing speeds −v_z below this count as "not approaching" (TTC = ∞), so that
            round-off velocities of static points never produce huge finite TTCs.
        use_ba_outliers: with per-observation lifting, tracks rejected by the robust BA still get a
            TTC (they did not shape the poses, but their own motion is real: moving obstacles); False
            marks them BA_OUTLIER and skips them. Static-landmark lifting always skips them.
        min_support: the frame's TTC is the ``min_support``-th smallest track TTC (1 = the minimum, the
            paper's rule). The minimum of a few hundred noisy per-track TTCs is biased low (an extreme
            value), so one mis-tracked point raises an alarm; requiring k tracks at or below the frame
            TTC trades a little recall on obstacles with fewer than k tracks for precision (ablation).
        velocity_confidence_k: > 0 computes each TTC with the lower confidence bound of the closing speed,
            −v_z − k·SE(v_z) (the least-squares slope's standard error from the window's residuals), so a
            track whose approach is not distinguishable from its own jitter raises no alarm; 0 = the
            paper's point estimate.
        alarm_rule: how the frame's TTC and alarm come from the tracks: ``"kth"`` — the ``min_support``-th
            smallest track TTC (1 = the paper's minimum-TTC keypoint); ``"obstacle"`` — tracks grouped into
            obstacles, the alarm from P(TTC < alarm TTC) of the most threatening one
            (:mod:`ttclab.obstacles`).
        obstacles: settings of the obstacle rule.
        use_expansion: with the obstacle rule, fuse each track's depth-based inverse TTC with the optical
            expansion of its neighbourhood (:mod:`ttclab.expansion`; the caller supplies it).
        expansion: settings of the optical-expansion estimate.
        velocity_estimator: with the obstacle rule, where the velocity of a track that follows its own
            motion (a BA outlier under hybrid lifting, every track without the SBA) comes from:
            ``"window"`` — the least-squares line over the window; ``"filter"`` — the track's
            whole-life Kalman filter (:mod:`ttclab.track_filter`; the caller supplies its estimates).
        track_filter: noise model of the per-track filter.
        memory: the last alarmed obstacle carried on for a few frames once it has left the image
            (:mod:`ttclab.obstacle_memory`; obstacle rule only; the pipeline holds its state).
        dense_depth: with the obstacle rule, every pixel of a coarse grid of the depth map (not only the
            keypoints) is a static-world candidate: lifted with its depth, moving relative to the camera
            by the ego-motion the SBA estimated (r_z / closing speed). Obstacles without keypoints — dark,
            low-contrast trunks in front of a bright background, a surface that fills the view — are then
            still seen; moving obstacles still come from their tracks.
        dense_stride_frac: grid step of the dense candidates as a fraction of the image width.
        dense_max_rel_error: the dense candidates are used only when the ego closing speed is known to
            this relative standard error (far-only or few tracks leave the camera's translation poorly
            determined, and every dense point would inherit the error).
        depth_time_model: with per-observation lifting, ``frame="current"`` and the SBA, samples whose depth
            of what moves on its own was measured at another time than the frame (``TrackWindow.
            depth_offset_s``: a 10 Hz LiDAR moved to the frame time as a static world) are moved to the
            frame times before the line fit (``ttclab.depth_sync.correct_stale_depth``).
        ego_acceleration_k: with ``frame="current"`` and the SBA, the camera's acceleration over the window
            (a quadratic fit of the BA's camera centres, each axis kept where it exceeds this many
            standard errors) is removed from every relative trajectory before the line fit, so velocities
            and TTCs are those of now, not of the window's middle (:mod:`ttclab.ego_acceleration`); None
            = the line alone (the paper).
        sba: solver settings used when ``ttc_for_window`` has to run the BA itself.
    """

    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    lifting: str = "per-observation"
    frame: str = "current"
    use_sba: bool = True
    min_samples: int = 2
    min_closing_mps: float = 1e-3
    use_ba_outliers: bool = True
    min_support: int = 1
    velocity_confidence_k: float = 0.0
    alarm_rule: str = "kth"
    obstacles: ObstacleConfig = field(default_factory=ObstacleConfig)
    use_expansion: bool = False
    expansion: ExpansionConfig = field(default_factory=ExpansionConfig)
    velocity_estimator: str = "window"
    track_filter: TrackFilterConfig = field(default_factory=TrackFilterConfig)
    memory: ObstacleMemoryConfig = field(default_factory=ObstacleMemoryConfig)
    dense_depth: bool = False
    dense_stride_frac: float = 0.025
    dense_max_rel_error: float = 0.3
    ego_acceleration_k: float | None = None
    depth_time_model: bool = False
    sba: SBAConfig = field(default_factory=SBAConfig)

    def __post_init__(self) -> None:
        if self.lifting not in ("per-observation", "static-landmark"):
            raise ValueError(f"DecisionConfig.lifting must be 'per-observation' or 'static-landmark', "
                             f"got {self.lifting!r}")  # fmt: skip
        if self.frame not in ("current", "camera"):
            raise ValueError(f"DecisionConfig.frame must be 'current' or 'camera', got {self.frame!r}")
        if self.lifting == "static-landmark" and not self.use_sba:
            raise ValueError(
                "DecisionConfig: lifting='static-landmark' needs use_sba=True (landmarks come from the BA)"
            )
        if self.min_samples < 2:
            raise ValueError(f"DecisionConfig.min_samples must be >= 2, got {self.min_samples}")
        if self.ego_acceleration_k is not None and not self.ego_acceleration_k >= 0:
            raise ValueError(
                f"DecisionConfig.ego_acceleration_k must be >= 0 or None, got {self.ego_acceleration_k}"
            )
        if self.min_support < 1:
            raise ValueError(f"DecisionConfig.min_support must be >= 1, got {self.min_support}")
        if self.velocity_estimator not in ("window", "filter"):
            raise ValueError(
                "DecisionConfig.velocity_estimator must be 'window' or 'filter', "
                f"got {self.velocity_estimator!r}"
            )
        if self.alarm_rule not in ("kth", "obstacle"):
            raise ValueError(
                f"DecisionConfig.alarm_rule must be 'kth' or 'obstacle', got {self.alarm_rule!r}"
            )


@dataclass
class FrameDecision:
    """The decision of one frame.

    Attributes:
        ts_us: current frame timestamp.
        track_ids: (M,) ids of the window's tracks.
        status: (M,) int8 ``Status`` per track.
        ttc_s: (M,) TTC per track (inf = not approaching, NaN = no estimate for that track).
        cpa: (M, 3) closest point of approach in the current camera frame (m).
        velocity: (M, 3) relative velocity (m/s), current camera axes (or camera axes, frame="camera").
        position: (M, 3) relative position now, r(t_n).
        min_ttc_s: frame minimum TTC over TTC_VALID tracks (inf: tracks but none approaching within
            the CPA; NaN: no estimate, see ``reason``).
        chosen_track_id: id of the minimum-TTC track (−1 if none).
        primitive: (2,) unit ground-plane motion (m_x, m_z) away from its CPA (NaN if none).
        alarm: min_ttc_s < geometry.alarm_ttc_s.
        reason: why there is no estimate (None when there is one).
        sba: the bundle-adjustment result used (None without BA).
        ba_outlier: (M,) bool, tracks the robust BA rejected (with per-observation lifting they still
            get a TTC, de-rotated with the inliers' poses: an independently moving obstacle is exactly
            such a track).
        velocity_se: (M, 3) standard errors of the velocities (NaN with fewer than 3 samples).
        p_alarm: with the obstacle rule, P(TTC < alarm TTC) of the most threatening obstacle.
        obstacles: with the obstacle rule, the frame's ``Obstacles``.
        front: with the obstacle rule, (position (3,), relative velocity (3,)) of the most threatening
            obstacle's front member (a track or a depth-grid point), current camera axes; else None.
        remembered: the alarm comes from an obstacle that has left the image (``ttclab.obstacle_memory``).
    """

    ts_us: int
    track_ids: np.ndarray
    status: np.ndarray
    ttc_s: np.ndarray
    cpa: np.ndarray
    velocity: np.ndarray
    position: np.ndarray
    min_ttc_s: float
    chosen_track_id: int
    primitive: np.ndarray
    alarm: bool
    reason: str | None = None
    sba: SBAResult | None = None
    ba_outlier: np.ndarray | None = None
    velocity_se: np.ndarray | None = None
    p_alarm: float = float("nan")
    obstacles: Obstacles | None = None
    front: tuple[np.ndarray, np.ndarray] | None = None
    remembered: bool = False

    @property
    def has_estimate(self) -> bool:
        return self.reason is None

    @property
    def n_in_ba(self) -> int:
        """Tracks that entered the decision as BA inliers."""
        return int(np.sum(self.status != Status.BA_OUTLIER))


def no_estimate(
    window: TrackWindow, reason: str, status: np.ndarray | None = None, sba: SBAResult | None = None
) -> FrameDecision:
    M = window.n_tracks
    return FrameDecision(
        ts_us=int(window.ts_us[-1]) if len(window.ts_us) else -1,
        track_ids=window.track_ids.copy(),
        status=np.full(M, Status.IN_BA, np.int8) if status is None else status,
        ttc_s=np.full(M, np.nan),
        cpa=np.full((M, 3), np.nan),
        velocity=np.full((M, 3), np.nan),
        position=np.full((M, 3), np.nan),
        min_ttc_s=float("nan"),
        chosen_track_id=-1,
        primitive=np.full(2, np.nan),
        alarm=False,
        reason=reason,
        sba=sba,
    )


def select_frame_ttc(
    status: np.ndarray,
    ttc_s: np.ndarray,
    cpa: np.ndarray,
    track_ids: np.ndarray,
    geometry: GeometryConfig,
    min_support: int = 1,
) -> tuple[float, int, np.ndarray]:
    """The frame decision from per-track results: marks the chosen track MIN_TTC in ``status`` (in place).

    Args:
        status: (M,) per-track ``Status``; only TTC_VALID tracks compete.
        ttc_s: (M,) per-track TTC.
        cpa: (M, 3) per-track closest points of approach.
        track_ids: (M,) track ids.
        geometry: thresholds (the primitive's tie rule).
        min_support: the frame TTC is the k-th smallest valid TTC (``DecisionConfig.min_support``).

    Returns:
        (frame TTC, chosen track id, primitive (2,)); (inf, -1, NaN) when fewer than ``min_support``
        tracks are valid.
    """
    cand = np.flatnonzero(status == Status.TTC_VALID)
    if len(cand) < min_support:
        return float("inf"), -1, np.full(2, np.nan)
    order = cand[np.argsort(ttc_s[cand], kind="stable")]
    best = order[min_support - 1]
    status[best] = Status.MIN_TTC
    return float(ttc_s[best]), int(track_ids[best]), motion_primitive(cpa[best], geometry.tie_cpa_m)


def ttc_for_window(
    window: TrackWindow,
    conf: DecisionConfig | None = None,
    sba_result: SBAResult | None = None,
    exclude: np.ndarray | None = None,
) -> FrameDecision:
    """Per-track TTC / CPA / status and the frame decision for the current window.

    Args:
        window: the track manager's window (frames oldest → newest, last = now).
        conf: decision settings.
        sba_result: a BA solution of this window (computed here with ``conf.sba`` when None and
            ``conf.use_sba``).
        exclude: optional (M,) bool, tracks that are not obstacles (e.g. traversable ground): they get
            status GROUND and never become the minimum.

    Returns:
        ``FrameDecision``; no estimate (``reason`` set, ``min_ttc_s`` NaN) when the window has no
        tracks, the BA has no estimate, or no track has a velocity.
    """
    conf = conf or DecisionConfig()
    M = window.n_tracks
    if M == 0:
        return no_estimate(window, "no track eligible for BA (none seen for the whole window)")
    if window.n_frames < 2:
        return no_estimate(window, "window has a single frame: no velocity")
    status = np.full(M, Status.IN_BA, np.int8)
    if conf.use_sba:
        sba = sba_result if sba_result is not None else solve_window(window.points_cam, window.mask, conf.sba)
        if not sba.ok:
            return no_estimate(window, f"sba: {sba.reason}", status, sba)
        ba_outlier = ~sba.inliers
        if conf.lifting == "static-landmark" or not conf.use_ba_outliers:
            status[ba_outlier] = Status.BA_OUTLIER
        accel = window_acceleration(window, sba, conf)
        r = _trajectories(window, sba, conf.lifting, conf.frame, accel, _stale_depth(window, conf))
    else:
        sba = None
        ba_outlier = np.zeros(M, bool)
        r = window.points_cam
        accel = None
    return _track_decisions(window, conf, r, status, exclude, sba, ba_outlier, accel)[0]


def _stale_depth(window: TrackWindow, conf: DecisionConfig) -> bool:
    """Whether the window's depth of moving content was measured at other times (``depth_time_model``)."""
    off = window.depth_offset_s
    return bool(conf.depth_time_model and off is not None and np.any(np.asarray(off) != 0))


def window_acceleration(
    window: TrackWindow, sba: SBAResult, conf: DecisionConfig
) -> tuple[np.ndarray, np.ndarray] | None:
    """The camera's significant acceleration term (q, se) in the current axes
    (:func:`ttclab.ego_acceleration.ego_acceleration`), or None when off, not significant or not defined."""
    if conf.ego_acceleration_k is None or conf.frame != "current" or sba is None or not sba.ok:
        return None
    q, se = ego_acceleration(window.t_s, sba.t, sba.R[-1], conf.ego_acceleration_k)
    return (q, se) if q.any() else None


def _trajectories(
    window: TrackWindow, sba: SBAResult, lifting: str, frame: str,
    accel: tuple[np.ndarray, np.ndarray] | None = None, stale: bool = False,
) -> np.ndarray:
    """(M, W, 3) relative trajectories of the tracks for ``lifting`` and ``frame`` (module docstring);
    ``accel``: the camera's acceleration term removed from them (:func:`window_acceleration`); ``stale``:
    per-observation samples moved from their depth times to the frame times (:func:`_stale_depth`)."""
    r = _trajectories_of(window, sba, lifting, frame)
    r = r if accel is None else remove_acceleration(r, window.t_s, accel[0])
    if stale and lifting == "per-observation" and frame == "current":
        v_static = ego_velocity(window.t_s, sba.t, sba.R[-1], accel)[0]
        if np.isfinite(v_static).all():
            r = correct_stale_depth(r, window.mask, window.t_s, window.depth_offset_s, v_static)
    return r


def _trajectories_of(window: TrackWindow, sba: SBAResult, lifting: str, frame: str) -> np.ndarray:
    if lifting == "per-observation":
        if frame == "current":
            return relative_trajectories(window.points_cam, sba.s, sba.R)
        return window.points_cam * sba.s[None, :, None]  # own camera axes, BA scale only
    # a landmark exists at every window time; the samples where the track was seen are used
    return landmark_trajectories(sba.landmarks, sba.s, sba.R, sba.t, ref=-1 if frame == "current" else None)


@njit(cache=True)
def _seen_finite(mask, r):
    """(M,) every sample a track has (``mask`` (M, W)) is finite in ``r`` (M, W, 3)."""
    M, W = mask.shape
    out = np.ones(M, np.bool_)
    for m in range(M):
        for k in range(W):
            finite = np.isfinite(r[m, k, 0]) and np.isfinite(r[m, k, 1]) and np.isfinite(r[m, k, 2])
            if mask[m, k] and not finite:
                out[m] = False
                break
    return out


# statuses as plain integers for the compiled kernel
_TOO_SHORT, _NO_RISK = int(Status.TOO_SHORT), int(Status.NO_RISK)
_RECEDING, _TTC_VALID = int(Status.RECEDING), int(Status.TTC_VALID)


@njit(cache=True, error_model="numpy")
def _per_track_kernel(t_s, r, mask, status, usable, min_samples, confidence_k, min_closing_mps, cpa_max_m,
                      depth_cap_m):  # fmt: skip
    """The per-track part of :func:`_track_decisions` in one pass per track.

    Velocity and standard error from the least-squares line (``ttclab.geometry.least_squares_fit``); the
    current position (the current sample, or the line's value now when the track was not seen now); CPA
    and TTC (``closest_point_of_approach``, ``time_to_collision`` with the closing-speed bound v_z + k·se_z);
    then the statuses TOO_SHORT, NO_RISK, RECEDING and TTC_VALID of the ``usable`` tracks, in that order.

    Args:
        t_s: (W,) times; r: (M, W, 3) trajectories; mask: (M, W) samples; status: (M,) int8, updated in
            place; usable: (M,) tracks that get a status here.

    Returns:
        v, se, r_now, cpa (M, 3); ttc (M,) (∞ not approaching, NaN without a velocity); novel (M,) no
        velocity or position.
    """
    M, W = mask.shape
    v, se = _ls_fit_kernel(t_s, r, mask, min_samples)
    r_now = np.full((M, 3), np.nan)
    cpa = np.empty((M, 3))
    ttc = np.empty(M)
    novel = np.empty(M, np.bool_)
    for m in range(M):
        if mask[m, W - 1]:
            for c in range(3):
                r_now[m, c] = r[m, W - 1, c]
        else:
            n = 0
            tm = 0.0
            rm = np.zeros(3)
            for k in range(W):
                if mask[m, k]:
                    n += 1
                    tm += t_s[k]
                    for c in range(3):
                        rm[c] += r[m, k, c]
            if n >= min_samples and n > 0:  # the line's value now (t = 0)
                for c in range(3):
                    r_now[m, c] = rm[c] / n + v[m, c] * (0.0 - tm / n)
        finite = True
        for c in range(3):
            finite = finite and np.isfinite(v[m, c]) and np.isfinite(r_now[m, c])
        novel[m] = not finite
        vv = v[m, 0] * v[m, 0] + v[m, 1] * v[m, 1] + v[m, 2] * v[m, 2]
        rv = r_now[m, 0] * v[m, 0] + r_now[m, 1] * v[m, 1] + r_now[m, 2] * v[m, 2]
        tau = -rv / vv if vv > 1e-18 else 0.0
        if tau < 0.0:  # NaN stays NaN, as np.maximum
            tau = 0.0
        for c in range(3):
            cpa[m, c] = r_now[m, c] + v[m, c] * tau
        vz = v[m, 2]
        if confidence_k > 0 and np.isfinite(se[m, 2]):
            vz = vz + confidence_k * se[m, 2]
        rz = r_now[m, 2]
        if np.isnan(rz) or np.isnan(vz):
            ttc[m] = np.nan
        else:
            closing = max(-vz, 0.0)
            ttc[m] = rz / closing if closing > 0 and rz > 0 else np.inf
        if -v[m, 2] < min_closing_mps:  # round-off velocities of static points
            ttc[m] = np.inf
        if not usable[m]:
            continue
        if novel[m]:
            status[m] = _TOO_SHORT
            continue
        far = np.sqrt(cpa[m, 0] ** 2 + cpa[m, 1] ** 2 + cpa[m, 2] ** 2) > cpa_max_m
        if far or rz > depth_cap_m:
            status[m] = _NO_RISK
        elif not np.isfinite(ttc[m]):
            status[m] = _RECEDING
        else:
            status[m] = _TTC_VALID
    return v, se, r_now, cpa, ttc, novel


def _track_decisions(
    window: TrackWindow,
    conf: DecisionConfig,
    r: np.ndarray,
    status: np.ndarray,
    exclude: np.ndarray | None,
    sba: SBAResult | None,
    ba_outlier: np.ndarray,
    accel: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[FrameDecision, np.ndarray]:
    """The per-track part of :func:`ttc_for_window` on given trajectories, and the frame decision.

    Args:
        window: the track window.
        conf: decision settings.
        r: (M, W, 3) relative trajectories.
        status: (M,) initial statuses (IN_BA, or BA_OUTLIER for tracks to skip); updated in place.
        exclude: optional (M,) bool, GROUND tracks.
        sba, ba_outlier: recorded in the decision.
        accel: the acceleration term removed from ``r`` and its standard error: its error is added to
            each velocity's standard error (the kth rule's confidence bound uses the line's alone).

    Returns:
        (the decision, (M,) bool tracks without a velocity estimate).
    """
    geo = conf.geometry
    M = window.n_tracks
    usable = status != Status.BA_OUTLIER
    mask = window.mask & usable[:, None]  # skipped tracks get no samples
    if exclude is not None:
        exclude = np.asarray(exclude, dtype=bool).reshape(-1)
        if exclude.shape != (M,):
            raise ValueError(f"ttc_for_window: exclude has shape {exclude.shape}, expected ({M},)")
        status[exclude & usable] = Status.GROUND
        usable &= ~exclude
    v, se, r_now, cpa, ttc, novel = _per_track_kernel(
        np.asarray(window.t_s, np.float64), np.ascontiguousarray(r, dtype=np.float64),
        np.ascontiguousarray(mask), status, usable, conf.min_samples, conf.velocity_confidence_k,
        conf.min_closing_mps, geo.cpa_max_m, geo.depth_cap_m,
    )  # fmt: skip
    if accel is not None:
        lever = slope_of_t_squared(window.t_s, mask)
        se = np.sqrt(se**2 + (lever[:, None] * accel[1][None, :]) ** 2)
    ttc_out = np.where(novel, np.nan, ttc)
    if novel.all():
        return no_estimate(window, "no track with a velocity estimate", status, sba), novel
    min_ttc, chosen, prim = select_frame_ttc(status, ttc, cpa, window.track_ids, geo, conf.min_support)
    dec = FrameDecision(
        ts_us=int(window.ts_us[-1]),
        track_ids=window.track_ids.copy(),
        status=status,
        ttc_s=ttc_out,
        cpa=cpa,
        velocity=v,
        position=r_now,
        min_ttc_s=min_ttc,
        chosen_track_id=chosen,
        primitive=prim,
        alarm=bool(min_ttc < geo.alarm_ttc_s),
        reason=None,
        sba=sba,
        ba_outlier=ba_outlier,
        velocity_se=se,
    )
    return dec, novel


def hybrid_ttc_for_window(
    window: TrackWindow, conf: DecisionConfig, sba: SBAResult, exclude: np.ndarray | None = None
) -> FrameDecision:
    """Hybrid lifting in one pass: BA inliers take the static-landmark trajectory, BA outliers their own
    (``conf.lifting``) one.

    The same decision as ``merge_decisions(ttc_for_window(static-landmark), ttc_for_window(conf), inliers)``
    where both have an estimate, and as ``ttc_for_window(conf)`` alone where the static-landmark pass has
    none (``decide_frame``'s rule); every per-track quantity depends on that track's trajectory only.

    Args:
        window: the track window.
        conf: decision settings (``use_sba``; the outliers' lifting and the frame).
        sba: a successful BA solution of this window.
        exclude: optional (M,) bool, GROUND tracks.
    """
    M = window.n_tracks
    if not conf.use_sba or conf.lifting != "per-observation" or M == 0 or window.n_frames < 2 or not sba.ok:
        return _two_pass(window, conf, sba, exclude)
    inlier = np.asarray(sba.inliers, bool)
    accel = window_acceleration(window, sba, conf)
    own = _trajectories(window, sba, conf.lifting, conf.frame, accel, _stale_depth(window, conf))
    static = _trajectories(window, sba, "static-landmark", conf.frame, accel)
    r = np.where(inlier[:, None, None], static, own)
    status = np.full(M, Status.IN_BA, np.int8)
    if not conf.use_ba_outliers:
        status[~inlier] = Status.BA_OUTLIER
    dec, novel = _track_decisions(window, conf, r, status, exclude, sba, ~inlier, accel)
    if not (inlier & ~novel).any():  # the static-landmark pass has no estimate: the own-lifting pass decides
        return ttc_for_window(window, conf, sba, exclude)
    if not (~inlier & ~novel).any():
        # the own-lifting pass has an estimate when an inlier with a static-landmark velocity (enough samples,
        # a time spread) has finite own samples too (finite samples give a finite fit)
        finite = _seen_finite(window.mask, np.ascontiguousarray(own))
        if not (inlier & ~novel & finite).any():
            return ttc_for_window(window, conf, sba, exclude)  # no estimate
    return dec


def _two_pass(window, conf, sba, exclude) -> FrameDecision:
    """Hybrid lifting as two ``ttc_for_window`` passes merged per track (:func:`merge_decisions`)."""
    dec = ttc_for_window(window, conf, sba, exclude=exclude)
    if sba.ok and dec.has_estimate:
        static = ttc_for_window(window, replace(conf, lifting="static-landmark"), sba, exclude=exclude)
        if static.has_estimate:
            dec = merge_decisions(static, dec, np.asarray(sba.inliers, bool), conf.geometry, conf.min_support)
    return dec


def keypoint_status(frame: TrackFrame, decision: FrameDecision | None) -> np.ndarray:
    """Per-keypoint statuses of the current frame, with the decision's statuses for tracks in the window.

    Args:
        frame: the ``TrackManager.update`` result of the current frame.
        decision: its ``ttc_for_window`` result (None: the track manager's statuses only).

    Returns:
        (N,) int8 statuses (one per current keypoint).
    """
    out = frame.status.copy()
    if decision is None or len(decision.track_ids) == 0:
        return out
    order = np.argsort(decision.track_ids)
    ids = decision.track_ids[order]
    pos = np.clip(np.searchsorted(ids, frame.track_ids), 0, len(ids) - 1)
    hit = ids[pos] == frame.track_ids
    out[hit] = decision.status[order][pos[hit]]
    return out


def track_trajectories(record: dict, track_id: int, world_T_cam: np.ndarray | None = None) -> dict:
    """Raw, BA-refined and (optionally) true relative trajectories of one track in a traced frame.

    Args:
        record: one element of ``ttclab.pipeline.trace``'s output.
        track_id: a track of the record's window.
        world_T_cam: optional (W, 4, 4) true poses of the window frames: the truth is the same
            observations de-rotated with the true rotations, R_nᵀ R_k q_k (valid for moving points too;
            it isolates the error of the BA's rotations and scales from the depth error).

    Returns:
        t_s (W,) times relative to now; raw (W, 3) lifted points in each frame's own camera;
        refined (W, 3) r(t_k) = R_nᵀ R_k s_k q_k (NaN without an SBA estimate); truth (W, 3) or None.
    """
    win: TrackWindow = record["window"]
    rows = np.flatnonzero(win.track_ids == track_id)
    if len(rows) == 0:
        raise ValueError(f"track_trajectories: track {track_id} is not in the window of frame {record['i']}")
    j = int(rows[0])
    raw = win.points_cam[j]
    sba: SBAResult | None = record["sba"]
    if sba is not None and sba.ok:
        refined = relative_trajectories(win.points_cam[j : j + 1], sba.s, sba.R)[0]
    else:
        refined = np.full_like(raw, np.nan)
    truth = None
    if world_T_cam is not None:
        T = np.asarray(world_T_cam, dtype=np.float64)
        truth = relative_trajectories(win.points_cam[j : j + 1], np.ones(len(T)), T[:, :3, :3])[0]
    return dict(t_s=win.t_s, raw=raw, refined=refined, truth=truth)


def decide_frame(
    win: TrackWindow,
    dconf: DecisionConfig,
    sba_res: SBAResult | None,
    ground_ids: np.ndarray,
    hybrid: bool = False,
    expansion: ExpansionResult | None = None,
    filtered: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    dense: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> FrameDecision:
    """The frame's decision: ``ttc_for_window`` without the ground tracks (they still served the SBA),
    then the frame rule (``dconf.alarm_rule``).

    ``hybrid``: BA inliers (static world) take the static-landmark trajectory — their relative motion is the
    ego-motion the SBA estimated from all tracks, and the landmark averages the window's depth noise — while
    BA outliers (independently moving points, or bad depth) keep their own per-observation trajectory.
    ``expansion``: per-track optical expansion of the window's tracks (used by the obstacle rule when
    ``dconf.use_expansion``). ``filtered``: (r, v, se_v) of the window's tracks from their Kalman filters
    (used by the obstacle rule when ``dconf.velocity_estimator == "filter"``). ``dense``: (points (P, 3),
    ego velocity (3,), its error (3,)) static-world candidates from the depth map (``dconf.dense_depth``).
    """
    exclude = np.isin(win.track_ids, ground_ids) if len(ground_ids) else None
    accel = window_acceleration(win, sba_res, dconf) if dconf.use_sba else None
    if accel is not None and expansion is not None:  # the expansion lags like the depth trajectories
        d_eta, d_se = expansion_correction(win.t_s, np.isfinite(win.uv[..., 0]), win.depth_m[:, -1],
                                           accel[0][2], accel[1][2])  # fmt: skip
        expansion = replace(expansion, inv_ttc=expansion.inv_ttc + d_eta,
                            sigma=np.sqrt(expansion.sigma**2 + d_se**2))  # fmt: skip
    if hybrid and sba_res is not None and sba_res.ok:
        dec = hybrid_ttc_for_window(win, dconf, sba_res, exclude)
    else:
        dec = ttc_for_window(win, dconf, sba_res, exclude=exclude)
    if dconf.alarm_rule == "obstacle" and dec.has_estimate:
        if dconf.velocity_estimator == "filter" and filtered is not None:
            own = np.ones(win.n_tracks, bool)
            if hybrid and sba_res is not None and sba_res.ok:
                own = ~np.asarray(sba_res.inliers, bool)  # the inliers follow the SBA's ego-motion
            dec = substitute_filtered(dec, filtered, own, dconf.geometry)
        own = None  # the tracks' own motion, computed only when the moving-body test needs it
        if hybrid and sba_res is not None and sba_res.ok:
            own = partial(ttc_for_window, win, dconf, sba_res, exclude=exclude)
        elif dconf.lifting == "per-observation":
            own = partial(replace, dec)  # every track already follows its own motion
        dec = obstacle_rule(dec, win, dconf, expansion if dconf.use_expansion else None,
                            dense if dconf.dense_depth else None, own)  # fmt: skip
    return dec


def substitute_filtered(
    dec: FrameDecision, filtered: tuple[np.ndarray, np.ndarray, np.ndarray], own: np.ndarray,
    geometry: GeometryConfig,
) -> FrameDecision:
    """Tracks in ``own`` that have a filter estimate take its position, velocity and error (and the CPA and
    status that follow from them) in place of the window's least-squares ones."""
    r, v, se = filtered
    use = own & np.isfinite(v).all(axis=1) & np.isfinite(r).all(axis=1)
    if not use.any():
        return dec
    pos, vel = dec.position.copy(), dec.velocity.copy()
    vse = dec.velocity_se.copy() if dec.velocity_se is not None else np.full_like(vel, np.nan)
    pos[use], vel[use], vse[use] = r[use], v[use], se[use]
    cpa = dec.cpa.copy()
    cpa[use] = closest_point_of_approach(pos[use], vel[use])[0]
    status = dec.status.copy()
    stage = np.isin(status, (Status.TTC_VALID, Status.MIN_TTC, Status.RECEDING, Status.NO_RISK)) & use
    far = (np.linalg.norm(cpa, axis=1) > geometry.cpa_max_m) | (pos[:, 2] > geometry.depth_cap_m)
    status[stage & far] = Status.NO_RISK
    status[stage & ~far] = Status.TTC_VALID  # approaching or not is decided by the obstacle rule
    return replace(dec, position=pos, velocity=vel, velocity_se=vse, cpa=cpa, status=status)


def obstacle_rule(
    dec: FrameDecision,
    win: TrackWindow,
    dconf: DecisionConfig,
    expansion: ExpansionResult | None = None,
    dense: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    own: Callable[[], FrameDecision] | None = None,
) -> FrameDecision:
    """Replace the per-track frame rule by the obstacle rule (:mod:`ttclab.obstacles`).

    Candidates are the tracks that reached the TTC stage within the CPA limit (TTC_VALID, MIN_TTC and
    RECEDING: a receding member lowers its obstacle's estimate). Each track's TTC becomes 1/η of its
    (fused) inverse-TTC estimate; the frame TTC is the most threatening obstacle's, the chosen track its
    front member with the largest η and the primitive points away from the obstacle's CPA.

    ``dense``: static-world candidates of the depth grid, members of the obstacles like tracks. ``own``:
    computes the tracks' own motion (per-observation lifting for every track, BA inliers too); an obstacle
    whose tracks' own motion and expansion both contradict its grid members is a moving body
    (:func:`ttclab.obstacles.moving_bodies`): its grid members leave it and its tracks take their own
    motion. Without ``own`` (or ``dense``, or ``expansion``) there is no such test.
    """
    geo, oconf = dconf.geometry, dconf.obstacles
    status = dec.status.copy()
    status[status == Status.MIN_TTC] = Status.TTC_VALID
    cand = (status == Status.TTC_VALID) | (status == Status.RECEDING)
    mask = win.mask
    t = win.t_s
    with np.errstate(invalid="ignore"):
        t_lo = np.where(mask, t[None, :], np.inf).min(axis=1)
    span = np.where(np.isfinite(t_lo), -t_lo, 0.0)
    se = dec.velocity_se if dec.velocity_se is not None else np.full_like(dec.velocity, np.nan)
    eta_d, sigma_d = inverse_ttc_from_depth(dec.position, dec.velocity, se, span, oconf)
    M = len(eta_d)
    pos, cpa, cand_all = dec.position, dec.cpa, cand
    eta_all, sig_all = eta_d, sigma_d
    eta_x = expansion.inv_ttc if expansion is not None else None
    sig_x = expansion.sigma if expansion is not None else None
    if dense is not None and len(dense[0]):
        pts, v_ego, se_ego = dense
        P = len(pts)
        v = np.broadcast_to(np.asarray(v_ego, np.float64), (P, 3))
        d_eta, d_sig = inverse_ttc_from_depth(pts, v, np.broadcast_to(se_ego, (P, 3)),
                                              np.full(P, -float(t.min())), oconf)  # fmt: skip
        d_cpa = closest_point_of_approach(pts, v)[0]
        near = (np.linalg.norm(d_cpa, axis=1) <= geo.cpa_max_m) & (pts[:, 2] <= geo.depth_cap_m)
        pos, cpa = np.vstack([pos, pts]), np.vstack([cpa, d_cpa])
        eta_all, sig_all = np.concatenate([eta_d, d_eta]), np.concatenate([sigma_d, d_sig])
        cand_all = np.concatenate([cand, near])
        if eta_x is not None:
            eta_x = np.concatenate([eta_x, np.full(P, np.nan)])
            sig_x = np.concatenate([sig_x, np.full(P, np.nan)])
    obs = group_obstacles(pos, eta_all, sig_all, cpa, cand_all, geo.alarm_ttc_s, oconf, eta_x, sig_x)
    test = len(pos) > M and expansion is not None and own is not None and oconf.moving_k is not None
    ex_args = (expansion.inv_ttc, expansion.sigma, eta_all[M:], sig_all[M:]) if test else ()
    if test and moving_bodies(obs.label, obs.n_obstacles, None, None, *ex_args, oconf).any():
        od = own()
        o_cand = np.isin(od.status, (Status.TTC_VALID, Status.MIN_TTC, Status.RECEDING))
        o_se = od.velocity_se if od.velocity_se is not None else np.full_like(od.velocity, np.nan)
        e_o, s_o = inverse_ttc_from_depth(od.position, od.velocity, o_se, span, oconf)
        e_o = np.where(o_cand, e_o, np.nan)
        moving = moving_bodies(obs.label, obs.n_obstacles, e_o, s_o, *ex_args, oconf)
        if moving.any():
            # a moving body's tracks follow their own motion; its grid points assumed a static world
            body = np.isin(obs.label, np.flatnonzero(moving))
            bt = body[:M]
            pos, cpa, eta_all, sig_all, cand_all = (a.copy() for a in (pos, cpa, eta_all, sig_all, cand_all))
            pos[:M][bt], cpa[:M][bt], cand_all[:M][bt] = od.position[bt], od.cpa[bt], o_cand[bt]
            eta_all[:M][bt], sig_all[:M][bt] = e_o[bt], s_o[bt]
            cand_all[M:] &= ~body[M:]
            eta_d, sigma_d, cand = eta_all[:M], sig_all[:M], cand_all[:M]
            vel, vse = dec.velocity.copy(), se.copy()
            vel[bt], vse[bt] = od.velocity[bt], o_se[bt]
            status[bt] = np.where(od.status[bt] == Status.MIN_TTC, Status.TTC_VALID, od.status[bt])
            dec = replace(dec, position=pos[:M].copy(), cpa=cpa[:M].copy(), velocity=vel, velocity_se=vse,
                          ttc_s=np.where(bt, od.ttc_s, dec.ttc_s))  # fmt: skip
            obs = group_obstacles(pos, eta_all, sig_all, cpa, cand_all, geo.alarm_ttc_s, oconf, eta_x, sig_x)
    if expansion is not None:
        eta, _ = fuse_inverse_ttc(eta_d, sigma_d, expansion.inv_ttc, expansion.sigma)  # per-track display
    else:
        eta = eta_d
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(cand, np.where(eta > 0, 1.0 / eta, np.inf), dec.ttc_s)
    # a candidate whose fused estimate is not approaching is receding; one that is, is valid
    status[cand & ~(eta > 0)] = Status.RECEDING
    status[cand & (eta > 0)] = Status.TTC_VALID
    if obs.best < 0:
        return replace(dec, status=status, ttc_s=ttc, min_ttc_s=float("inf"), chosen_track_id=-1,
                       primitive=np.full(2, np.nan), alarm=False, p_alarm=0.0, obstacles=obs)  # fmt: skip
    b = obs.best
    cpa_b = obs.cpa[b]
    if oconf.wide_primitive == "nearer-side":
        # the depth cue only: the expansion's per-group noise varies across a face far more than a
        # degree of tilt does (its slope over the bearing swings sign from frame to frame)
        mem = obs.label == b
        side = nearer_side_cpa(pos[mem], eta_all[mem], sig_all[mem], cpa[mem], geo.tie_cpa_m,
                               oconf.side_quantile)
        cpa_b = cpa_b if side is None else side
    chosen = int(obs.front_track[b])
    if chosen < M:  # the obstacle's front is a track (else a dense depth-map point: no track id)
        status[chosen] = Status.MIN_TTC
    v_front = dec.velocity[chosen] if chosen < M else np.asarray(dense[1], np.float64)
    p = float(obs.p_alarm[b])
    return replace(
        dec,
        status=status,
        ttc_s=ttc,
        min_ttc_s=float(obs.ttc_s[b]),
        chosen_track_id=int(dec.track_ids[chosen]) if chosen < M else -1,
        primitive=motion_primitive(cpa_b, geo.tie_cpa_m),
        alarm=bool(p > oconf.alarm_probability),
        p_alarm=p,
        obstacles=obs,
        front=(pos[chosen].copy(), v_front.copy()),
    )


def merge_decisions(static, moving, use_static: np.ndarray, geometry, min_support: int = 1):
    """Per track, take ``static``'s TTC / CPA / status where ``use_static`` else ``moving``'s; then the frame
    TTC, chosen track, primitive and alarm of the merged tracks (same window, same track order)."""
    pick = np.asarray(use_static, bool)
    status = np.where(pick, static.status, moving.status).astype(np.int8)
    status[status == Status.MIN_TTC] = Status.TTC_VALID
    ttc_s = np.where(pick, static.ttc_s, moving.ttc_s)
    cpa = np.where(pick[:, None], static.cpa, moving.cpa)
    min_ttc, chosen, prim = select_frame_ttc(status, ttc_s, cpa, moving.track_ids, geometry, min_support)
    return replace(
        moving,
        status=status,
        ttc_s=ttc_s,
        cpa=cpa,
        velocity=np.where(pick[:, None], static.velocity, moving.velocity),
        velocity_se=np.where(pick[:, None], static.velocity_se, moving.velocity_se)
        if static.velocity_se is not None and moving.velocity_se is not None
        else None,
        position=np.where(pick[:, None], static.position, moving.position),
        min_ttc_s=min_ttc,
        chosen_track_id=chosen,
        primitive=prim,
        alarm=bool(min_ttc < geometry.alarm_ttc_s),
    )

