"""Rigid movers that carry most of a window's tracks (``ttclab.movers``), on analytic windows."""

from __future__ import annotations

import numpy as np
import pytest

from ttclab.movers import MoverConfig, mover_tracks, reject_movers, track_residuals
from ttclab.obstacles import link_components
from ttclab.sba import SBAConfig, solve_window

T_S = np.arange(5) * 0.04  # five frames at 25 Hz
EGO = np.array([0.0, 0.0, 1.0])  # the camera walks forward at 1 m/s, no rotation


def _window(n_static=40, n_mover=120, mover_velocity=(1.5, 0.0, 0.0), seed=0):
    """(points_cam (M, 5, 3), mask, is_mover (M,)): exact lifted points of a static world and one mover.

    The static points are far (8–15 m), the mover's near (2–2.6 m, a 0.6 m cube): with inverse-depth²
    weights the mover carries most of the weight, as a textured pedestrian does.
    """
    rng = np.random.default_rng(seed)
    n = n_static
    static = np.stack([rng.uniform(-6, 6, n), rng.uniform(-2, 1, n), rng.uniform(8, 15, n)], axis=1)
    mover = np.array([0.3, -0.3, 2.0]) + rng.uniform(0, 0.6, (n_mover, 3))
    pts = []
    for t in T_S:
        c = EGO * t
        world = np.concatenate([static, mover + np.asarray(mover_velocity) * t])
        pts.append(world - c)  # camera axes = world axes (no rotation)
    q = np.stack(pts, axis=1)
    is_mover = np.r_[np.zeros(n_static, bool), np.ones(n_mover, bool)]
    return q, np.ones(q.shape[:2], bool), is_mover


def test_link_components_by_hand():
    # 0–1 are 0.2 m apart (linked at link_m 0.3), 2 is 1 m away; 3–4 at 10 m depth link through the
    # depth-proportional part (0.3 + 0.1·10 = 1.3 m > 1.2 m)
    p = np.array([[0, 0, 1], [0.2, 0, 1], [1.2, 0, 1], [0, 0, 10], [1.2, 0, 10]], float)
    n, lab = link_components(p, 0.3, 0.1)
    assert n == 3 and lab.tolist() == [0, 0, 1, 2, 2]
    assert link_components(np.zeros((0, 3)), 0.3, 0.1)[0] == 0


def test_mover_that_carries_the_window_is_dropped_and_the_ego_motion_recovered():
    q, mask, is_mover = _window()
    sba = SBAConfig(scale_prior_lambda=1.0)
    base = solve_window(q, mask, sba)
    assert base.ok
    truth = EGO * T_S[:, None]  # camera centres in the window's world (camera 0)
    base_err = np.abs(base.t - truth).max()
    assert base_err > 0.05, "the plain robust BA should follow the mover here (else the test shows nothing)"
    out = reject_movers(q, mask, base, sba, MoverConfig(enabled=True))
    assert not out.inliers[is_mover].any() and out.inliers[~is_mover].all()
    assert np.abs(out.t - truth).max() < 1e-3
    assert set(out.outliers.tolist()) == set(np.flatnonzero(is_mover).tolist())
    assert sorted(mover_tracks(out).tolist()) == np.flatnonzero(is_mover).tolist()
    assert len(mover_tracks(base)) == 0
    # the static world fits exactly under the new poses, the mover does not
    res = track_residuals(q, mask, out, sba)
    assert res[~is_mover].max() < 1e-6 < res[is_mover].min()


def test_static_world_is_left_alone():
    q, mask, _ = _window(mover_velocity=(0.0, 0.0, 0.0))  # the "mover" stands still: a static box
    sba = SBAConfig(scale_prior_lambda=1.0)
    base = solve_window(q, mask, sba)
    out = reject_movers(q, mask, base, sba, MoverConfig(enabled=True))
    assert out is base


def test_applies_only_with_accurate_depth_and_config_errors():
    conf = MoverConfig(enabled=True, max_depth_rel_error=0.05)
    assert conf.applies(0.02) and not conf.applies(0.1) and not conf.applies(None)
    assert not MoverConfig(enabled=False).applies(0.0)
    with pytest.raises(ValueError, match="max_rest_ratio"):
        MoverConfig(max_rest_ratio=1.5)


def test_static_near_group_is_kept_when_the_rest_cannot_fix_the_path():
    # a static trunk at 0.8–1 m carries 150 tracks; 14 far tracks (18 m, near the optical axis) carry a
    # common depth error that alternates by ±0.1 m per frame (a depth frame's scale). Without the trunk
    # the far tracks fit themselves exactly on a path that jumps by 0.2 m every 40 ms: no ego-motion
    rng = np.random.default_rng(0)
    trunk = np.stack(
        [rng.uniform(-0.2, 0.2, 150), rng.uniform(-0.5, 0.5, 150), rng.uniform(0.8, 1.0, 150)], 1
    )
    far = np.stack([rng.uniform(-0.3, 0.3, 14), rng.uniform(-0.3, 0.3, 14), rng.uniform(17.5, 18.5, 14)], 1)
    offset_m = np.array([0.0, 0.1, -0.1, 0.1, -0.1])
    frames = []
    for k, t in enumerate(T_S):
        f = far - EGO * t
        frames.append(np.concatenate([trunk - EGO * t, f * (1 + offset_m[k] / f[:, 2:3])]))
    q = np.stack(frames, axis=1)
    mask = np.ones(q.shape[:2], bool)
    sba = SBAConfig(scale_prior_lambda=1.0)
    base = solve_window(q, mask, sba)
    assert base.ok and base.inliers.all()
    assert np.abs(base.t - EGO * T_S[:, None]).max() < 0.01
    ungated = reject_movers(q, mask, base, sba, MoverConfig(enabled=True, max_rest_path_rms_m=None))
    assert ungated.inliers.sum() == 14, "without the path test the trunk is taken for a mover"
    assert np.abs(np.diff(ungated.t[:, 2])).max() > 0.15  # ... and the path jumps
    assert reject_movers(q, mask, base, sba, MoverConfig(enabled=True)) is base
    with pytest.raises(ValueError, match="max_rest_path_rms_m"):
        MoverConfig(max_rest_path_rms_m=0.0)
