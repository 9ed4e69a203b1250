"""Depth-independent TTC from optical expansion: the rate of change of the image scale of a rigid group.

A surface patch at depth Z that closes at speed v_c has an image size proportional to 1/Z, so the ratio of
its size now (frame n) to its size at an earlier frame k is

    s_k = size_n / size_k = Z_k / Z_n = 1 + η x_k,     x_k = t_n − t_k ≥ 0,   η = v_c / Z_n = 1 / TTC,

exactly linear in the elapsed time for a constant closing speed (Lee, "A theory of visual control of
braking based on information about time-to-collision", Perception 1976: τ = s / ṡ; Yang & Ramanan,
"Upgrading Optical Flow to 3D Scene Flow through Optical Expansion", CVPR 2020, for expansion as a TTC
cue). No depth is differenced, so depth noise does not enter: it complements the depth-based TTC.

Per track, the group is the track and its nearest neighbours in the current image at a similar depth (one
rigid surface). Camera rotation changes image positions without any approach, so every observation is
first de-rotated into the current camera's axes with the bundle adjustment's rotations (the infinite
homography R_nᵀ R_k), in undistorted normalised coordinates. Per frame k the scale is the least-squares
scale between the group's centred configurations (translation removed), and η is the slope of a line
through the origin of (x_k, s_k − 1). Its standard error combines the fit residuals with a keypoint-noise
model (``pixel_sigma``), so a group of few, close keypoints is trusted less.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ttclab.geometry import undistort_normalised

__all__ = ["ExpansionConfig", "ExpansionResult", "derotate_observations", "optical_expansion"]


@dataclass(frozen=True)
class ExpansionConfig:
    """Settings of the optical-expansion estimate.

    Attributes:
        neighbours: neighbours per group (nearest in the current image), besides the track itself.
        radius_frac: neighbours farther than this fraction of the image width are not in the group.
        max_depth_ratio: neighbours whose current depth differs by more than this fraction are on another
            surface (not the same rigid patch) and are left out.
        min_members: a group needs at least this many members (the track included) in a frame.
        min_spread_px: groups whose rms spread around their centroid is below this (pixels) are too small
            for a scale.
        pixel_sigma: keypoint position noise (pixels) of the noise model.
    """

    neighbours: int = 8
    radius_frac: float = 0.15
    max_depth_ratio: float = 0.25
    min_members: int = 4
    min_spread_px: float = 6.0
    pixel_sigma: float = 1.0

    def __post_init__(self) -> None:
        if self.neighbours < 2:
            raise ValueError(f"ExpansionConfig.neighbours must be >= 2, got {self.neighbours}")
        if not 0 < self.radius_frac <= 1:
            raise ValueError(f"ExpansionConfig.radius_frac must be in (0, 1], got {self.radius_frac}")
        if self.min_members < 3:
            raise ValueError(f"ExpansionConfig.min_members must be >= 3, got {self.min_members}")
        if self.pixel_sigma <= 0 or self.max_depth_ratio <= 0:
            raise ValueError("ExpansionConfig.pixel_sigma and max_depth_ratio must be > 0")


@dataclass
class ExpansionResult:
    """Per-track expansion estimate.

    Attributes:
        inv_ttc: (M,) η = 1 / TTC in 1/s (positive = approaching; NaN = no estimate).
        sigma: (M,) standard error of η (1/s).
        n_members: (M,) group size in the current frame (0 without an estimate).
    """

    inv_ttc: np.ndarray
    sigma: np.ndarray
    n_members: np.ndarray


def _derotated_planes(
    uv: np.ndarray, R: np.ndarray | None, K: np.ndarray, dist: np.ndarray | None
) -> np.ndarray:
    """:func:`derotate_observations` as coordinate planes (2, W, M), tracks contiguous (the group sums)."""
    uv = np.ascontiguousarray(uv, dtype=np.float64)
    A = np.ascontiguousarray(R[-1].T[None] @ R, np.float64) if R is not None else np.zeros((0, 3, 3))
    if dist is None or not np.any(np.asarray(dist)):
        return _derotate_pinhole(uv, A, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    flat = uv.reshape(-1, 2)
    ok = np.isfinite(flat).all(axis=1)
    xy = np.full_like(flat, np.nan)
    if ok.any():
        xy[ok] = undistort_normalised(flat[ok], K, dist)
    return _derotate_pinhole(xy.reshape(uv.shape), A, 1.0, 1.0, 0.0, 0.0)  # already normalised


@njit(cache=True, error_model="numpy")
def _derotate_pinhole(uv, A, fx, fy, cx, cy):
    """:func:`_derotated_planes` of pinhole pixels (M, W, 2) (NaN = missing); ``A`` (W, 3, 3) the rotations
    into the current camera's axes (none: (0, 3, 3), no de-rotation)."""
    M, W, _ = uv.shape
    out = np.full((2, W, M), np.nan)
    for w in range(W):
        for j in range(M):
            u, v = uv[j, w, 0], uv[j, w, 1]
            if not (np.isfinite(u) and np.isfinite(v)):
                continue
            x, y = (u - cx) / fx, (v - cy) / fy
            if len(A) == 0:
                out[0, w, j], out[1, w, j] = x, y
                continue
            # A (x, y, 1)ᵀ (this summation order reproduces the earlier einsum to the bit)
            rx = A[w, 0, 0] * x + A[w, 0, 2] + A[w, 0, 1] * y
            ry = A[w, 1, 0] * x + A[w, 1, 2] + A[w, 1, 1] * y
            rz = A[w, 2, 0] * x + A[w, 2, 2] + A[w, 2, 1] * y
            if rz > 1e-6:
                out[0, w, j], out[1, w, j] = rx / rz, ry / rz
    return out


