"""Geometry conventions (literal pins: axes, units, signs) and the relative-trajectory helpers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ttclab.geometry import (
    angular_size,
    closest_point_of_approach,
    expansion_ttc,
    landmark_trajectories,
    least_squares_velocity,
    lift_pixels,
    motion_primitive,
    project_points,
    relative_positions_from_poses,
    relative_trajectories,
    simulate_depth_noise_ttc,
    so3_exp,
    so3_log,
    time_to_collision,
)

K = np.array([[500.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])


# ----------------------------------------------------------------------------- convention pins
def test_pin_lift_axes_opencv():
    # principal point at 2 m is straight ahead; right of it is +x, below it is +y (OpenCV axes)
    q = lift_pixels(np.array([[320.0, 240.0], [420.0, 240.0], [320.0, 340.0]]), np.array([2.0, 2.0, 2.0]), K)
    np.testing.assert_allclose(q[0], [0.0, 0.0, 2.0])
    np.testing.assert_allclose(q[1], [100 * 2 / 500, 0.0, 2.0])  # x = (u − cx) Z / fx = 0.4 m
    np.testing.assert_allclose(q[2], [0.0, 100 * 2 / 400, 2.0])  # y = (v − cy) Z / fy = 0.5 m


def test_pin_depth_is_z_not_range():
    q = lift_pixels(np.array([[820.0, 240.0]]), np.array([3.0]), K)
    assert q[0, 2] == 3.0 and np.linalg.norm(q[0]) > 3.0


def test_pin_project_roundtrip_and_behind():
    pts = np.array([[0.4, -0.2, 2.0], [1.0, 1.0, -1.0]])
    uv, z = project_points(pts, K)
    np.testing.assert_allclose(uv[0], [320 + 500 * 0.2, 240 - 400 * 0.1])
    assert np.isnan(uv[1]).all() and z[1] == -1.0
    np.testing.assert_allclose(lift_pixels(uv[:1], z[:1], K), pts[:1])


def test_pin_ttc_head_on_units_seconds():
    # 2 m ahead, approaching at 1 m/s (v_z < 0 means approaching) → 2 s
    assert time_to_collision(np.array([0.0, 0, 2.0]), np.array([0.0, 0, -1.0])) == pytest.approx(2.0)
    assert time_to_collision(np.array([0.0, 0, 2.0]), np.array([0.0, 0, 1.0])) == np.inf
    assert time_to_collision(np.array([0.0, 0, -2.0]), np.array([0.0, 0, -1.0])) == np.inf  # behind


def test_pin_cpa_passing_and_receding():
    cpa, tau = closest_point_of_approach(np.array([4.0, 0, 10.0]), np.array([0.0, 0, -1.0]))
    np.testing.assert_allclose(cpa, [4.0, 0, 0])
    assert tau == pytest.approx(10.0)
    cpa, tau = closest_point_of_approach(np.array([1.0, 0, 5.0]), np.array([0.0, 0, 2.0]))  # receding
    np.testing.assert_allclose(cpa, [1.0, 0, 5.0])
    assert tau == 0.0


def test_pin_primitive_points_away_in_xz_plane():
    # CPA on the left (x < 0) → move right (+x); CPA on the right → move left; tie → (1, 0)
    np.testing.assert_allclose(motion_primitive(np.array([-1.0, 0.3, 0.0])), [1.0, 0.0])
    np.testing.assert_allclose(motion_primitive(np.array([1.0, -5.0, 0.0])), [-1.0, 0.0])
    np.testing.assert_allclose(motion_primitive(np.array([0.0, 0.5, 0.01])), [1.0, 0.0])
    m = motion_primitive(np.array([0.6, 0.0, 0.8]))
    np.testing.assert_allclose(m, [-0.6, -0.8])



def test_primitive_of_one_cpa_is_the_batch_one():
    """The single-CPA fast path gives the batch result bit for bit: ties, NaN, infinite, ordinary."""
    rng = np.random.default_rng(3)
    cpa = rng.normal(0, 1, (400, 3))
    cpa[::7] *= 0.01  # ties
    cpa[::11, 0] = np.nan
    cpa[5], cpa[6], cpa[8] = [0.0, 0.0, 0.0], [0.05, 1.0, 0.0], [np.inf, 0.0, 1.0]
    one = np.array([motion_primitive(c, 0.05) for c in cpa])
    np.testing.assert_array_equal(one, motion_primitive(cpa, 0.05))

def test_pin_least_squares_velocity_uses_timestamps():
    t = np.array([0.0, 0.04, 0.12, 0.16])  # a dropped frame: irregular spacing
    r = np.zeros((1, 4, 3))
    r[0, :, 2] = 5.0 - 1.5 * t
    np.testing.assert_allclose(least_squares_velocity(t, r)[0], [0, 0, -1.5], atol=1e-12)


# ----------------------------------------------------------------------------- relative trajectories
def test_relative_trajectories_matches_loop():
    rng = np.random.default_rng(1)
    M, W = 7, 4
    q = rng.normal(size=(M, W, 3))
    R = Rotation.random(W, random_state=2).as_matrix()
    s = rng.uniform(0.5, 2, W)
    out = relative_trajectories(q, s, R)
    for m in range(M):
        for k in range(W):
            np.testing.assert_allclose(out[m, k], R[-1].T @ R[k] @ (s[k] * q[m, k]), atol=1e-12)
    out0 = relative_trajectories(q, s, R, ref=0)
    np.testing.assert_allclose(out0[2, 3], R[0].T @ R[3] @ (s[3] * q[2, 3]), atol=1e-12)


def test_relative_trajectories_static_point_pure_rotation_is_constant():
    # a rotating camera at a fixed centre: r(t_k) of a static point is the same at every t_k
    W = 5
    R = Rotation.from_rotvec(np.outer(np.linspace(0, 0.3, W), [0, 1, 0])).as_matrix()
    x = np.array([0.5, -0.2, 4.0])
    q = np.einsum("kba,b->ka", R, x)[None]  # camera-frame observations R_kᵀ x
    r = relative_trajectories(q, np.ones(W), R)
    np.testing.assert_allclose(r[0], np.tile(R[-1].T @ x, (W, 1)), atol=1e-12)


def test_landmark_trajectories_both_frames():
    rng = np.random.default_rng(3)
    W = 3
    R = Rotation.random(W, random_state=4).as_matrix()
    t = rng.normal(size=(W, 3))
    s = np.array([1.0, 1.2, 0.8])
    p = rng.normal(size=(2, 3))
    cur = landmark_trajectories(p, s, R, t)
    own = landmark_trajectories(p, s, R, t, ref=None)
    np.testing.assert_allclose(cur[1, 2], R[-1].T @ (p[1] - t[2]), atol=1e-12)
    np.testing.assert_allclose(own[0, 1], R[1].T @ (p[0] - t[1]) / s[1], atol=1e-12)


def test_relative_positions_from_poses_rotation_compensation():
    W = 5
    T = np.tile(np.eye(4), (W, 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(np.outer(np.linspace(0, 0.2, W), [0, 1, 0])).as_matrix()
    x = np.array([[0.0, 0.0, 5.0]])
    comp = relative_positions_from_poses(x, T, compensate_rotation=True)
    raw = relative_positions_from_poses(x, T, compensate_rotation=False)
    assert np.ptp(comp, axis=1).max() < 1e-12  # no apparent motion
    assert np.ptp(raw[..., 0], axis=1).max() > 0.5  # rotation alone moves the point in camera axes


def test_expansion_ttc_equals_z_over_speed():
    t = np.linspace(0, 2, 201)
    z = 10.0 - 2.0 * t
    tau = expansion_ttc(angular_size(0.05, z), t)
    np.testing.assert_allclose(tau[5:-5], z[5:-5] / 2.0, rtol=2e-3)


def test_depth_noise_ttc_simulation():
    clean = simulate_depth_noise_ttc(4.0, 1.0, 0.0, n_samples=10)
    np.testing.assert_allclose(clean, 4.0)
    a = simulate_depth_noise_ttc(4.0, 1.0, 0.01, n_samples=500)
    b = simulate_depth_noise_ttc(4.0, 1.0, 0.03, n_samples=500)
    ia = np.percentile(a, 75) - np.percentile(a, 25)
    ib = np.percentile(b, 75) - np.percentile(b, 25)
    assert ib > 2 * ia


def test_first_order_noise_matches_monte_carlo():
    from ttclab.geometry import ttc_noise_first_order

    for window in (5, 10):
        mc = simulate_depth_noise_ttc(3.0, 1.0, 0.005, window=window, n_samples=4000, seed=1)
        rel = np.std(mc[np.isfinite(mc)]) / 3.0
        assert rel == pytest.approx(ttc_noise_first_order(3.0, 1.0, 0.005, window), rel=0.25)
    assert ttc_noise_first_order(3.0, 1.0, 0.01, 10) < ttc_noise_first_order(3.0, 1.0, 0.01, 5)


def test_velocity_standard_error_matches_linregress():
    from scipy import stats

    from ttclab.geometry import least_squares_velocity, velocity_standard_error

    rng = np.random.default_rng(3)
    t = np.array([0.0, 0.04, 0.08, 0.13, 0.16])  # uneven timestamps
    r = rng.normal(size=(4, 5, 3))
    mask = np.ones((4, 5), bool)
    mask[1, 2] = False  # one missing sample
    mask[3, 2:] = False  # two samples only: no residual, NaN
    v = least_squares_velocity(t, r, mask)
    se = velocity_standard_error(t, r, v, mask)
    for m in range(3):
        keep = mask[m]
        for axis in range(3):
            fit = stats.linregress(t[keep], r[m, keep, axis])
            assert v[m, axis] == pytest.approx(fit.slope, rel=1e-9)
            assert se[m, axis] == pytest.approx(fit.stderr, rel=1e-9)
    assert np.isnan(se[3]).all()


@pytest.mark.parametrize("n", [2, 3, 5, 8, 11])
def test_least_squares_fit_is_velocity_and_standard_error(n):
    """The compiled one-pass fit gives least_squares_velocity and velocity_standard_error (any window length,
    missing samples, NaN at masked samples, tracks with too few samples or no time spread)."""
    from ttclab.geometry import least_squares_fit, velocity_standard_error

    rng = np.random.default_rng(n)
    t = np.sort(rng.uniform(-0.5, 0.0, n))
    r = rng.normal(0, 3, (50, n, 3))
    r[0] = -0.0
    mask = rng.random((50, n)) > 0.3
    r[~mask & (rng.random((50, n)) > 0.5)] = np.nan  # masked samples are ignored, NaN or not
    v, se = least_squares_fit(t, r, mask, min_samples=3)
    v_ref = least_squares_velocity(t, r, mask)
    v_ref[mask.sum(axis=1) < 3] = np.nan
    np.testing.assert_allclose(v, v_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(se, velocity_standard_error(t, r, v_ref, mask), rtol=1e-12, atol=1e-12)
    assert np.array_equal(np.isnan(v), np.isnan(v_ref))
    t_flat = np.zeros(n)  # no time spread: no velocity
    assert np.isnan(least_squares_fit(t_flat, r, mask)[0]).all()
    from ttclab.geometry import _sum_samples

    assert _sum_samples(r).tobytes() == r.sum(axis=1).tobytes()  # numpy's own order, zeros' signs too


def test_pin_so3_exp_right_hand_and_matches_scipy():
    # a quarter turn about +z takes x̂ to ŷ (right-handed); tiny, zero and near-π angles included
    assert np.allclose(so3_exp(np.array([[0.0, 0.0, np.pi / 2]]))[0] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    rng = np.random.default_rng(4)
    v = np.concatenate([rng.normal(0, 0.8, (50, 3)), rng.normal(0, 1e-10, (3, 3)), np.zeros((1, 3))])
    v[:4] *= (np.pi - 1e-6) / np.linalg.norm(v[:4], axis=1, keepdims=True)
    R = Rotation.from_rotvec(v).as_matrix()
    assert np.allclose(so3_exp(v), R, atol=1e-12)
    assert np.allclose(so3_log(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-9)
