"""Rigid movers that carry most of a window's tracks: the scaled bundle adjustment without them.

Why: the robust loop of ``ttclab.sba.solve_window`` drops tracks whose residual is large against the
median track's. When one independently moving object carries most of the window's tracks (a textured
pedestrian a few metres away, whose near points also have the largest inverse-depth² weights), the median
track is the mover's: the solution follows the mover, the static world's motion comes out wrong and the
mover's own approach is lost (it is lifted as if it were static).

A mover is compact in space: the inlier tracks' current 3D positions, linked when closer than
``link_m + link_rel · z`` (``ttclab.obstacles.link_components``), form groups. For the heaviest groups
(their share of the observation weights at least ``min_weight_share``), the window is solved again
without the group. The group is a mover when, without it, the remaining inlier tracks fit much better:
their median per-track residual under the new poses is below ``max_rest_ratio`` of their median residual
under the old ones (and above ``min_rest_residual`` there: a rest that fits exactly is not pulled).
Removing a part of a rigid static world leaves the rest's fit about as it was, so a static wall or the
ground is kept. Further rounds repeat the test (a mover split into several groups, a
second mover). The dropped tracks become the BA's outliers: the decision then follows their own motion
(``PipelineConfig.hybrid_lifting``), as for any other independently moving track.

The test needs depth noise below the mover's motion residual (a pedestrian walking at 1 m/s, 3 m away,
moves 5 % of its depth in a 5-frame window): it is run only for depth back-ends whose relative error
(``ttclab.depth.relative_error``) is at most ``max_depth_rel_error``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ttclab.obstacles import link_components
from ttclab.reprojection import path_roughness
from ttclab.sba import SBAConfig, SBAResult, _landmarks, _prepare, solve_window

__all__ = ["MoverConfig", "mover_tracks", "reject_movers", "track_residuals"]


@dataclass(frozen=True)
class MoverConfig:
    """Settings of the mover test (module docstring).

    Attributes:
        enabled: run the test after every solved window (off in the paper preset).
        max_depth_rel_error: ... when the depth back-end's relative error is at most this.
        link_m: two inlier tracks belong to one group when their current positions are closer than
            ``link_m + link_rel · z`` (z = the nearer one's depth, m).
        link_rel: depth-proportional part of the link distance.
        min_weight_share: only groups with at least this share of the inliers' observation weight are
            tested (a light group cannot pull the solution).
        candidates: the heaviest this many groups are tested per round.
        max_rest_ratio: a group is a mover when the rest's median residual without it is below this
            fraction of the rest's median residual with it.
        min_rest_tracks: the rest must keep at least this many tracks (and the SBA's ``min_tracks``).
        min_rest_residual: the rest's median residual (relative to depth, as the SBA's ``outlier_threshold``)
            must be at least this for the test to mean anything (noise-free data fits to round-off).
        rounds: at most this many groups are removed.
        max_rest_path_rms_m: the poses without the group must keep the camera on a plausible path: its
            centres within this RMS (m) of their straight line (``ttclab.reprojection.path_roughness``).
            Over a 5-frame window a walking robot deviates millimetres from a line; a rest too weak to fix
            the poses (a few far tracks once a near trunk, carrying most of the tracks, is taken out) fits
            itself better on a path that jumps by decimetres to metres, and that is no ego-motion.
    """

    enabled: bool = False
    max_depth_rel_error: float = 0.05
    link_m: float = 0.3
    link_rel: float = 0.1
    min_weight_share: float = 0.2
    candidates: int = 2
    max_rest_ratio: float = 0.6
    min_rest_tracks: int = 12
    min_rest_residual: float = 1e-4
    rounds: int = 2
    max_rest_path_rms_m: float | None = 0.05

    def __post_init__(self) -> None:
        if not (self.link_m > 0 and self.link_rel >= 0 and 0 <= self.min_weight_share <= 1):
            raise ValueError("MoverConfig: link_m > 0, link_rel >= 0 and min_weight_share in [0, 1]")
        if not 0 < self.max_rest_ratio < 1:
            raise ValueError(f"MoverConfig.max_rest_ratio must be in (0, 1), got {self.max_rest_ratio}")
        if self.candidates < 1 or self.rounds < 0 or self.min_rest_tracks < 1:
            raise ValueError("MoverConfig: candidates >= 1, rounds >= 0 and min_rest_tracks >= 1")
        if self.max_rest_path_rms_m is not None and not self.max_rest_path_rms_m > 0:
            raise ValueError(
                f"MoverConfig.max_rest_path_rms_m must be > 0 or None, got {self.max_rest_path_rms_m}"
            )
        if not self.max_depth_rel_error >= 0:
            raise ValueError(f"MoverConfig.max_depth_rel_error must be >= 0, got {self.max_depth_rel_error}")

    def applies(self, depth_rel_error: float | None) -> bool:
        """Whether the test runs for a depth back-end with this relative error (None: unknown, no)."""
        return self.enabled and depth_rel_error is not None and depth_rel_error <= self.max_depth_rel_error


def track_residuals(
    points_cam: np.ndarray, mask: np.ndarray, result: SBAResult, conf: SBAConfig
) -> np.ndarray:
    """(M,) per-track weighted RMS residual √(Σ_k w ‖s_k R_k q + t_k − p‖² / n_obs) under ``result``'s
    poses, each track's landmark re-fitted (the quantity the SBA's robust loop thresholds)."""
    points_cam, mask, w = _prepare(points_cam, mask, None, conf)
    return _residuals(np.where(mask[..., None], points_cam, 0.0).transpose(1, 0, 2), w.T, result)


def _residuals(qT: np.ndarray, wT: np.ndarray, result: SBAResult) -> np.ndarray:
    """:func:`track_residuals` from the frame-major points (W, M, 3) and weights (W, M)."""
    _, res_sq = _landmarks(qT, wT, result.s, result.R, result.t)
    nobs = (wT > 0).sum(axis=0)
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.sum(np.where(wT > 0, wT * res_sq, 0.0), axis=0) / np.maximum(nobs, 1))


def _plausible_path(centres: np.ndarray, max_rms_m: float | None) -> bool:
    """Whether a window's camera centres lie within ``max_rms_m`` RMS of their straight line (None: any)."""
    if max_rms_m is None:
        return True
    rough = path_roughness(centres)
    return bool(np.isfinite(rough) and rough <= max_rms_m**2)


