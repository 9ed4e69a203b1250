"""``ttclab.depth_sync``: keypoints moved to the depth frame's time; truth from TUM's own association file and
the motion-capture rotation of the rotation-only fr1/rpy clip."""

from __future__ import annotations

import numpy as np
import pytest

from ttclab.depth_sync import depth_time_offset_us, keypoints_at_time, matched_previous


def test_keypoints_at_time_extrapolates_linearly_and_skips_unmatched():
    cur = np.array([[100.0, 50.0], [10.0, 10.0], [5.0, 5.0]])
    prev = np.array([[90.0, 54.0], [np.nan, np.nan], [200.0, 5.0]])
    # 33 ms frames, target 11 ms before the current frame: one third of the frame motion back
    out = keypoints_at_time(cur, prev, 1_033_000, 1_000_000, 1_022_000, max_shift_px=40.0)
    np.testing.assert_allclose(out[0], [100 - 10 / 3, 50 + 4 / 3])
    np.testing.assert_array_equal(out[1], cur[1])  # unmatched: unchanged
    np.testing.assert_array_equal(out[2], cur[2])  # 65 px shift: a mismatch, not applied
    with pytest.raises(ValueError, match="must precede"):
        keypoints_at_time(cur, prev, 1_000_000, 1_000_000, 0)
    with pytest.raises(ValueError, match="differ"):
        keypoints_at_time(cur, prev[:2], 1, 0, 1)


def test_matched_previous_maps_pairs_and_rejects_bad_indices():
    kp_prev = np.array([[1.0, 2.0], [3.0, 4.0]])
    out = matched_previous(kp_prev, np.array([[1, 0], [0, 2]]), 3)
    np.testing.assert_array_equal(out[[0, 2]], [[3.0, 4.0], [1.0, 2.0]])
    assert np.isnan(out[1]).all()
    assert np.isnan(matched_previous(kp_prev, np.zeros((0, 2)), 2)).all()
    with pytest.raises(ValueError, match="out of range"):
        matched_previous(kp_prev, np.array([[2, 0]]), 3)


def test_depth_time_offset_is_the_nearest_depth_stamp(tum_dir):
    """Truth: the depth.txt stamps parsed here. The sensor back-end's nearest-in-time association agrees
    with TUM's one-to-one associations.txt except where two RGB frames share one depth frame (the offset's
    sign flips to +16 ms: 7 of the 37 fr1/xyz frames)."""
    from ttclab.data import open_sequence

    seq = open_sequence(tum_dir)
    stamps = [ln.split() for ln in (tum_dir / "depth.txt").read_text().splitlines() if ln[:1].isdigit()]
    depth_us = np.array([round(float(r[0]) * 1e6) for r in stamps])
    rows = [ln.split() for ln in (tum_dir / "associations.txt").read_text().splitlines() if ln.strip()]
    assoc = {round(float(r[0]) * 1e6): round(float(r[2]) * 1e6) for r in rows}
    agree = 0
    for i, ts in enumerate(seq.ts_us):
        dt = depth_time_offset_us(seq, i)
        nearest = depth_us[np.argmin(np.abs(depth_us - int(ts)))] - int(ts)
        assert dt == nearest and abs(dt) <= 20_000
        if assoc[int(ts)] - int(ts) == dt:
            agree += 1
        else:
            assert dt > 0 > assoc[int(ts)] - int(ts)
    assert 25 <= agree < len(seq)


@pytest.fixture(scope="module")
def rpy_seq(tum_rpy_dir):
    from ttclab.data import open_sequence

    return open_sequence(tum_rpy_dir)


def test_keypoints_at_depth_time_follow_the_mocap_rotation(rpy_seq):
    """fr1/rpy rotates at ~90 deg/s: the depth frame (~13 ms away) sees the scene several pixels away. The
    truth of where a keypoint was at the depth frame's time is the mocap rotation between the two times
    (rotation-only motion: the pixel moves by K R K^-1). Extrapolating along the keypoint's own match halves
    the error (measured 3.4 -> 1.7 px median on 40 frames)."""
    import cv2

    from ttclab.geometry import project_points, undistort_normalised

    seq = rpy_seq
    orb = cv2.ORB_create(800)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    e_raw, e_sync, prev = [], [], None
    for i in range(0, 16):
        kp, des = orb.detectAndCompute(cv2.cvtColor(seq.rgb(i), cv2.COLOR_RGB2GRAY), None)
        uv = np.array([k.pt for k in kp])
        if prev is not None:
            pairs = np.array([(m.queryIdx, m.trainIdx) for m in bf.match(prev[1], des)])
            p = matched_previous(prev[0], pairs, len(uv))
            ts, dt = int(seq.ts_us[i]), depth_time_offset_us(seq, i)
            assert dt != 0
            moved = keypoints_at_time(uv, p, ts, int(seq.ts_us[i - 1]), ts + dt)
            T_now, T_depth = seq.world_T_cam_at(np.array([ts, ts + dt]))
            R = T_depth[:3, :3].T @ T_now[:3, :3]  # current camera -> camera at the depth time
            rays = np.c_[undistort_normalised(uv, seq.K, seq.dist), np.ones(len(uv))]
            truth = project_points(rays @ R.T, seq.K, seq.dist)[0]
            sel = np.isfinite(p).all(axis=1) & (np.linalg.norm(uv - p, axis=1) < 60)
            e_raw.append(np.linalg.norm(uv[sel] - truth[sel], axis=1))
            e_sync.append(np.linalg.norm(moved[sel] - truth[sel], axis=1))
        prev = (uv, des)
    e_raw, e_sync = np.concatenate(e_raw), np.concatenate(e_sync)
    assert np.median(e_raw) > 2.0
    assert np.median(e_sync) < 0.65 * np.median(e_raw)


