"""Read a keypoint's depth where the keypoint was when the depth frame was taken (depth / RGB time offset).

TUM RGB-D's Kinect depth and RGB frames are stamped separately: the depth frame associated with an RGB frame
is up to ~20 ms away from it (fr1 clips of ttclab: median −13 ms, range −19..+19 ms). While the camera moves,
the scene in the depth frame is shifted against the RGB frame by the image motion over that offset (fr1/rpy at
~90°/s: ~265 px/s median keypoint speed, so ~3.5 px at 13 ms; 13 px at the fastest keypoints). A keypoint
on an object silhouette then reads the other side of the depth edge.

Without any pose truth, the keypoint's position at the depth frame's time is extrapolated along its own
image motion (the match to the previous frame): uv(t_d) = uv_n + (uv_n − uv_{n−1}) (t_d − t_n) / (t_n −
t_{n−1}). Against the mocap rotation of fr1/rpy (independent truth) this halves the position error at the
depth time (3.4 → 1.7 px median, tests/test_depth_sync.py).

Measured effect (issue 9 part 6, default preset, sensor depth): it does NOT remove the clips' false alarms
(fr1/xyz 11 → 13, fr1/rpy 4 → 2 frames); their cause is keypoints on depth discontinuities, which read
the other side of the edge whatever the time alignment — ``ttclab.tracking.sample_depth(mode="edge-aware")``
removes them all (0 and 0). The nearest-in-time association (``sensor`` back-end) also flips the offset's
sign on 7 of 37 fr1/xyz frames (two RGB frames share a depth frame); TUM's one-to-one associations.txt does
not, but gives more alarms (16), for the same reason. Use this module as an option on top of edge-aware
sampling, not instead of it.

M3ED and the synthetic scenes have the opposite problem. Their depth (LiDAR, 10 Hz) is moved from the
nearest depth frame to the RGB frame's time with the ground-truth poses, assuming a static world (``sensor``
back-end): exact for the static world, but what moves on its own is where it was at the depth frame's
time, up to ±50 ms earlier or later (``DepthBackend.moving_content_offset_us``). A pedestrian closing at
1.3 m/s is then up to 6.5 cm off in depth, with an offset that cycles with the RGB / depth phase: its
window velocity flickers. :func:`correct_stale_depth` models it: a sample of frame k measured at t_k + o_k is
r̃_k = r_k + β_k (v_z − v_s,z) o_k (β_k its ray, scaled to unit z; v the track's relative velocity, v_s the
static world's, so v − v_s is the track's own motion), hence r̃_z,k + v_s,z o_k = r_z(0) + v_z (t_k + o_k)
is a line in the depth times: its slope is v_z, which then takes the offset out of every sample.

This module is the data-agnostic part of the TUM fix: the time offset comes from the sequence
(:func:`depth_time_offset_us`), the previous positions from the front-end's lag-1 matches
(:func:`matched_previous`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["correct_stale_depth", "depth_time_offset_us", "keypoints_at_time", "matched_previous"]


def depth_time_offset_us(seq, i: int, max_offset_us: int | None = None) -> int:
    """``t_depth − t_rgb`` (µs) of the depth frame the ``sensor`` back-end uses for RGB frame ``i``.

    TUM: the nearest depth frame (the back-end's association); 0 when it is further than
    ``max_offset_us`` (default: the sequence's ``conf.tum_max_depth_offset_us``, the back-end then has no
    depth at all). Other sequences (M3ED, synthetic): 0, their sensor depth is moved to the RGB time already.

    Args:
        seq: a ``ttclab.data.Sequence``.
        i: RGB frame index.
        max_offset_us: association limit.

    Returns:
        the offset in microseconds (negative: the depth frame is older than the RGB frame).
    """
    if getattr(seq, "kind", "") != "tum" or not getattr(seq, "has_depth_gt", False):
        return 0
    if max_offset_us is None:
        max_offset_us = int(getattr(getattr(seq, "conf", None), "tum_max_depth_offset_us", 20_000))
    _, dt = seq.nearest_depth(i)
    return int(dt) if abs(int(dt)) <= max_offset_us else 0


def matched_previous(kp_prev: np.ndarray, pairs: np.ndarray, n_cur: int) -> np.ndarray:
    """Per current keypoint its matched position in the previous frame (NaN where unmatched).

    Args:
        kp_prev: (N0, 2) keypoints of the previous frame (pixels).
        pairs: (M, 2) int matches (index in kp_prev, index in the current keypoints), e.g. the lag-1
            entry of ``ttclab.features.match_to_history``.
        n_cur: number of current keypoints N.

    Returns:
        (N, 2) float64 pixels.
    """
    kp_prev = np.asarray(kp_prev, np.float64).reshape(-1, 2)
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    out = np.full((int(n_cur), 2), np.nan)
    if len(pairs):
        if pairs[:, 0].max() >= len(kp_prev) or pairs[:, 1].max() >= n_cur or pairs.min() < 0:
            raise ValueError(
                f"matched_previous: match indices out of range "
                f"({len(kp_prev)} previous, {n_cur} current keypoints)"
            )
        out[pairs[:, 1]] = kp_prev[pairs[:, 0]]
    return out


def keypoints_at_time(
    uv_cur: np.ndarray,
    uv_prev: np.ndarray,
    ts_cur_us: int,
    ts_prev_us: int,
    ts_target_us: int,
    max_shift_px: float = 40.0,
) -> np.ndarray:
    """Keypoint positions at ``ts_target_us`` by linear extrapolation along each keypoint's own motion.

    Args:
        uv_cur: (N, 2) keypoints at ``ts_cur_us`` (pixels).
        uv_prev: (N, 2) the same keypoints at ``ts_prev_us`` (NaN rows: unmatched, kept at ``uv_cur``).
        ts_cur_us: current frame time.
        ts_prev_us: previous frame time (< ``ts_cur_us``).
        ts_target_us: the time to move to (e.g. the depth frame's).
        max_shift_px: shifts longer than this (a mismatch, or a far extrapolation) are not applied.

    Returns:
        (N, 2) float64 pixels.
    """
    uv_cur = np.asarray(uv_cur, np.float64).reshape(-1, 2)
    uv_prev = np.asarray(uv_prev, np.float64).reshape(-1, 2)
    if uv_prev.shape != uv_cur.shape:
        raise ValueError(f"keypoints_at_time: uv_prev {uv_prev.shape} and uv_cur {uv_cur.shape} differ")
    dt_frame = int(ts_cur_us) - int(ts_prev_us)
    if dt_frame <= 0:
        raise ValueError(f"keypoints_at_time: ts_prev_us ({ts_prev_us}) must precede ts_cur_us ({ts_cur_us})")
    shift = (uv_cur - uv_prev) * ((int(ts_target_us) - int(ts_cur_us)) / dt_frame)
    ok = np.isfinite(shift).all(axis=1) & (np.linalg.norm(np.nan_to_num(shift), axis=1) <= max_shift_px)
    return np.where(ok[:, None], uv_cur + np.nan_to_num(shift), uv_cur)


def correct_stale_depth(
    r: np.ndarray, mask: np.ndarray, t_s: np.ndarray, offset_s: np.ndarray, v_static: np.ndarray
) -> np.ndarray:
    """Relative trajectories whose depth was measured at other times, moved to the frame times.

    Args:
        r: (M, W, 3) per-observation relative trajectories (current camera axes, metres).
        mask: (M, W) valid samples.
        t_s: (W,) frame times (s, ≤ 0).
        offset_s: (W,) depth time minus frame time of each frame (s).
        v_static: (3,) relative velocity of the static world in the same axes (m/s).

    Returns:
        (M, W, 3) corrected trajectories (module docstring); a track with fewer than two samples, or with
        all of them from one depth frame, is returned as it is.
    """
    r = np.asarray(r, np.float64)
    m = np.asarray(mask, bool) & np.isfinite(r).all(axis=2)
    o = np.asarray(offset_s, np.float64)[None, :]
    tau = np.asarray(t_s, np.float64)[None, :] + o
    y = r[..., 2] + float(v_static[2]) * o
    n = m.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        tm = np.where(m, tau, 0.0).sum(axis=1) / n
        ym = np.where(m, y, 0.0).sum(axis=1) / n
        d = np.where(m, tau - tm[:, None], 0.0)
        sxx = np.sum(d * d, axis=1)
        v_z = np.sum(d * np.where(m, y - ym[:, None], 0.0), axis=1) / sxx
        # two frames that share a depth frame share its time: at least two depth frames (spread ≫ 1 ms)
        own = np.where((n >= 2) & (sxx > 1e-6), v_z - float(v_static[2]), 0.0)  # (M,) own closing rate
        ray = r / r[..., 2:3]
    shift = np.where(m[..., None], ray * (own[:, None] * o)[..., None], 0.0)
    return r - shift