def mover_tracks(result: SBAResult) -> np.ndarray:
    """Indices of the tracks :func:`reject_movers` removed from ``result`` (empty when none)."""
    found = [h["tracks"] for h in (result.history or []) if "tracks" in h]
    return np.concatenate(found).astype(np.int64) if found else np.zeros(0, np.int64)


def reject_movers(
    points_cam: np.ndarray, mask: np.ndarray, result: SBAResult, sba_conf: SBAConfig, conf: MoverConfig
) -> SBAResult:
    """The window's SBA solution without the rigid movers that pulled it (module docstring).

    Args:
        points_cam: (M, W, 3) the window's lifted points (camera axes, m).
        mask: (M, W) valid observations.
        result: ``solve_window``'s solution of that window (returned as it is when it has no estimate).
        sba_conf: the solver settings (the same as for ``result``).
        conf: the test's settings (``conf.enabled`` is the caller's to check, see ``MoverConfig.applies``).

    Returns:
        ``result``, or the solution without the groups found to move: their tracks are outliers, every
        landmark is re-fitted under the new poses (outliers included, for inspection), and ``history``
        gains one entry per removed group (``mover_tracks``: its size, ``rest_ratio``, ``tracks``: its
        track indices).
    """
    if not result.ok:
        return result
    points_cam = np.asarray(points_cam, np.float64)
    mask = np.asarray(mask, bool)
    _, _, w = _prepare(points_cam, mask, None, sba_conf)
    qT = np.where(mask[..., None], points_cam, 0.0).transpose(1, 0, 2)  # once: every residual below uses it
    best, history = result, list(result.history or [])
    for _ in range(conf.rounds):
        inl = np.asarray(best.inliers, bool)
        cur = points_cam[:, -1]
        here = np.flatnonzero(inl & mask[:, -1] & np.isfinite(cur).all(axis=1))
        if len(here) < 2:
            break
        n, lab = link_components(cur[here], conf.link_m, conf.link_rel)
        weight = np.bincount(lab, weights=w[here].sum(axis=1), minlength=n)
        share = weight / max(float(w[inl].sum()), 1e-300)
        rms_now = _residuals(qT, w.T, best)
        found = None
        for g in np.argsort(-share)[: conf.candidates]:
            rest = inl.copy()
            rest[here[lab == g]] = False
            too_few = rest.sum() < max(conf.min_rest_tracks, sba_conf.min_tracks)
            if share[g] < conf.min_weight_share or too_few:
                continue
            new = solve_window(points_cam, mask & rest[:, None], sba_conf)
            if not new.ok or not _plausible_path(new.t, conf.max_rest_path_rms_m):
                continue
            kept = rest & np.asarray(new.inliers, bool)
            if not kept.any():
                continue
            before = float(np.median(rms_now[kept]))
            if before < conf.min_rest_residual:
                continue  # the rest already fits (exact data): a ratio of round-off means nothing
            after = float(np.median(_residuals(qT, w.T, new)[kept]))
            ratio = after / max(before, 1e-300)
            if ratio < conf.max_rest_ratio and (found is None or ratio < found[0]):
                found = (ratio, here[lab == g], new, kept)
        if found is None:
            break
        ratio, members, new, kept = found
        history.append({"mover_tracks": len(members), "rest_ratio": ratio, "tracks": members})
        best = replace(new, inliers=kept, history=history)
    if best is result:
        return result
    # every track's landmark under the new poses; outliers = usable tracks that are not inliers
    p, _ = _landmarks(qT, w.T, best.s, best.R, best.t)
    usable = (w > 0).sum(axis=1) >= 2
    p[(w > 0).sum(axis=1) == 0] = np.nan
    return replace(best, landmarks=p, outliers=np.flatnonzero(usable & ~best.inliers), history=history)
