"""Tracks that survive close range: Lucas–Kanade continuation of keypoints the descriptors lost.

When the camera closes in on an obstacle its image grows by 10–20 % per frame; the detector no longer
re-finds the same corners and descriptor matching loses the obstacle's tracks exactly when they matter.
:func:`continue_tracks` (used by ``match_to_history`` with ``FeatureConfig.lk_continuation``) takes every
keypoint of frame n-1 that was tracked (matched to an earlier frame) but got no descriptor match in
frame n and

1. predicts its position in frame n from a local similarity transform (translation, scale, rotation):
   fitted to the current lag-1 matches around it when there are enough, else to the previous step's
   motion of the tracked keypoints around it (frame n-2 → n-1, extrapolated one frame: a constant
   rate of expansion), else its own previous motion;
2. refines the prediction with pyramidal LK (``cv2.calcOpticalFlowPyrLK`` with
   ``OPTFLOW_USE_INITIAL_FLOW``), then with a Gauss–Newton alignment at the predicted scale and
   rotation (:func:`refine_scaled`: translation-only LK is biased when the patch grows);
3. accepts it when tracking back to frame n-1 (the same two steps, inverse similarity) lands within
   ``lk_continuation_fb_px`` of the start (forward-backward check), the result stayed within one LK
   window of the prediction, and the patch around it in frame n-1 correlates with the patch around
   the result in frame n sampled at the predicted scale and rotation (NCC ≥
   ``lk_continuation_min_ncc``).

An accepted point becomes the match of an unmatched detected keypoint of frame n within
``lk_continuation_snap_px`` (moved to the LK position) or is appended to frame n's Features with the
descriptor, score and extra values of its frame n-1 keypoint.
"""

from __future__ import annotations

import cv2
import numpy as np

from ttclab.features.base import FeatureConfig, Features

__all__ = ["continue_tracks", "fit_local_similarity"]


