"""Obstacle grouping, obstacle-level inverse TTC and P(TTC < T) against hand-worked cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr

from ttclab.decision import DecisionConfig, obstacle_rule, ttc_for_window
from ttclab.expansion import ExpansionResult
from ttclab.geometry import closest_point_of_approach, motion_primitive
from ttclab.obstacles import (
    ObstacleConfig,
    combine_cues,
    dense_candidates,
    ego_velocity,
    group_obstacles,
    inverse_ttc_from_depth,
    link_components,
    moving_bodies,
    nearer_side_cpa,
    robust_mean,
    robust_means,
)
from ttclab.tracking import TrackWindow
from ttclab.traversable import GroundConfig


def test_robust_mean_common_and_independent_errors():
    e, s = np.full(100, 0.5), np.full(100, 0.2)
    # fully independent errors average away (σ/√N); fully common ones do not
    m, err = robust_mean(e, s, common=0.0, robust_k=10.0)
    assert m == pytest.approx(0.5) and err == pytest.approx(0.02)
    m, err = robust_mean(e, s, common=1.0, robust_k=10.0)
    assert err == pytest.approx(0.2)
    # one wild member does not move a Huber mean much; its dispersion inflates the error
    e2 = e.copy()
    e2[0] = 50.0
    m2, err2 = robust_mean(e2, s, common=0.0, robust_k=2.5)
    assert abs(m2 - 0.5) < 0.01 and err2 > 0.02


def test_robust_means_is_robust_mean_per_group():
    rng = np.random.default_rng(4)
    e, s = rng.normal(1.0, 0.3, 60), rng.uniform(0.1, 0.5, 60)
    e[[3, 40]] = [9.0, -7.0]  # outliers in two groups
    lab = rng.integers(0, 5, 60)
    est, err = robust_means(e, s, lab, 6, common=0.3, robust_k=2.5)  # group 5 is empty
    for g in range(5):
        m, se = robust_mean(e[lab == g], s[lab == g], 0.3, 2.5)
        assert est[g] == pytest.approx(m) and err[g] == pytest.approx(se)
    assert np.isnan(est[5]) and np.isnan(err[5])


def test_combine_cues_agreement_and_conflict():
    eta, sig = combine_cues(1.0, 0.1, 1.2, 0.1)  # agreeing cues: inverse-variance mean, smaller error
    assert eta == pytest.approx(1.1) and sig == pytest.approx(0.1 / np.sqrt(2))
    eta, sig = combine_cues(1.25, 0.05, 0.0, 0.06)  # depth says 0.8 s, expansion says "no approach"
    assert sig == pytest.approx(0.625)  # the conflict covers half the gap: no confident alarm
    assert combine_cues(1.0, 0.1, np.nan, np.nan) == (1.0, 0.1)


def test_two_obstacles_and_the_alarm_probability():
    conf = ObstacleConfig(min_tracks=3, link_m=0.3, link_rel=0.0, depth_common=0.0)
    rng = np.random.default_rng(0)
    near = np.column_stack([rng.uniform(-0.2, 0.2, 20), rng.uniform(-0.2, 0.2, 20), np.full(20, 1.5)])
    far = np.column_stack([rng.uniform(2.0, 2.4, 20), rng.uniform(-0.2, 0.2, 20), np.full(20, 6.0)])
    pos = np.vstack([near, far, [[-3.0, 0.0, 1.0]]])  # plus an isolated track
    eta = np.concatenate([np.full(20, 1.25), np.full(20, 0.2), [5.0]])  # TTC 0.8 s, 5 s, 0.2 s
    sig = np.full(41, 0.4)
    cand = np.ones(41, bool)
    obs = group_obstacles(pos, eta, sig, pos, cand, 1.0, conf)
    assert obs.n_obstacles == 3
    assert sorted(obs.n_tracks.tolist()) == [1, 20, 20]
    b = obs.best
    assert obs.n_tracks[b] == 20 and obs.ttc_s[b] == pytest.approx(0.8)  # the isolated one cannot decide
    # the front is the nearest ⌈0.3 · 20⌉ = 6 members: independent errors give σ/√6
    assert obs.sigma[b] == pytest.approx(0.4 / np.sqrt(6))
    assert obs.p_alarm[b] == pytest.approx(1 - ndtr((1.0 - 1.25) / obs.sigma[b]))
    assert obs.p_alarm[b] > 0.9


def test_most_threatening_obstacle_when_the_probabilities_saturate():
    # two obstacles both certain to be under 1 s (P rounds to 1): the nearer in time (larger η) decides;
    # two both certain to be over it (P rounds to 0): the one closer to the threshold in σ decides
    conf = ObstacleConfig(min_tracks=3, link_m=0.3, link_rel=0.0, depth_common=0.0, min_front=20)
    a = np.column_stack([np.linspace(-0.1, 0.1, 20), np.zeros(20), np.full(20, 1.5)])
    b = a + [3.0, 0.0, 0.0]
    pos = np.vstack([a, b])
    sig = np.full(40, 0.01)
    for eta_a, eta_b, want in ((3.0, 5.0, 1), (0.10, 0.05, 0)):  # TTC 0.33 s vs 0.2 s; 10 s vs 20 s
        eta = np.concatenate([np.full(20, eta_a), np.full(20, eta_b)])
        obs = group_obstacles(pos, eta, sig, pos, np.ones(40, bool), 1.0, conf)
        assert obs.n_obstacles == 2 and obs.p_alarm[0] == obs.p_alarm[1]  # saturated: a tie in P
        assert obs.best == obs.label[20 * want]
        assert obs.ttc_s[obs.best] == pytest.approx(1.0 / max(eta_a, eta_b))


def test_front_cpa_and_front_track_by_hand():
    """One obstacle of 10 tracks, front = the nearest max(⌈0.3 · 10⌉, 2) = 3: its CPA is their
    1/σ²-weighted mean, its front track the one of them with the largest η (a tie: the first)."""
    conf = ObstacleConfig(min_tracks=1, link_m=0.5, link_rel=0.0, depth_common=0.0, front_quantile=0.3,
                          min_front=2)  # fmt: skip
    z = np.array([2.0, 1.0, 3.0, 1.2, 4.0, 1.1, 5.0, 6.0, 7.0, 8.0]) * 0.1 + 1.0  # nearest: 1, 5, 3
    pos = np.column_stack([np.zeros(10), np.zeros(10), z])
    eta = np.array([9.0, 1.0, 9.0, 2.0, 9.0, 2.0, 9.0, 9.0, 9.0, 9.0])
    sig = np.array([1.0, 1.0, 1.0, 2.0, 1.0, 0.5, 1.0, 1.0, 1.0, 1.0])
    cpa = np.column_stack([np.arange(10.0), np.zeros(10), np.zeros(10)])
    obs = group_obstacles(pos, eta, sig, cpa, np.ones(10, bool), 1.0, conf)
    assert obs.n_obstacles == 1 and obs.n_tracks[0] == 10
    w = 1.0 / sig[[1, 5, 3]] ** 2
    assert obs.cpa[0, 0] == pytest.approx(np.sum(w * [1.0, 5.0, 3.0]) / np.sum(w))
    assert obs.front_track[0] == 3  # η 2.0 at tracks 3 and 5: the first of them in track order


def test_inverse_ttc_from_depth_noise_model():
    conf = ObstacleConfig(depth_rel_sigma=0.1, min_sigma=1e-6)
    pos = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 2.0]])
    vel = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    se = np.array([[0.0, 0.0, 0.2], [np.nan, np.nan, np.nan]])
    eta, sig = inverse_ttc_from_depth(pos, vel, se, np.array([0.16, 0.16]), conf)
    np.testing.assert_allclose(eta, 0.5)
    assert sig[0] == pytest.approx(np.hypot(0.2 / 2.0, 0.5 * 0.1))
    # no residual left: two samples of depth noise 0.1 · 2 m over 0.16 s
    assert sig[1] == pytest.approx(np.hypot(np.sqrt(2) * 0.2 / 0.16 / 2.0, 0.05))


def test_ego_velocity_and_dense_candidates_of_a_wall():
    t = np.array([-0.16, -0.12, -0.08, -0.04, 0.0])
    centres = np.column_stack([np.zeros(5), np.zeros(5), 1.0 * (t - t[0])])  # forward at 1 m/s
    v, se = ego_velocity(t, centres, np.eye(3))
    np.testing.assert_allclose(v, [0, 0, -1.0], atol=1e-12)
    np.testing.assert_allclose(se, 0.0, atol=1e-12)
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    depth = np.full((80, 100), 2.0, np.float32)  # a wall 2 m ahead
    vs, us = np.mgrid[5:80:10, 5:100:10]
    uv = np.stack([us.ravel(), vs.ravel()], 1).astype(float)
    pts, v2, _ = dense_candidates(depth, uv, K, None, 20.0, None, GroundConfig(), t, centres, np.eye(3), 0.3)
    assert len(pts) == len(uv) and np.allclose(pts[:, 2], 2.0)
    eta, _ = inverse_ttc_from_depth(pts, np.broadcast_to(v2, pts.shape), np.zeros_like(pts),
                                    np.full(len(pts), 0.16), ObstacleConfig())  # fmt: skip
    np.testing.assert_allclose(eta, 0.5)  # TTC 2 s everywhere
    # an undetermined translation (noisy centres): no candidates
    noisy = centres + np.array([[0, 0, 0.3], [0, 0, -0.3], [0, 0, 0.3], [0, 0, -0.3], [0, 0, 0.3]])
    assert dense_candidates(depth, uv, K, None, 20.0, None, GroundConfig(), t, noisy, np.eye(3), 0.3) is None
    # a track moving on its own at the wall's centre (x = 0, z = 2): its neighbourhood, within
    # 0.3 + 0.1 · 2 = 0.5 m, is not static world; the grid's pixels are 0.2 m apart on the wall
    mover = np.array([[0.0, 0.0, 2.0]])
    kept, _, _ = dense_candidates(depth, uv, K, None, 20.0, None, GroundConfig(), t, centres, np.eye(3), 0.3,
                                  movers=mover, link=(0.3, 0.1))  # fmt: skip
    gone = np.linalg.norm(pts - mover, axis=1) <= 0.5
    assert 0 < gone.sum() < len(pts) and len(kept) == len(pts) - gone.sum()
    assert (np.linalg.norm(kept - mover, axis=1) > 0.5).all()


def _window(points_t: np.ndarray, t_s: np.ndarray) -> TrackWindow:
    """A window from relative positions (M, W, 3) in a static camera (no rotation): lifted = relative."""
    M, W, _ = points_t.shape
    uv = points_t[..., :2] / points_t[..., 2:3] * 300.0 + 160.0
    return TrackWindow(
        ts_us=(t_s * 1e6).astype(np.int64), track_ids=np.arange(M), uv=uv, depth_m=points_t[..., 2],
        points_cam=points_t, mask=np.ones((M, W), bool),
    )  # fmt: skip


def test_obstacle_rule_ignores_isolated_fast_tracks_and_catches_a_group():
    t = np.array([-0.16, -0.12, -0.08, -0.04, 0.0])
    rng = np.random.default_rng(1)
    bg = np.column_stack([rng.uniform(-3, 3, 60), rng.uniform(-1, 1, 60), rng.uniform(6, 10, 60)])
    static = np.repeat(bg[:, None], 5, axis=1)  # camera at rest: static points stay put
    lone = np.array([0.3, 0.0, 0.9]) + np.outer(-t, [0, 0, 2.5])[None]  # one track closing at 2.5 m/s
    conf = DecisionConfig(use_sba=False, alarm_rule="obstacle",
                          obstacles=ObstacleConfig(min_tracks=3))  # fmt: skip
    win = _window(np.concatenate([static, lone]), t)
    dec = obstacle_rule(ttc_for_window(win, conf), win, conf)
    assert not dec.alarm  # the isolated track would have alarmed under the minimum-TTC rule
    assert ttc_for_window(win, DecisionConfig(use_sba=False)).alarm
    # a group of 8 tracks on one surface 1 m ahead, closing at 1.6 m/s (TTC 0.625 s): an alarm
    g = np.column_stack([rng.uniform(-0.15, 0.15, 8), rng.uniform(-0.15, 0.15, 8), np.full(8, 1.0)])
    group = g[:, None] + np.outer(-t, [0, 0, 1.6])[None]
    win = _window(np.concatenate([static, group]), t)
    dec = obstacle_rule(ttc_for_window(win, conf), win, conf)
    assert dec.alarm and dec.p_alarm > 0.9 and dec.min_ttc_s == pytest.approx(0.625, rel=0.05)
    assert dec.chosen_track_id >= 60  # a member of the group
    # the front handed to the obstacle memory: that member's position now and its velocity (0, 0, −1.6)
    pos, vel = dec.front
    np.testing.assert_allclose(pos, g[dec.chosen_track_id - 60], atol=1e-9)
    np.testing.assert_allclose(vel, [0.0, 0.0, -1.6], atol=1e-9)


def test_moving_bodies_needs_both_cues_against_the_grid():
    # four obstacles of 5 tracks each, then 40 grid points in obstacles 0, 1 and 2 (none in 3)
    lab = np.concatenate([np.repeat([0, 1, 2, 3], 5), np.repeat([0, 1, 2, 0], 10)])
    e_t = np.concatenate([np.full(5, 1.0), np.full(5, 0.3), np.full(10, 1.0)])
    e_x = np.concatenate([np.full(5, 0.9), np.full(5, 0.3), np.full(5, 0.3), np.full(5, 1.0)])
    e_g = np.concatenate([np.full(10, 0.01), np.full(20, 0.3), np.full(10, 0.01)])  # 0: a standing robot
    s_t, s_x, s_g = np.full(20, 0.1), np.full(20, 0.1), np.full(40, 0.014)
    conf = ObstacleConfig()

    def moving(e_t, e_x, conf=conf):
        return moving_bodies(lab, 4, e_t, s_t, e_x, s_x, e_g, s_g, conf)

    # 0: both cues say ~1 /s against a grid at 0.01 /s; 1: all agree; 2: the expansion agrees with the
    # grid; 3: no grid member to contradict
    assert moving(e_t, e_x).tolist() == [True, False, False, False]
    assert moving(None, e_x).tolist() == [True, False, False, False]  # the expansion's test alone
    # the cues must point the same way: a depth cue above and an expansion cue below the grid is a conflict
    ex2 = e_x.copy()
    ex2[:5] = -0.9
    assert not moving(e_t, ex2)[0] and moving(None, ex2)[0]
    # a cue needs max(min_front, min_tracks) = 3 finite members
    ex3 = e_x.copy()
    ex3[:3] = np.nan
    assert not moving(e_t, ex3)[0]
    # each cue alone must clear moving_cue_k = 2. Depth cue at 0.15: σ² = ½·0.1² + ½·0.1²/5 = 0.006; the
    # grid's σ² = ½·0.014² + ½·0.014²/20 ≈ 1.03e-4; z = 0.14 / √(0.006 + 1.03e-4) ≈ 1.79 (the fused z ≈ 12.5)
    et4 = e_t.copy()
    et4[:5] = 0.15
    assert not moving(et4, e_x)[0]
    et4[:5] = 0.2  # z = 0.19 / 0.078 ≈ 2.43
    assert moving(et4, e_x)[0]
    assert not moving(e_t, e_x, ObstacleConfig(moving_k=None)).any()
    with pytest.raises(ValueError, match="moving_k"):
        ObstacleConfig(moving_k=0.0)


def test_obstacle_rule_catches_a_pedestrian_the_depth_grid_calls_static():
    """A standing camera, a pedestrian 1 m ahead walking at it at 1.6 m/s (TTC 0.625 s): 8 tracks and a
    depth grid of 60 points on the body. The grid points are static-world candidates (the ego-motion is
    zero), so they say "not closing" and outvote the tracks, unless the tracks' depth and expansion cues
    reveal a moving body."""
    t = np.array([-0.16, -0.12, -0.08, -0.04, 0.0])
    rng = np.random.default_rng(3)
    g = np.column_stack([rng.uniform(-0.15, 0.15, 8), rng.uniform(-0.15, 0.15, 8), np.full(8, 1.0)])
    group = g[:, None] + np.outer(-t, [0, 0, 1.6])[None]
    win = _window(group, t)
    body = np.column_stack([rng.uniform(-0.2, 0.2, 60), rng.uniform(-0.2, 0.2, 60), np.full(60, 1.0)])
    dense = (body, np.zeros(3), np.full(3, 0.01))
    expansion = ExpansionResult(np.full(8, 1.6), np.full(8, 0.15), np.full(8, 5))
    conf = DecisionConfig(use_sba=False, alarm_rule="obstacle")
    raw = ttc_for_window(win, conf)  # without a BA every track follows its own motion
    dec = obstacle_rule(raw, win, conf, expansion, dense, own=lambda: raw)
    assert dec.alarm and dec.min_ttc_s == pytest.approx(0.625, rel=0.05)
    assert dec.obstacles.n_tracks[dec.obstacles.best] == 8  # the grid left the moving body's obstacle
    assert not obstacle_rule(raw, win, conf, expansion, dense).alarm  # no own motion: no test
    off = DecisionConfig(use_sba=False, alarm_rule="obstacle", obstacles=ObstacleConfig(moving_k=None))
    assert not obstacle_rule(raw, win, off, expansion, dense, own=lambda: raw).alarm
    static = ExpansionResult(np.zeros(8), np.full(8, 0.15), np.full(8, 5))  # the expansion sees no approach
    assert not obstacle_rule(raw, win, conf, static, dense, own=lambda: raw).alarm


def _brute_force_groups(p: np.ndarray, link_m: float, link_rel: float) -> tuple[int, np.ndarray]:
    """Every pair tested against its own link distance, components by scipy (numbered by first point)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    near = d <= link_m + link_rel * np.minimum(p[:, 2][:, None], p[:, 2][None])
    i, j = np.nonzero(near)
    return connected_components(coo_matrix((np.ones(len(i)), (i, j)), shape=(len(p),) * 2), directed=False)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_link_components_matches_every_pair_tested(seed):
    # dense near clusters (linked below the smallest link distance) beside sparse far points that link
    # only through the depth-proportional part, and a chain that joins two near clusters
    rng = np.random.default_rng(seed)
    clusters = [c + rng.normal(0, 0.05, (60, 3)) for c in ([0, 0, 0.8], [0.9, 0, 1.0], [-1.0, 0.2, 1.2])]
    chain = np.array([[0.3, 0, 0.9], [0.6, 0, 0.95]])
    far = np.c_[rng.uniform(-6, 6, 80), rng.uniform(-1, 1, 80), rng.uniform(4, 15, 80)]
    p = rng.permutation(np.concatenate([*clusters, chain, far]))
    n, lab = link_components(p, 0.3, 0.1)
    n_ref, lab_ref = _brute_force_groups(p, 0.3, 0.1)
    assert 1 < n == n_ref < len(p)
    assert lab.tolist() == lab_ref.tolist()