# ---- depth of moving content measured at the depth frame's time (M3ED / synthetic sensor depth)
T_S = np.arange(-4, 1) * 0.04
# a 10 Hz depth frame nearest to each 25 Hz RGB frame (depth minus RGB time, s): the M3ED-layout clock
OFFSETS = np.array([0.013, -0.027, 0.033, -0.007, -0.047])


def _stale_patch(v_cam=0.6, u=(0.2, 0.0, -1.3), z0=2.0, n=6):
    """Points of a fronto-parallel patch moving by ``u`` (own motion), seen by a camera moving forward at
    ``v_cam``: true relative trajectories r_k, and what the sensor depth gives, r̃_k = the bearing of the
    frame time times the depth of the patch at the depth frame's time (its depth at every pixel is its z)."""
    rng = np.random.default_rng(0)
    p0 = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.5, 0.5, n), np.full(n, z0)])
    u = np.asarray(u, float)
    cam = np.array([0.0, 0.0, v_cam])
    r = p0[:, None, :] + (u - cam)[None, None, :] * T_S[None, :, None]  # (n, 5, 3) at the frame times
    z_stale = r[..., 2] + u[2] * OFFSETS[None, :]  # the patch's z at the depth time, seen from frame k
    return r, r * (z_stale / r[..., 2])[..., None], -cam


def test_correct_stale_depth_recovers_the_frame_time_trajectories():
    from ttclab.depth_sync import correct_stale_depth
    from ttclab.geometry import least_squares_velocity

    r, stale, v_static = _stale_patch()
    mask = np.ones(r.shape[:2], bool)
    fixed = correct_stale_depth(stale, mask, T_S, OFFSETS, v_static)
    np.testing.assert_allclose(fixed, r, atol=1e-12)  # the model is exact for a face moving along z
    v_true = np.array([0.2, 0.0, -1.9])  # own motion minus the camera's
    np.testing.assert_allclose(least_squares_velocity(T_S, fixed, mask), np.tile(v_true, (6, 1)), atol=1e-9)
    # uncorrected, the offsets' pattern biases the closing speed (here by 0.3 m/s, 16 %)
    assert np.abs(least_squares_velocity(T_S, stale, mask)[:, 2] - v_true[2]).min() > 0.2
    # the static world is exact already: it is left as it is
    static = r - np.array([0.2, 0.0, -1.3])[None, None, :] * T_S[None, :, None]
    np.testing.assert_allclose(correct_stale_depth(static, mask, T_S, OFFSETS, v_static), static, atol=1e-12)
    # samples that all come from one depth frame carry no own motion: nothing to correct them by
    one = np.zeros(5, bool)
    one[[3, 4]] = True
    same_frame = np.array([0.0, 0.0, 0.0, 0.02, -0.02])  # t + o = -0.02 for both
    out = correct_stale_depth(stale, np.tile(one, (6, 1)), T_S, same_frame, v_static)
    np.testing.assert_array_equal(out, stale)


def test_decision_with_the_depth_time_model_sees_the_pedestrian_closing_speed():
    from dataclasses import replace

    from ttclab.config import PipelineConfig
    from ttclab.decision import DecisionConfig, ttc_for_window
    from ttclab.sba import solve_window
    from ttclab.tracking import TrackWindow

    r, stale, _ = _stale_patch(n=8)
    rng = np.random.default_rng(1)
    side = np.where(rng.random(40) < 0.5, -1.0, 1.0)
    bg = np.stack([side * rng.uniform(6, 10, 40), rng.uniform(-2, 2, 40), rng.uniform(5, 15, 40)], axis=1)
    bg_traj = bg[:, None, :] - np.array([0.0, 0.0, 0.6])[None, None, :] * T_S[None, :, None]
    pts = np.concatenate([stale, bg_traj])  # identity rotations: camera axes are the world's
    M = len(pts)
    win = TrackWindow(ts_us=np.round((T_S - T_S[0]) * 1e6).astype(np.int64), track_ids=np.arange(M),
                      uv=np.full((M, 5, 2), np.nan), depth_m=pts[..., 2].copy(), points_cam=pts,
                      mask=np.ones((M, 5), bool), depth_offset_s=OFFSETS)  # fmt: skip
    # the ego-motion from the static background alone (the pedestrian is no part of the static world)
    bg_sba = solve_window(win.points_cam[8:], win.mask[8:], PipelineConfig.preset("default").sba)
    assert bg_sba.ok
    sba = replace(bg_sba, inliers=np.arange(M) >= 8, landmarks=np.full((M, 3), np.nan))
    on = ttc_for_window(win, DecisionConfig(depth_time_model=True), sba)
    off = ttc_for_window(win, DecisionConfig(), sba)
    z_now = r[:8, -1, 2]
    np.testing.assert_allclose(on.ttc_s[:8], z_now / 1.9, rtol=1e-5)  # the truth: 1.05 s
    assert np.all(np.abs(off.ttc_s[:8] / (z_now / 1.9) - 1) > 0.1)
