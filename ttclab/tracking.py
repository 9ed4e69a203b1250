"""Track manager: keypoint track ids, 2D histories with per-observation depth, and the paper's track rules.

The manager is fed one frame at a time with keypoints, their depth and matches to the previous
``max_lag`` frames, and keeps, per track, a ring buffer of the last ``window`` observations (pixel,
depth, lifted point, timestamp). It applies the rules of the paper (docs/design.md) as configuration:

* a track is eligible for bundle adjustment (status ``IN_BA``) when it is observed in the current
  frame with valid depth, its history since (re-)initialisation spans at least ``window`` frames, and
  at least ``min_observations`` of the last ``window`` frames hold a valid observation of it
  (default: all of them, the paper's "tracked for five frames"; ``window - 1`` tolerates the one-frame
  dropout that a lag-2 match bridges);
* an observation with depth beyond ``depth_cap_m`` (or invalid depth) is kept in the 2D history but
  is not a valid 3D sample: it is excluded from the BA mask and the track is not eligible in that
  frame;
* when the lifted point jumps more than ``jump_m`` from the track's previous valid lifted point (in
  camera coordinates, as the paper does before any bundle adjustment), the track is re-initialised:
  its history is dropped (it keeps its id) and it must be seen ``window`` frames again.

Storage is array-based (no per-track Python objects): per-track arrays of shape (T, ...) plus a ring
buffer (T, window, ...) that is compacted once per frame when tracks die (a track dies when it has
not been seen for more than ``max_lag`` frames, because no later match can reach it).
"""

from __future__ import annotations

import collections
import warnings
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numba import njit

from .geometry import lift_pixels

__all__ = [
    "STATUS_COLOURS",
    "Status",
    "TrackFrame",
    "TrackManager",
    "TrackWindow",
    "TrackingConfig",
    "DEPTH_SAMPLE_MODES",
    "sample_depth",
    "status_colours_rgb",
]


class Status(IntEnum):
    """Per-frame status of a keypoint / track (the paper's keypoint colouring, plus two extras).

    The first five are set by the track manager, the rest by ``ttclab.decision.ttc_for_window``.
    ``INVALID_DEPTH`` (no finite positive depth at the pixel) and ``GROUND`` (excluded by the
    traversable-ground rule) are ttclab additions to the paper's list.
    """

    NEW = 0
    TOO_SHORT = 1
    BEYOND_DEPTH_CAP = 2
    REINITIALISED = 3
    IN_BA = 4
    BA_OUTLIER = 5
    NO_RISK = 6
    RECEDING = 7
    TTC_VALID = 8
    MIN_TTC = 9
    INVALID_DEPTH = 10
    GROUND = 11


#: Fixed colour per status (hex RGB) for plots, so every figure colours keypoints the same way.
STATUS_COLOURS: dict[Status, str] = {
    Status.NEW: "#9e9e9e",  # grey
    Status.TOO_SHORT: "#f5f5f5",  # white
    Status.BEYOND_DEPTH_CAP: "#4a148c",  # dark purple
    Status.REINITIALISED: "#ff9800",  # orange
    Status.IN_BA: "#03a9f4",  # light blue
    Status.BA_OUTLIER: "#e91e63",  # pink
    Status.NO_RISK: "#4caf50",  # green
    Status.RECEDING: "#1a237e",  # navy
    Status.TTC_VALID: "#ffeb3b",  # yellow
    Status.MIN_TTC: "#f44336",  # red
    Status.INVALID_DEPTH: "#000000",  # black
    Status.GROUND: "#795548",  # brown
}


def status_colours_rgb(status: np.ndarray) -> np.ndarray:
    """Map an array of statuses to (N, 3) uint8 RGB colours from ``STATUS_COLOURS``."""
    table = np.zeros((max(Status) + 1, 3), dtype=np.uint8)
    for s, hexcol in STATUS_COLOURS.items():
        table[int(s)] = [int(hexcol[i : i + 2], 16) for i in (1, 3, 5)]
    return table[np.asarray(status, dtype=np.int64).reshape(-1)]


