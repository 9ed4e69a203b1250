"""Optical expansion against analytic scenes: an approached plane (η = v/Z), pure rotation (η = 0)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ttclab.expansion import ExpansionConfig, _neighbours_within, derotate_observations, optical_expansion

K = np.array([[300.0, 0, 160], [0, 300.0, 100], [0, 0, 1]])
T_S = np.array([-0.16, -0.12, -0.08, -0.04, 0.0])


def _observe(points_w, cam_pos, cam_R):
    """Pixels (M, W, 2) of world points seen by cameras at cam_pos (W, 3) with camera-to-world cam_R."""
    out = []
    for c, R in zip(cam_pos, cam_R):
        p = (points_w - c) @ R  # world -> camera: R^T (x - c)
        out.append((p[:, :2] / p[:, 2:3]) * K[0, 0] + K[:2, 2])
    return np.stack(out, axis=1), p[:, 2]


def _plane(n=120, z=2.0, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.8, 0.8, n), rng.uniform(-0.5, 0.5, n), np.full(n, z)])


@pytest.mark.parametrize("yaw_rate", [0.0, 1.5])
def test_approached_plane_gives_inverse_ttc(yaw_rate):
    pts = _plane(z=2.0)
    v = 1.0  # camera moves forward at 1 m/s: at t = 0 the plane is 2 m away -> TTC 2 s, η = 0.5
    cam_pos = np.column_stack([np.zeros(5), np.zeros(5), v * T_S])
    cam_R = Rotation.from_euler("y", (yaw_rate * T_S)[:, None]).as_matrix()  # rotating while approaching
    uv, z_now = _observe(pts, cam_pos, cam_R)
    res = optical_expansion(uv, T_S, z_now, K, None, 320, R=cam_R)
    ok = np.isfinite(res.inv_ttc)
    assert ok.mean() > 0.8
    np.testing.assert_allclose(res.inv_ttc[ok], 0.5, atol=1e-6)  # exact: s_k = 1 + η x_k


def test_pure_rotation_gives_no_expansion_when_compensated():
    pts = _plane(z=1.0)
    cam_pos = np.zeros((5, 3))
    cam_R = Rotation.from_euler("xyz", np.column_stack([0.5 * T_S, 1.6 * T_S, 0.3 * T_S])).as_matrix()
    uv, z_now = _observe(pts, cam_pos, cam_R)
    res = optical_expansion(uv, T_S, z_now, K, None, 320, R=cam_R)
    ok = np.isfinite(res.inv_ttc)
    assert ok.mean() > 0.8 and np.abs(res.inv_ttc[ok]).max() < 1e-6
    # without the compensation the same rotation looks like scale change for off-centre groups
    raw = optical_expansion(uv, T_S, z_now, K, None, 320, R=None)
    assert np.nanmax(np.abs(raw.inv_ttc)) > 0.05


def test_noise_model_and_groups_at_other_depths():
    rng = np.random.default_rng(3)
    near, far = _plane(80, z=1.0, seed=1), _plane(80, z=4.0, seed=2)
    pts = np.vstack([near, far])
    cam_pos = np.column_stack([np.zeros(5), np.zeros(5), 0.5 * T_S])  # 0.5 m/s: η = 0.5 near, 0.125 far
    uv, z_now = _observe(pts, cam_pos, np.tile(np.eye(3), (5, 1, 1)))
    uv_noisy = uv + rng.normal(0, 0.5, uv.shape)
    res = optical_expansion(uv_noisy, T_S, z_now, K, None, 320, conf=ExpansionConfig(pixel_sigma=0.5))
    ok = np.isfinite(res.inv_ttc)
    truth = np.where(z_now < 2, 0.5, 0.125)
    z = (res.inv_ttc[ok] - truth[ok]) / res.sigma[ok]
    # the depth test keeps the groups on one surface; the standard error covers the noise
    assert np.median(np.abs(res.inv_ttc[ok] - truth[ok])) < 0.15
    assert np.mean(np.abs(z) < 3) > 0.9


def test_derotate_observations_convention():
    """Convention pin: a pixel seen by a camera yawed by +10° maps to where the current camera sees it."""
    R = np.stack([Rotation.from_euler("y", 10, degrees=True).as_matrix(), np.eye(3)])
    p = np.array([[0.3, 0.1, 2.0]])  # world point; camera 0 rotated, camera 1 at identity (now)
    uv, _ = _observe(p, np.zeros((2, 3)), R)
    x = derotate_observations(uv, R, K)
    np.testing.assert_allclose(x[0, 0], x[0, 1], atol=1e-12)
    np.testing.assert_allclose(x[0, 1], [0.15, 0.05], atol=1e-12)


@pytest.mark.parametrize("seed", range(12))
def test_neighbour_search_is_the_brute_force_one(seed):
    """The sweep's groups against all pairwise distances: the k nearest within the radius, nearest first,
    the point itself leading (rounded coordinates make duplicates and equal distances; a dense cluster and a
    lone far point; one point, or all points at one place)."""
    rng = np.random.default_rng(seed)
    m, k, radius = int(rng.integers(1, 300)), int(rng.integers(2, 12)), float(rng.uniform(0.02, 1.0))
    k = min(k, m)
    p = rng.uniform(-1, 1, (m, 2))
    if seed % 2:
        p = np.round(p, 1)
    if seed % 3 == 2:  # a dense cluster, a sparse field and one far point
        p[: m // 2] = rng.normal(0.3, 0.01, (m // 2, 2))
        p[-1] = (9.0, -7.0)
    if seed == 4:
        p[:] = 0.25
    nb, member = _neighbours_within(p, np.argsort(p[:, 0], kind="stable"), k, radius)
    d2 = ((p[:, None] - p[None]) ** 2).sum(-1)
    for i in range(m):
        near = np.flatnonzero(d2[i] <= radius**2)
        want = np.sort(d2[i, near])[:k]  # distances of the k nearest (ties make the indices ambiguous)
        got = nb[i, member[i]]
        assert got[0] == i and len(got) == min(k, len(near)) and len(set(got)) == len(got)
        np.testing.assert_array_equal(d2[i, got][1:], want[1:])
        assert np.all(d2[i, got] <= radius**2)
