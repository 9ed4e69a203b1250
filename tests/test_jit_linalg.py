"""``ttclab.jit_linalg``: the compiled 3 × 3 / 6 × 6 routines against numpy's LAPACK and scipy's rotations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ttclab.jit_linalg import (
    cholesky_solve,
    eig_extremes,
    rodrigues,
    rotation_log,
    svd3,
    sym_eig,
    well_conditioned,
)


@pytest.mark.parametrize("n", [3, 6])
def test_eig_extremes_and_cholesky_solve_match_lapack(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        A = rng.normal(size=(n, n))
        A = A @ A.T * 10.0 ** rng.uniform(-3, 3)
        u = rng.normal(size=n)
        A += 1e6 * np.abs(A).max() * np.outer(u, u) * (rng.random() < 0.3)  # badly conditioned ones too
        ev = np.linalg.eigvalsh(A)
        lo, hi = eig_extremes(A)
        assert abs(lo - ev[0]) <= 1e-13 * ev[-1] and abs(hi - ev[-1]) <= 1e-13 * ev[-1]
        B = rng.normal(size=(n, 2))
        np.testing.assert_allclose(cholesky_solve(A, B), np.linalg.solve(A, B), rtol=1e-6, atol=1e-9)


def test_well_conditioned_is_the_eigenvalue_ratio():
    A = np.diag([1.0, 1.0, 1e-7])
    assert well_conditioned(A, 1e-8) and not well_conditioned(A, 1e-6)
    assert not well_conditioned(np.zeros((6, 6)), 1e-9)  # no information at all
    flat = np.diag([2.0, 3.0, 0.0])  # a plane of points: one direction unconstrained
    assert not well_conditioned(flat, 1e-8)


@pytest.mark.parametrize("v", [(0.0, 0.0, 0.0), (1e-10, -2e-10, 0.0), (0.3, -0.2, 0.1), (0.0, 3.0, 0.0)])
def test_rodrigues_matches_scipy(v):
    np.testing.assert_allclose(rodrigues(*v), Rotation.from_rotvec(v).as_matrix(), atol=1e-15)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.5, 2.0, np.pi - 2e-3, np.pi - 5e-4, np.pi - 1e-6,
                                   np.pi])
def test_rotation_log_matches_scipy(angle):
    """Small angles, generic ones and the branch near π, where the skew part vanishes (there the rotation
    vector is defined up to sign at exactly π)."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = Rotation.from_rotvec(angle * axis).as_matrix()
        got, want = rotation_log(R), Rotation.from_matrix(R).as_rotvec()
        err = np.abs(got - want).max()
        if angle == np.pi:  # ±v are the same rotation
            err = min(err, np.abs(got + want).max())
        assert err <= 1e-8, (angle, got, want)
        np.testing.assert_allclose(rodrigues(*got), R, atol=1e-8)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 15, 16])
def test_sym_eig_matches_lapack(n):
    """Generic, PSD with a null space (as the certificate matrix Z), repeated eigenvalues, diagonal, zero."""
    rng = np.random.default_rng(n)
    mats = [np.zeros((n, n))]
    for i in range(60):
        B = rng.normal(size=(n, n))
        A = (B + B.T) * 10.0 ** rng.uniform(-5, 5)
        if i % 4 == 1:
            X = rng.normal(size=(n, max(1, n - 3)))
            A = X @ X.T
        elif i % 4 == 2:
            A = np.diag(rng.integers(0, 3, n).astype(float))
        elif i % 4 == 3:
            Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
            A = Q @ np.diag(np.repeat([1.0, 2.0], n)[:n]) @ Q.T
        mats.append(A)
    for A in mats:
        w, V = sym_eig(A)
        scale = max(np.abs(A).max(), 1e-300)
        np.testing.assert_allclose(w, np.linalg.eigvalsh(A), atol=1e-13 * scale)
        assert np.all(np.diff(w) >= 0)
        np.testing.assert_allclose(V.T @ V, np.eye(n), atol=1e-13)
        np.testing.assert_allclose(V @ np.diag(w) @ V.T, A, atol=1e-13 * scale)


@pytest.mark.parametrize("rank", [3, 2, 1, 0])
def test_svd3_matches_lapack(rank):
    rng = np.random.default_rng(rank)
    for _ in range(100):
        A = rng.normal(size=(3, rank)) @ rng.normal(size=(rank, 3)) * 10.0 ** rng.uniform(-3, 3)
        U, S, Vt = svd3(A)
        scale = max(np.abs(A).max(), 1e-300)
        np.testing.assert_allclose(S, np.linalg.svd(A, compute_uv=False), atol=1e-14 * scale)
        np.testing.assert_allclose(U.T @ U, np.eye(3), atol=1e-13)
        np.testing.assert_allclose(Vt @ Vt.T, np.eye(3), atol=1e-13)
        np.testing.assert_allclose(U @ np.diag(S) @ Vt, A, atol=1e-14 * scale)