@dataclass(frozen=True)
class TrackingConfig:
    """Track-manager rules (docs/design.md; the paper's values are the defaults).

    Attributes:
        window: number of frames in the sliding window (paper: 5); also the minimum track length.
        depth_cap_m: observations with depth beyond this are not valid 3D samples (paper: 20 m).
        jump_m: a lifted point moving more than this from the track's previous valid lifted point
            re-initialises the track (paper: 2 m).
        max_lag: matches are accepted up to this many frames back (2 bridges a one-frame dropout);
            a track unseen for more than ``max_lag`` frames is closed.
        min_observations: valid observations needed in the last ``window`` frames to be eligible for
            BA; ``None`` means ``window`` (seen in all of them, the paper's rule).
        min_age: frames since (re-)initialisation a track needs to be eligible; ``None`` means ``window``.
            Smaller values let the young tracks of a near obstacle — which break under its fast image
            scale change — into the decision with the samples they have (at least ``min_observations``).
    """

    window: int = 5
    depth_cap_m: float = 20.0
    jump_m: float = 2.0
    max_lag: int = 2
    min_observations: int | None = None
    min_age: int | None = None

    def __post_init__(self) -> None:
        if self.window < 2:  # a velocity needs two observations
            raise ValueError(f"TrackingConfig.window: expected an integer >= 2, got {self.window!r}")
        for name in ("depth_cap_m", "jump_m"):
            v = getattr(self, name)
            if not v > 0:  # also catches NaN
                raise ValueError(f"TrackingConfig.{name}: expected a number > 0, got {v!r}")
        if self.max_lag < 1:
            raise ValueError(f"TrackingConfig.max_lag must be >= 1, got {self.max_lag}")
        if self.min_observations is not None and not 1 <= self.min_observations <= self.window:
            raise ValueError(
                f"TrackingConfig.min_observations must be in [1, window={self.window}], "
                f"got {self.min_observations}"
            )
        if self.min_age is not None and not 2 <= self.min_age <= self.window:
            raise ValueError(f"TrackingConfig.min_age must be in [2, {self.window}], got {self.min_age}")

    @property
    def required_observations(self) -> int:
        return self.window if self.min_observations is None else self.min_observations


@dataclass
class TrackFrame:
    """Result of one ``TrackManager.update``: per current keypoint its track id and status.

    Attributes:
        ts_us: frame timestamp (µs).
        frame_index: running index of the frame in this manager (0-based).
        track_ids: (N,) int64 track id of every current keypoint.
        status: (N,) int8 ``Status`` values (NEW, TOO_SHORT, BEYOND_DEPTH_CAP, INVALID_DEPTH,
            REINITIALISED or IN_BA).
        in_ba: (N,) bool, keypoints whose track is eligible for the window.
    """

    ts_us: int
    frame_index: int
    track_ids: np.ndarray
    status: np.ndarray
    in_ba: np.ndarray


@dataclass
class TrackWindow:
    """The BA window of the current frame: eligible tracks over the last ``W`` frames.

    Frames are ordered oldest → newest; the last column is the current frame. ``W`` is the
    configured window, or fewer at the start of a sequence.

    Attributes:
        ts_us: (W,) int64 frame timestamps.
        track_ids: (M,) int64 ids of the eligible tracks.
        uv: (M, W, 2) pixel observations (NaN where not observed).
        depth_m: (M, W) depth per observation (NaN where not observed).
        points_cam: (M, W, 3) lifted points q = d K⁻¹[u v 1]ᵀ in each frame's camera (NaN where invalid).
        mask: (M, W) bool, valid 3D observations (observed, depth valid and within the cap).
        other_track_ids: (P,) ids of the current frame's tracks that are not eligible.
        other_status: (P,) their statuses (TOO_SHORT, NEW, REINITIALISED, BEYOND_DEPTH_CAP, ...).
        depth_offset_s: (W,) depth time of what moves on its own minus the frame time (s), or None (the same).
    """

    ts_us: np.ndarray
    track_ids: np.ndarray
    uv: np.ndarray
    depth_m: np.ndarray
    points_cam: np.ndarray
    mask: np.ndarray
    other_track_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    other_status: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    depth_offset_s: np.ndarray | None = None

    @property
    def n_tracks(self) -> int:
        return len(self.track_ids)

    @property
    def n_frames(self) -> int:
        return len(self.ts_us)

    @property
    def t_s(self) -> np.ndarray:
        """(W,) timestamps in seconds relative to the current frame (≤ 0)."""
        return (self.ts_us - self.ts_us[-1]).astype(np.float64) * 1e-6