def derotate_observations(
    uv: np.ndarray, R: np.ndarray | None, K: np.ndarray, dist: np.ndarray | None = None
) -> np.ndarray:
    """Window observations in undistorted normalised coordinates, de-rotated into the current camera.

    Args:
        uv: (M, W, 2) pixel observations (NaN where missing), frames oldest → newest.
        R: (W, 3, 3) camera-to-world rotations of the window frames (the bundle adjustment's), or None
            for no rotation compensation.
        K: (3, 3) intrinsics.
        dist: distortion coefficients or None.

    Returns:
        (M, W, 2) normalised coordinates of the rays R_nᵀ R_k K⁻¹[u v 1]ᵀ (NaN where missing or behind).
    """
    return np.ascontiguousarray(_derotated_planes(uv, R, K, dist).transpose(2, 1, 0))


def optical_expansion(
    uv: np.ndarray,
    t_s: np.ndarray,
    depth_now_m: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray | None,
    image_width: int,
    R: np.ndarray | None = None,
    conf: ExpansionConfig | None = None,
) -> ExpansionResult:
    """1 / TTC of every track from the optical expansion of its neighbourhood.

    Args:
        uv: (M, W, 2) window pixel observations (NaN = missing), last column = the current frame.
        t_s: (W,) frame times in seconds relative to the current frame (≤ 0).
        depth_now_m: (M,) current depth of each track (NaN = unknown: no depth test for that pair).
        K: (3, 3) intrinsics; dist: distortion coefficients or None.
        image_width: pixels (sets the neighbour radius).
        R: (W, 3, 3) window rotations for de-rotation (None: no compensation).
        conf: settings.

    Returns:
        ``ExpansionResult``; tracks without a usable group get NaN.
    """
    conf = conf or ExpansionConfig()
    uv = np.asarray(uv, dtype=np.float64)
    M, W, _ = uv.shape
    nan = np.full(M, np.nan)
    if M < conf.min_members or W < 2:
        return ExpansionResult(nan, nan.copy(), np.zeros(M, np.int64))
    f = float(K[0, 0])
    X = _derotated_planes(uv, R, K, dist)  # (2, W, M) normalised
    now = X[:, -1]  # (2, M)
    idx_now = np.flatnonzero(np.isfinite(now).all(axis=0))
    if len(idx_now) < conf.min_members:
        return ExpansionResult(nan, nan.copy(), np.zeros(M, np.int64))
    k = min(conf.neighbours + 1, len(idx_now))
    p_now = now[:, idx_now]  # (2, m)
    radius = conf.radius_frac * image_width / f
    pts = np.ascontiguousarray(p_now.T)
    nb, member = _neighbours_within(pts, np.argsort(pts[:, 0], kind="stable"), k, radius)
    nb = idx_now[nb]  # (m, k) track indices, first = the track itself
    _drop_other_surfaces(nb, member, np.ascontiguousarray(depth_now_m, np.float64), conf.max_depth_ratio)
    eta, se, ok, n_last = _group_expansion(
        X, nb, member, -np.asarray(t_s, dtype=np.float64), f, conf.min_members, conf.min_spread_px,
        conf.pixel_sigma,
    )  # fmt: skip
    inv_ttc, sigma, n_members = nan.copy(), nan.copy(), np.zeros(M, np.int64)
    rows = idx_now[ok]
    inv_ttc[rows] = eta[ok]
    sigma[rows] = se[ok]
    n_members[rows] = n_last[ok]
    return ExpansionResult(inv_ttc, sigma, n_members)


