"""Track manager rules: ids, lag-2 bridging, minimum length, depth cap, jump re-initialisation."""

from __future__ import annotations

import numpy as np
import pytest

from ttclab.geometry import lift_pixels
from ttclab.tracking import STATUS_COLOURS, Status, TrackingConfig, TrackManager, status_colours_rgb

K = np.array([[300.0, 0, 160], [0, 300.0, 100], [0, 0, 1]])
DT_US = 40000


def ident(n: int) -> np.ndarray:
    return np.stack([np.arange(n), np.arange(n)], axis=1)


def feed(tm: TrackManager, n_frames: int, depth: np.ndarray, uv: np.ndarray | None = None, start: int = 0):
    """Feed ``n_frames`` frames of the same keypoints (identity matches); depth (F, N) or (N,)."""
    depth = np.atleast_2d(depth)
    N = depth.shape[1]
    uv = np.tile([[100.0, 80.0]], (N, 1)) + np.arange(N)[:, None] if uv is None else uv
    out = []
    for i in range(n_frames):
        d = depth[min(i, len(depth) - 1)]
        n = start + i
        out.append(tm.update(n * DT_US, uv, d, {1: ident(N)} if n > 0 else {}, K))
    return out


def test_min_track_length_is_window():
    tm = TrackManager(TrackingConfig(window=5))
    frames = feed(tm, 6, np.full(3, 4.0))
    assert list(frames[0].status) == [Status.NEW] * 3
    for f in frames[1:4]:
        assert (f.status == Status.TOO_SHORT).all() and not f.in_ba.any()
    assert (frames[4].status == Status.IN_BA).all()  # 5th frame: seen in 5 frames
    np.testing.assert_array_equal(frames[5].track_ids, frames[0].track_ids)  # ids are kept
    win = tm.window()
    assert win.n_tracks == 3 and win.n_frames == 5
    np.testing.assert_array_equal(win.ts_us, np.arange(1, 6) * DT_US)
    assert win.mask.all()
    np.testing.assert_allclose(win.t_s, [-0.16, -0.12, -0.08, -0.04, 0.0])
    uv = np.tile([[100.0, 80.0]], (3, 1)) + np.arange(3)[:, None]
    np.testing.assert_allclose(win.points_cam[:, -1], lift_pixels(uv, np.full(3, 4.0), K))


def test_jump_of_2p1_m_reinitialises_and_needs_window_frames_again():
    tm = TrackManager(TrackingConfig(window=5, jump_m=2.0))
    # track 0 jumps 2.1 m in depth at frame 6; track 1 moves 1.9 m (kept); pixel at the principal
    # point so that the lifted displacement equals the depth change
    depth = np.array([[5.0, 5.0]] * 6 + [[7.1, 6.9]] * 6)
    uv = np.array([[160.0, 100.0], [160.0, 100.0]])
    frames = feed(tm, 12, depth, uv)
    assert frames[5].status[0] == Status.IN_BA
    assert frames[6].status[0] == Status.REINITIALISED
    assert frames[6].status[1] == Status.IN_BA
    assert frames[6].track_ids[0] == frames[5].track_ids[0]
    for f in frames[7:10]:
        assert f.status[0] == Status.TOO_SHORT
    assert frames[10].status[0] == Status.IN_BA  # frames 6..10: seen 5 frames since the jump
    win = tm.window()
    assert win.mask.all()  # the pre-jump history is gone from the window
    np.testing.assert_allclose(win.depth_m[0], 7.1)


def test_depth_cap_20p1_excluded_19p9_kept():
    tm = TrackManager(TrackingConfig(depth_cap_m=20.0))
    frames = feed(tm, 5, np.array([19.9, 20.1, np.nan]))
    assert frames[4].status[0] == Status.IN_BA
    assert frames[4].status[1] == Status.BEYOND_DEPTH_CAP
    assert frames[4].status[2] == Status.INVALID_DEPTH
    win = tm.window()
    np.testing.assert_array_equal(win.track_ids, [frames[4].track_ids[0]])
    other = dict(zip(win.other_track_ids.tolist(), win.other_status.tolist(), strict=True))
    assert other[frames[4].track_ids[1]] == Status.BEYOND_DEPTH_CAP