def _yawed_wall(yaw_deg: float, d_m: float = 0.9, speed_mps: float = 1.0, n: int = 40, seed: int = 0):
    """Points of a wall facing a camera that walks along its normal, yawed by ``yaw_deg`` (left > 0).

    Returns (positions (n, 3) camera axes, common relative velocity (3,), the ground-truth primitive:
    away from the CPA of the minimum-TTC point of a dense sampling of the visible face).
    """
    th = np.deg2rad(yaw_deg)

    def cam(u, h):  # world (forward d, left u, up h) → camera (x right, y down, z forward)
        return np.stack([np.sin(th) * d_m - np.cos(th) * u, -h, np.cos(th) * d_m + np.sin(th) * u], -1)

    v = np.array([-speed_mps * np.sin(th), 0.0, -speed_mps * np.cos(th)])
    u_dense = np.linspace(-2, 2, 4001)
    dense = cam(u_dense, np.zeros_like(u_dense))
    dense = dense[np.abs(dense[:, 0] / dense[:, 2]) < 0.55]  # inside the view
    k = np.argmin(dense[:, 2] / -v[2])  # TTC = r_z / −v_z
    m_gt = motion_primitive(closest_point_of_approach(dense[k], v)[0])
    rng = np.random.default_rng(seed)
    u = np.linspace(-0.45, 0.45, n) * d_m / 0.9  # symmetric about the path
    return cam(u, rng.uniform(-0.3, 0.3, n)), v, m_gt


