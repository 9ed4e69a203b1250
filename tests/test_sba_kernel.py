"""``ttclab.sba_kernel``: the compiled rank-3 path against the Python solver (``_solve_once_reference`` in the
Python robust loop), which shares no code with it, on windows with noise, missing observations, moving
clusters (several robust rounds), the scale prior and warm starts; the hand-offs to the Python loop."""

from __future__ import annotations

import numpy as np
import pytest

from ttclab import sba
from ttclab.sba import SBAConfig, solve_window, synthetic_window
from ttclab.sba_kernel import degeneracy_code, landmarks


def reference(points_cam, mask, conf, init=None):
    """solve_window entirely in Python: the robust loop around the reference solver."""
    points_cam, mask, w = sba._prepare(points_cam, mask, None, conf)
    usable = (w > 0).sum(axis=1) >= 2
    qT, wT = sba.frame_major(np.ascontiguousarray(points_cam), mask, np.ascontiguousarray(w))
    Y0 = None
    if init is not None:
        Y0 = (init[0][:, None, None] * init[1]).transpose(0, 2, 1).reshape(-1, 3)
    return sba._robust_loop(qT, wT, usable, (wT > 0).sum(axis=0), Y0, conf, sba._solve_once_reference)


def windows():
    rng = np.random.default_rng(5)
    for lam in (0.0, 10.0):
        for noise in (0.0, 0.01, 0.05, 0.2):
            for N in (2, 3, 5, 8):
                for seed in range(3):
                    q, m, _ = synthetic_window(80, N, noise_rel=noise, seed=seed, missing=0.2)
                    if seed == 1:  # a cluster moving with the frames: the robust loop drops it
                        q[:12] += rng.normal(scale=0.3, size=(12, 1, 3)) * np.arange(N)[None, :, None]
                    yield q, m, SBAConfig(scale_prior_lambda=lam)


def assert_same(a, b, tol=1e-10):
    assert a.reason == b.reason
    if a.reason:
        return
    np.testing.assert_allclose(a.s, b.s, atol=tol)
    np.testing.assert_allclose(a.R, b.R, atol=tol)
    np.testing.assert_allclose(a.t, b.t, atol=tol * max(1.0, np.abs(b.t).max()))
    np.testing.assert_allclose(a.landmarks, b.landmarks, atol=tol * max(1.0, np.nanmax(np.abs(b.landmarks))))
    assert a.cost == pytest.approx(b.cost, rel=1e-8, abs=1e-14)
    assert np.array_equal(a.inliers, b.inliers) and np.array_equal(a.outliers, b.outliers)
    assert (a.rank, a.rounds, a.certified) == (b.rank, b.rounds, b.certified)
    assert [(h["round"], h["n_tracks"], h["certified"]) for h in a.history] == [
        (h["round"], h["n_tracks"], h["certified"]) for h in b.history
    ]


def test_compiled_path_matches_python_solver():
    rounds = []
    for q, m, conf in windows():
        a, b = solve_window(q, m, conf), reference(q, m, conf)
        assert_same(a, b)
        rounds.append(b.rounds)
    assert max(rounds) >= 1  # the moving clusters made the loop drop tracks and re-solve warm-started


def test_compiled_path_with_a_given_start():
    q, m, gt = synthetic_window(120, 5, noise_rel=0.02, seed=4, missing=0.1)
    init = (np.ones(5), np.tile(np.eye(3), (5, 1, 1)))
    conf = SBAConfig()
    assert_same(solve_window(q, m, conf, init=init), reference(q, m, conf, init))


def test_windows_the_kernel_hands_back():
    # rank 3 not certified (50 % noise on 8 tracks): the Python loop climbs the staircase
    q, m, _ = synthetic_window(8, 4, noise_rel=0.5, seed=0, rot_sigma_rad=2.0, trans_sigma_m=2, missing=0.3)
    conf = SBAConfig(robust_max_rounds=0, min_tracks=4)
    points_cam, mask, w = sba._prepare(q, m, None, conf)
    qT, wT = sba.frame_major(np.ascontiguousarray(points_cam), mask, np.ascontiguousarray(w))
    usable = (w > 0).sum(axis=1) >= 2
    assert sba._solve_compiled(qT, wT, usable, (wT > 0).sum(axis=0), None, conf) is None
    res = solve_window(q, m, conf)
    assert res.rank == 4
    assert_same(res, reference(q, m, conf))
    # degenerate windows: the code of the kernel and the message of the Python check agree
    q, m, _ = synthetic_window(30, 4, seed=1)
    cases = {0: (q, m), 3: (q, np.where(np.arange(4) == 2, False, m))}
    line = np.linspace(0, 1, 30)[:, None] * np.array([1.0, 0.5, 2.0]) + np.array([0, 0, 4.0])
    ql = np.repeat(line[:, None, :], 4, axis=1) + 0.1 * np.arange(4)[None, :, None]
    cases[5] = (ql, np.ones((30, 4), bool))
    for code, (qq, mm) in cases.items():
        qT = np.ascontiguousarray(np.where(mm[..., None], qq, 0.0).transpose(1, 0, 2))
        wT = np.ascontiguousarray(sba.observation_weights(qq, mm, "inverse_depth_sq").T)
        assert degeneracy_code(qT, wT, 6, 1e-6) == code
        assert (sba._degenerate_reason(qT, wT, SBAConfig()) is None) == (code == 0)
        assert_same(solve_window(qq, mm), reference(qq, mm, SBAConfig()))


def test_landmarks_by_hand():
    """Two frames, one track: frame 1 is frame 0 scaled by 2 and shifted by (1, 0, 0); weights 1 and 3."""
    qT = np.array([[[1.0, 2.0, 4.0]], [[0.5, 1.0, 2.0]]])
    wT = np.array([[1.0], [3.0]])
    s, R, t = np.array([1.0, 2.0]), np.tile(np.eye(3), (2, 1, 1)), np.array([[0.0, 0, 0], [1.0, 0, 0]])
    p, res_sq, wres = landmarks(qT, wT, s, R, t)
    # world points (1, 2, 4) and (2, 2, 4); p = (1·1 + 3·2)/4 = 1.75
    np.testing.assert_allclose(p, [[1.75, 2.0, 4.0]])
    np.testing.assert_allclose(res_sq, [[0.75**2], [0.25**2]])
    np.testing.assert_allclose(wres, [0.75**2 + 3 * 0.25**2])
    p, _, wres = landmarks(qT, np.zeros((2, 1)), s, R, t)
    assert np.isnan(p).all() and wres[0] == 0.0  # no observation: no landmark