@njit(cache=True)
def _neighbours_within(p, order, k, radius):
    """The ``k`` nearest points of every point within ``radius`` (itself first), by a sweep along x.

    Args:
        p: (m, 2) points; order: (m,) indices that sort them by x; k: neighbours per point, itself
            included (k ≤ m); radius: search radius.

    Returns:
        (nb (m, k) indices sorted by distance, member (m, k) bool: a neighbour within the radius; slots
        without one hold index 0).
    """
    m = p.shape[0]
    xs, ys = p[order, 0], p[order, 1]  # in sweep order: the inner loop reads them sequentially
    nb = np.zeros((m, k), np.int64)
    member = np.zeros((m, k), np.bool_)
    best_d = np.empty(k)
    best_j = np.empty(k, np.int64)
    r2 = radius * radius
    for s in range(m):
        i = order[s]
        xi, yi = p[i, 0], p[i, 1]
        best_d[0], best_j[0] = -1.0, i  # the point itself leads, even among duplicates
        n = 1
        for step in (1, -1):  # sweep right, then left, while x alone can still be close enough
            t = s + step
            while 0 <= t < m:
                dx = xs[t] - xi
                bound = r2 if n < k else min(r2, best_d[k - 1])
                if dx * dx > bound:
                    break
                dy = ys[t] - yi
                d2 = dx * dx + dy * dy
                if d2 <= bound and (n < k or d2 < best_d[k - 1]):
                    j = order[t]
                    q = n if n < k else k - 1  # insertion into the sorted list of the best k
                    while q > 0 and best_d[q - 1] > d2:
                        if q < k:
                            best_d[q], best_j[q] = best_d[q - 1], best_j[q - 1]
                        q -= 1
                    best_d[q], best_j[q] = d2, j
                    n = min(n + 1, k)
                t += step
        for q in range(n):
            nb[i, q] = best_j[q]
            member[i, q] = True
    return nb, member


@njit(cache=True, error_model="numpy")
def _drop_other_surfaces(nb, member, depth_m, max_depth_ratio):
    """In place: neighbours whose current depth differs from the group's own track by more than
    ``max_depth_ratio`` of it are not members (an unknown depth is no test)."""
    m, k = nb.shape
    for r in range(m):
        d0 = depth_m[nb[r, 0]]
        for j in range(1, k):
            if member[r, j] and np.abs(depth_m[nb[r, j]] - d0) / d0 > max_depth_ratio:
                member[r, j] = False


