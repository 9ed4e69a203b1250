"""Tests of ttclab.features: real matches on the TUM clip checked against depth + mocap ground truth,
hand-worked helpers (history matching, chaining), model-loading pitfalls (the sequence statistics
are tested in test_analysis_features.py)."""

from __future__ import annotations

import copy
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from ttclab.features import (
    FeatureConfig,
    FeatureError,
    Features,
    Matches,
    chain_tracks,
    make_frontend,
    match_to_history,
    refine_lk,
    refine_subpixel,
)
from ttclab.geometry import lift_pixels, project_points, transform_points

# TUM RGB-D fr1 RGB camera (published calibration)
K_FR1 = np.array([[517.3, 0.0, 318.6], [0.0, 516.5, 255.3], [0.0, 0.0, 1.0]])
DIST_FR1 = np.array([0.2624, -0.9531, -0.0054, 0.0026, 1.1633])


def _rows(path: Path) -> list[list[str]]:
    return [ln.split() for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]


def _load_tum(tum_dir: Path, n: int):
    """First ``n`` associated frames: RGB (H,W,3) uint8, depth (m, 0 -> NaN), world_T_cam (4x4) at RGB times.

    Read directly with OpenCV (independent of ttclab.data) so the test checks features alone.
    """
    assoc = _rows(tum_dir / "associations.txt")[:n]
    rgb = [cv2.cvtColor(cv2.imread(str(tum_dir / a[1])), cv2.COLOR_BGR2RGB) for a in assoc]
    depth = []
    for a in assoc:
        d = cv2.imread(str(tum_dir / a[3]), cv2.IMREAD_UNCHANGED).astype(np.float64) / 5000.0
        depth.append(np.where(d > 0, d, np.nan))
    ts = np.array([float(a[0]) for a in assoc])
    gt = np.array(_rows(tum_dir / "groundtruth.txt"), dtype=np.float64)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Slerp(gt[:, 0], Rotation.from_quat(gt[:, 4:8]))(ts).as_matrix()
    for j in range(3):
        T[:, j, 3] = np.interp(ts, gt[:, 0], gt[:, 1 + j])
    return rgb, depth, T


def _gt_errors(kp0, kpk, depth0, world_T_0, world_T_k) -> np.ndarray:
    """Distance (px) between matched keypoints in frame k and frame-0 keypoints moved there with GT."""
    ij = np.clip(np.round(kp0).astype(int), 0, [depth0.shape[1] - 1, depth0.shape[0] - 1])
    z = depth0[ij[:, 1], ij[:, 0]]
    q0 = lift_pixels(kp0, z, K_FR1, DIST_FR1)
    qk = transform_points(np.linalg.inv(world_T_k) @ world_T_0, q0)
    uv, _ = project_points(qk, K_FR1, DIST_FR1)
    e = np.linalg.norm(uv - kpk, axis=1)
    return e[np.isfinite(e)]


@pytest.fixture(scope="module")
def tum_frames(tum_dir):
    return _load_tum(tum_dir, 3)


# Measured on frames 0->1 and 0->2 (median px, share within 5 px), FeatureConfig() defaults:
#   orb 1.31/1.79, 0.994/0.996; sift 0.90/1.56, 0.967/0.949; xfeat 1.79/2.16, 0.963/0.955;
#   aliked 1.13/1.63, 0.984/0.968. The ground truth itself (depth/RGB time offset, mocap) has a ~1 px
#   floor. Thresholds below leave a margin of about 1 px and 7 points of inlier share.
#   LK-refined medians 0->1: orb 1.02, sift 0.70, xfeat 1.35, aliked 0.99 (all lower than raw by >= 0.14).
GT_LIMITS = {
    "orb": (3.0, 0.90),
    "sift": (2.6, 0.88),
    "xfeat-lighterglue": (3.2, 0.88),
    "aliked-lightglue": (2.7, 0.90),
}
MIN_MATCHES = {"orb": 300, "sift": 300, "xfeat-lighterglue": 350, "aliked-lightglue": 500}