@pytest.mark.parametrize("yaw_deg", [-1.5, -0.5, 0.5, 1.5])
def test_nearer_side_of_a_wall_across_the_path(yaw_deg):
    pos, v, m_gt = _yawed_wall(yaw_deg)
    assert abs(m_gt[0]) > 0.9  # the ground truth sidesteps away from the nearer edge
    vel = np.broadcast_to(v, pos.shape)
    cpa = closest_point_of_approach(pos, vel)[0]
    eta = -v[2] / pos[:, 2]
    side = nearer_side_cpa(pos, eta, np.full(len(pos), 0.05), cpa, tie_cpa_m=0.05)
    assert side is not None and motion_primitive(side) @ m_gt > 0
    # the members' mean CPA is the CPA of their mean position: the middle of the face, on no side
    assert np.linalg.norm(cpa.mean(axis=0)[[0, 2]]) < 0.1
    # not across the path (every CPA right of the camera; the positions stand in for them): no side rule
    shifted = pos + [1.0, 0.0, 0.0]
    assert nearer_side_cpa(shifted, eta, np.full(len(pos), 0.05), shifted, 0.05) is None
    assert nearer_side_cpa(pos[:2], eta[:2], np.full(2, 0.05), cpa[:2], 0.05) is None


@pytest.mark.parametrize("yaw_deg", [-1.0, 1.0])
def test_obstacle_rule_primitive_of_a_head_on_wall(yaw_deg):
    t = np.array([-0.16, -0.12, -0.08, -0.04, 0.0])
    pos, v, m_gt = _yawed_wall(yaw_deg, n=60)
    win = _window(pos[:, None] + t[None, :, None] * v, t)  # exact depth, no rotation within the window
    side = ObstacleConfig(min_tracks=3, wide_primitive="nearer-side")
    conf = DecisionConfig(use_sba=False, alarm_rule="obstacle", obstacles=side)
    dec = obstacle_rule(ttc_for_window(win, conf), win, conf)
    assert dec.alarm and dec.min_ttc_s == pytest.approx(0.9, rel=0.05)
    assert dec.primitive @ m_gt > 0 and abs(dec.primitive[0]) > 0.9  # a sidestep away from the nearer edge
    with pytest.raises(ValueError, match="wide_primitive"):
        ObstacleConfig(wide_primitive="middle")


def test_nearer_side_of_a_trunk_ahead_is_its_front():
    # a trunk of radius 0.2 m, 1 m ahead, 0.08 m right of the path; static world, walking at 1 m/s: the
    # minimum-TTC point is the front of the trunk (x = 0.08), not an edge of its visible face
    a = np.linspace(-1.2, 1.2, 41)  # angles of the visible half (front: a = 0)
    pos = np.column_stack([0.08 + 0.2 * np.sin(a), np.linspace(-0.3, 0.3, 41), 1.2 - 0.2 * np.cos(a)])
    v = np.array([0.0, 0.0, -1.0])
    cpa = closest_point_of_approach(pos, np.broadcast_to(v, pos.shape))[0]
    k = np.argmin(pos[:, 2] / -v[2])
    m_gt = motion_primitive(cpa[k])
    assert m_gt[0] < -0.9  # away from the front, which is right of the path
    side = nearer_side_cpa(pos, -v[2] / pos[:, 2], np.full(len(pos), 0.05), cpa, 0.05)
    assert side is not None and motion_primitive(side) @ m_gt > 0
    assert abs(side[0] - 0.08) < 0.05