def test_depth_cap_observation_blocks_window_until_it_leaves():
    tm = TrackManager(TrackingConfig(window=5))
    depth = np.array([[5.0]] * 5 + [[25.0]] + [[5.0]] * 5)
    frames = feed(tm, 11, depth)
    assert frames[4].in_ba[0] and frames[5].status[0] == Status.BEYOND_DEPTH_CAP
    assert [f.in_ba[0] for f in frames[6:11]] == [False, False, False, False, True]


def test_lag2_bridges_a_dropout():
    for min_obs, expect in ((None, False), (4, True)):
        tm = TrackManager(TrackingConfig(window=5, max_lag=2, min_observations=min_obs))
        uv2 = np.array([[50.0, 50.0], [60.0, 60.0]])
        uv1 = np.array([[50.0, 50.0]])
        d2, d1 = np.full(2, 3.0), np.full(1, 3.0)
        ids = []
        for n in range(6):
            if n == 3:  # keypoint 1 is not detected in frame 3
                f = tm.update(n * DT_US, uv1, d1, {1: np.array([[0, 0]])}, K)
            elif n == 4:  # matched to frame 2 (lag 2) for keypoint 1, lag 1 for keypoint 0
                f = tm.update(n * DT_US, uv2, d2, {1: np.array([[0, 0]]), 2: np.array([[0, 0], [1, 1]])}, K)
            else:
                f = tm.update(n * DT_US, uv2, d2, {1: ident(2)} if n else {}, K)
            ids.append(f.track_ids)
        assert ids[4][1] == ids[2][1] == ids[0][1]  # the same track across the dropout
        assert ids[4][0] == ids[0][0]
        assert bool(f.in_ba[1]) is expect and f.in_ba[0]
        if expect:
            win = tm.window()
            row = int(np.flatnonzero(win.track_ids == ids[0][1])[0])
            np.testing.assert_array_equal(win.mask[row], [True, True, False, True, True])
            assert np.isnan(win.points_cam[row, 2]).all()


def test_lag1_wins_and_duplicate_claims_get_new_tracks():
    tm = TrackManager(TrackingConfig(max_lag=2))
    uv = np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0]])
    d = np.full(3, 2.0)
    f0 = tm.update(0, uv, d, {}, K)
    f1 = tm.update(DT_US, uv, d, {1: ident(3)}, K)
    # current 0 and 1 both claim previous 0; current 2 gets lag-1 to prev 2 and a conflicting lag-2
    f2 = tm.update(2 * DT_US, uv, d, {1: np.array([[0, 0], [0, 1], [2, 2]]), 2: np.array([[1, 2]])}, K)
    assert f2.track_ids[0] == f1.track_ids[0] == f0.track_ids[0]
    assert f2.status[1] == Status.NEW and f2.track_ids[1] not in f1.track_ids
    assert f2.track_ids[2] == f0.track_ids[2]
    # lag 2 from frame 3 reaches frame 1: track 0 was seen again at frame 2, so it cannot continue
    # from frame 1 (it went elsewhere) → new track; track 1 was last seen at frame 1 → bridged
    f3 = tm.update(3 * DT_US, uv[:2], d[:2], {2: np.array([[0, 0], [1, 1]])}, K)
    assert f3.status[0] == Status.NEW
    assert f3.track_ids[1] == f1.track_ids[1]