@pytest.mark.parametrize("name", list(GT_LIMITS))
def test_matches_agree_with_tum_ground_truth(name, tum_frames):
    rgb, depth, T = tum_frames
    fe = make_frontend(name, FeatureConfig(torch_threads=1))  # robust on shared 2-core machines
    feats = [fe.detect(im) for im in rgb]
    for f in feats:
        assert f.keypoints.dtype == np.float32 and f.keypoints.shape == (len(f), 2)
        assert f.scores.shape == (len(f),) and f.descriptors.shape[0] == len(f)
        assert f.image_size == (640, 480)
        assert 0 < len(f) <= 1024
        assert np.all((f.keypoints >= -0.5) & (f.keypoints <= [639.5, 479.5]))
    max_med, min_in5 = GT_LIMITS[name]
    for k in (1, 2):
        m = fe.match(feats[0], feats[k])
        assert m.pairs.dtype == np.int64 and m.pairs.shape == (len(m), 2) and m.scores.shape == (len(m),)
        assert len(m) >= MIN_MATCHES[name]
        # one-to-one
        assert len(np.unique(m.pairs[:, 0])) == len(m) and len(np.unique(m.pairs[:, 1])) == len(m)
        e = _gt_errors(
            feats[0].keypoints[m.pairs[:, 0]], feats[k].keypoints[m.pairs[:, 1]], depth[0], T[0], T[k]
        )
        assert len(e) > 0.6 * len(m)  # most matched keypoints have a Kinect depth
        assert np.median(e) < max_med, f"{name} 0->{k}: median GT error {np.median(e):.2f} px"
        assert np.mean(e < 5.0) > min_in5, f"{name} 0->{k}: only {np.mean(e < 5):.3f} within 5 px"
        # Lucas-Kanade refined positions (FeatureConfig.lk_refine, on by default) do at least as well
        assert m.keypoints1 is not None and m.keypoints1.shape == (len(m), 2)
        e_lk = _gt_errors(feats[0].keypoints[m.pairs[:, 0]], m.keypoints1, depth[0], T[0], T[k])
        assert np.median(e_lk) < max_med and np.mean(e_lk < 5.0) > min_in5
        if k == 1:
            assert np.median(e_lk) < np.median(e) - 0.05, (
                f"{name}: LK {np.median(e_lk):.2f} vs {np.median(e):.2f}"
            )


def test_random_pairs_fail_ground_truth_check(tum_frames):
    """The GT check can fail: shuffled correspondences land far from their projections."""
    rgb, depth, T = tum_frames
    fe = make_frontend("orb")
    f0, f1 = fe.detect(rgb[0]), fe.detect(rgb[1])
    m = fe.match(f0, f1)
    rng = np.random.default_rng(0)
    shuffled = rng.permutation(m.pairs[:, 1])
    e = _gt_errors(f0.keypoints[m.pairs[:, 0]], f1.keypoints[shuffled], depth[0], T[0], T[1])
    assert np.median(e) > 50.0 and np.mean(e < 5.0) < 0.05


def test_kornia_lightglue_default_conf_intact():
    from kornia.feature import LightGlue

    before = copy.deepcopy(LightGlue.default_conf)
    make_frontend("xfeat-lighterglue")
    make_frontend("aliked-lightglue")
    assert LightGlue.default_conf == before
    assert LightGlue.default_conf["n_layers"] == 9 and LightGlue.default_conf["input_dim"] == 256


def test_learned_models_are_cached():
    a = make_frontend("xfeat-lighterglue")
    b = make_frontend("xfeat-lighterglue", FeatureConfig(max_keypoints=256))
    assert a._xfeat is b._xfeat and a._glue is b._glue


def test_max_keypoints_respected(tum_frames):
    rgb = tum_frames[0]
    for name in ("orb", "sift", "xfeat-lighterglue"):
        f = make_frontend(name, FeatureConfig(max_keypoints=200, torch_threads=1)).detect(rgb[0])
        assert 150 <= len(f) <= 200, name
        assert np.all(np.diff(f.scores) <= 0), f"{name}: scores not sorted strongest first"


def test_orb_identical_images_match_themselves(tum_frames):
    rgb = tum_frames[0]
    fe = make_frontend("orb", FeatureConfig(ratio=0.9))
    f = fe.detect(rgb[0])
    m = fe.match(f, f)
    # ORB keeps near-duplicate keypoints across pyramid levels, so ratio-ambiguous ones drop out;
    # every surviving match must be the keypoint itself.
    assert len(m) > 0.5 * len(f)
    np.testing.assert_array_equal(m.pairs[:, 0], m.pairs[:, 1])