def fit_local_similarity(
    src: np.ndarray,
    dst: np.ndarray,
    query: np.ndarray,
    k: int,
    radius_px: float,
    min_points: int = 3,
    inverse: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per query point, the least-squares similarity ``dst ≈ s R src + t`` of its nearest correspondences.

    Closed form (complex-number least squares) over the ``k`` nearest ``src`` points within
    ``radius_px``, refitted once without the correspondences whose residual exceeds
    ``max(2 px, 3 × median residual)`` (a stray mismatch).

    Args:
        src: (M, 2) positions in the earlier frame.
        dst: (M, 2) the same points in the later frame.
        query: (Q, 2) points of the earlier frame to map.
        k: neighbours per query.
        radius_px: neighbours farther than this are ignored.
        min_points: fewer usable neighbours = no fit.
        inverse: map the query points by the inverse of each fitted similarity (the neighbours are
            still those of the query among ``src``).

    Returns:
        ``mapped`` (Q, 2) the query points mapped (NaN without a fit), ``scale`` (Q,) and ``angle_rad``
        (Q,) of the applied similarities (NaN without a fit).
    """
    from scipy.spatial import cKDTree

    src = np.asarray(src, np.float64).reshape(-1, 2)
    dst = np.asarray(dst, np.float64).reshape(-1, 2)
    query = np.asarray(query, np.float64).reshape(-1, 2)
    q = len(query)
    mapped = np.full((q, 2), np.nan)
    scale = np.full(q, np.nan)
    angle = np.full(q, np.nan)
    if q == 0 or len(src) < min_points:
        return mapped, scale, angle
    k = min(int(k), len(src))
    dist, nb = cKDTree(src).query(query, k=k)
    dist, nb = dist.reshape(q, k), nb.reshape(q, k)
    with np.errstate(invalid="ignore", divide="ignore"):
        return _fit(src, dst, query, dist, nb, radius_px, min_points, inverse)


def _fit(src, dst, query, dist, nb, radius_px, min_points, inverse):
    q, k = nb.shape
    mapped = np.full((q, 2), np.nan)
    scale = np.full(q, np.nan)
    angle = np.full(q, np.nan)
    w = dist <= radius_px
    zs = src[nb, 0] + 1j * src[nb, 1]  # (Q, k)
    zd = dst[nb, 0] + 1j * dst[nb, 1]
    for _ in range(2):
        n = w.sum(axis=1)
        ok = n >= min_points
        wn = w / np.maximum(n, 1)[:, None]
        ms, md = (wn * zs).sum(axis=1), (wn * zd).sum(axis=1)
        cs, cd = zs - ms[:, None], zd - md[:, None]
        den = (wn * np.abs(cs) ** 2).sum(axis=1)
        a = (wn * np.conj(cs) * cd).sum(axis=1) / np.maximum(den, 1e-9)  # s · e^{iθ}
        ok &= den > 1e-9
        res = np.abs(cs * a[:, None] - cd)
        srt = np.sort(np.where(w, res, np.inf), axis=1)
        med = srt[np.arange(q), np.maximum(n - 1, 0) // 2]  # (lower) median of the used residuals
        w = w & (res <= np.maximum(2.0, 3.0 * np.where(np.isfinite(med), med, 0.0))[:, None])
    zq = query[:, 0] + 1j * query[:, 1]
    if inverse:
        a = 1.0 / np.where(np.abs(a) > 1e-9, a, np.nan)
        zm = ms + a * (zq - md)
    else:
        zm = md + a * (zq - ms)
    ok &= np.isfinite(zm)
    mapped[ok] = np.stack([zm.real, zm.imag], axis=1)[ok]
    scale[ok] = np.abs(a[ok])
    angle[ok] = np.angle(a[ok])
    return mapped, scale, angle


def _grid_offsets(scale: np.ndarray, angle: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """(Q, side²) float32 x and y offsets of a side × side pixel grid, scaled and rotated per point."""
    r = np.arange(side, dtype=np.float32) - np.float32((side - 1) / 2.0)
    gx, gy = np.meshgrid(r, r)
    gx, gy = gx.ravel()[None], gy.ravel()[None]
    c = (scale * np.cos(angle)).astype(np.float32)[:, None]
    s = (scale * np.sin(angle)).astype(np.float32)[:, None]
    return c * gx - s * gy, s * gx + c * gy


def _sample(gray: np.ndarray, centres: np.ndarray, ox: np.ndarray, oy: np.ndarray) -> np.ndarray:
    """(Q, K) float32 bilinear samples of ``gray`` at ``centres`` + the per-point offsets ``ox``, ``oy``."""
    mx = centres[:, :1].astype(np.float32) + ox
    my = centres[:, 1:].astype(np.float32) + oy
    return cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)


def _patches(gray: np.ndarray, centres: np.ndarray, scale: np.ndarray, angle: np.ndarray, side: int):
    """(Q, side²) float32 bilinear patches around ``centres``, the grid scaled and rotated per point."""
    return _sample(gray, centres, *_grid_offsets(scale, angle, side))


def refine_scaled(
    gray0: np.ndarray,
    gray1: np.ndarray,
    p0: np.ndarray,
    q: np.ndarray,
    scale: np.ndarray,
    angle: np.ndarray,
    side: int = 21,
    iters: int = 8,
) -> np.ndarray:
    """Sub-pixel position in frame 1 of frame 0's points, for a known local scale and rotation.

    Translation-only LK is biased when the patch grows between the frames (the window holds different
    content). Here frame 1 is resampled around the estimate ``q`` with the known similarity (so the patch
    looks like frame 0's), and Gauss–Newton on the translation aligns it with frame 0's patch (inverse
    compositional: the template gradients are computed once); the update, in frame-0 pixels, moves
    ``q`` by ``s R d``.

    Args:
        gray0, gray1: (H, W) uint8 frames.
        p0: (Q, 2) points in frame 0.
        q: (Q, 2) their current estimates in frame 1.
        scale, angle: (Q,) the local similarity frame 0 → frame 1 (``angle`` in radians).
        side: patch side (pixels of frame 0).
        iters: Gauss–Newton iterations.

    Returns:
        (Q, 2) float64 refined positions (the input estimate where the system is degenerate).
    """
    q = np.asarray(q, np.float64).copy()
    p0 = np.asarray(p0, np.float64)
    if len(q) == 0:
        return q
    ones, zeros = np.ones(len(q)), np.zeros(len(q))
    t = _patches(gray0, p0, ones, zeros, side + 2).reshape(-1, side + 2, side + 2)
    gx = 0.5 * (t[:, 1:-1, 2:] - t[:, 1:-1, :-2]).reshape(len(q), -1)
    gy = 0.5 * (t[:, 2:, 1:-1] - t[:, :-2, 1:-1]).reshape(len(q), -1)
    t = t[:, 1:-1, 1:-1].reshape(len(q), -1)
    h11, h12, h22 = (gx * gx).sum(1), (gx * gy).sum(1), (gy * gy).sum(1)
    det = h11 * h22 - h12 * h12
    good = det > 1e-6 * np.maximum(h11 + h22, 1e-12) ** 2
    scale = np.broadcast_to(np.asarray(scale, np.float64), (len(q),))
    angle = np.broadcast_to(np.asarray(angle, np.float64), (len(q),))
    c, sn = scale * np.cos(angle), scale * np.sin(angle)
    t_mean, t_std = t.mean(1, keepdims=True), t.std(1, keepdims=True)
    det = np.where(good, det, 1.0)
    act = np.flatnonzero(good)  # points still moving; a converged one (step < 0.01 px) is left alone
    ox, oy = _grid_offsets(scale, angle, side)  # fixed per point: only the centre moves
    for _ in range(int(iters)):
        if len(act) == 0:
            break
        i = _sample(gray1, q[act], ox[act], oy[act])
        # brightness/contrast normalised residual (the frames' gains may differ a little)
        gain = t_std[act] / np.maximum(i.std(1, keepdims=True), 1e-6)
        e = (i - i.mean(1, keepdims=True)) * gain + t_mean[act] - t[act]
        b1, b2 = (gx[act] * e).sum(1), (gy[act] * e).sum(1)
        dx = (h22[act] * b1 - h12[act] * b2) / det[act]
        dy = (h11[act] * b2 - h12[act] * b1) / det[act]
        # the patch content at offset +d in frame 0 sits at q: move the estimate by -s R d
        q[act, 0] -= c[act] * dx - sn[act] * dy
        q[act, 1] -= sn[act] * dx + c[act] * dy
        act = act[np.hypot(dx, dy) >= 0.01]
    return q


def _ncc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean(axis=1, keepdims=True)
    den = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
    return np.where(den > 1e-6, (a * b).sum(axis=1) / np.maximum(den, 1e-6), 0.0)


def continue_tracks(
    conf: FeatureConfig, prev: Features, current: Features, pairs: np.ndarray, claimed: np.ndarray
) -> np.ndarray:
    """Continue frame n-1's tracked-but-unmatched keypoints into frame n with LK (module docstring).

    Args:
        conf: the front-end's configuration (the ``lk_continuation_*`` options).
        prev: frame n-1's Features (with ``gray``, ``motion_px`` and ``lk_frames`` as set by
            ``match_to_history``).
        current: frame n's Features (with ``gray``); accepted points not snapped onto an existing
            keypoint are APPENDED to it in place (keypoints, descriptors, scores, extra).
        pairs: (M, 2) the lag-1 descriptor matches (index in prev, index in current), after LK refinement
            of the current keypoints.
        claimed: (len(current),) bool, current keypoints already matched at any lag (never snapped).

    Returns:
        (A, 2) int64 new lag-1 pairs (index in prev, index in current).
    """
    empty = np.zeros((0, 2), np.int64)
    if prev.gray is None or current.gray is None or prev.motion_px is None or len(prev) == 0:
        return empty
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    motion = np.asarray(prev.motion_px, np.float64)
    tracked = np.isfinite(motion).all(axis=1)
    if prev.lk_frames is not None:
        tracked &= np.asarray(prev.lk_frames) < conf.lk_continuation_max_frames
    lost = tracked.copy()
    lost[pairs[:, 0]] = False
    cand = np.flatnonzero(lost)
    if len(cand) == 0:
        return empty
    p0 = np.asarray(prev.keypoints, np.float64)[cand]
    k, rad = conf.lk_continuation_neighbours, conf.lk_continuation_radius_px
    # 1. prediction: current-step neighbours, else the previous step's local motion, else own motion
    kp_prev = np.asarray(prev.keypoints, np.float64)
    pred, scale, angle = fit_local_similarity(
        kp_prev[pairs[:, 0]], np.asarray(current.keypoints, np.float64)[pairs[:, 1]], p0, k, rad, 4
    )
    miss = ~np.isfinite(pred).all(axis=1)
    if miss.any():
        trk = np.flatnonzero(np.isfinite(motion).all(axis=1))
        before = kp_prev[trk] - motion[trk]  # their positions one frame earlier
        # the local map n-2 -> n-1 around the point, applied to it once more (constant expansion rate)
        pred[miss], scale[miss], angle[miss] = fit_local_similarity(
            kp_prev[trk], before, p0[miss], k, rad, 3, inverse=True
        )
        still = ~np.isfinite(pred).all(axis=1)
        pred[still] = p0[still] + motion[cand[still]]
        scale[still], angle[still] = 1.0, 0.0
    # 2. pyramidal LK from the prediction, 3. forward-backward check
    win = (int(conf.lk_continuation_window),) * 2
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    lv = int(conf.lk_continuation_levels)
    a0 = np.ascontiguousarray(p0.astype(np.float32).reshape(-1, 1, 2))
    q1, st1, _ = cv2.calcOpticalFlowPyrLK(
        prev.gray, current.gray, a0, pred.astype(np.float32).reshape(-1, 1, 2).copy(),
        winSize=win, maxLevel=lv, criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )  # fmt: skip
    q1 = q1.reshape(-1, 2).astype(np.float64)
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
    angle = np.where(np.isfinite(angle), angle, 0.0)
    lk_ok = (st1.reshape(-1) == 1) & np.isfinite(q1).all(axis=1)
    q1 = np.where(lk_ok[:, None], q1, pred)
    # translation-only LK is biased under zoom: align at the predicted scale and rotation
    q1 = refine_scaled(prev.gray, current.gray, p0, q1, scale, angle, win[0])
    b0, st0, _ = cv2.calcOpticalFlowPyrLK(
        current.gray, prev.gray, np.ascontiguousarray(q1.astype(np.float32).reshape(-1, 1, 2)),
        (q1 - (pred - p0)).astype(np.float32).reshape(-1, 1, 2), winSize=win, maxLevel=lv,
        criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )  # fmt: skip
    b0 = refine_scaled(current.gray, prev.gray, q1, b0.reshape(-1, 2), 1.0 / scale, -angle, win[0])
    fb = np.linalg.norm(b0 - p0, axis=1)
    w, h = current.image_size
    m = conf.lk_continuation_patch
    ok = lk_ok & (st0.reshape(-1) == 1) & np.isfinite(q1).all(axis=1)
    ok &= fb < conf.lk_continuation_fb_px
    ok &= np.linalg.norm(q1 - pred, axis=1) <= win[0]  # LK wandered off its prediction
    ok &= (q1[:, 0] >= m) & (q1[:, 0] < w - 1 - m) & (q1[:, 1] >= m) & (q1[:, 1] < h - 1 - m)
    # 4. photometric check at the predicted scale and rotation
    if ok.any():
        side = int(conf.lk_continuation_patch)
        pa = _patches(prev.gray, p0[ok], np.ones(int(ok.sum())), np.zeros(int(ok.sum())), side)
        pb = _patches(current.gray, q1[ok], scale[ok], angle[ok], side)
        sub = np.flatnonzero(ok)
        ok[sub[_ncc(pa, pb) < conf.lk_continuation_min_ncc]] = False
    src, q1 = cand[ok], q1[ok]
    if len(src) == 0:
        return empty
    # snap onto unclaimed detected keypoints nearby (nearest first, one-to-one), else append
    tgt = np.full(len(src), -1, np.int64)
    free = np.flatnonzero(~np.asarray(claimed, bool))
    if len(free) and conf.lk_continuation_snap_px > 0:
        from scipy.spatial import cKDTree

        d, j = cKDTree(np.asarray(current.keypoints, np.float64)[free]).query(q1, k=1)
        near = np.flatnonzero(d <= conf.lk_continuation_snap_px)
        near = near[np.argsort(d[near], kind="stable")]
        _, first = np.unique(j[near], return_index=True)
        near = near[first]
        tgt[near] = free[j[near]]
        current.keypoints[tgt[near]] = q1[near].astype(current.keypoints.dtype)
    add = np.flatnonzero(tgt < 0)
    if len(add):
        n0 = len(current)
        tgt[add] = n0 + np.arange(len(add))
        _append(current, prev, src[add], q1[add])
    return np.stack([src, tgt], axis=1).astype(np.int64)


def _append(current: Features, prev: Features, src: np.ndarray, xy: np.ndarray) -> None:
    """Append points at ``xy`` to ``current`` with the descriptors / scores / extras of ``prev[src]``."""
    current.keypoints = np.concatenate([current.keypoints, xy.astype(current.keypoints.dtype)])
    current.descriptors = np.concatenate(
        [current.descriptors, prev.descriptors[src].astype(current.descriptors.dtype)]
    )
    current.scores = np.concatenate([current.scores, prev.scores[src].astype(current.scores.dtype)])
    for key, v in current.extra.items():
        v = np.asarray(v)
        fill = (
            np.asarray(prev.extra[key])[src].astype(v.dtype)
            if key in prev.extra and len(prev.extra[key]) == len(prev)
            else np.zeros((len(src), *v.shape[1:]), v.dtype)
        )
        current.extra[key] = np.concatenate([v, fill])


def refine_matches_scaled(conf: FeatureConfig, prev: Features, current: Features, pairs: np.ndarray) -> None:
    """Move the matched current keypoints to their scale-aware sub-pixel positions (in place).

    Each lag-1 match gets the local similarity of the matches around it (:func:`fit_local_similarity`)
    and is aligned by :func:`refine_scaled`; a refinement farther than ``conf.lk_max_shift_px`` from the
    matched position (or without a fit) is dropped. Under zoom this removes the per-frame bias of
    translation-only LK, which otherwise accumulates along a track.
    """
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    if len(pairs) < 4 or prev.gray is None or current.gray is None:
        return
    src = np.asarray(prev.keypoints, np.float64)[pairs[:, 0]]
    dst = np.asarray(current.keypoints, np.float64)[pairs[:, 1]]
    pred, scale, angle = fit_local_similarity(
        src, dst, src, conf.lk_continuation_neighbours, conf.lk_continuation_radius_px, 4
    )
    win = int(conf.lk_continuation_window)
    reach = max(float(conf.lk_max_shift_px), 0.25 * win)
    ok = np.isfinite(pred).all(axis=1) & (np.linalg.norm(pred - dst, axis=1) <= reach)
    if not ok.any():
        return
    side = int(conf.lk_continuation_patch)
    q = refine_scaled(prev.gray, current.gray, src[ok], dst[ok], scale[ok], angle[ok], side)
    keep = np.isfinite(q).all(axis=1) & (np.linalg.norm(q - dst[ok], axis=1) <= reach)
    w, h = current.image_size
    keep &= (q[:, 0] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] >= 0) & (q[:, 1] <= h - 1)  # stays in the image
    idx = pairs[ok, 1][keep]
    current.keypoints[idx] = q[keep].astype(current.keypoints.dtype)
