"""``ttclab.reprojection``: camera poses from bearings with known landmarks, and their fusion with the
BA's (analytic windows: the truth is the generator's poses; hand-worked information matrices)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ttclab.geometry import project_points
from ttclab.reprojection import (
    ReprojectionConfig,
    depth_rotation_information,
    fuse_centres,
    fuse_rotations,
    path_roughness,
    refine_poses,
    resect_poses,
    resect_translations,
)
from ttclab.sba import SBAConfig, solve_window

K = np.array([[320.0, 0, 320], [0, 320.0, 200], [0, 0, 1]])


def _walk(n_tracks=300, n_frames=5, seed=0):
    """A camera walking forward 4 cm per frame with a small sway among static points 3–6 m ahead
    (a narrow depth band: a forward shift and a depth scale look alike there)."""
    rng = np.random.default_rng(seed)
    P = np.c_[rng.uniform(-3, 3, n_tracks), rng.uniform(-1.5, 1.0, n_tracks), rng.uniform(3, 6, n_tracks)]
    k = np.arange(n_frames)
    c = np.c_[0.01 * np.sin(k), 0.005 * np.cos(2 * k), 0.04 * k]
    R = Rotation.from_rotvec(np.c_[0.01 * np.sin(k), 0.02 * k, np.zeros(n_frames)]).as_matrix()
    # frame 0 is the world (the BA's gauge)
    c = (c - c[0]) @ R[0]
    R = np.einsum("ba,kbc->kac", R[0], R)
    pc = np.einsum("kba,mkb->mka", R, P[:, None, :] - c[None])  # R_kᵀ (p − c_k)
    uv = np.stack([project_points(pc[:, j], K)[0] for j in range(n_frames)], axis=1)
    return P, R, c, pc, uv


def _rays(uv):
    return (uv - K[:2, 2]) / K[0, 0]


def test_exact_bearings_recover_the_centres_from_a_wrong_start():
    P, R, c, _, uv = _walk()
    c0 = c + np.array([0.0, 0.0, 0.03]) * np.arange(5)[:, None]  # forward errors of up to 12 cm
    got, refined = resect_translations(_rays(uv), np.ones(uv.shape[:2], bool), P, R, c0, K[0, 0])
    assert refined.all()
    np.testing.assert_allclose(got, c, atol=1e-9)


def test_per_frame_depth_offsets_no_longer_move_the_centres():
    """Every depth of frame k off by δ_k (a depth frame taken ±20 ms away from the RGB frame at 0.36 m/s):
    the SBA's centres move along the view; the bearings' centres move less than half as much."""
    P, R, c, pc, uv = _walk()
    delta = np.array([0.0, 0.007, -0.007, 0.006, -0.005])
    q = pc * (1.0 + delta[None, :, None] / pc[..., 2:3])  # z + δ along each ray
    mask = np.ones(uv.shape[:2], bool)
    sba = solve_window(q, mask, SBAConfig(weights="inverse_depth_sq", scale_prior_lambda=1.0))  # `default`
    assert sba.ok

    def rel_err(t):
        return np.abs((t - t[-1]) - (c - c[-1])).max()

    before = rel_err(sba.t)
    after = rel_err(refine_poses(sba, uv, mask, K, conf=ReprojectionConfig(fuse=False)).t)
    assert before > 1.5e-3  # the depth offsets reach the BA centres (mm level)
    assert after < 0.6 * before  # halved here (the BA rotations and landmarks keep part of the offsets)


def test_too_few_points_keep_the_ba_centre_and_no_estimate_passes_through():
    P, R, c, _, uv = _walk(n_tracks=40)
    mask = np.ones(uv.shape[:2], bool)
    mask[5:, 2] = False  # frame 2 keeps 5 observations < min_points 8
    c0 = c + 0.02
    got, refined = resect_translations(_rays(uv), mask, P, R, c0, K[0, 0], ReprojectionConfig(min_points=8))
    assert not refined[2] and refined[[0, 1, 3, 4]].all()
    np.testing.assert_array_equal(got[2], c0[2])
    np.testing.assert_allclose(got[[0, 1, 3, 4]], c[[0, 1, 3, 4]], atol=1e-9)
    bad = solve_window(np.full((3, 2, 3), np.nan), np.zeros((3, 2), bool), SBAConfig())
    assert not bad.ok and refine_poses(bad, np.zeros((3, 2, 2)), np.zeros((3, 2), bool), K) is bad


def _angle_deg(Ra, Rb):
    return np.degrees(np.linalg.norm(Rotation.from_matrix(np.swapaxes(Ra, -1, -2) @ Rb).as_rotvec(), axis=-1))


def test_exact_bearings_recover_rotations_and_centres_from_a_wrong_start():
    """Motion-only BA: 1.5° rotation errors and 5 cm centre errors at the start, the generator's poses
    recovered (a translation-only solve with those rotations held fixed cannot do it)."""
    P, R, c, _, uv = _walk()
    R0 = R @ Rotation.from_rotvec(np.tile(np.radians([0.5, -1.2, 0.7]), (5, 1))).as_matrix()
    c0 = c + np.array([0.03, -0.02, 0.03])
    mask = np.ones(uv.shape[:2], bool)
    conf = ReprojectionConfig(iterations=4)
    got_R, got_c, solved, resid, _ = resect_poses(_rays(uv), mask, P, R0, c0, K[0, 0], conf)
    assert solved.all() and (resid < 1e-6).all()
    assert _angle_deg(got_R, R).max() < 1e-7
    np.testing.assert_allclose(got_c, c, atol=1e-8)
    fixed, _ = resect_translations(_rays(uv), mask, P, R0, c0, K[0, 0])
    assert np.abs(fixed - c).max() > 0.05  # a held rotation error becomes a centre error


def test_resect_poses_solves_only_the_given_frames_and_skips_missing_observations():
    """``frames`` leaves a frame unsolved at its start pose; NaN rays and landmarks are not used (the
    others still give the exact poses) and a frame behind every landmark is not solved."""
    P, R, c, _, uv = _walk()
    R0 = R @ Rotation.from_rotvec(np.tile(np.radians([0.3, -0.4, 0.2]), (5, 1))).as_matrix()
    c0 = c + np.array([0.02, -0.01, 0.02])
    rays = _rays(uv)
    rays[::7, 1] = np.nan  # missing observations of frame 1
    P_nan = P.copy()
    P_nan[::11] = np.nan  # unknown landmarks
    mask = np.ones(uv.shape[:2], bool)
    frames = np.array([True, True, False, True, True])
    conf = ReprojectionConfig(iterations=4)
    got_R, got_c, solved, resid, info = resect_poses(rays, mask, P_nan, R0, c0, K[0, 0], conf, frames)
    np.testing.assert_array_equal(solved, frames)
    np.testing.assert_array_equal(got_R[2], R0[2])
    np.testing.assert_array_equal(got_c[2], c0[2])
    assert np.isinf(resid[2]) and not info[2].any()
    assert _angle_deg(got_R[frames], R[frames]).max() < 1e-7
    np.testing.assert_allclose(got_c[frames], c[frames], atol=1e-8)
    behind = c0.copy()
    behind[3] = [0.0, 0.0, 10.0]  # every landmark (z ≤ 6 m) behind camera 3
    _, got_c, solved, resid, _ = resect_poses(rays, mask, P, R0, behind, K[0, 0], conf)
    assert not solved[3] and np.isinf(resid[3]) and solved[[0, 1, 2, 4]].all()
    np.testing.assert_array_equal(got_c[3], behind[3])


def test_anchored_refinement_repairs_a_broken_ba_rotation():
    """The BA's poses 4–10° off (what noisy depth of a few near points gives): anchored on the current
    frame's lifted points, the relative rotations and centres come back to the generator's."""
    P, R, c, pc, uv = _walk()
    mask = np.ones(uv.shape[:2], bool)
    sba = solve_window(pc, mask, SBAConfig())
    assert sba.ok
    wrong = Rotation.from_rotvec(np.radians(np.c_[[10.0, -6, 4, -5, 0], [3.0, 4, -4, 2, 0], np.zeros(5)]))
    shift = np.r_[[[0.1, -0.05, 0.08]] * 4, [[0.0, 0.0, 0.0]]]  # the current pose is right
    broken = dataclasses.replace(sba, R=sba.R @ wrong.as_matrix(), t=sba.t + shift)
    conf = ReprojectionConfig(rotation=True, anchor="current", fuse=False, iterations=4)
    got = refine_poses(broken, uv, mask, K, conf=conf, points_cam=pc)
    rel = lambda RR: np.einsum("ba,wbc->wac", RR[-1], RR)  # noqa: E731  R_nᵀ R_k
    assert _angle_deg(rel(broken.R), rel(R)).max() > 5.0
    assert _angle_deg(rel(got.R), rel(R)).max() < 1e-6
    # centres relative to the current camera, in its axes
    np.testing.assert_allclose((got.t - got.t[-1]) @ got.R[-1], (c - c[-1]) @ R[-1], atol=1e-8)
    np.testing.assert_allclose(got.R[0], np.eye(3), atol=1e-12)  # the BA's gauge: world = camera 0
    # the anchor held the BA's landmarks for the current frame: each still projects onto its ray there
    y = (got.landmarks - got.t[-1]) @ got.R[-1]
    np.testing.assert_allclose(y[:, :2] / y[:, 2:], _rays(uv[:, -1]), atol=1e-9)


def test_depth_rotation_information_hand_worked():
    """Two points at (±1, 0, 2) m with 10 % depth error: centred ±x̂, [x̂]×ᵀ[x̂]× = diag(0, 1, 1) each and
    w = 1 / (2 (0.1 · 2)²) = 12.5, so I = 25 · diag(0, 1, 1) (no information about a turn about x̂)."""
    q = np.array([[[1.0, 0.0, 2.0]], [[-1.0, 0.0, 2.0]]])  # (M=2, W=1, 3)
    info = depth_rotation_information(q, np.ones((2, 1), bool), 0.1)
    np.testing.assert_allclose(info[0], 25.0 * np.diag([0.0, 1.0, 1.0]), atol=1e-12)


def test_rotation_fusion_weights_by_information():
    Rd = np.stack([np.eye(3)] * 3)
    Rb = Rotation.from_rotvec([[0, 0.02, 0]] * 3).as_matrix()
    info = np.eye(3) * 100.0
    info_d = np.stack([info, np.zeros((3, 3)), info])
    info_b = np.stack([info, info, np.zeros((3, 3))])
    got = Rotation.from_matrix(fuse_rotations(Rd, Rb, info_d, info_b)).as_rotvec()
    np.testing.assert_allclose(got[0], [0, 0.01, 0], atol=1e-12)  # equal information: half-way
    np.testing.assert_allclose(got[1], [0, 0.02, 0], atol=1e-12)  # no depth information: the bearings'
    np.testing.assert_allclose(got[2], [0, 0.0, 0], atol=1e-12)  # no bearing information: the BA's


def test_config_is_validated():
    with pytest.raises(ValueError, match="iterations"):
        ReprojectionConfig(iterations=0)
    with pytest.raises(ValueError, match="huber_px"):
        ReprojectionConfig(huber_px=0.0)
    with pytest.raises(ValueError, match="anchor"):
        ReprojectionConfig(anchor="first")


def test_fusion_keeps_the_smoother_path():
    """A straight path has roughness 0 and wins outright; equal roughness gives the midpoint."""
    k = np.arange(5.0)[:, None]
    line = np.c_[0.01 * k, 0 * k, 0.04 * k]
    wobble = line + np.array([[0, 0, 0.003], [0, 0, -0.003], [0, 0, 0.003], [0, 0, -0.003], [0, 0, 0.003]])
    assert path_roughness(line) == pytest.approx(0.0, abs=1e-18)
    # independently: the residuals of numpy's straight-line fit
    z = wobble[:, 2]
    res = z - np.polyval(np.polyfit(np.arange(5.0), z, 1), np.arange(5.0))
    assert path_roughness(wobble) == pytest.approx(np.sum(res**2) / 3)
    np.testing.assert_allclose(fuse_centres(line, wobble), line, atol=1e-12)  # smooth depth path: kept
    np.testing.assert_allclose(fuse_centres(wobble, line), line, atol=1e-12)  # smooth bearings: taken
    other = line - (wobble - line)
    # equal roughness: the midpoint
    np.testing.assert_allclose(fuse_centres(wobble, other), line, atol=1e-15)