def test_bad_inputs_raise_clear_errors(tum_frames):
    fe = make_frontend("orb")
    with pytest.raises(FeatureError, match="RGB image"):
        fe.detect(np.zeros((480, 640), np.uint8))
    with pytest.raises(FeatureError, match="uint8"):
        fe.detect(np.zeros((480, 640, 3), np.float32))
    with pytest.raises(FeatureError, match="unknown keypoint front-end"):
        make_frontend("harris")
    with pytest.raises(FeatureError, match="device"):
        make_frontend("xfeat-lighterglue", FeatureConfig(device="tpu"))
    f_orb = fe.detect(tum_frames[0][0])
    f_sift = make_frontend("sift").detect(tum_frames[0][0])
    with pytest.raises(FeatureError, match="descriptor shapes differ"):
        fe.match(f_orb, f_sift)


def test_blank_image_gives_empty_features_and_matches():
    fe = make_frontend("sift")
    f = fe.detect(np.full((120, 160, 3), 128, np.uint8))
    assert len(f) == 0 and f.keypoints.shape == (0, 2) and f.descriptors.shape == (0, 128)
    m = fe.match(f, f)
    assert m.pairs.shape == (0, 2) and m.scores.shape == (0,)


def _feats(n: int, seed: int) -> Features:
    rng = np.random.default_rng(seed)
    return Features(
        rng.uniform(0, 100, (n, 2)).astype(np.float32),
        rng.normal(size=(n, 8)).astype(np.float32),
        np.ones(n, np.float32),
        (100, 100),
    )


class _PermutationFrontEnd:
    """A stand-in matcher: matches keypoint i of one frame to i of the other (descriptors equal)."""

    def __init__(self, lags):
        self.conf = FeatureConfig(match_lags=lags)
        self.calls = []

    def match(self, f0, f1):
        self.calls.append((id(f0), id(f1)))
        n = min(len(f0), len(f1))
        return Matches(np.stack([np.arange(n), np.arange(n)], 1).astype(np.int64), np.ones(n, np.float32))


def test_match_to_history_lags_and_order():
    hist = [_feats(5, 0), _feats(6, 1), _feats(7, 2)]  # frames n-3, n-2, n-1
    cur = _feats(4, 3)
    fe = _PermutationFrontEnd((1, 2))
    out = match_to_history(fe, hist, cur)
    assert sorted(out) == [1, 2]
    assert fe.calls == [(id(hist[-1]), id(cur)), (id(hist[-2]), id(cur))]  # (frame n-lag, current)
    assert out[1].shape == (4, 2)
    # lags deeper than the history are skipped
    assert sorted(match_to_history(fe, hist[:1], cur)) == [1]
    assert match_to_history(fe, [], cur) == {}
    with pytest.raises(FeatureError, match="lags"):
        match_to_history(fe, hist, cur, lags=(0,))


def test_chain_tracks_hand_worked():
    # frame0: 3 kps, frame1: 2 kps, frame2: 3 kps
    m01 = np.array([[0, 1], [2, 0]])  # kp0->1, kp2->0
    m12 = np.array([[1, 2]])  # frame1 kp1 (= track 0) -> frame2 kp2
    ids = chain_tracks([m01, m12], [3, 2, 3])
    np.testing.assert_array_equal(ids[0], [0, 1, 2])
    np.testing.assert_array_equal(ids[1], [2, 0])
    np.testing.assert_array_equal(ids[2], [3, 4, 0])
    with pytest.raises(FeatureError, match="outside"):
        chain_tracks([np.array([[5, 0]])], [3, 2])
    with pytest.raises(FeatureError, match="frame sizes"):
        chain_tracks([m01], [3])