def test_duplicate_claims_keypoint_first_then_track():
    """The rule's order, worked by hand: pairs (prev 0 → cur 0), (prev 0 → cur 1), (prev 1 → cur 1). Each
    keypoint keeps its first pair: cur 0 ← prev 0, cur 1 ← prev 0 (prev 1's pair is dropped); then each
    track its first remaining pair: track of prev 0 → cur 0. So cur 1 opens a new track and the track of
    prev 1 is not continued (a greedy pass would have given cur 1 to it)."""
    tm = TrackManager(TrackingConfig(max_lag=1))
    uv = np.array([[10.0, 10.0], [20.0, 20.0]])
    d = np.full(2, 2.0)
    f0 = tm.update(0, uv, d, {}, K)
    f1 = tm.update(DT_US, uv, d, {1: np.array([[0, 0], [0, 1], [1, 1]])}, K)
    assert f1.track_ids[0] == f0.track_ids[0]
    assert f1.status[1] == Status.NEW and f1.track_ids[1] not in f0.track_ids
    assert tm.n_tracks == 2  # prev 1's track is closed: with max_lag 1 nothing can reach it any more


def test_tracks_close_after_max_lag():
    tm = TrackManager(TrackingConfig(max_lag=2))
    uv, d = np.array([[10.0, 10.0]]), np.array([2.0])
    tm.update(0, uv, d, {}, K)
    tm.update(DT_US, np.zeros((0, 2)), np.zeros(0), {}, K)
    assert tm.n_tracks == 1  # frame 2 can still reach frame 0 with a lag-2 match
    tm.update(2 * DT_US, np.zeros((0, 2)), np.zeros(0), {}, K)
    assert tm.n_tracks == 0  # frame 3 cannot
    f = tm.update(3 * DT_US, uv, d, {2: np.zeros((0, 2), np.int64)}, K)
    assert f.status[0] == Status.NEW


def test_bad_inputs_raise_clear_errors():
    tm = TrackManager()
    tm.update(0, np.zeros((2, 2)), np.ones(2), {}, K)
    with pytest.raises(ValueError, match="timestamps must increase"):
        tm.update(0, np.zeros((2, 2)), np.ones(2), {}, K)
    with pytest.raises(ValueError, match="lag 3"):
        tm.update(DT_US, np.zeros((2, 2)), np.ones(2), {3: ident(2)}, K)
    with pytest.raises(ValueError, match="frame n-1, which has 2 keypoints"):
        tm.update(DT_US, np.zeros((2, 2)), np.ones(2), {1: np.array([[5, 0]])}, K)
    with pytest.raises(ValueError, match="2 keypoints but 3 depths"):
        tm.update(DT_US, np.zeros((2, 2)), np.ones(3), {}, K)
    with pytest.raises(RuntimeError):
        TrackManager().window()
    with pytest.raises(ValueError, match="min_observations"):
        TrackingConfig(window=5, min_observations=6)


def test_status_colours_cover_every_status():
    assert set(STATUS_COLOURS) == set(Status)
    assert len(set(STATUS_COLOURS.values())) == len(Status)
    rgb = status_colours_rgb(np.array([Status.MIN_TTC, Status.NO_RISK]))
    np.testing.assert_array_equal(rgb, [[0xF4, 0x43, 0x36], [0x4C, 0xAF, 0x50]])


def test_many_tracks_with_churn_matches_independent_count():
    """Random match drops: eligibility equals an independent run-length count of consecutive matches."""
    rng = np.random.default_rng(0)
    tm = TrackManager(TrackingConfig(window=5, max_lag=1))
    N = 300
    uv = rng.uniform(0, 300, (N, 2))
    depth = rng.uniform(1, 25, N)  # fixed per keypoint: no jumps
    run = np.zeros(N, int)
    for n in range(40):  # long enough for the lazy compaction of dead tracks to run several times
        matched = rng.random(N) < 0.9 if n else np.zeros(N, bool)
        pairs = np.stack([np.arange(N), np.arange(N)], 1)[matched]
        f = tm.update(n * DT_US, uv, depth, {1: pairs} if n else {}, K)
        run = np.where(matched, run + 1, 1)
        np.testing.assert_array_equal(f.in_ba, (run >= 5) & (depth <= 20))
        np.testing.assert_array_equal(f.status == Status.NEW, ~matched & (depth <= 20))
        win = tm.window()
        assert win.mask.all() and win.n_tracks == int(f.in_ba.sum())
        np.testing.assert_array_equal(np.sort(win.track_ids), np.sort(f.track_ids[f.in_ba]))