@njit(cache=True)
def _group_expansion(X, nb, member, elapsed_s, f, min_members, min_spread_px, pixel_sigma):
    """Per group (row of ``nb``): the scale s_k of every earlier frame and the slope η of s_k − 1 over the
    elapsed time, with its standard error.

    Args:
        X: (2, W, M) de-rotated normalised observations (NaN = missing).
        nb: (m, k) track indices of each group, first = the group's own track (seen now).
        member: (m, k) bool, neighbours that belong to the group.
        elapsed_s: (W,) t_n − t_k ≥ 0.
        f: focal length (pixels); min_members, min_spread_px, pixel_sigma: :class:`ExpansionConfig`.

    Returns:
        (eta (m,), se (m,), ok (m,) bool, members now (m,)).
    """
    m, k = nb.shape
    W = X.shape[1]
    eta = np.full(m, np.nan)
    se = np.full(m, np.nan)
    ok = np.zeros(m, np.bool_)
    n_last = np.zeros(m, np.int64)
    s = np.empty(W)
    sxx = np.empty(W)
    use = np.zeros(W, np.bool_)
    for r in range(m):
        own = nb[r, 0]
        x0, y0 = X[0, W - 1, own], X[1, W - 1, own]
        for w in range(W):
            cnt = 0
            skx = sky = snx = sny = skk = snk = 0.0
            for j in range(k):
                if not member[r, j]:
                    continue
                t = nb[r, j]
                # positions relative to the track's current one (small numbers: the sums do not cancel)
                ax, ay = X[0, w, t] - x0, X[1, w, t] - y0
                bx, by = X[0, W - 1, t] - x0, X[1, W - 1, t] - y0
                if not (np.isfinite(ax) and np.isfinite(ay) and np.isfinite(bx) and np.isfinite(by)):
                    continue
                cnt += 1
                skx += ax
                sky += ay
                snx += bx
                sny += by
                skk += ax * ax + ay * ay
                snk += ax * bx + ay * by
            if w == W - 1:
                n_last[r] = cnt
            use[w] = False
            if cnt == 0 or w == W - 1:  # the current frame is the reference (s = 1, x = 0)
                continue
            # centred sums (same members at both ends): Σ a_k·a_k and Σ a_n·a_k
            sxx[w] = skk - (skx * skx + sky * sky) / cnt
            s[w] = (snk - (snx * skx + sny * sky) / cnt) / sxx[w] if sxx[w] != 0 else np.nan
            spread_px = np.sqrt(max(sxx[w], 0.0) / cnt) * f
            use[w] = cnt >= min_members and spread_px >= min_spread_px and np.isfinite(s[w])
        # the line through the origin of (elapsed, s − 1)
        sxx_t = sxy = 0.0
        n_use = 0
        for w in range(W):
            if use[w]:
                sxx_t += elapsed_s[w] ** 2
                sxy += elapsed_s[w] * (s[w] - 1.0)
                n_use += 1
        if n_use == 0 or not sxx_t > 0:
            continue
        e = sxy / sxx_t
        # per-frame scale noise of the model: both ends' positions, averaged over the members' spread
        model_var = rss = 0.0
        for w in range(W):
            if use[w]:
                sig_s = np.sqrt(2.0) * (pixel_sigma / f) / np.sqrt(sxx[w])
                model_var += elapsed_s[w] ** 2 * sig_s**2
                rss += (s[w] - 1.0 - e * elapsed_s[w]) ** 2
        model_se = np.sqrt(model_var) / sxx_t
        if n_use >= 3:
            resid_se = np.sqrt(rss / (n_use - 1) / sxx_t)
            err = resid_se if resid_se > model_se else model_se
            if np.isnan(resid_se) or np.isnan(model_se):
                err = np.nan
        else:
            err = model_se * 2.0
        if np.isfinite(e) and np.isfinite(err):
            eta[r], se[r], ok[r] = e, err, True
    return eta, se, ok, n_last