def test_refine_subpixel_finds_a_known_corner():
    # a checkerboard corner at (20.5, 30.5)... rendered by area sampling at 4x then downsampled
    hi = np.zeros((240, 320), np.float32)
    cx4, cy4 = 4 * 20.5 + 1.5, 4 * 30.5 + 1.5  # pixel centres: x_hi = 4 x + 1.5
    yy, xx = np.mgrid[0:240, 0:320]
    hi[((xx < cx4) ^ (yy < cy4))] = 255.0
    gray = cv2.resize(hi, (80, 60), interpolation=cv2.INTER_AREA).astype(np.uint8)
    gray = cv2.GaussianBlur(gray, (3, 3), 0.8)
    ref = refine_subpixel(gray, np.array([[21.0, 30.0]]), window=3, iters=20, max_shift_px=1.5)
    np.testing.assert_allclose(ref[0], [20.5, 30.5], atol=0.1)
    # a point on a flat patch does not drift (stays put)
    flat = refine_subpixel(np.full((60, 80), 100, np.uint8), np.array([[40.0, 30.0]]))
    np.testing.assert_allclose(flat[0], [40.0, 30.0])


# ---------------------------------------------------------------------------------------------------
# SuperPoint / SuperGlue: architecture plumbing with random weights (no published weights here)
# ---------------------------------------------------------------------------------------------------
SUPERPOINT_V1_KEYS = {
    f"{layer}.{p}"
    for layer in (
        "conv1a",
        "conv1b",
        "conv2a",
        "conv2b",
        "conv3a",
        "conv3b",
        "conv4a",
        "conv4b",
        "convPa",
        "convPb",
        "convDa",
        "convDb",
    )
    for p in ("weight", "bias")
}


def test_superpoint_matches_published_layout():
    import torch

    from ttclab.features.superpoint import SuperPoint

    net = SuperPoint()
    sd = net.state_dict()
    assert set(sd) == SUPERPOINT_V1_KEYS
    assert tuple(sd["conv1a.weight"].shape) == (64, 1, 3, 3)
    assert tuple(sd["convPb.weight"].shape) == (65, 256, 1, 1)
    assert tuple(sd["convDb.weight"].shape) == (256, 256, 1, 1)
    assert sum(v.numel() for v in sd.values()) == 1300865  # SuperPoint v1: 1.3 M parameters
    assert isinstance(sd["conv1a.bias"], torch.Tensor)


def test_superglue_matches_published_layout():
    from ttclab.features.superglue import SuperGlue

    sd = SuperGlue().state_dict()
    for key in (
        "bin_score",
        "final_proj.weight",
        "final_proj.bias",
        "kenc.encoder.0.weight",
        "kenc.encoder.1.running_mean",
        "kenc.encoder.12.bias",
        "gnn.layers.0.attn.proj.2.weight",
        "gnn.layers.17.attn.merge.bias",
        "gnn.layers.17.mlp.0.weight",
        "gnn.layers.17.mlp.1.running_var",
        "gnn.layers.17.mlp.3.bias",
    ):
        assert key in sd, key
    assert "gnn.layers.18.attn.merge.bias" not in sd
    assert tuple(sd["kenc.encoder.0.weight"].shape) == (32, 3, 1)
    assert tuple(sd["kenc.encoder.12.weight"].shape) == (256, 256, 1)
    assert tuple(sd["gnn.layers.3.mlp.0.weight"].shape) == (512, 512, 1)
    assert tuple(sd["gnn.layers.3.mlp.3.weight"].shape) == (256, 512, 1)
    assert sd["bin_score"].shape == ()


def test_superpoint_depth_to_space_and_border():
    """Only the convPb bias of channel 8 r + c is high: the keypoint of every 8x8 cell is pixel (r, c)."""
    import torch

    from ttclab.features.superpoint import SuperPoint

    net = SuperPoint({"max_keypoints": -1, "remove_borders": 4, "nms_radius": 3}).eval()
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net.convPb.bias[8 * 3 + 5] = 10.0  # r = 3 (row in cell), c = 5 (column in cell)
    out = net(torch.rand(1, 1, 48, 64))
    kp = out["keypoints"][0].numpy()
    expected = {(8 * j + 5, 8 * i + 3) for i in range(6) for j in range(8)}
    expected = {(x, y) for x, y in expected if 4 <= x < 60 and 4 <= y < 44}
    assert {(int(x), int(y)) for x, y in kp} == expected
    assert out["descriptors"][0].shape == (len(expected), 256)


