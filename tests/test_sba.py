"""Certified scaled bundle adjustment: exact recovery, certificates, optimality vs local and SDP solvers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ttclab.sba import (
    SBAConfig,
    build_reduced_problem,
    observation_weights,
    solve_window,
    synthetic_window,
    window_cost,
)
from ttclab.sba_local import solve_window_local


def make_window(M=60, N=5, seed=0, noise=0.0, rot_sigma=0.1, trans_sigma=0.5, scale_sigma=0.1, p_missing=0.0):
    """Random static scene seen from N cameras: q_kj = R_kᵀ(p_j − t_k)/s_k, frame 0 = world."""
    rng = np.random.default_rng(seed)
    P = rng.uniform([-5, -2, 3], [5, 2, 15], (M, 3))
    R = Rotation.from_rotvec(rng.normal(0, rot_sigma, (N, 3))).as_matrix()
    R[0] = np.eye(3)
    t = rng.normal(0, trans_sigma, (N, 3))
    t[0] = 0
    s = np.exp(rng.normal(0, scale_sigma, N))
    s[0] = 1
    q = np.einsum("kba,mkb->mka", R, P[:, None, :] - t[None]) / s[None, :, None]
    q = q * (1 + noise * rng.standard_normal((M, N, 1)))
    mask = rng.random((M, N)) >= p_missing
    mask[np.arange(M), rng.integers(0, N, M)] = True  # every track seen twice at least
    mask[np.arange(M), (rng.integers(1, N, M) + np.argmax(mask, axis=1)) % N] = True
    return q, mask, dict(P=P, R=R, t=t, s=s)


@pytest.mark.parametrize("N", [2, 3, 5, 10])
@pytest.mark.parametrize("p_missing", [0.0, 0.3])
def test_noise_free_exact_recovery_and_certificate(N, p_missing):
    q, mask, gt = make_window(M=80, N=N, seed=N, p_missing=p_missing)
    res = solve_window(q, mask, SBAConfig())
    assert res.ok and res.certified and res.rank == 3
    np.testing.assert_allclose(res.s, gt["s"], atol=1e-6)
    np.testing.assert_allclose(res.R, gt["R"], atol=1e-6)
    np.testing.assert_allclose(res.t, gt["t"], atol=1e-6)
    np.testing.assert_allclose(res.landmarks, gt["P"], atol=1e-6)
    assert res.cost < 1e-10
    assert len(res.outliers) == 0


def test_reduced_cost_equals_explicit_elimination():
    """tr(YᵀQY) equals the minimum over t, p of the full cost, computed by dense least squares."""
    q, mask, _ = make_window(M=12, N=4, seed=3, noise=0.05, p_missing=0.2)
    w = observation_weights(q, mask, "inverse_depth_sq")
    red = build_reduced_problem(np.where(mask[..., None], q, 0), w)
    rng = np.random.default_rng(0)
    B = np.exp(rng.normal(0, 0.2, 4))[:, None, None] * Rotation.random(4, random_state=1).as_matrix()
    B[0] = np.eye(3)
    Y = B.transpose(0, 2, 1).reshape(12, 3)
    # unknowns: t_1..t_3 (9) and p_j (36); residual sqrt(w)(B_k q + t_k − p_j) per observation
    M, N = 12, 4
    rows, rhs = [], []
    for j in range(M):
        for k in range(N):
            if not mask[j, k]:
                continue
            for c in range(3):
                a = np.zeros(3 * (N - 1) + 3 * M)
                if k > 0:
                    a[3 * (k - 1) + c] = 1.0
                a[3 * (N - 1) + 3 * j + c] = -1.0
                rows.append(np.sqrt(w[j, k]) * a)
                rhs.append(-np.sqrt(w[j, k]) * (B[k] @ q[j, k])[c])
    A, b = np.array(rows), np.array(rhs)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    explicit = float(np.sum((A @ x - b) ** 2))
    assert np.trace(Y.T @ red.Q @ Y) == pytest.approx(explicit, rel=1e-9)
    assert np.linalg.eigvalsh(red.Q)[0] > -1e-9 * np.linalg.eigvalsh(red.Q)[-1]


@pytest.mark.parametrize("seed", [0, 1])
def test_noisy_certified_and_not_worse_than_local_solver(seed):
    q, mask, _ = make_window(M=60, N=5, seed=seed, noise=0.03, rot_sigma=0.3, p_missing=0.2)
    conf = SBAConfig(robust_max_rounds=0)
    res = solve_window(q, mask, conf)
    assert res.ok and res.certified
    assert res.cost == pytest.approx(window_cost(q, mask, res.s, res.R, res.t, res.landmarks, conf), rel=1e-9)
    for init, s in (("identity", 0), ("umeyama", 0), ("random", 1)):
        loc = solve_window_local(q, mask, conf, init=init, seed=s)
        assert res.cost <= loc.cost * (1 + 1e-7) + 1e-12


def test_scale_prior_certified_and_consistent():
    q, mask, gt = make_window(M=50, N=5, seed=7, noise=0.02, scale_sigma=0.2)
    conf = SBAConfig(scale_prior_lambda=5.0, robust_max_rounds=0)
    res = solve_window(q, mask, conf)
    assert res.ok and res.certified
    assert res.cost == pytest.approx(window_cost(q, mask, res.s, res.R, res.t, res.landmarks, conf), rel=1e-9)
    free = solve_window(q, mask, SBAConfig(robust_max_rounds=0))
    # the prior pulls scales towards 1
    assert np.sum((res.s - 1) ** 2) < np.sum((free.s - 1) ** 2)
    loc = solve_window_local(q, mask, conf, init="umeyama")
    assert res.cost <= loc.cost * (1 + 1e-7) + 1e-12


def _sdp_optimum(Q: np.ndarray, N: int, lam: float = 0.0) -> float:
    import cvxpy as cp

    X = cp.Variable((3 * N, 3 * N), PSD=True)
    cons = [X[0:3, 0:3] == np.eye(3)]
    obj = cp.trace(Q @ X)
    for k in range(1, N):
        B = X[3 * k : 3 * k + 3, 3 * k : 3 * k + 3]
        cons += [B[0, 1] == 0, B[0, 2] == 0, B[1, 2] == 0, B[0, 0] == B[1, 1], B[1, 1] == B[2, 2]]
        if lam:
            obj = obj + lam * cp.square(cp.trace(B) / 3 - 1)
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    return float(prob.value)


@pytest.mark.parametrize("seed,lam", [(0, 0.0), (1, 0.0), (2, 0.0), (3, 2.0)])
def test_matches_cvxpy_sdp_optimum(seed, lam):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(2, 5))
    q, mask, _ = make_window(M=15, N=N, seed=100 + seed, noise=0.08, rot_sigma=0.5, p_missing=0.25)
    conf = SBAConfig(robust_max_rounds=0, scale_prior_lambda=lam, min_tracks=4)
    res = solve_window(q, mask, conf)
    assert res.ok and res.certified
    w = observation_weights(q, mask, conf.weights)
    Q = build_reduced_problem(np.where(mask[..., None], q, 0), w).Q
    ref = _sdp_optimum(Q, N, lam)
    assert res.cost == pytest.approx(ref, rel=1e-4)


def test_outlier_rejection_isolates_moving_cluster():
    rng = np.random.default_rng(5)
    q, mask, gt = make_window(M=120, N=5, seed=5, noise=0.002)
    mask[:] = True
    # 15 tracks on a nearby object moving at 2.8 m/s (frames 40 ms apart): not static-world
    moving = np.arange(100, 115)
    dt = 0.04 * np.arange(5)
    gt["P"][moving] = rng.uniform([-1, -1, 3], [1, 1, 5], (15, 3))  # a nearby obstacle
    x = gt["P"][moving][:, None, :] + np.array([2.0, 0, -2.0])[None, None, :] * dt[None, :, None]
    q[moving] = np.einsum("kba,mkb->mka", gt["R"], x - gt["t"][None]) / gt["s"][None, :, None]
    q[moving] *= 1 + 0.002 * rng.standard_normal((15, 5, 1))
    res = solve_window(q, mask, SBAConfig())
    assert res.ok and res.certified
    assert set(res.outliers.tolist()) == set(moving.tolist())
    assert not res.inliers[moving].any() and res.inliers[:100].all()
    np.testing.assert_allclose(res.R, gt["R"], atol=2e-3)
    plain = solve_window(q, mask, SBAConfig(robust_max_rounds=0))
    assert np.abs(plain.R - gt["R"]).max() > np.abs(res.R - gt["R"]).max()


def test_degenerate_windows_return_reason():
    q, mask, _ = make_window(M=30, N=5, seed=9)
    r = solve_window(q[:4], mask[:4], SBAConfig(min_tracks=6))
    assert not r.ok and "need >= 6" in r.reason and np.isnan(r.s).all()
    m2 = mask.copy()
    m2[:, 2] = False
    r = solve_window(q, m2)
    assert not r.ok and "frame(s) [2]" in r.reason
    r = solve_window(q[:, :1], mask[:, :1])
    assert not r.ok and "1 frame" in r.reason
    # collinear points: every landmark on one line through the scene
    line = np.linspace(0, 1, 30)[:, None] * np.array([1.0, 0.5, 2.0]) + np.array([0, 0, 4.0])
    ql = np.repeat(line[:, None, :], 3, axis=1) + np.array([0, 0, 0.1]) * np.arange(3)[None, :, None]
    r = solve_window(ql, np.ones((30, 3), bool))
    assert not r.ok and "collinear" in r.reason
    # disconnected: frames {0,1} and {2,3} share no track
    q4, m4, _ = make_window(M=40, N=4, seed=2)
    m4[:] = False
    m4[:20, :2] = True
    m4[20:, 2:] = True
    r = solve_window(q4, m4)
    assert not r.ok and "disconnected" in r.reason
    # NaN / zero depth never reach linear algebra
    qn = q.copy()
    qn[0, 0] = np.nan
    assert solve_window(qn, mask).ok
    with pytest.raises(ValueError, match=r"\(M, W, 3\)"):
        solve_window(q[..., :2], mask)


def test_local_solver_noise_free_from_umeyama():
    q, mask, gt = make_window(M=40, N=4, seed=11)
    loc = solve_window_local(q, mask, init="umeyama")
    assert loc.method == "local" and loc.certificate is None
    np.testing.assert_allclose(loc.R, gt["R"], atol=1e-6)
    np.testing.assert_allclose(loc.s, gt["s"], atol=1e-6)


@pytest.mark.parametrize("seed", [0, 22])
def test_rank_staircase_and_non_tight_relaxation_against_cvxpy(seed):
    """Extreme noise (50 %, 8 tracks, large rotations): the staircase climbs to rank 4. Seed 22: the
    rank-3 refinement of the rank-4 SDP solution reaches the bound (certified); seed 0: the relaxation is
    not tight — reported as not certified, with the SDP bound below the returned cost."""
    from ttclab.sba import synthetic_window

    q, m, _ = synthetic_window(
        8, 4, noise_rel=0.5, seed=seed, rot_sigma_rad=2.0, trans_sigma_m=2, missing=0.3
    )
    conf = SBAConfig(robust_max_rounds=0, min_tracks=4)
    res = solve_window(q, m, conf)
    assert res.ok and res.rank == 4
    Q = build_reduced_problem(np.where(m[..., None], q, 0), observation_weights(q, m, conf.weights)).Q
    ref = _sdp_optimum(Q, 4)
    assert res.certificate.sdp_bound == pytest.approx(ref, rel=1e-4)
    if seed == 0:
        assert not res.certified and res.cost > ref * (1 + 1e-3)
        assert res.certificate.suboptimality == pytest.approx(res.cost - res.certificate.sdp_bound, rel=1e-6)
    else:
        assert res.certified and res.cost == pytest.approx(ref, rel=1e-4)
        # certified: never worse than a local solver on the same cost
        loc = solve_window_local(q, m, conf, init="umeyama", max_nfev=200)
        assert res.cost <= loc.cost * (1 + 1e-7) + 1e-12


def test_held_scale_for_metric_depth_without_scale_error():
    # metric depth with 2 % independent noise and no per-frame scale error (a depth sensor): the weak
    # prior (λ = 1, for monocular networks' scale jitter) lets the scales wander by tenths of a percent,
    # which moves the far points' centres; the held scale (λ = 1e4, `accurate_depth_scale_prior_lambda`)
    # keeps them at the truth 1 and the camera centres closer to the truth
    for seed in range(3):
        q, mask, truth = synthetic_window(
            n_tracks=300, noise_rel=0.02, seed=seed, scale_sigma=0.0, trans_sigma_m=0.05, rot_sigma_rad=0.02
        )
        errs = {}
        for lam in (1.0, 1e4):
            r = solve_window(q, mask, SBAConfig(scale_prior_lambda=lam))
            assert r.ok
            errs[lam] = (np.abs(r.s - 1).max(), np.linalg.norm(r.t - truth["t"], axis=1).max())
        assert errs[1e4][0] < 1e-4 < 1e-3 < errs[1.0][0]
        assert errs[1e4][1] < 0.95 * errs[1.0][1]
