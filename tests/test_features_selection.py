"""Tests of the spatial keypoint selection (ttclab.features.selection) and its use by every front-end:
grid bucketing against a round-robin reference, ANMS radii against brute force, the validity mask."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ttclab.features import FeatureConfig, FeatureError, make_frontend
from ttclab.features.selection import anms_radii, grid_select, select_keypoints


def _round_robin_grid(kp, sc, image_size, budget, cells):
    """Reference grid bucketing: round k takes the k-th best of every cell that still has one; the
    last, incomplete round takes the best of those by score (plain loops, independent of the code)."""
    cols, rows = cells
    w, h = image_size
    buckets: dict[int, list[int]] = {}
    for i, (x, y) in enumerate(kp):
        c = min(int((x + 0.5) * cols / w), cols - 1) + cols * min(int((y + 0.5) * rows / h), rows - 1)
        buckets.setdefault(c, []).append(i)
    for c in buckets:
        buckets[c].sort(key=lambda i: (-sc[i], i))
    chosen: list[int] = []
    k = 0
    while len(chosen) < budget:
        layer = [b[k] for b in buckets.values() if len(b) > k]
        if not layer:
            break
        if len(chosen) + len(layer) > budget:
            layer = sorted(layer, key=lambda i: (-sc[i], i))[: budget - len(chosen)]
        chosen += layer
        k += 1
    return set(chosen)


def _brute_radii(kp, sc, robust):
    d = np.linalg.norm(kp[:, None] - kp[None], axis=2)
    m = robust * sc[None, :] > sc[:, None]
    np.fill_diagonal(m, False)
    return np.where(m, d, np.inf).min(axis=1)


def test_grid_select_redistributes_unused_quota_hand_worked():
    # 2 x 1 cells on a 100 x 50 image; left cell 2 candidates, right cell 10; budget 6
    kp = np.array([[10, 10], [20, 20]] + [[60 + i, 25] for i in range(10)], float)
    sc = np.array([0.1, 0.2] + [1.0 - 0.05 * i for i in range(10)])
    sel = grid_select(kp, sc, (100, 50), 6, (2, 1))
    # both left candidates (share 3 each, left can use only 2) + the 4 best on the right
    assert set(sel.tolist()) == {0, 1, 2, 3, 4, 5}
    assert np.all(np.diff(sc[sel]) <= 0)  # by decreasing score


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grid_select_equals_round_robin_reference(seed):
    rng = np.random.default_rng(seed)
    n = 700
    kp = rng.uniform([0, 0], [320, 240], (n, 2))
    kp[:500] = rng.uniform([0, 0], [60, 50], (500, 2))  # a dense corner
    sc = rng.random(n)
    for budget in (5, 48, 100, 333):
        sel = grid_select(kp, sc, (320, 240), budget, (8, 6))
        assert len(sel) == budget == len(set(sel.tolist()))
        assert set(sel.tolist()) == _round_robin_grid(kp, sc, (320, 240), budget, (8, 6))


@pytest.mark.parametrize("robust", [0.9, 1.0])
def test_anms_radii_equal_brute_force(robust):
    rng = np.random.default_rng(3)
    kp = np.round(rng.uniform([0, 0], [200, 150], (900, 2)) * 2) / 2  # some exact duplicates
    kp[:400] = np.round(rng.uniform([0, 0], [30, 20], (400, 2)))
    sc = rng.exponential(1.0, 900)
    sc[:50] = sc[50:100]  # equal scores
    r = anms_radii(kp, sc, robust)
    np.testing.assert_allclose(r, _brute_radii(kp, sc, robust))
    # the strongest candidate is never suppressed
    assert np.isinf(r[np.argmax(sc)])


def test_anms_selection_keeps_the_largest_radii():
    rng = np.random.default_rng(4)
    n, budget = 5000, 1024
    kp = rng.uniform([0, 0], [640, 480], (n, 2))
    kp[:4000] = rng.uniform([0, 0], [160, 120], (4000, 2))
    sc = rng.exponential(1.0, n)
    sel = select_keypoints(kp, sc, (640, 480), budget, "anms")
    rb = _brute_radii(kp, sc, 0.9)
    ref = np.lexsort((-sc, -rb))[:budget]
    assert set(sel.tolist()) == set(ref.tolist())


def test_select_keypoints_validity_mask_and_fallback():
    rng = np.random.default_rng(5)
    kp = rng.uniform([0, 0], [100, 100], (400, 2))
    sc = rng.random(400)
    valid = kp[:, 0] < 50
    for dist in ("none", "grid", "anms"):
        sel = select_keypoints(kp, sc, (100, 100), 100, dist, (4, 4), valid)
        assert len(sel) == 100 and valid[sel].all()
    # "none" with a mask = the best valid scores
    sel = select_keypoints(kp, sc, (100, 100), 100, "none", valid=valid)
    best = np.flatnonzero(valid)[np.argsort(-sc[valid])[:100]]
    assert set(sel.tolist()) == set(best.tolist())
    # fewer than 20 % valid: all candidates stay eligible
    few = np.zeros(400, bool)
    few[:50] = True
    sel = select_keypoints(kp, sc, (100, 100), 100, "none", valid=few)
    assert set(sel.tolist()) == set(np.argsort(-sc)[:100].tolist())
    with pytest.raises(ValueError, match="distribution"):
        select_keypoints(kp, sc, (100, 100), 10, "poisson")
    with pytest.raises(ValueError, match="validity"):
        select_keypoints(kp, sc, (100, 100), 10, valid=valid[:10])


def test_feature_config_rejects_bad_selection_options():
    with pytest.raises(FeatureError, match="distribution"):
        FeatureConfig(distribution="random")
    with pytest.raises(FeatureError, match="grid_cells"):
        FeatureConfig(grid_cells=(8, 0))
    with pytest.raises(FeatureError, match="overdetect_factor"):
        FeatureConfig(overdetect_factor=0.5)
    assert FeatureConfig(grid_cells=[4, 3]).grid_cells == (4, 3)


def _textured_corner_image(seed=0, w=640, h=480):
    """A bright binary block texture in the top-left quarter, a soft low-contrast texture elsewhere."""
    rng = np.random.default_rng(seed)
    img = 110 + 200 * cv2.GaussianBlur(rng.standard_normal((h, w)), (0, 0), 3.0)
    corner = rng.integers(0, 2, (h // 16, w // 16)).astype(np.float64) * 255
    img[: h // 2, : w // 2] = cv2.resize(corner, (w // 2, h // 2), interpolation=cv2.INTER_NEAREST)
    return np.repeat(img.clip(0, 255).astype(np.uint8)[..., None], 3, axis=2)


def _cell_counts(kp, image_size, cells):
    cols, rows = cells
    cx = np.clip((kp[:, 0] + 0.5) * cols / image_size[0], 0, cols - 1).astype(int)
    cy = np.clip((kp[:, 1] + 0.5) * rows / image_size[1], 0, rows - 1).astype(int)
    return np.bincount(cy * cols + cx, minlength=cols * rows)


# SIFT's candidates are nearly all on the bright blocks at 3x over-detection: it needs a larger factor
@pytest.mark.parametrize("name,factor", [("orb", 3.0), ("sift", 6.0)])
def test_classical_frontends_spread_keypoints_with_grid_and_anms(name, factor):
    img = _textured_corner_image()
    plain = make_frontend(name, FeatureConfig(max_keypoints=300)).detect(img)
    counts0 = _cell_counts(plain.keypoints, (640, 480), (4, 4))
    share0 = counts0[[0, 1, 4, 5]].sum() / counts0.sum()
    assert share0 > 0.85  # the plain top-k sits on the bright quarter
    for dist in ("grid", "anms"):
        conf = FeatureConfig(
            max_keypoints=300, distribution=dist, grid_cells=(4, 4), overdetect_factor=factor
        )
        f = make_frontend(name, conf).detect(img)
        assert len(f) == 300
        assert len(f.descriptors) == len(f.scores) == len(f)
        assert all(len(v) == len(f) for v in f.extra.values())
        assert np.all(np.diff(f.scores) <= 0)
        counts = _cell_counts(f.keypoints, (640, 480), (4, 4))
        share = counts[[0, 1, 4, 5]].sum() / counts.sum()
        assert share < share0 - 0.2, (dist, share, share0)
        assert (counts > 0).all()
        if dist == "grid":  # equal shares (300 / 16 = 18.75) wherever a cell has enough candidates
            assert counts[[0, 1, 4, 5]].max() <= 40


def test_detect_valid_mask_drops_invalid_candidates_and_checks_shape(tum_dir):
    img = cv2.cvtColor(cv2.imread(str(sorted((tum_dir / "rgb").glob("*.png"))[0])), cv2.COLOR_BGR2RGB)
    h, w = img.shape[:2]
    fe = make_frontend("orb", FeatureConfig(max_keypoints=300))
    mask = np.zeros((h, w), bool)
    mask[:, : w // 2] = True
    f = fe.detect(img, valid_mask=mask)
    assert 250 <= len(f) <= 300
    assert np.all(np.rint(f.keypoints[:, 0]) < w // 2)
    # almost nothing valid: the fallback keeps keypoints everywhere
    tiny = np.zeros((h, w), bool)
    tiny[:5, :5] = True
    f = fe.detect(img, valid_mask=tiny)
    assert len(f) == 300 and np.any(f.keypoints[:, 0] > w // 2)
    with pytest.raises(FeatureError, match="valid_mask"):
        fe.detect(img, valid_mask=mask[:-1])


@pytest.mark.parametrize("name", ["xfeat-lighterglue", "aliked-lightglue"])
def test_learned_frontends_go_through_the_selection(name, tum_dir):
    img = cv2.cvtColor(cv2.imread(str(sorted((tum_dir / "rgb").glob("*.png"))[0])), cv2.COLOR_BGR2RGB)
    h, w = img.shape[:2]
    mask = np.zeros((h, w), bool)
    mask[h // 2 :] = True
    fe = make_frontend(name, FeatureConfig(max_keypoints=256, distribution="grid", device="cpu"))
    f = fe.detect(img, valid_mask=mask)
    assert 0 < len(f) <= 256 and len(f.descriptors) == len(f.scores) == len(f)
    assert np.all(np.rint(f.keypoints[:, 1]) >= h // 2)
    counts = _cell_counts(f.keypoints, (w, h), (8, 6))
    assert (counts[24:] > 0).sum() >= 20  # the lower half's 24 cells are nearly all populated