def test_superpoint_descriptor_sampling_at_cell_centres():
    import torch

    from ttclab.features.superpoint import sample_descriptors

    g = torch.Generator().manual_seed(0)
    desc = torch.nn.functional.normalize(torch.randn(16, 5, 7, generator=g), dim=0)
    kp = torch.tensor([[8 * 2 + 3.5, 8 * 1 + 3.5], [8 * 6 + 3.5, 8 * 4 + 3.5]])
    out = sample_descriptors(kp, desc)
    torch.testing.assert_close(out[0], desc[:, 1, 2])
    torch.testing.assert_close(out[1], desc[:, 4, 6])
    # half-way between two cell centres: the normalised mean of both
    mid = sample_descriptors(torch.tensor([[8 * 2 + 3.5 + 4.0, 8 * 1 + 3.5]]), desc)[0]
    torch.testing.assert_close(mid, torch.nn.functional.normalize(desc[:, 1, 2] + desc[:, 1, 3], dim=0))


def test_sinkhorn_recovers_known_assignment_and_marginals():
    import torch

    from ttclab.features.superglue import log_optimal_transport, mutual_matches

    # 3 keypoints in image 0, 4 in image 1: 0->2, 1->0, 2 has no partner (all low), column 1 and 3 unmatched
    s = torch.full((1, 3, 4), -4.0)
    s[0, 0, 2] = 4.0
    s[0, 1, 0] = 4.0
    la = log_optimal_transport(s, torch.tensor(0.0), iters=200)
    p = la.exp()[0]
    torch.testing.assert_close(p.sum(1), torch.tensor([1.0, 1.0, 1.0, 4.0]), atol=1e-4, rtol=0)
    torch.testing.assert_close(p.sum(0), torch.tensor([1.0, 1.0, 1.0, 1.0, 3.0]), atol=1e-4, rtol=0)
    m0, c0 = mutual_matches(la, threshold=0.2)
    assert m0[0].tolist() == [2, 0, -1]
    assert c0[0, 0] > 0.8 and c0[0, 1] > 0.8 and c0[0, 2] == 0
    # independent reference: Sinkhorn-Knopp scaling in the probability domain (numpy, float64)
    Kmat = np.exp(np.pad(s[0].numpy().astype(np.float64), ((0, 1), (0, 1))))  # dustbin score 0
    mu, nu = np.array([1.0, 1.0, 1.0, 4.0]), np.array([1.0, 1.0, 1.0, 1.0, 3.0])
    a, b = np.ones(4), np.ones(5)
    for _ in range(2000):
        a = mu / (Kmat @ b)
        b = nu / (Kmat.T @ a)
    np.testing.assert_allclose(p.numpy(), a[:, None] * Kmat * b[None], atol=1e-4)
    # with a very high dustbin score nothing is matched
    m0, _ = mutual_matches(log_optimal_transport(s, torch.tensor(20.0), iters=200), threshold=0.2)
    assert m0[0].tolist() == [-1, -1, -1]


def test_superpoint_superglue_frontend_round_trip(tmp_path, tum_frames):
    import torch

    from ttclab.features.superglue import SuperGlue
    from ttclab.features.superpoint import SuperPoint

    torch.manual_seed(0)
    sp, sg = SuperPoint(), SuperGlue()
    torch.save(sp.state_dict(), tmp_path / "superpoint_v1.pth")
    torch.save(sg.state_dict(), tmp_path / "superglue_outdoor.pth")
    conf = FeatureConfig(
        torch_threads=1,
        max_keypoints=300,
        superpoint_weights=str(tmp_path / "superpoint_v1.pth"),
        superglue_weights=str(tmp_path),
    )  # a folder holding the file also works
    fe = make_frontend("superpoint-superglue", conf)
    for name, p in fe._sp.state_dict().items():
        torch.testing.assert_close(p, sp.state_dict()[name])
    for name, p in fe._sg.state_dict().items():
        torch.testing.assert_close(p, sg.state_dict()[name])
    rgb = [cv2.resize(im, (320, 240), interpolation=cv2.INTER_AREA) for im in tum_frames[0][:2]]  # CPU time
    f0, f1 = fe.detect(rgb[0]), fe.detect(rgb[1])
    assert 0 < len(f0) <= 300 and f0.descriptors.shape == (len(f0), 256)
    np.testing.assert_allclose(np.linalg.norm(f0.descriptors, axis=1), 1.0, atol=1e-5)
    assert np.all(f0.keypoints == np.round(f0.keypoints))  # pixel heatmap maxima
    assert np.all((f0.keypoints >= 4) & (f0.keypoints < [316, 236]))
    m = fe.match(f0, f1)
    assert m.pairs.shape == (len(m), 2) and m.scores.shape == (len(m),)
    if len(m):
        assert len(np.unique(m.pairs[:, 1])) == len(m) and m.scores.min() > 0.2
        assert m.pairs[:, 0].max() < len(f0) and m.pairs[:, 1].max() < len(f1)


