"""Obstacles, not points: tracks grouped into obstacles, an obstacle-level TTC with its uncertainty, and the
frame alarm from the probability that the most threatening obstacle's TTC is below the alarm threshold.

Why: the minimum of a few hundred noisy per-track TTCs is biased low (an extreme value), so one
mis-tracked point raises an alarm; an obstacle is many tracks that agree.

Per track (the TTC-stage tracks that are approaching or receding within the CPA limit) the inverse TTC
η = −v_z / r_z (1/s; TTC < T ⟺ η > 1/T for an approaching point) is estimated with a standard error:

* from depth: the least-squares velocity and its standard error (``geometry.velocity_standard_error``),
  or, for tracks with too few samples for a residual, a depth-noise model (``depth_rel_sigma``);
* optionally fused (inverse variance, on η) with the depth-independent optical-expansion estimate of
  :mod:`ttclab.expansion`.

Tracks are linked when their current 3D positions are within ``link_m + link_rel · z`` (single linkage:
connected components), so an obstacle is a connected group of nearby points. An obstacle's η is the
robust inverse-variance mean over its nearest part (the members within the ``front_quantile`` of its
depths, at least ``min_front``), its standard error inflated by the members' dispersion; then
P(TTC < T) = P(η > 1/T) = 1 − Φ((1/T − η̂) / σ̂). The most threatening obstacle has the largest
(η̂ − 1/T) / σ̂, ties to the larger η̂ (in floating point P saturates at 0 and at 1, and an arbitrary pick
among several "certain" obstacles would set the frame TTC and the primitive). The frame alarm is raised
when its probability exceeds ``alarm_probability``; the motion primitive points away from that
obstacle's (weighted) closest point of approach (an ablation: for an obstacle across the path, the CPA of
its part nearest in time, :func:`nearer_side_cpa`).

With dense depth, the obstacles also hold static-world candidates of a depth grid; on a body that moves
by itself they outvote its tracks, unless both of the tracks' own cues contradict them
(:func:`moving_bodies`: the grid points then leave the body's obstacle).

Size: one stage (per-track η, grouping, per-obstacle estimates and cue fusion, the ablation's side rule)
with the compiled kernels of its per-frame loops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree
from scipy.special import ndtr

__all__ = [
    "ObstacleConfig",
    "Obstacles",
    "combine_cues",
    "dense_candidates",
    "fuse_inverse_ttc",
    "ego_velocity",
    "group_obstacles",
    "inverse_ttc_from_depth",
    "link_components",
    "moving_bodies",
    "nearer_side_cpa",
    "robust_mean",
    "robust_means",
]


@dataclass(frozen=True)
class ObstacleConfig:
    """Settings of the obstacle-level decision.

    Attributes:
        link_m: two tracks belong to one obstacle when their current positions are closer than
            ``link_m + link_rel · z`` (z = the nearer one's depth).
        link_rel: depth-proportional part of the link distance (far points are sparser and noisier).
        front_quantile: the obstacle's TTC is that of its nearest part: members whose depth is within this
            quantile of the obstacle's depths.
        min_front: at least this many nearest members form the front (all members if fewer).
        alarm_probability: frame alarm when P(TTC < alarm TTC) of the most threatening obstacle exceeds it.
        depth_rel_sigma: relative depth noise of the depth back-end: it enters every track's η error
            (η ∝ 1 / r_z) and replaces the least-squares error when the fit has no residual (2 samples).
            None: the back-end's own error model (``ttclab.depth.relative_error``), filled in by the
            pipeline (``PipelineConfig.with_depth_error_model``).
        min_sigma: floor of a track's η standard error (1/s): no single track is infinitely certain.
        robust_k: members whose η is more than this many standard errors from the obstacle's estimate are
            down-weighted (Huber weights), so a few wrong tracks inside an obstacle do not decide.
        min_tracks: an obstacle needs this many tracks to decide the frame (an isolated track is more
            likely a mismatch or a depth-edge artefact than an obstacle; it is reported, not alarmed on).
        depth_common: share of a member's depth-based error that is common to all members (the
            ego-motion and the depth scale of a frame are shared, so averaging tracks does not remove it):
            σ² = ρ σ̄² + (1 − ρ) / Σw.
        expansion_common: the same for the expansion cue (neighbourhoods overlap a little).
        wide_primitive: where the primitive of an obstacle that lies across the path (its members' CPAs
            on both sides of the camera, beyond the tie distance) points away from: ``"front-mean"`` (the
            front's weighted mean CPA, as for every other obstacle) or ``"nearer-side"`` (the part nearest
            in time, from a fit of the members' depth-based η across the image; :func:`nearer_side_cpa`).
            An ablation that did not carry over: on ttclab's eval-quick seeds 0, 1 (true-motion labels) the
            side rule got 206 of 221 TP frames right with exact depth (front mean: 197) and 181 of 196 with
            monocular depth (177), on the held-out seeds 2, 3 it got fewer with exact depth (the front, the
            nearest members, already is the nearer side of a face there) and as many with monocular depth.
        side_quantile: ``"nearer-side"`` takes the weighted mean CPA of this share of the members, those
            nearest in bearing to the fit's maximum.
        moving_k: an obstacle with depth-grid members (static-world candidates) is a moving body, and
            loses them, when its tracks' own η (their depth-based and optical-expansion estimates fused)
            differs from the grid members' η by more than this many standard errors and each cue alone by
            more than ``moving_cue_k`` in the same direction (:func:`moving_bodies`); None: the grid
            members always stay.
        moving_cue_k: see ``moving_k``.
    """

    link_m: float = 0.3
    link_rel: float = 0.1
    front_quantile: float = 0.3
    min_front: int = 3
    alarm_probability: float = 0.5
    depth_rel_sigma: float | None = 0.05
    min_sigma: float = 0.02
    robust_k: float = 2.5
    min_tracks: int = 2
    depth_common: float = 0.5
    expansion_common: float = 0.2
    wide_primitive: str = "front-mean"
    side_quantile: float = 0.2
    moving_k: float | None = 3.0
    moving_cue_k: float = 2.0

    def __post_init__(self) -> None:
        if self.link_m <= 0 or self.link_rel < 0:
            raise ValueError("ObstacleConfig.link_m must be > 0 and link_rel >= 0")
        if not 0 < self.front_quantile <= 1:
            raise ValueError(f"ObstacleConfig.front_quantile must be in (0, 1], got {self.front_quantile}")
        if not 0 < self.alarm_probability < 1:
            raise ValueError(
                f"ObstacleConfig.alarm_probability must be in (0, 1), got {self.alarm_probability}"
            )
        if not (0 <= self.depth_common <= 1 and 0 <= self.expansion_common <= 1):
            raise ValueError("ObstacleConfig.depth_common and expansion_common must be in [0, 1]")
        if self.depth_rel_sigma is not None and not self.depth_rel_sigma >= 0:
            raise ValueError(
                f"ObstacleConfig.depth_rel_sigma must be >= 0 or None, got {self.depth_rel_sigma}"
            )
        if self.wide_primitive not in ("nearer-side", "front-mean"):
            raise ValueError(f"ObstacleConfig.wide_primitive must be 'nearer-side' or 'front-mean', "
                             f"got {self.wide_primitive!r}")
        if not 0 < self.side_quantile <= 0.5:
            raise ValueError(f"ObstacleConfig.side_quantile must be in (0, 0.5], got {self.side_quantile}")
        if (self.moving_k is not None and not self.moving_k > 0) or not self.moving_cue_k >= 0:
            raise ValueError(f"ObstacleConfig.moving_k must be > 0 or None and moving_cue_k >= 0, "
                             f"got {self.moving_k}, {self.moving_cue_k}")
        if self.min_front < 1 or self.min_sigma <= 0 or self.robust_k <= 0 or self.min_tracks < 1:
            raise ValueError("ObstacleConfig: min_front >= 1, min_sigma > 0, robust_k > 0, min_tracks >= 1")


@dataclass
class Obstacles:
    """The obstacles of one frame.

    Attributes:
        label: (M,) obstacle index per track (−1 = not a candidate).
        inv_ttc: (O,) obstacle η (1/s); ttc_s: (O,) 1/η (inf when not approaching).
        sigma: (O,) standard error of η.
        p_alarm: (O,) P(TTC < alarm TTC).
        n_tracks: (O,) members; cpa: (O, 3) weighted CPA of the front; front_track: (O,) index (into the
            M tracks) of the front member with the largest η.
        best: index of the most threatening obstacle with at least ``min_tracks`` tracks: the largest
            P(TTC < T), ties (P saturates at 0 and 1) to the larger η; −1 if none.
    """

    label: np.ndarray
    inv_ttc: np.ndarray
    ttc_s: np.ndarray
    sigma: np.ndarray
    p_alarm: np.ndarray
    n_tracks: np.ndarray
    cpa: np.ndarray
    front_track: np.ndarray
    best: int

    @property
    def n_obstacles(self) -> int:
        return len(self.inv_ttc)


def ego_velocity(
    t_s: np.ndarray, centres: np.ndarray, R_now: np.ndarray,
    accel: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity of the static world relative to the camera, in the current camera's axes, and its error.

    Args:
        t_s: (W,) window times (s, ≤ 0).
        centres: (W, 3) camera centres in the bundle adjustment's world frame.
        R_now: (3, 3) current camera-to-world rotation.
        accel: optional (q (3,), se (3,)) acceleration term in the current axes
            (``ttclab.ego_acceleration``): removed from the centres first, so v is the velocity now; its
            error is added to se.

    Returns:
        (v (3,), se (3,)): v = −R_nᵀ ċ with ċ the least-squares slope of the centres over time; se its
        standard error (NaN with fewer than 3 frames).
    """
    t = np.asarray(t_s, np.float64)
    c = np.asarray(centres, np.float64)
    R = np.asarray(R_now, np.float64)
    if accel is not None:
        c = c - (t * t)[:, None] * (R @ np.asarray(accel[0], np.float64))[None, :]
    dt = t - t.mean()
    sxx = float(np.sum(dt**2))
    if len(t) < 2 or sxx <= 0:
        return np.full(3, np.nan), np.full(3, np.nan)
    cd = dt @ (c - c.mean(axis=0)) / sxx
    resid = c - c.mean(axis=0) - np.outer(dt, cd)
    se = np.sqrt(np.sum(resid**2, axis=0) / (len(t) - 2) / sxx) if len(t) > 2 else np.full(3, np.nan)
    se = np.abs(R.T) @ se
    if accel is not None:
        se = np.sqrt(se**2 + (float(dt @ (t * t)) / sxx * np.asarray(accel[1], np.float64)) ** 2)
    return -R.T @ cd, se


def dense_candidates(
    depth_m: np.ndarray,
    uv: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray | None,
    depth_cap_m: float,
    plane,
    ground_conf,
    t_s: np.ndarray,
    centres: np.ndarray,
    R_now: np.ndarray,
    max_rel_error: float,
    movers: np.ndarray | None = None,
    link: tuple[float, float] = (0.3, 0.1),
    accel: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Static-world candidates from a grid of depth-map pixels, moving by the camera's ego-motion.

    Args:
        depth_m: (H, W) depth map; uv: (P, 2) grid pixels; K, dist: intrinsics.
        depth_cap_m: deeper pixels are left out.
        plane: the traversable ground plane (``ttclab.traversable``) or None; its points are left out.
        ground_conf: the ground rule's ``GroundConfig``.
        t_s, centres, R_now: window times, the bundle adjustment's camera centres and current rotation.
        max_rel_error: no candidates when the ego closing speed's standard error exceeds this fraction of
            it (of 0.2 m/s at rest): an undetermined translation would make every pixel an obstacle.
        movers: optional (K, 3) current positions of tracks found to move on their own
            (``ttclab.movers``): depth points closer to one than ``link[0] + link[1] · z`` are left out
            (they move with it, not with the ego-motion).
        accel: the camera's acceleration term (:func:`ego_velocity`): the ego velocity is that of now.

    Returns:
        (points (P', 3), ego velocity (3,), its standard error (3,)) or None.
    """
    from ttclab.geometry import lift_pixels
    from ttclab.traversable import is_ground

    v, se = ego_velocity(t_s, centres, R_now, accel)
    if not np.isfinite(v).all() or not np.isfinite(se).all():
        return None
    if se[2] > max_rel_error * max(abs(v[2]), 0.2):  # (a robot at rest: within 0.2 m/s · max_rel_error)
        return None
    d = depth_m[uv[:, 1].astype(np.int64), uv[:, 0].astype(np.int64)].astype(np.float64)
    ok = np.isfinite(d) & (d > 0) & (d <= depth_cap_m)
    pts = lift_pixels(uv[ok], d[ok], K, dist)
    if plane is not None and len(pts):
        pts = pts[~is_ground(pts, plane, ground_conf)]
    if movers is not None and len(movers) and len(pts):
        reach = link[0] + link[1] * pts[:, 2]
        near, _ = cKDTree(np.asarray(movers, np.float64)).query(pts, distance_upper_bound=float(reach.max()))
        pts = pts[~(near <= reach)]
    return pts, v, se


def inverse_ttc_from_depth(
    position: np.ndarray,
    velocity: np.ndarray,
    velocity_se: np.ndarray,
    t_span_s: np.ndarray,
    conf: ObstacleConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """η = −v_z / r_z per track and its standard error.

    Args:
        position: (M, 3) current relative positions r(t_n).
        velocity: (M, 3) relative velocities.
        velocity_se: (M, 3) least-squares standard errors (NaN = no residual left).
        t_span_s: (M,) time spanned by each track's samples (for the depth-noise model).
        conf: settings (``depth_rel_sigma``, ``min_sigma``).

    Returns:
        (η (M,), σ (M,)); NaN where the position or velocity is not finite.
    """
    if conf.depth_rel_sigma is None:
        raise ValueError(
            "ObstacleConfig.depth_rel_sigma is None (the depth back-end's error model): resolve it with "
            "PipelineConfig.with_depth_error_model() before deciding"
        )
    z, v_z, se_v_z = (np.asarray(a, np.float64)[:, 2] for a in (position, velocity, velocity_se))
    span = np.asarray(t_span_s, np.float64)
    return _inverse_ttc_from_depth(z, v_z, se_v_z, span, float(conf.depth_rel_sigma), float(conf.min_sigma))


@njit(cache=True, error_model="numpy")
def _inverse_ttc_from_depth(z, v_z, se_v_z, t_span_s, depth_rel_sigma, min_sigma):
    """:func:`inverse_ttc_from_depth` on the depth components (M,)."""
    eta, sigma = np.empty(len(z)), np.empty(len(z))
    for i in range(len(z)):
        e = -v_z[i] / z[i]
        # two samples at depth z, each with relative noise depth_rel_sigma: σ_v = √2 σ_z / Δt
        se = se_v_z[i]
        if not np.isfinite(se):
            se = np.sqrt(2.0) * depth_rel_sigma * z[i] / max(t_span_s[i], 1e-3)
        # the depth itself is uncertain too: η = −v_z / r_z scales with 1 / r_z
        s = np.hypot(se / z[i], e * depth_rel_sigma)
        if s < min_sigma:
            s = min_sigma
        ok = np.isfinite(e) and np.isfinite(s) and z[i] > 0
        eta[i], sigma[i] = (e, s) if ok else (np.nan, np.nan)
    return eta, sigma


def fuse_inverse_ttc(
    eta_a: np.ndarray, sigma_a: np.ndarray, eta_b: np.ndarray, sigma_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse-variance fusion of two estimates of η; where one is missing the other is kept."""
    return _fuse_inverse_ttc(*(np.asarray(a, np.float64) for a in (eta_a, sigma_a, eta_b, sigma_b)))


@njit(cache=True, error_model="numpy")
def _fuse_inverse_ttc(eta_a, sigma_a, eta_b, sigma_b):
    """:func:`fuse_inverse_ttc` on (M,) arrays."""
    eta, sigma = np.full(len(eta_a), np.nan), np.full(len(eta_a), np.nan)
    for i in range(len(eta_a)):
        a_ok = np.isfinite(eta_a[i]) and np.isfinite(sigma_a[i])
        b_ok = np.isfinite(eta_b[i]) and np.isfinite(sigma_b[i])
        wa = 1.0 / (sigma_a[i] * sigma_a[i]) if a_ok else 0.0
        wb = 1.0 / (sigma_b[i] * sigma_b[i]) if b_ok else 0.0
        w = wa + wb
        if w != 0:
            eta[i] = ((eta_a[i] * wa if a_ok else 0.0) + (eta_b[i] * wb if b_ok else 0.0)) / w
            sigma[i] = 1.0 / np.sqrt(w)
    return eta, sigma


def robust_mean(eta: np.ndarray, sigma: np.ndarray, common: float, robust_k: float) -> tuple[float, float]:
    """Huber-weighted inverse-variance mean of member estimates and its standard error.

    The error has a part common to all members (share ``common`` of the weighted mean variance) that
    averaging does not remove, and an independent part that it does; it is inflated when the members
    disagree more than their errors say (χ² / dof > 1).

    Returns:
        (mean, standard error); (NaN, NaN) without a finite member.
    """
    ok = np.isfinite(eta) & np.isfinite(sigma) & (sigma > 0)
    if not ok.any():
        return float("nan"), float("nan")
    e, s = eta[ok], sigma[ok]
    w = 1.0 / s**2
    est = float(np.sum(w * e) / np.sum(w))
    hw = w
    for _ in range(2):  # Huber re-weighting around the estimate
        r = np.abs(e - est) / s
        hw = w * np.minimum(1.0, robust_k / np.maximum(r, 1e-12))
        est = float(np.sum(hw * e) / np.sum(hw))
    n = len(e)
    var_mean = float(np.sum(hw * s**2) / np.sum(hw))  # weighted mean member variance
    var = common * var_mean + (1.0 - common) / float(np.sum(hw))
    if n > 1:
        chi2 = float(np.sum(np.minimum(((e - est) / s) ** 2, robust_k**2)))
        var *= max(1.0, chi2 / (n - 1))
    return est, float(np.sqrt(var))


def robust_means(
    eta: np.ndarray,
    sigma: np.ndarray,
    label: np.ndarray,
    n_groups: int,
    common: float | np.ndarray,
    robust_k: float,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`robust_mean` of every group at once (members labelled 0..n_groups−1; NaN members ignored);
    ``common`` is one share for all groups or (n_groups,) shares."""
    common = np.broadcast_to(np.asarray(common, np.float64), (n_groups,))
    return _robust_means(np.asarray(eta, np.float64), np.asarray(sigma, np.float64),
                         np.asarray(label, np.int64), int(n_groups), np.ascontiguousarray(common),
                         float(robust_k))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _robust_means(eta, sigma, label, n_groups, common, robust_k):
    """:func:`robust_means` with (n_groups,) ``common`` shares: per-group sums in member order."""
    n = 0
    for i in range(len(eta)):
        if np.isfinite(eta[i]) and np.isfinite(sigma[i]) and sigma[i] > 0:
            n += 1
    est = np.full(n_groups, np.nan)
    out = np.full(n_groups, np.nan)
    if n == 0:
        return est, out
    e, s, lab, w = np.empty(n), np.empty(n), np.empty(n, np.int64), np.empty(n)
    n = 0
    for i in range(len(eta)):
        if np.isfinite(eta[i]) and np.isfinite(sigma[i]) and sigma[i] > 0:
            e[n], s[n], lab[n] = eta[i], sigma[i], label[i]
            w[n] = 1.0 / (sigma[i] * sigma[i])
            n += 1
    num, den = np.zeros(n_groups), np.zeros(n_groups)
    for i in range(n):
        num[lab[i]] += w[i] * e[i]
        den[lab[i]] += w[i]
    est = num / den
    hw = w.copy()
    for _ in range(2):  # Huber re-weighting around each group's estimate
        num[:], den[:] = 0.0, 0.0
        for i in range(n):
            r = np.abs(e[i] - est[lab[i]]) / s[i]
            hw[i] = w[i] * min(1.0, robust_k / max(r, 1e-12))
            num[lab[i]] += hw[i] * e[i]
            den[lab[i]] += hw[i]
        est = num / den
    cnt = np.zeros(n_groups, np.int64)
    hsum, vsum, chi2 = np.zeros(n_groups), np.zeros(n_groups), np.zeros(n_groups)
    for i in range(n):
        g = lab[i]
        cnt[g] += 1
        hsum[g] += hw[i]
        vsum[g] += hw[i] * (s[i] * s[i])
        chi2[g] += min(((e[i] - est[g]) / s[i]) ** 2, robust_k**2)
    for g in range(n_groups):
        if cnt[g] == 0:
            est[g] = np.nan
            continue
        var = common[g] * (vsum[g] / hsum[g]) + (1.0 - common[g]) / hsum[g]
        inflate = max(1.0, chi2[g] / max(cnt[g] - 1, 1)) if cnt[g] > 1 else 1.0
        out[g] = np.sqrt(var * inflate)
    return est, out


def moving_bodies(
    label: np.ndarray,
    n_obs: int,
    eta_tracks: np.ndarray | None,
    sigma_tracks: np.ndarray | None,
    eta_expansion: np.ndarray,
    sigma_expansion: np.ndarray,
    eta_grid: np.ndarray,
    sigma_grid: np.ndarray,
    conf: ObstacleConfig,
) -> np.ndarray:
    """Obstacles whose tracks contradict the static world that their depth-grid members assume.

    A grid member's η comes from the ego-motion alone (a static point), so on a body that moves by
    itself (a pedestrian walking at a standing robot) hundreds of them outvote its few tracks. Two cues
    measure the body's own motion: its tracks' depth-based η from their own trajectories and their
    optical expansion, which uses no depth differencing at all. A body is moving when the two cues' inverse-
    variance fusion differs from the grid's robust mean by more than ``conf.moving_k`` standard errors and
    each cue alone by more than ``conf.moving_cue_k`` in the same direction (the cues and the grid each
    with at least ``max(min_front, min_tracks)`` finite members): one cue alone is not enough (real depth
    gives static outlier groups apparent speeds; the expansion of a small group is noisy).

    Args:
        label: (M + P,) obstacle per member (−1 = none): the M tracks first, then the P grid points.
        n_obs: number of obstacles.
        eta_tracks, sigma_tracks: (M,) the tracks' own depth-based η and its error (NaN = none); None:
            only the expansion cue's test (a necessary condition, cheaper than the tracks' own motion).
        eta_expansion, sigma_expansion: (M,) the tracks' expansion η and error (NaN = none).
        eta_grid, sigma_grid: (P,) the grid points' static-world η and error.
        conf: settings (``moving_k``, ``moving_cue_k``, ``depth_common``, ``expansion_common``,
            ``robust_k``).

    Returns:
        (n_obs,) bool; all False when ``conf.moving_k`` is None.
    """
    if conf.moving_k is None or n_obs == 0:
        return np.zeros(n_obs, bool)
    need = max(conf.min_front, conf.min_tracks)
    label = np.asarray(label, np.int64)
    M = len(eta_expansion)

    def cue(lab, e, s, common):
        use = (lab >= 0) & np.isfinite(e) & np.isfinite(s) & (s > 0)
        m, se = robust_means(e[use], s[use], lab[use], n_obs, common, conf.robust_k)
        n = np.bincount(lab[use], minlength=n_obs)
        return np.where(n >= need, m, np.nan), se

    e_x, s_x = cue(label[:M], eta_expansion, sigma_expansion, conf.expansion_common)
    e_s, s_s = cue(label[M:], eta_grid, sigma_grid, conf.depth_common)
    with np.errstate(invalid="ignore", divide="ignore"):
        d_x = e_x - e_s
        moving = np.abs(d_x) > conf.moving_cue_k * np.hypot(s_x, s_s)
        if eta_tracks is None:
            return moving
        e_t, s_t = cue(label[:M], eta_tracks, sigma_tracks, conf.depth_common)
        e_f, s_f = fuse_inverse_ttc(e_t, s_t, e_x, s_x)  # where a cue is missing, its own test fails below
        d_t, d_f = e_t - e_s, e_f - e_s
        return (moving & (np.sign(d_t) == np.sign(d_x))
                & (np.abs(d_f) > conf.moving_k * np.hypot(s_f, s_s))
                & (np.abs(d_t) > conf.moving_cue_k * np.hypot(s_t, s_s)))  # fmt: skip


@njit(cache=True, error_model="numpy")
def combine_cues(eta_d: float, sig_d: float, eta_e: float, sig_e: float) -> tuple[float, float]:
    """Inverse-variance fusion of the depth and the expansion estimate of one obstacle; when they disagree
    beyond their errors the fused error grows to cover half their difference (a conflict lowers the
    confidence instead of being averaged away)."""
    if not np.isfinite(eta_e) or not np.isfinite(sig_e):
        return eta_d, sig_d
    if not np.isfinite(eta_d) or not np.isfinite(sig_d):
        return eta_e, sig_e
    wd, we = 1.0 / sig_d**2, 1.0 / sig_e**2
    eta = (wd * eta_d + we * eta_e) / (wd + we)
    sig = 1.0 / np.sqrt(wd + we)
    gap = abs(eta_d - eta_e)
    if gap > 2.0 * np.hypot(sig_d, sig_e):
        sig = max(sig, 0.5 * gap)
    return eta, sig


def nearer_side_cpa(
    position: np.ndarray, eta: np.ndarray, sigma: np.ndarray, cpa: np.ndarray, tie_cpa_m: float,
    side_quantile: float = 0.2,
) -> np.ndarray | None:
    """The CPA of the part of an obstacle across the path that is nearest in time, or None when the obstacle
    does not lie across the path.

    The ground truth's primitive points away from the CPA of the minimum-TTC point. On a wide face
    approached head-on (a wall, a block filling the view) that point is at the image edge on the side the
    face is nearer (a tilt of a degree decides); on a trunk or a pedestrian ahead it is the front, near
    the middle. The members' mean CPA sits in the middle of a face, its side set by noise. Here the
    members' η is fitted as a quadratic in the bearing b = x/z (weighted least squares: η = −v_z / Z is
    linear in b on a plane, and peaks inside on a convex front); the fit's maximum over the members'
    bearings is the part nearest in time, and the CPA returned is the weighted mean of the
    ``side_quantile`` share of the members nearest to it in bearing. The decision passes the depth-based
    η (tracks and dense depth points): the expansion cue's per-group noise across a face is larger than a
    degree of tilt.

    Args:
        position: (n, 3) current positions of the obstacle's members (camera axes).
        eta: (n,) their inverse TTC (1/s); sigma: (n,) its standard errors.
        cpa: (n, 3) their closest points of approach.
        tie_cpa_m: the primitive's tie distance: the obstacle lies across the path when members' CPAs are
            beyond it on both sides (x < −tie and x > +tie).
        side_quantile: share of the members that form the CPA.

    Returns:
        (3,) CPA, or None (not across the path, fewer than 4 usable members, or a degenerate fit).
    """
    ok = np.isfinite(eta) & np.isfinite(sigma) & (sigma > 0) & np.isfinite(cpa).all(axis=1)
    ok &= np.isfinite(position).all(axis=1) & (position[:, 2] > 0)
    if ok.sum() < 4:
        return None
    p, e, c = position[ok], eta[ok], cpa[ok]
    if not ((c[:, 0] < -tie_cpa_m).any() and (c[:, 0] > tie_cpa_m).any()):
        return None
    sw = 1.0 / sigma[ok]
    b = p[:, 0] / p[:, 2]
    lo, hi = float(b.min()), float(b.max())
    if not hi > lo:
        return None
    u = (b - 0.5 * (lo + hi)) / (0.5 * (hi - lo))  # in [−1, 1]: a well-conditioned fit
    A = np.stack([np.ones_like(u), u, u * u], axis=1) * sw[:, None]
    coef, _, rank, _ = np.linalg.lstsq(A, e * sw, rcond=None)
    if rank < 3:
        return None
    c0, c1, c2 = coef
    cands = [-1.0, 1.0]
    if c2 < 0 and abs(c1) < -2.0 * c2:  # the vertex lies inside
        cands.append(-c1 / (2.0 * c2))
    u_best = max(cands, key=lambda x: c0 + c1 * x + c2 * x * x)
    k = max(3, int(np.ceil(side_quantile * len(u))))
    near = np.argsort(np.abs(u - u_best), kind="stable")[:k]
    w = np.square(sw[near])
    return np.sum(w[:, None] * c[near], axis=0) / np.sum(w)


def link_components(points: np.ndarray, link_m: float, link_rel: float) -> tuple[int, np.ndarray]:
    """Groups of 3D points linked when closer than ``link_m + link_rel · z`` (z the nearer one's depth).

    Every pair within the largest link distance along x is tested exactly (a sweep over the points sorted
    by x), and linked pairs are merged by union-find.

    Args:
        points: (n, 3) finite positions in camera axes (z = depth, m).

    Returns:
        (number of groups, (n,) labels 0..groups−1, numbered in the order of their first point).
    """
    p = np.ascontiguousarray(points, np.float64)
    if len(p) == 0:
        return 0, np.zeros(0, np.int64)
    reach = link_m + link_rel * float(p[:, 2].max())  # no pair links farther apart
    lab = _link_sweep(p, np.argsort(p[:, 0], kind="stable"), float(link_m), float(link_rel), reach)
    return int(lab.max()) + 1, lab


@njit(cache=True, error_model="numpy")
def _link_sweep(p, order, link_m, link_rel, reach):
    """:func:`link_components`' labels; ``order`` sorts the points by x."""
    n = len(p)
    parent = np.arange(n)
    for a in range(n):
        i = order[a]
        for b in range(a + 1, n):
            j = order[b]
            dx = p[j, 0] - p[i, 0]
            if dx > reach:
                break
            lim = link_m + link_rel * min(p[i, 2], p[j, 2])
            if lim < 0 or dx * dx + (p[j, 1] - p[i, 1]) ** 2 + (p[j, 2] - p[i, 2]) ** 2 > lim * lim:
                continue
            ri, rj = i, j
            while parent[ri] != ri:
                ri = parent[ri]
            while parent[rj] != rj:
                rj = parent[rj]
            # the smaller index becomes the root: a root is always its group's first point
            if ri < rj:
                parent[rj] = ri
            elif rj < ri:
                parent[ri] = rj
            parent[i], parent[j] = min(ri, rj), min(ri, rj)  # path shortening
    lab = np.empty(n, np.int64)
    k = 0
    for i in range(n):  # a root precedes its members
        r = i
        while parent[r] != r:
            r = parent[r]
        if r == i:
            lab[i] = k
            k += 1
        else:
            lab[i] = lab[r]
    return lab


def group_obstacles(
    position: np.ndarray,
    eta: np.ndarray,
    sigma: np.ndarray,
    cpa: np.ndarray,
    candidate: np.ndarray,
    alarm_ttc_s: float,
    conf: ObstacleConfig,
    eta_expansion: np.ndarray | None = None,
    sigma_expansion: np.ndarray | None = None,
) -> Obstacles:
    """Group candidate tracks into obstacles and estimate each obstacle's η, its error and P(TTC < T).

    Args:
        position: (M, 3) current positions; eta, sigma: (M,) per-track depth-based η and standard error.
        cpa: (M, 3) per-track closest points of approach.
        candidate: (M,) bool, tracks that may form obstacles (within the CPA limit, finite η).
        alarm_ttc_s: the alarm threshold T.
        conf: settings.
        eta_expansion, sigma_expansion: optional (M,) per-track optical-expansion η and error; the
            obstacle's expansion estimate is fused with its depth estimate (:func:`combine_cues`).

    Returns:
        ``Obstacles`` (empty arrays and best = −1 when there is no candidate).
    """
    M = len(position)
    has_x = eta_expansion is not None and sigma_expansion is not None
    ex = np.ascontiguousarray(eta_expansion if has_x else np.zeros(M), np.float64)
    sx = np.ascontiguousarray(sigma_expansion if has_x else np.zeros(M), np.float64)
    position = np.ascontiguousarray(position, np.float64)
    usable = candidate & np.isfinite(eta) & np.isfinite(sigma) & np.isfinite(position).all(axis=1)
    idx = np.flatnonzero(usable)
    p = position[idx]
    n_obs, comp = link_components(p, conf.link_m, conf.link_rel)
    by_z = np.argsort(p[:, 2], kind="stable")  # the fronts' order in depth (ties keep the track order)
    arrays = (np.ascontiguousarray(a, np.float64) for a in (eta, sigma, cpa))
    label, inv, sig, count, ocpa, front_track, z, best = _group_obstacles(
        M, idx, comp, n_obs, by_z, *arrays, float(alarm_ttc_s), float(conf.front_quantile),
        int(conf.min_front), float(conf.depth_common), float(conf.expansion_common), float(conf.robust_k),
        int(conf.min_tracks), has_x, ex, sx,
    )  # fmt: skip
    with np.errstate(divide="ignore"):
        ttc = np.where(inv > 0, 1.0 / inv, np.inf)
    p_alarm = ndtr(z)  # = 1 − Φ((1/T − η) / σ)
    return Obstacles(label, inv, ttc, sig, p_alarm, count, ocpa, front_track, int(best))


@njit(cache=True, error_model="numpy")
def _group_obstacles(M, idx, comp, n_obs, by_z, eta, sigma, cpa, alarm_ttc_s, front_quantile, min_front,
                     depth_common, expansion_common, robust_k, min_tracks, has_x, eta_x, sigma_x):
    """:func:`group_obstacles` up to P(TTC < T) on the usable tracks ``idx``, linked into ``n_obs``
    obstacles ``comp`` and sorted in depth by ``by_z``: (label (M,), η (O,), σ (O,), members (O,), front
    CPA (O, 3), front track (O,), z = (η − 1/T) / σ (O,), best obstacle or −1)."""
    label = np.full(M, -1, np.int64)
    n = len(idx)
    if n == 0:
        e, none = np.zeros(0), np.zeros(0, np.int64)
        return label, e, e.copy(), none, np.zeros((0, 3)), none.copy(), e.copy(), -1
    count = np.zeros(n_obs, np.int64)
    for a in range(n):
        label[idx[a]] = comp[a]
        count[comp[a]] += 1
    # the front of each obstacle: its nearest max(⌈q·n⌉, min_front) members (all when fewer); walking the
    # tracks in depth order ranks them within their obstacle (ties of depth keep the track order)
    front = np.zeros(n, np.bool_)
    seen = np.zeros(n_obs, np.int64)
    for r in range(n):
        a = by_z[r]
        g = comp[a]
        if seen[g] < max(np.ceil(front_quantile * count[g]), float(min(min_front, count[g]))):
            front[a] = True
        seen[g] += 1
    n_f = 0
    for a in range(n):
        n_f += front[a]
    f_pos, f_lab = np.empty(n_f, np.int64), np.empty(n_f, np.int64)
    e_f, s_f, c_f = np.empty(n_f), np.empty(n_f), np.empty((n_f, 3))
    m = 0
    for a in range(n):
        if front[a]:
            i = idx[a]
            f_pos[m], f_lab[m], e_f[m], s_f[m] = a, comp[a], eta[i], sigma[i]
            c_f[m] = cpa[i]
            m += 1
    inv, sig = _robust_means(e_f, s_f, f_lab, n_obs, np.full(n_obs, depth_common), robust_k)
    if has_x:
        ee, se = np.empty(n_f), np.empty(n_f)
        for m in range(n_f):
            ee[m], se[m] = eta_x[idx[f_pos[m]]], sigma_x[idx[f_pos[m]]]
        inv_x, sig_x = _robust_means(ee, se, f_lab, n_obs, np.full(n_obs, expansion_common), robust_k)
        for g in range(n_obs):
            inv[g], sig[g] = combine_cues(inv[g], sig[g], inv_x[g], sig_x[g])
    # the front's CPA weighted by 1 / σ², and its member with the largest η (ties: the first)
    wsum = np.zeros(n_obs)
    ocpa = np.zeros((n_obs, 3))
    front_track = np.full(n_obs, -1, np.int64)
    best_e = np.full(n_obs, -np.inf)
    for m in range(n_f):
        g = f_lab[m]
        w = 1.0 / s_f[m] ** 2
        wsum[g] += w
        for c in range(3):
            ocpa[g, c] += w * c_f[m, c]
        if front_track[g] < 0 or e_f[m] > best_e[g]:
            best_e[g], front_track[g] = e_f[m], idx[f_pos[m]]
    z = np.empty(n_obs)
    best, z_best, inv_best = -1, np.nan, np.nan
    for g in range(n_obs):
        for c in range(3):
            ocpa[g, c] /= wsum[g]
        z[g] = (inv[g] - 1.0 / alarm_ttc_s) / sig[g]
        # the most threatening: the largest z (P saturates at 0 and 1 in floating point), then η (NaN last)
        zg = z[g] if np.isfinite(z[g]) or np.isinf(z[g]) else -np.inf
        ig = inv[g] if not np.isnan(inv[g]) else -np.inf
        if count[g] >= min_tracks and (best < 0 or zg > z_best or (zg == z_best and ig > inv_best)):
            best, z_best, inv_best = g, zg, ig
    return label, inv, sig, count, ocpa, front_track, z, best