class TrackManager:
    """Keeps keypoint tracks over a video (see the module docstring for the rules).

    Example:
        >>> tm = TrackManager(TrackingConfig())
        >>> frame = tm.update(ts_us, uv, depth_m, {1: pairs_prev_cur}, K)
        >>> win = tm.window()          # eligible tracks for the scaled bundle adjustment
    """

    def __init__(self, conf: TrackingConfig | None = None):
        self.conf = conf or TrackingConfig()
        self.reset()

    def reset(self) -> None:
        """Forget every track (e.g. at a sequence boundary)."""
        W = self.conf.window
        self._n = 0  # index of the next frame
        self._next_id = 0
        self._ids = np.zeros(0, np.int64)  # sorted: compaction keeps order, new ids are larger
        self._start = np.zeros(0, np.int64)  # frame of (re-)initialisation
        self._last_seen = np.zeros(0, np.int64)
        self._last_valid_frame = np.zeros(0, np.int64)
        self._last_valid_pt = np.zeros((0, 3))
        self._eligible = np.zeros(0, bool)
        self._status = np.zeros(0, np.int8)  # status in the frame where last seen
        self._uv = np.zeros((0, W, 2))
        self._depth = np.zeros((0, W))
        self._pts = np.zeros((0, W, 3))
        self._obs = np.zeros((0, W), bool)
        self._valid = np.zeros((0, W), bool)
        self._capacity = 0  # rows of the buffers behind the per-track arrays (they are views of them)
        self._buffers: dict[str, np.ndarray] = {}
        self._ring_ts = np.zeros(W, np.int64)
        self._kp_tracks: collections.deque[np.ndarray] = collections.deque(maxlen=self.conf.max_lag)
        self._last_ts: int | None = None

    _ARRAYS = (
        "_ids", "_start", "_last_seen", "_last_valid_frame", "_last_valid_pt", "_eligible", "_status",
        "_uv", "_depth", "_pts", "_obs", "_valid", "_ring_ts",
    )  # fmt: skip

    def state_dict(self) -> dict:
        """The manager's whole state as plain data (checkpoints: no pickle).

        Returns:
            ``{"scalars": {"n_frames", "next_id", "last_ts_us" (None before the first frame), "window",
            "max_lag", "n_kp_tracks"}, "arrays": {name: ndarray}}``: the per-track arrays (T, ...), the ring
            buffer's timestamps (window,) and the track ids of the last ``max_lag`` frames' keypoints
            (``kp_tracks_<k>``, oldest first). JSON-ready scalars, ``np.savez``-ready arrays.
        """
        arrays = {name[1:]: np.array(getattr(self, name)) for name in self._ARRAYS}
        for k, a in enumerate(self._kp_tracks):
            arrays[f"kp_tracks_{k}"] = np.array(a)
        scalars = {
            "n_frames": int(self._n),
            "next_id": int(self._next_id),
            "last_ts_us": None if self._last_ts is None else int(self._last_ts),
            "window": int(self.conf.window),
            "max_lag": int(self.conf.max_lag),
            "n_kp_tracks": len(self._kp_tracks),
        }
        return {"scalars": scalars, "arrays": arrays}

    @classmethod
    def from_state_dict(cls, state: dict, conf: TrackingConfig | None = None) -> TrackManager:
        """Inverse of :meth:`state_dict` (``conf`` must have the window and max_lag it was saved with).

        Raises:
            ValueError: the state does not fit ``conf`` or misses an array (names the key).
        """
        tm = cls(conf)
        sc, arrays = state["scalars"], state["arrays"]
        if int(sc["window"]) != tm.conf.window or int(sc["max_lag"]) != tm.conf.max_lag:
            raise ValueError(
                f"TrackManager.from_state_dict: state of window={sc['window']}, max_lag={sc['max_lag']} "
                f"does not fit TrackingConfig window={tm.conf.window}, max_lag={tm.conf.max_lag}"
            )
        for name in cls._ARRAYS:
            if name[1:] not in arrays:
                raise ValueError(f"TrackManager.from_state_dict: missing array {name[1:]!r}")
            setattr(tm, name, np.array(arrays[name[1:]]))
        n_t = len(tm._ids)
        lengths_differ = any(len(getattr(tm, name)) != n_t for name in cls._ARRAYS[:-1])
        if lengths_differ or len(tm._ring_ts) != tm.conf.window:
            raise ValueError("TrackManager.from_state_dict: per-track arrays of different lengths")
        for k in range(int(sc["n_kp_tracks"])):
            tm._kp_tracks.append(np.array(arrays[f"kp_tracks_{k}"]))
        tm._n = int(sc["n_frames"])
        tm._next_id = int(sc["next_id"])
        tm._last_ts = None if sc["last_ts_us"] is None else int(sc["last_ts_us"])
        return tm

    @property
    def n_frames(self) -> int:
        """Frames fed so far."""
        return self._n

    @property
    def n_tracks(self) -> int:
        """Tracks still open: a match from the next frame (lag ≤ ``max_lag``) can still continue them."""
        return int(np.sum(self._last_seen >= self._n - self.conf.max_lag))

    # ------------------------------------------------------------------ update
    def update(
        self,
        ts_us: int,
        uv: np.ndarray,
        depth_m: np.ndarray,
        matches: dict[int, np.ndarray] | None,
        K: np.ndarray,
        dist: np.ndarray | None = None,
    ) -> TrackFrame:
        """Add one frame.

        Args:
            ts_us: frame timestamp in µs (strictly increasing).
            uv: (N, 2) keypoint pixel coordinates (distorted if ``dist`` is given).
            depth_m: (N,) z-depth at the keypoints (NaN / ≤ 0 = invalid).
            matches: ``{lag: (M, 2) int}`` pairs (index into the keypoints of frame n−lag, index into
                the current keypoints); lag 1 = previous frame. Lag-1 matches win over lag-2 ones; a
                lag-``L`` match only continues a track not seen since frame n−L. A keypoint or track
                claimed twice keeps its first pair.
            K: (3, 3) intrinsics.
            dist: optional distortion coefficients (pixels are undistorted before lifting).

        Returns:
            ``TrackFrame`` with per-keypoint track ids and statuses.
        """
        conf = self.conf
        W = conf.window
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        depth_m = np.asarray(depth_m, dtype=np.float64).reshape(-1)
        N = len(uv)
        if len(depth_m) != N:
            raise ValueError(f"TrackManager.update: {N} keypoints but {len(depth_m)} depths")
        ts_us = int(ts_us)
        if self._last_ts is not None and ts_us <= self._last_ts:
            raise ValueError(
                f"TrackManager.update: timestamps must increase ({ts_us} µs after {self._last_ts} µs)"
            )
        n = self._n
        col = n % W

        # --- 1. match current keypoints to open tracks
        assigned = np.full(N, -1, np.int64)
        slot_of = np.full(N, -1, np.int64)  # the matched tracks' rows
        taken = np.zeros(len(self._ids), np.bool_)  # rows claimed by an earlier pair
        for lag in sorted((matches or {}).keys()):
            pairs = np.asarray(matches[lag], dtype=np.int64).reshape(-1, 2)
            if not 1 <= lag <= conf.max_lag:
                raise ValueError(f"TrackManager.update: match lag {lag} outside 1..max_lag={conf.max_lag}")
            if len(pairs) == 0 or lag > len(self._kp_tracks):
                continue
            prev_kp = self._kp_tracks[-lag]
            if pairs[:, 0].min() < 0 or pairs[:, 0].max() >= len(prev_kp):
                raise ValueError(
                    f"TrackManager.update: lag-{lag} match indexes keypoint {pairs[:, 0].max()} of frame "
                    f"n-{lag}, which has {len(prev_kp)} keypoints"
                )
            if pairs[:, 1].min() < 0 or pairs[:, 1].max() >= N:
                raise ValueError(
                    f"TrackManager.update: lag-{lag} match indexes current keypoint {pairs[:, 1].max()}, "
                    f"but only {N} were given"
                )
            # lag 1 first; only tracks last seen exactly at n-lag (a later sighting: it went elsewhere)
            _claim_matches(prev_kp[pairs[:, 0]], pairs[:, 1], self._ids, self._last_seen, n - lag, assigned,
                           slot_of, taken)  # fmt: skip

        # --- 2. close tracks that no match can reach any more (lazily: compaction copies every array, so
        # it runs once dead tracks are a large share; dead ones can neither match nor be eligible)
        keep = self._last_seen >= n - conf.max_lag
        n_dead = len(keep) - int(keep.sum())
        compacted = bool(n_dead and n_dead >= max(256, len(keep) // 2))
        if compacted:
            self._compact(keep)
        self._obs[:, col] = False
        self._valid[:, col] = False
        self._uv[:, col] = np.nan
        self._depth[:, col] = np.nan
        self._pts[:, col] = np.nan

        # --- 3. open new tracks for unmatched keypoints
        is_new = assigned < 0
        n_new = int(is_new.sum())
        size = len(self._ids)
        if n_new:
            assigned[is_new] = self._next_id + np.arange(n_new)
            self._next_id += n_new
            self._append(n_new, n)
        if compacted:
            slot = np.searchsorted(self._ids, assigned)
        else:  # rows found by the matching; new tracks' ids ascend at the end
            slot = slot_of
            slot[is_new] = size + np.arange(n_new)

        # --- 4. lift, depth rules, jump rule
        pts = lift_pixels(uv, np.where(np.isfinite(depth_m), depth_m, np.nan), K, dist)
        finite = np.isfinite(depth_m) & (depth_m > 0)
        within = finite & (depth_m <= conf.depth_cap_m)
        has_prev = ~is_new & (self._last_valid_frame[slot] >= self._start[slot])
        jump = np.zeros(N, bool)
        if has_prev.any():
            d = np.linalg.norm(pts - self._last_valid_pt[slot], axis=1)
            jump = has_prev & within & (d > conf.jump_m)
        if jump.any():
            js = slot[jump]
            self._start[js] = n
            self._obs[js] = False
            self._valid[js] = False
            self._uv[js] = np.nan
            self._depth[js] = np.nan
            self._pts[js] = np.nan

        # --- 5. write the observations
        self._uv[slot, col] = uv
        self._depth[slot, col] = depth_m
        self._pts[slot, col] = np.where(within[:, None], pts, np.nan)
        self._obs[slot, col] = True
        self._valid[slot, col] = within
        self._last_seen[slot] = n
        vs = slot[within]
        self._last_valid_pt[vs] = pts[within]
        self._last_valid_frame[vs] = n
        self._ring_ts[col] = ts_us

        # --- 6. eligibility and status
        age = n - self._start[slot] + 1
        n_valid = self._valid[slot].sum(axis=1)
        min_age = W if conf.min_age is None else conf.min_age
        eligible = within & (age >= min_age) & (n_valid >= conf.required_observations)
        status = np.full(N, Status.TOO_SHORT, np.int8)
        status[is_new] = Status.NEW
        status[eligible] = Status.IN_BA
        status[jump] = Status.REINITIALISED
        status[finite & ~within] = Status.BEYOND_DEPTH_CAP
        status[~finite] = Status.INVALID_DEPTH
        self._eligible[:] = False
        self._eligible[slot] = eligible
        self._status[slot] = status

        self._kp_tracks.append(assigned.copy())
        self._last_ts = ts_us
        self._n += 1
        return TrackFrame(ts_us=ts_us, frame_index=n, track_ids=assigned, status=status, in_ba=eligible)

    _TRACK_ARRAYS = (
        "_ids", "_start", "_last_seen", "_last_valid_frame", "_last_valid_pt", "_eligible", "_status",
        "_uv", "_depth", "_pts", "_obs", "_valid",
    )  # fmt: skip

    def _compact(self, keep: np.ndarray) -> None:
        for name in self._TRACK_ARRAYS:
            self._buffers[name] = getattr(self, name)[keep]  # fresh arrays without spare rows
            setattr(self, name, self._buffers[name])
        self._capacity = len(self._ids)

    def _append(self, k: int, n: int) -> None:
        """k new tracks (ids ``_next_id − k`` …) opened at frame n. The arrays are views of buffers that grow
        by doubling, so opening tracks does not copy every open track each frame."""
        size = len(self._ids)
        need = size + k
        if need > self._capacity:
            cap = max(2 * need, 1024)
            for name in self._TRACK_ARRAYS:
                old = getattr(self, name)
                buf = np.empty((cap, *old.shape[1:]), old.dtype)
                buf[:size] = old
                self._buffers[name] = buf
            self._capacity = cap
        for name in self._TRACK_ARRAYS:
            setattr(self, name, self._buffers[name][:need])
        new = slice(size, need)
        self._ids[new] = self._next_id - k + np.arange(k)
        self._start[new] = n
        self._last_seen[new] = n
        self._last_valid_frame[new] = -1
        self._last_valid_pt[new] = np.nan
        self._eligible[new] = False
        self._status[new] = Status.NEW
        self._uv[new] = np.nan
        self._depth[new] = np.nan
        self._pts[new] = np.nan
        self._obs[new] = False
        self._valid[new] = False

    # ------------------------------------------------------------------ window
    def window(self) -> TrackWindow:
        """The current frame's BA window: eligible tracks, frames oldest → newest.

        Raises:
            RuntimeError: before the first ``update``.
        """
        if self._n == 0:
            raise RuntimeError("TrackManager.window: no frame has been added yet")
        W = self.conf.window
        last = self._n - 1
        frames = np.arange(max(0, last - W + 1), last + 1)
        cols = frames % W
        el = self._eligible
        cur = self._last_seen == last
        other = cur & ~el
        return TrackWindow(
            ts_us=self._ring_ts[cols].copy(),
            track_ids=self._ids[el].copy(),
            uv=self._uv[el][:, cols],
            depth_m=self._depth[el][:, cols],
            points_cam=self._pts[el][:, cols],
            mask=self._valid[el][:, cols],
            other_track_ids=self._ids[other].copy(),
            other_status=self._status[other].copy(),
        )


@njit(cache=True)
def _claim_matches(tid, cur, ids, last_seen, seen_at, assigned, slot_of, taken):
    """In place: one lag's pairs (track ``tid``, keypoint ``cur``) continue tracks last seen at ``seen_at``,
    not yet claimed; each keypoint keeps its first such pair, then each track its first remaining one."""
    P, T = len(tid), len(ids)
    row = np.searchsorted(ids, tid)
    first, cur_taken = np.zeros(P, np.bool_), np.zeros(len(assigned), np.bool_)
    for p in range(P):
        r, c = row[p], cur[p]
        if r < T and ids[r] == tid[p] and last_seen[r] == seen_at and assigned[c] == -1 and not taken[r]:
            if not cur_taken[c]:
                cur_taken[c] = first[p] = True
    for p in range(P):
        r = row[p]
        if first[p] and not taken[r]:
            taken[r] = True
            assigned[cur[p]] = tid[p]
            slot_of[cur[p]] = r


#: modes of :func:`sample_depth`
DEPTH_SAMPLE_MODES = ("nearest", "median3", "edge-aware")


def sample_depth(
    depth_m: np.ndarray,
    uv: np.ndarray,
    mode: str = "nearest",
    edge_radius_px: int = 2,
    edge_rel: float = 0.1,
) -> np.ndarray:
    """Depth at keypoints from a dense map.

    Args:
        depth_m: (H, W) z-depth in metres, NaN = invalid.
        uv: (N, 2) pixel coordinates (x, y), pixel centres at integers; NaN rows give NaN.
        mode: ``"nearest"`` (the pixel the keypoint falls in), ``"median3"`` (median of the valid
            values of its 3×3 neighbourhood; no interpolation across depth edges either way) or
            ``"edge-aware"`` (the nearest pixel's depth, but NaN — no depth — when the keypoint lies on a
            depth discontinuity: the valid depths of its (2·``edge_radius_px`` + 1)² neighbourhood span more
            than ``edge_rel`` × the keypoint's depth). A keypoint on an object's silhouette reads the
            foreground in one frame and the background in the next (a 1–2 px shift of the depth edge
            against the RGB corner: motion during the depth/RGB time offset, registration); the jump looks
            like a closing speed of metres per second (TUM fr1: 98 % of the TTC < 1 s tracks).
        edge_radius_px: neighbourhood half-size of ``"edge-aware"`` (pixels).
        edge_rel: relative depth range above which ``"edge-aware"`` declares a discontinuity.

    Returns:
        (N,) float64 depth, NaN outside the image or where invalid.
    """
    if mode not in DEPTH_SAMPLE_MODES:
        raise ValueError(f"sample_depth: mode must be one of {DEPTH_SAMPLE_MODES}, got {mode!r}")
    depth_m = np.asarray(depth_m)
    if depth_m.ndim != 2:
        raise ValueError(f"sample_depth: depth_m must be an (H, W) map, got shape {depth_m.shape}")
    H, W = depth_m.shape
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    finite = np.isfinite(uv).all(axis=1)
    x = np.where(finite, np.rint(np.nan_to_num(uv[:, 0])), -1).astype(np.int64)
    y = np.where(finite, np.rint(np.nan_to_num(uv[:, 1])), -1).astype(np.int64)
    inside = (x >= 0) & (x < W) & (y >= 0) & (y < H)
    out = np.full(len(uv), np.nan)
    if mode == "nearest":
        out[inside] = depth_m[y[inside], x[inside]]
        return out
    r = 1 if mode == "median3" else int(edge_radius_px)
    if r < 1:
        raise ValueError(f"sample_depth: edge_radius_px must be >= 1, got {edge_radius_px}")
    offs = np.array([(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)])
    yy = np.clip(y[:, None] + offs[None, :, 0], 0, H - 1)
    xx = np.clip(x[:, None] + offs[None, :, 1], 0, W - 1)
    vals = depth_m[yy, xx].astype(np.float64)
    with warnings.catch_warnings():  # all-NaN neighbourhoods give NaN, as documented
        warnings.simplefilter("ignore", RuntimeWarning)
        if mode == "median3":
            out[inside] = np.nanmedian(vals, axis=1)[inside]
            return out
        centre = depth_m[np.clip(y, 0, H - 1), np.clip(x, 0, W - 1)].astype(np.float64)
        span = np.nanmax(vals, axis=1) - np.nanmin(vals, axis=1)
    on_edge = ~(span <= edge_rel * centre)  # NaN centre or span: no depth either
    out[inside] = np.where(on_edge, np.nan, centre)[inside]
    return out