def test_superpoint_superglue_missing_or_wrong_weights(tmp_path, monkeypatch):
    import torch

    monkeypatch.delenv("TTCLAB_SUPERPOINT_WEIGHTS", raising=False)
    monkeypatch.delenv("TTCLAB_SUPERGLUE_WEIGHTS", raising=False)
    with pytest.raises(FeatureError, match=r"superpoint_v1\.pth.*TTCLAB_SUPERPOINT_WEIGHTS"):
        make_frontend("superpoint-superglue")
    bad = tmp_path / "superpoint_v1.pth"
    torch.save({"conv1a.weight": torch.zeros(64, 1, 3, 3)}, bad)
    monkeypatch.setenv("TTCLAB_SUPERPOINT_WEIGHTS", str(bad))
    with pytest.raises(FeatureError, match=r"superglue_outdoor\.pth"):
        make_frontend("superpoint-superglue")
    monkeypatch.setenv("TTCLAB_SUPERGLUE_WEIGHTS", str(tmp_path / "nowhere.pth"))
    with pytest.raises(FeatureError, match="does not exist"):
        make_frontend("superpoint-superglue")
    from ttclab.features.superglue import SuperGlue

    torch.save(SuperGlue().state_dict(), tmp_path / "superglue_indoor.pth")
    monkeypatch.setenv("TTCLAB_SUPERGLUE_WEIGHTS", str(tmp_path / "superglue_indoor.pth"))
    with pytest.raises(FeatureError, match="published architecture"):
        make_frontend("superpoint-superglue")


def test_match_to_history_feeds_track_manager(tum_frames):
    """The matches dict drives ttclab.tracking: matched keypoints continue the track of their partner."""
    tracking = pytest.importorskip("ttclab.tracking")
    rgb, depth, _ = tum_frames
    fe = make_frontend("orb", FeatureConfig(match_lags=(1, 2)))
    tm = tracking.TrackManager(tracking.TrackingConfig(window=3))
    history, frames_out = [], []
    for i, im in enumerate(rgb):
        f = fe.detect(im)
        matches = match_to_history(fe, history, f)
        assert sorted(matches) == [lag for lag in (1, 2) if lag <= i]
        ij = np.round(f.keypoints).astype(int)
        frames_out.append(
            tm.update(1000 + 33_000 * i, f.keypoints, depth[i][ij[:, 1], ij[:, 0]], matches, K_FR1, DIST_FR1)
        )
        history.append(f)
    lag1 = match_to_history(fe, history[:1], history[1], lags=(1,))[1]
    np.testing.assert_array_equal(frames_out[1].track_ids[lag1[:, 1]], frames_out[0].track_ids[lag1[:, 0]])
    assert len(np.intersect1d(frames_out[2].track_ids, frames_out[0].track_ids)) > 200


def _textured(h: int, w: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def test_refine_lk_recovers_known_subpixel_shift():
    g0 = _textured(120, 160)
    shift = np.array([0.3, -0.6])
    g1 = cv2.warpAffine(
        g0, np.float32([[1, 0, shift[0]], [0, 1, shift[1]]]), (160, 120), flags=cv2.INTER_CUBIC
    )
    kp0 = (
        np.stack(np.meshgrid(np.arange(30, 131, 20), np.arange(30, 91, 20)), -1).reshape(-1, 2).astype(float)
    )
    kp1 = np.round(kp0 + shift)  # what a grid-snapped detector reports
    ref = refine_lk(g0, g1, kp0, kp1)
    np.testing.assert_allclose(ref, kp0 + shift, atol=0.08)  # measured max 0.051, median ~0.035
    assert np.median(np.abs(ref - (kp0 + shift))) < 0.05
    assert np.abs(kp1 - (kp0 + shift)).max() > 0.3  # the snapped positions were off
    # a flat image gives LK nothing to lock onto: positions stay at the matched keypoints
    flat = np.full((120, 160), 90, np.uint8)
    np.testing.assert_allclose(refine_lk(flat, flat, kp0, kp1 + 0.0), kp1, atol=1e-6)


def test_match_to_history_moves_current_keypoints_with_lk():
    g0 = _textured(120, 160, seed=1)
    g1 = cv2.warpAffine(g0, np.float32([[1, 0, 0.4], [0, 1, 0.25]]), (160, 120), flags=cv2.INTER_CUBIC)
    kp = np.array([[40.0, 40.0], [80.0, 60.0], [120.0, 80.0]], np.float32)
    f0 = Features(kp.copy(), np.eye(3, dtype=np.float32), np.ones(3, np.float32), (160, 120), gray=g0)
    f1 = Features(kp.copy(), np.eye(3, dtype=np.float32), np.ones(3, np.float32), (160, 120), gray=g1)
    fe = make_frontend("sift", FeatureConfig(lk_refine=True, cross_check=True, ratio=0.9))
    out = match_to_history(fe, [f0], f1)
    np.testing.assert_array_equal(out[1], [[0, 0], [1, 1], [2, 2]])
    np.testing.assert_allclose(f1.keypoints, kp + [0.4, 0.25], atol=0.08)  # measured max 0.054
    f1.gray = None
    with pytest.raises(FeatureError, match="lk_refine needs Features.gray"):
        fe.match(f0, f1)


@pytest.mark.parametrize("name", ["xfeat-lighterglue", "aliked-lightglue"])
def test_learned_frontends_on_odd_image_size(name, tum_frames):
    """Sizes that are not multiples of 8 / 32 (resize and padding paths) keep keypoints inside the image,
    and matching a frame against a 1-px-shifted crop of itself recovers the shift."""
    img = tum_frames[0][0][:250, :333]
    shifted = tum_frames[0][0][1:251, 2:335]  # content moves by (-2, -1) px
    fe = make_frontend(name, FeatureConfig(max_keypoints=300, torch_threads=1))
    f0, f1 = fe.detect(np.ascontiguousarray(img)), fe.detect(np.ascontiguousarray(shifted))
    assert f0.image_size == (333, 250) and len(f0) > 100
    assert np.all((f0.keypoints >= 0) & (f0.keypoints <= [332, 249]))
    m = fe.match(f0, f1)
    d = m.keypoints1 - f0.keypoints[m.pairs[:, 0]]
    assert len(m) > 80
    np.testing.assert_allclose(np.median(d, axis=0), [-2.0, -1.0], atol=0.1)
    within = np.mean(np.linalg.norm(d - [-2.0, -1.0], axis=1) < 1.0)
    # measured: xfeat 0.78 (LighterGlue sometimes picks a keypoint 2-4 px away), aliked 0.996
    assert within > {"xfeat-lighterglue": 0.7, "aliked-lightglue": 0.85}[name]


def test_orb_edge_threshold_sets_the_keypoint_free_border():
    """ORB detects nothing closer to the image border than ``orb_edge_threshold`` (at pyramid level 0 the
    border is in image pixels); 19 instead of OpenCV's 31 finds the corners between the two borders."""
    rng = np.random.default_rng(0)
    cells = (rng.random((20, 32)) > 0.5).astype(np.uint8) * 200 + 30  # 8-px random checker blocks
    img = np.repeat(np.repeat(cells, 8, axis=0), 8, axis=1)  # (160, 256)
    rgb = np.ascontiguousarray(np.repeat(img[..., None], 3, axis=2))
    border = {}
    for edge in (31, 19):
        f = make_frontend("orb", FeatureConfig(orb_edge_threshold=edge)).detect(rgb)
        x, y = f.keypoints[:, 0], f.keypoints[:, 1]
        border[edge] = np.minimum.reduce([x, y, 255 - x, 159 - y])
        assert len(f) > 50 and border[edge].min() >= edge - 1.0, (edge, border[edge].min())
    assert np.sum(border[19] < 31) > 10 and np.sum(border[31] < 31) == 0
    assert len(border[19]) > 1.4 * len(border[31])  # 256 x 160: the 31-px border is 39 % of the rows
    with pytest.raises(FeatureError, match="orb_edge_threshold"):
        FeatureConfig(orb_edge_threshold=0)
