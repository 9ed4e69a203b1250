"""Tests of the ttclab.depth package (back-ends, cache, metrics): real data (TUM), analytic scenes, and
model plumbing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import types
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from ttclab.depth import (
    CacheConfig,
    DepthBackend,
    DepthCache,
    DepthConfig,
    DepthError,
    SimulatedMonocularConfig,
    StereoSGBMConfig,
    depth_metrics,
    fill_small_holes,
    make_depth_backend,
    precompute,
    splat_depth,
)


# ------------------------------------------------------------------------------------------ fakes
class _Truth:
    def __init__(self, maps):
        self.maps = maps

    def rgb_depth_m(self, i):
        return self.maps[i]


class FakeSeq:
    """The few Sequence attributes the depth back-ends use, over analytic depth maps."""

    kind = "synthetic"

    def __init__(self, maps, name="fake", K=None):
        self.maps = [np.asarray(m, np.float32) for m in maps]
        h, w = self.maps[0].shape
        self.name = name
        self.path = Path(f"/nonexistent/{name}")
        self.ts_us = np.arange(len(maps), dtype=np.int64) * 40_000 + 1_000_000
        self.image_size = (w, h)
        self.K = np.array([[w, 0, w / 2], [0, w, h / 2], [0, 0, 1]], float) if K is None else K
        self.dist = np.zeros(4)
        self.truth = _Truth(self.maps)
        self.has_depth_gt = False
        self.has_stereo = False

    def __len__(self):
        return len(self.maps)

    def rgb(self, i):
        rng = np.random.default_rng(i)
        h, w = self.maps[i].shape
        return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def edge_scene(h=120, w=160, n=1):
    """Wall at 8 m, a box at 3 m in the middle, a far band at 40 m on top (depth edges + far range)."""
    d = np.full((h, w), 8.0, np.float32)
    d[h // 3: 2 * h // 3, w // 3: 2 * w // 3] = 3.0
    d[: h // 6] = 40.0
    return [d.copy() for _ in range(n)]


class CountingDepth(DepthBackend):
    """A back-end with a known output that counts its calls."""

    name = "counting"

    def __init__(self):
        super().__init__()
        self.calls = 0

    def _predict(self, seq, i):
        self.calls += 1
        h, w = seq.image_size[1], seq.image_size[0]
        return np.full((h, w), 1.0 + i, np.float32)


# ---------------------------------------------------------------------------------------- metrics
def test_depth_metrics_hand_worked():
    gt = np.array([1.0, 2.0, 4.0, 8.0, 25.0, np.nan, 3.0])
    pred = np.array([1.1, 1.5, 4.0, 10.0, 25.0, 7.0, np.nan])
    t = depth_metrics(pred, gt)
    # valid pairs: (1.1,1), (1.5,2), (4,4), (10,8), (25,25); pixel 7 has gt but no prediction
    rel = [0.1, 0.25, 0.0, 0.25, 0.0]
    assert t.loc["all", "n"] == 5
    assert t.loc["all", "abs_rel"] == pytest.approx(np.mean(rel))
    assert t.loc["all", "rmse_m"] == pytest.approx(np.sqrt((0.01 + 0.25 + 0 + 4 + 0) / 5))
    assert t.loc["all", "delta1"] == pytest.approx(3 / 5)  # 2/1.5 = 1.33 and 10/8 = 1.25 are not < 1.25
    assert t.loc["all", "scale_bias"] == pytest.approx(np.median([1 / 1.1, 2 / 1.5, 1, 0.8, 1]))
    assert t.loc["all", "coverage"] == pytest.approx(5 / 6)
    assert t.loc["0-5 m", "n"] == 3 and t.loc["0-5 m", "coverage"] == pytest.approx(3 / 4)
    assert t.loc["5-10 m", "abs_rel"] == pytest.approx(0.25)
    assert t.loc["10-20 m", "n"] == 0 and np.isnan(t.loc["10-20 m", "abs_rel"])
    assert t.loc[">20 m", "rmse_m"] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="shape"):
        depth_metrics(pred[:3], gt)


def test_splat_depth_nearest_point_wins_and_hole_filling():
    K = np.array([[10.0, 0, 5], [0, 10.0, 5], [0, 0, 1]])
    # two points on the ray of pixel (5, 5) and one on pixel (7, 5); one behind the camera
    pts = np.array([[0, 0, 4.0], [0, 0, 2.0], [0.4, 0, 2.0], [0, 0, -1.0]])
    d = splat_depth(pts, K, None, (10, 10))
    assert d[5, 5] == pytest.approx(2.0) and d[5, 7] == pytest.approx(2.0)
    assert np.isfinite(d).sum() == 2
    full = np.full((5, 5), 3.0, np.float32)
    full[2, 2] = np.nan
    full[0, 0] = 1.0
    filled = fill_small_holes(full, 1, 4)
    assert filled[2, 2] == pytest.approx(3.0)  # min of the 8 neighbours (all 3 m)
    lone = np.full((5, 5), np.nan, np.float32)
    lone[0, 0] = 2.0
    assert np.isfinite(fill_small_holes(lone, 1, 4)).sum() == 1  # too few neighbours: not invented


# --------------------------------------------------------------------------------------- sensor
def test_sensor_tum_equals_png_over_5000(tum_dir):
    from ttclab.data import open_sequence

    seq = open_sequence(tum_dir)
    be = make_depth_backend("sensor")
    assoc = [line.split() for line in (tum_dir / "associations.txt").read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    for i in (0, 17, len(seq) - 1):
        png = cv2.imread(str(tum_dir / assoc[i][3]), cv2.IMREAD_UNCHANGED)
        expected = png.astype(np.float32) / 5000.0
        expected[png == 0] = np.nan
        got = be.predict(seq, i)
        assert got.dtype == np.float32 and got.shape == (480, 640)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
        np.testing.assert_array_equal(got[np.isfinite(got)], expected[np.isfinite(expected)])
    with pytest.raises(IndexError):
        be.predict(seq, len(seq))


def test_sensor_without_depth_is_a_clear_error():
    seq = FakeSeq(edge_scene(20, 30))
    with pytest.raises(DepthError, match="no depth ground truth"):
        make_depth_backend("sensor").predict(seq, 0)


# ---------------------------------------------------------------------------------- simulated mono
def _sim(**kw):
    return make_depth_backend("simulated-monocular", DepthConfig(simulated=SimulatedMonocularConfig(**kw)))


def test_simulated_level_zero_is_truth_and_deterministic():
    seq = FakeSeq(edge_scene(n=3))
    np.testing.assert_array_equal(_sim(level=0.0).predict(seq, 1), seq.maps[1])
    a, b = _sim().predict(seq, 1), _sim().predict(seq, 1)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, _sim().predict(seq, 2))
    assert not np.array_equal(a, _sim(seed=1).predict(seq, 1))
    assert not np.array_equal(a, _sim().predict(FakeSeq(edge_scene(n=3), name="other"), 1))


def test_simulated_scale_bias_and_jitter_statistics():
    # scale terms only: pred / gt is exactly the per-frame scale everywhere
    n = 400
    seq = FakeSeq([np.full((4, 4), 5.0, np.float32)] * n)
    be = _sim(noise_rel=0.0, edge_px=0.0, far_compress=0.0)
    scales = np.array([float(np.median(be.predict(seq, i) / seq.maps[i])) for i in range(n)])
    np.testing.assert_allclose(scales[:5], [be.frame_scale(seq, i) for i in range(5)], rtol=1e-6)
    log_s = np.log(scales)
    # mean of n N(log 1.04, 0.03²) draws: standard error 0.03/sqrt(400) = 0.0015 -> 4 SE
    assert log_s.mean() == pytest.approx(np.log(1.04), abs=4 * 0.03 / np.sqrt(n))
    # sample std: standard error ≈ σ/sqrt(2n) = 0.00106 -> 4 SE
    assert log_s.std(ddof=1) == pytest.approx(0.03, abs=4 * 0.03 / np.sqrt(2 * n))
    t = depth_metrics(np.stack([be.predict(seq, i) for i in range(n)]), np.stack(seq.maps))
    assert t.loc["all", "scale_bias"] == pytest.approx(1 / 1.04, abs=0.01)


def test_simulated_noise_is_temporally_correlated_as_configured():
    # noise only, on a constant map: e_i = pred_i / gt − 1 = σ·n_i with n_i = √(1−f)·slow(t_i) + √f·fast_i.
    # Frames 40 ms apart share the slow key fields: corr = (1 − f)·cos(π/2 · Δt/T) (phase 0 -> 0.04);
    # frames exactly T apart: slow(0) = key_0, slow(T) = key_1, independent -> corr ≈ 0.
    seq = FakeSeq([np.full((120, 160), 5.0, np.float32)] * 30)
    conf = SimulatedMonocularConfig()
    f, T = conf.noise_frame_fraction, conf.noise_corr_time_s
    be = _sim(scale_bias=0.0, scale_jitter=0.0, edge_px=0.0, far_compress=0.0)
    err = [be.predict(seq, i).ravel() / 5.0 - 1 for i in (0, 1, 25)]
    assert T == pytest.approx(1.0) and 25 * 0.04 == pytest.approx(T)
    # corr. length 3.2 px on 160x120: ~1800 independent samples, standard error of a correlation ≈ 0.02
    expected = (1 - f) * np.cos(np.pi / 2 * 0.04 / T)
    assert np.corrcoef(err[0], err[1])[0, 1] == pytest.approx(expected, abs=0.03)
    assert abs(np.corrcoef(err[0], err[2])[0, 1]) < 0.1
    flicker = _sim(scale_bias=0.0, scale_jitter=0.0, edge_px=0.0, far_compress=0.0, noise_corr_time_s=0.0)
    e0, e1 = (flicker.predict(seq, i).ravel() / 5.0 - 1 for i in (0, 1))
    assert abs(np.corrcoef(e0, e1)[0, 1]) < 0.1


def test_simulated_noise_abs_rel_matches_configured_level():
    # noise only: AbsRel = σ · E|n| = σ · sqrt(2/π) for a unit-variance Gaussian field
    seq = FakeSeq([np.full((240, 320), 6.0, np.float32)] * 20)
    for level in (1.0, 2.0):
        be = _sim(level=level, scale_bias=0.0, scale_jitter=0.0, edge_px=0.0, far_compress=0.0)
        preds = np.stack([be.predict(seq, i) for i in range(len(seq))])
        abs_rel = depth_metrics(preds, np.stack(seq.maps)).loc["all", "abs_rel"]
        # correlation length 0.02·320 = 6.4 px -> ~150 independent samples per frame, 3000 pooled:
        # relative standard error of E|n| ≈ 0.6/sqrt(3000) = 1.1 %; allow 5 %
        sigma = SimulatedMonocularConfig().noise_rel
        assert abs_rel == pytest.approx(level * sigma * np.sqrt(2 / np.pi), rel=0.05)


def test_simulated_edges_and_far_compression():
    seq = FakeSeq(edge_scene())
    d = seq.maps[0]
    edges_only = _sim(scale_bias=0.0, scale_jitter=0.0, noise_rel=0.0, far_compress=0.0).predict(seq, 0)
    err = np.abs(edges_only - d) / d
    near_edge = np.zeros_like(d, bool)
    near_edge[40 - 3: 40 + 3, 60:100] = True  # top edge of the box
    assert err[near_edge].max() > 0.2  # background and foreground bled into each other
    assert err[70:75, 10:20].max() == 0.0  # far from every edge: untouched
    far_only = _sim(scale_bias=0.0, scale_jitter=0.0, noise_rel=0.0, edge_px=0.0).predict(seq, 0)
    assert far_only[5, 80] == pytest.approx(20.0 * 2.0 ** 0.85, rel=1e-5)  # 40 m beyond the 20 m knee
    assert far_only[60, 80] == pytest.approx(3.0)


def test_simulated_default_level_is_unidepth_class():
    seq = FakeSeq(edge_scene(n=8))
    be = _sim()
    preds = np.stack([be.predict(seq, i) for i in range(len(seq))])
    t = depth_metrics(preds, np.stack(seq.maps))
    # published outdoor UniDepth-class AbsRel 0.07-0.10 (see SimulatedMonocularConfig); the edge-heavy toy
    # scene sits at the top of that band, allow a little margin
    assert 0.06 < t.loc["all", "abs_rel"] < 0.12
    assert t.loc["all", "delta1"] > 0.9


# ------------------------------------------------------------------------------------------ cache
def test_cache_second_run_reads_instead_of_recomputing(tmp_path):
    seq = FakeSeq(edge_scene(12, 16, n=4))
    inner = CountingDepth()
    conf = DepthConfig(cache=CacheConfig(path=str(tmp_path / "c")))
    from ttclab.depth import CachedDepth

    first = CachedDepth(conf, inner=inner)
    maps = [first.predict(seq, i) for i in range(4)]
    assert inner.calls == 4 and first.misses == 4
    second = CachedDepth(conf, inner=inner)
    again = [second.predict(seq, i) for i in range(4)]
    assert inner.calls == 4 and second.hits == 4
    for a, b in zip(maps, again):
        np.testing.assert_array_equal(a, b)
    p = DepthCache(tmp_path / "c").path("fake", "counting", int(seq.ts_us[2]))
    assert p.name == f"{int(seq.ts_us[2]):016d}.h5" and p.parent.name == "counting"
    ro = CachedDepth(replace(conf, cache=CacheConfig(path=str(tmp_path / "c"), inner=None, key="counting")))
    np.testing.assert_array_equal(ro.predict(seq, 3), maps[3])
    with pytest.raises(DepthError, match="read-only"):
        CachedDepth(replace(conf, cache=CacheConfig(path=str(tmp_path / "c"), inner=None,
                                                    key="other"))).predict(seq, 0)


def test_cache_interrupted_write_leaves_readable_cache(tmp_path, monkeypatch):
    import h5py

    seq = FakeSeq(edge_scene(12, 16, n=4))
    inner = CountingDepth()
    assert precompute(seq, inner, tmp_path, frames=[0, 1], progress=False) == 2
    real = h5py.Group.create_dataset

    def broken(self, *a, **k):
        real(self, *a, **k)
        raise KeyboardInterrupt("simulated kill mid-write")

    monkeypatch.setattr(h5py.Group, "create_dataset", broken)
    with pytest.raises(KeyboardInterrupt):
        precompute(seq, inner, tmp_path, progress=False)
    monkeypatch.setattr(h5py.Group, "create_dataset", real)
    store = DepthCache(tmp_path)
    assert store.entries("fake", "counting") == [int(t) for t in seq.ts_us[:2]]
    assert not list((tmp_path / "fake" / "counting").glob("*.tmp"))
    calls = inner.calls
    assert precompute(seq, inner, tmp_path, progress=False) == 2  # resumes: only frames 2, 3
    assert inner.calls == calls + 2
    np.testing.assert_array_equal(store.read("fake", "counting", int(seq.ts_us[3])), np.full((12, 16), 4.0))


def test_cache_killed_subprocess_leaves_readable_cache(tmp_path):
    import h5py

    code = textwrap.dedent(f"""
        import numpy as np
        from ttclab.depth import DepthCache
        store = DepthCache({str(tmp_path)!r})
        rng = np.random.default_rng(0)
        for k in range(10_000):
            store.write("seq", "big", k, rng.random((1500, 1500), dtype=np.float32))
    """)
    proc = subprocess.Popen([sys.executable, "-c", code])
    folder = tmp_path / "seq" / "big"
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60 and len(list(folder.glob("*.h5"))) < 3:
        time.sleep(0.05)
    time.sleep(0.13)  # most likely mid-write now
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    stored = DepthCache(tmp_path).entries("seq", "big")
    assert len(stored) >= 3
    for ts in stored:
        with h5py.File(folder / f"{ts:016d}.h5", "r") as f:
            assert f["depth_m"].shape == (1500, 1500)


# ------------------------------------------------------------------------------------------- onnx
def _export(tmp_path, net, hw=(24, 32), name="net.onnx"):
    import torch

    path = tmp_path / name
    x = torch.zeros(1, 3, *hw)
    torch.onnx.export(net.eval(), (x,), str(path), input_names=["image"], output_names=["out"], dynamo=False)
    return path


def _tiny_net(bias=None):
    import torch

    torch.manual_seed(0)

    class Net(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.conv = torch.nn.Conv2d(3, 1, 3, padding=1)
            if bias is not None:
                torch.nn.init.zeros_(self.conv.weight)
                torch.nn.init.constant_(self.conv.bias, bias)

        def forward(self, x):
            return torch.nn.functional.softplus(self.conv(x)) + 0.5

    return Net()


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_onnx_matches_torch_and_converts_outputs(tmp_path):
    import torch

    from ttclab.depth import OnnxDepthConfig

    net = _tiny_net()
    path = _export(tmp_path, net)
    rgb = np.random.default_rng(0).integers(0, 256, (48, 80, 3), dtype=np.uint8)
    be = make_depth_backend("onnx", DepthConfig(onnx=OnnxDepthConfig(model_path=str(path), num_threads=1)))
    assert be.input_hw == (24, 32)
    x = be.preprocess(rgb)
    # preprocessing: resize, /255, ImageNet mean/std, NCHW
    small = cv2.resize(rgb, (32, 24), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
    ref = ((small - [0.485, 0.456, 0.406]) / [0.229, 0.224, 0.225]).transpose(2, 0, 1)[None]
    np.testing.assert_allclose(x, ref, atol=1e-5)
    with torch.no_grad():
        expected = net(torch.from_numpy(x)).numpy()[0, 0]
    np.testing.assert_allclose(be.raw_output(rgb), expected, rtol=1e-5, atol=1e-5)
    out = be.predict_image(rgb, np.eye(3))
    assert out.shape == (48, 80) and out.dtype == np.float32

    # a constant model: c = softplus(b) + 0.5 everywhere -> every conversion has a closed form
    b = 0.3
    c = float(np.log1p(np.exp(b)) + 0.5)
    cpath = _export(tmp_path, _tiny_net(bias=b), name="const.onnx")
    K = np.array([[200.0, 0, 40], [0, 200.0, 24], [0, 0, 1]])

    def run(**kw):
        conf = DepthConfig(onnx=OnnxDepthConfig(model_path=str(cpath), **kw))
        return make_depth_backend("onnx", conf).predict_image(rgb, K)

    np.testing.assert_allclose(run(output="metric", scale=2.0, shift=1.0), 2 * c + 1, rtol=1e-5)
    np.testing.assert_allclose(run(output="inverse"), 1 / c, rtol=1e-5)
    # disparity c px at 32 px input = c·80/32 px in the 80 px image: Z = B·fx / that
    np.testing.assert_allclose(run(output="disparity", baseline_m=0.12), 0.12 * 200 / (c * 80 / 32),
                               rtol=1e-5)
    with pytest.raises(DepthError, match="baseline_m"):
        run(output="disparity")
    with pytest.raises(DepthError, match="not found"):
        make_depth_backend("onnx", DepthConfig(onnx=OnnxDepthConfig(model_path=str(tmp_path / "no.onnx"))))


def test_fit_inverse_affine_recovers_scale_and_shift():
    from ttclab.depth.learned import fit_inverse_affine

    gt = np.linspace(1, 20, 200).reshape(10, 20)
    raw = (1 / gt - 0.02) / 0.5  # 0.5·raw + 0.02 = 1/gt
    gt_nan = gt.copy()
    gt_nan[0, :5] = np.nan
    assert fit_inverse_affine(raw, gt_nan) == pytest.approx((0.5, 0.02), rel=1e-9)


# ------------------------------------------------------------------------------------ depth anything
def _tiny_depth_anything(folder, depth_type="metric", head_bias=None, save_processor=True):
    import torch
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config

    backbone = Dinov2Config(hidden_size=32, num_hidden_layers=4, num_attention_heads=2, intermediate_size=64,
                            patch_size=14, image_size=56, reshape_hidden_states=False,
                            out_features=["stage1", "stage2", "stage3", "stage4"])
    conf = DepthAnythingConfig(backbone_config=backbone, fusion_hidden_size=16, reassemble_hidden_size=32,
                               neck_hidden_sizes=[8, 16, 16, 32], depth_estimation_type=depth_type,
                               max_depth=80)
    torch.manual_seed(0)
    model = DepthAnythingForDepthEstimation(conf).eval()
    with torch.no_grad():
        if head_bias is None:
            torch.nn.init.normal_(model.head.conv3.weight, std=0.5)
        else:
            torch.nn.init.zeros_(model.head.conv3.weight)
            torch.nn.init.constant_(model.head.conv3.bias, head_bias)
    model.save_pretrained(folder)
    if save_processor:
        from transformers import DPTImageProcessor

        DPTImageProcessor(do_resize=True, size={"height": 56, "width": 56}, keep_aspect_ratio=True,
                          ensure_multiple_of=14, resample=3, do_normalize=True,
                          image_mean=[0.485, 0.456, 0.406],
                          image_std=[0.229, 0.224, 0.225]).save_pretrained(folder)
    return model


@pytest.mark.filterwarnings("ignore")
def test_depth_anything_v2_metric_plumbing(tmp_path):
    import torch

    from ttclab.depth import DepthAnythingV2Config

    rgb = np.random.default_rng(1).integers(0, 256, (60, 90, 3), dtype=np.uint8)
    # constant head: metric output = max_depth · sigmoid(bias) everywhere, resized to the image
    _tiny_depth_anything(tmp_path / "const", head_bias=1.0, save_processor=False)
    conf = DepthConfig(depth_anything=DepthAnythingV2Config(model=str(tmp_path / "const"), input_size=56))
    be = make_depth_backend("depth-anything-v2", conf)
    assert be.max_depth_m == 80.0
    x = be.preprocess(rgb)
    assert tuple(x.shape) == (1, 3, 56, 84)  # 56/60 scale kept for both sides, multiples of 14
    out = be.predict_image(rgb)
    assert out.shape == (60, 90)
    np.testing.assert_allclose(out, 80 / (1 + np.exp(-1.0)), rtol=1e-5)

    # random head, with the saved image processor: adapter == model forward + bilinear resize, in (0, 80)
    model = _tiny_depth_anything(tmp_path / "rand")
    be = make_depth_backend("depth-anything-v2", replace(conf, depth_anything=DepthAnythingV2Config(
        model=str(tmp_path / "rand"), input_size=56)))
    x = be.preprocess(rgb)
    with torch.no_grad():
        ref = model(pixel_values=x).predicted_depth[None]
        ref = torch.nn.functional.interpolate(ref, size=(60, 90), mode="bilinear", align_corners=False)[0, 0]
    out = be.predict_image(rgb)
    np.testing.assert_allclose(out, ref.numpy(), rtol=1e-4, atol=1e-4)
    assert np.nanmin(out) > 0 and np.nanmax(out) < 80 and np.nanstd(out) > 0

    _tiny_depth_anything(tmp_path / "rel", depth_type="relative", save_processor=False)
    with pytest.raises(DepthError, match="metric"):
        make_depth_backend("depth-anything-v2", DepthConfig(
            depth_anything=DepthAnythingV2Config(model=str(tmp_path / "rel"))))
    with pytest.raises(DepthError, match="local_files_only"):
        make_depth_backend("depth-anything-v2", DepthConfig(
            depth_anything=DepthAnythingV2Config(model=str(tmp_path / "missing"))))


# ------------------------------------------------------------------------------------------ unidepth
def test_unidepth_missing_package_names_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "unidepth", None)
    monkeypatch.setitem(sys.modules, "unidepth.models", None)
    with pytest.raises(DepthError, match="not on PyPI") as e:
        make_depth_backend("unidepth")
    assert "github.com/lpiccinelli-eth/UniDepth" in str(e.value) and "CC BY-NC 4.0" in str(e.value)


def test_unidepth_adapter_plumbing_with_fake_module(monkeypatch):
    import torch

    from ttclab.depth.learned import uncertainty_to_weight

    calls = {}

    class FakeUniDepthV2(torch.nn.Module):
        @classmethod
        def from_pretrained(cls, name, local_files_only=False):
            calls["name"], calls["local"] = name, local_files_only
            return cls()

        def infer(self, rgb, intrinsics=None):
            calls["rgb"], calls["K"] = rgb, intrinsics
            h, w = rgb.shape[-2:]
            depth = intrinsics[0, 0] / (1.0 + torch.arange(h, dtype=torch.float32))[:, None].expand(h, w)
            err = 0.1 * depth
            return {"depth": depth[None, None], "confidence": err[None, None], "intrinsics": intrinsics[None],
                    "points": torch.zeros(1, 3, h, w)}

    models = types.ModuleType("unidepth.models")
    models.UniDepthV2 = FakeUniDepthV2
    pkg = types.ModuleType("unidepth")
    pkg.models = models
    monkeypatch.setitem(sys.modules, "unidepth", pkg)
    monkeypatch.setitem(sys.modules, "unidepth.models", models)

    be = make_depth_backend("unidepth")
    assert calls["name"] == "lpiccinelli/unidepth-v2-vits14" and calls["local"] is True
    seq = FakeSeq(edge_scene(30, 40))
    depth = be.predict(seq, 0)
    assert calls["rgb"].dtype == torch.uint8 and tuple(calls["rgb"].shape) == (3, 30, 40)
    np.testing.assert_array_equal(calls["rgb"].numpy().transpose(1, 2, 0), seq.rgb(0))
    np.testing.assert_allclose(calls["K"].numpy(), seq.K, rtol=1e-6)
    expected = 40.0 / (1.0 + np.arange(30))[:, None] * np.ones((1, 40))
    np.testing.assert_allclose(depth, expected, rtol=1e-6)
    np.testing.assert_allclose(be.last_error, 0.1 * expected, rtol=1e-6)
    # "confidence" is a predicted error: the weight must fall as the error grows (inverse square)
    w = uncertainty_to_weight(be.last_error)
    # error rows 4/(1+r): the last row (r = 29) has the smallest error and weight 1; the first row's error
    # is 30x larger, so its weight is 1/900
    assert w[-1, 0] == pytest.approx(1.0) and w[0, 0] == pytest.approx(1 / 900)
    np.testing.assert_allclose(uncertainty_to_weight(np.array([0.5, 1.0, 2.0, np.nan])), [1, 0.25, 0.0625, 0])


# -------------------------------------------------------------------------------------- factory
def test_factory_rejects_unknown_names_and_bad_configs():
    with pytest.raises(DepthError, match="unknown depth back-end"):
        make_depth_backend("midas")
    with pytest.raises(DepthError, match="multiple of 16"):
        make_depth_backend("stereo-sgbm", DepthConfig(stereo=StereoSGBMConfig(num_disparities=100)))
    with pytest.raises(DepthError, match="ximgproc"):
        make_depth_backend("stereo-sgbm", DepthConfig(stereo=StereoSGBMConfig(wls=True)))
    with pytest.raises(DepthError, match="path is required"):
        make_depth_backend("cache")


# ------------------------------------------------------------------------- synthetic M3ED layout
STEREO_SCENE = dict(duration_s=0.4, resolution_scale=0.5, progress=False)  # 640x400, 10 frames
CROSSING_SCENE = dict(duration_s=1.2, resolution_scale=0.125, progress=False)  # 160x100, 30 frames


@pytest.fixture(scope="module")
def stereo_seq(make_scene):
    from ttclab.data import open_sequence

    return open_sequence(make_scene("wall-approach", seed=0, **STEREO_SCENE))


@pytest.fixture(scope="module")
def crossing_seq(make_scene):
    from ttclab.data import open_sequence

    return open_sequence(make_scene("crossing-pedestrian", seed=0, **CROSSING_SCENE))


def test_stereo_sgbm_against_analytic_depth(stereo_seq):
    seq = stereo_seq
    be = make_depth_backend("stereo-sgbm")
    frames = [0, 5, 9]
    preds = np.stack([be.predict(seq, i) for i in frames])
    gts = np.stack([seq.truth.rgb_depth_m(i) for i in frames])
    oid = np.stack([seq.truth.object_id(i) for i in frames])
    assert preds.shape[1:] == (400, 640)
    t = depth_metrics(preds, gts, max_depth_m=20.0)
    wall = depth_metrics(np.where(oid == 1, preds, np.nan), np.where(oid == 1, gts, np.nan)).loc["all"]
    # Bound: f·B = 500 px · 0.12 m = 60 px·m at 640x400, so the wall at ~8 m has d ≈ 7.5 px; SGBM's
    # sub-pixel error (~0.3-0.4 px on this texture) is ≈ 5 % there, and the slanted, weakly textured
    # ground plus the fattening at object edges add more. Measured (seed 0): AbsRel 0.052-0.062 (≤ 20 m,
    # over revisions of the generator), wall AbsRel 0.049 with scale bias 1.023, coverage 0.81-0.83. A wrong
    # baseline, rectification rotation or RGB transform gives errors of tens of percent, far above these.
    assert t.loc["all", "abs_rel"] < 0.09
    assert t.loc["all", "delta1"] > 0.93
    assert t.loc["all", "coverage"] > 0.7
    assert wall["abs_rel"] < 0.07 and 0.95 < wall["scale_bias"] < 1.06 and wall["coverage"] > 0.85
    # the texture filter keeps only disparities whose 5x5 block in the rectified left image has grey std >= 4
    textured = make_depth_backend("stereo-sgbm", DepthConfig(stereo=StereoSGBMConfig(min_texture_std=4.0)))
    disp, rect = textured.disparity(seq, 5)
    left = cv2.remap(seq.stereo(5)[0], *rect["maps"][0], cv2.INTER_LINEAR).astype(np.float64)
    v, u = np.nonzero(np.isfinite(disp))
    sel = (v >= 2) & (v < disp.shape[0] - 2) & (u >= 2) & (u < disp.shape[1] - 2)
    stds = np.array([left[r - 2: r + 3, c - 2: c + 3].std() for r, c in zip(v[sel][::50], u[sel][::50])])
    assert stds.min() >= 4.0 - 0.05  # float32 E[x²] - E[x]² inside OpenCV
    assert np.isfinite(disp).sum() < 0.9 * np.isfinite(be.disparity(seq, 5)[0]).sum()


def test_simulated_default_level_on_synthetic_scene(stereo_seq):
    seq = stereo_seq
    be = make_depth_backend("simulated-monocular")
    frames = range(0, len(seq), 3)
    preds = np.stack([be.predict(seq, i) for i in frames])
    t = depth_metrics(preds, np.stack([seq.truth.rgb_depth_m(i) for i in frames]), max_depth_m=80)
    # published UniDepth-class outdoor AbsRel band 0.07-0.10 (SimulatedMonocularConfig); measured 0.076
    assert 0.065 < t.loc["all", "abs_rel"] < 0.10
    # median gt/pred = 1 / (1.04 · frame jitter) ≈ 0.96 ± jitter/sqrt(frames)
    assert 0.93 < t.loc["all", "scale_bias"] < 0.995


def test_sensor_m3ed_layout_matches_truth_except_moving_objects(crossing_seq):
    seq = crossing_seq
    be = make_depth_backend("sensor")
    moving_ids = [k + 1 for k, moving in enumerate(seq.truth.objects["moving"]) if moving]
    frames = range(len(seq))
    offsets = np.array([seq.nearest_depth(i)[1] for i in frames])
    assert np.abs(offsets).max() > 30_000  # depth_gt really is moved in time (10 Hz vs 25 Hz, offset clock)
    preds = np.stack([be.predict(seq, i) for i in frames])
    gts = np.stack([seq.truth.rgb_depth_m(i) for i in frames])
    moving = np.isin(np.stack([seq.truth.object_id(i) for i in frames]), moving_ids)
    assert moving.sum() > 1000  # the pedestrians are in view
    static = depth_metrics(np.where(moving, np.nan, preds), np.where(moving, np.nan, gts), max_depth_m=20)
    mover = depth_metrics(np.where(moving, preds, np.nan), np.where(moving, gts, np.nan), max_depth_m=20)
    # Static world: only resampling error remains (a 160x90 depth grid splatted into 160x100 pixels,
    # lens distortion, depth edges): measured AbsRel 0.015, median scale 1.000, delta1 0.997, coverage
    # 0.84 (the event camera sees less of the ground than the RGB camera). The moving pedestrians break the
    # static-world time alignment: measured AbsRel 0.028 pooled, up to 0.07 in single frames.
    s_all = static.loc["all"]
    assert s_all["abs_rel"] < 0.025 and abs(s_all["scale_bias"] - 1) < 0.005 and s_all["delta1"] > 0.99
    assert s_all["coverage"] > 0.75
    assert mover.loc["all", "abs_rel"] > 1.5 * s_all["abs_rel"]


def test_moving_content_offset_is_the_depth_frame_time(crossing_seq, tmp_path):
    """Sensor depth on the M3ED layout is a 10 Hz depth frame moved to the RGB time: what moves on its own
    is where it was at that frame's time. A network (here the simulated one, from the frame's own truth)
    sees the frame itself; the cache reports its inner back-end's offset."""
    from dataclasses import replace

    from ttclab.depth.base import CacheConfig, DepthConfig

    seq = crossing_seq
    frames = range(0, len(seq), 7)
    sensor = make_depth_backend("sensor")
    offsets = [sensor.moving_content_offset_us(seq, i) for i in frames]
    assert offsets == [seq.nearest_depth(i)[1] for i in frames] and any(offsets)
    mono = make_depth_backend("simulated-monocular")
    assert all(mono.moving_content_offset_us(seq, i) == 0 for i in frames)
    conf = replace(DepthConfig(), cache=CacheConfig(path=str(tmp_path), inner="sensor", key="k", write=True))
    assert [make_depth_backend("cache", conf).moving_content_offset_us(seq, i) for i in frames] == offsets


def test_cache_entry_of_wrong_shape_is_a_clear_error(tmp_path):
    seq = FakeSeq(edge_scene(12, 16))
    DepthCache(tmp_path).write("fake", "counting", int(seq.ts_us[0]), np.ones((5, 5), np.float32))
    from ttclab.depth import CachedDepth

    be = CachedDepth(DepthConfig(cache=CacheConfig(path=str(tmp_path))), inner=CountingDepth())
    with pytest.raises(DepthError, match="has shape"):
        be.predict(seq, 0)


def test_radtan_projection_matches_opencv():
    from ttclab.depth.base import _project_radtan

    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(-3, 3, 500), rng.uniform(-2, 2, 500), rng.uniform(0.5, 30, 500)])
    K = np.array([[517.3, 0.0, 318.6], [0.0, 516.5, 255.3], [0.0, 0.0, 1.0]])
    for dist in (np.array([0.2624, -0.9531, -0.0054, 0.0026, 1.1633]), np.array([-0.05, 0.01, 3e-4, -2e-4])):
        ref, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, dist)
        uv, z = _project_radtan(pts, K, dist)
        np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)
        np.testing.assert_array_equal(z, pts[:, 2])
    uv, _ = _project_radtan(np.array([[0.0, 0.0, -1.0]]), K, None)
    assert np.isnan(uv).all()


def test_splat_depth_equals_brute_force_minimum():
    rng = np.random.default_rng(7)
    K = np.array([[40.0, 0, 20], [0, 40.0, 15], [0, 0, 1]])
    pts = np.column_stack([rng.uniform(-1, 1, 20000), rng.uniform(-1, 1, 20000), rng.uniform(0.8, 50, 20000)])
    got = splat_depth(pts, K, None, (30, 40))
    u = np.floor(40 * pts[:, 0] / pts[:, 2] + 20 + 0.5).astype(int)
    v = np.floor(40 * pts[:, 1] / pts[:, 2] + 15 + 0.5).astype(int)
    ok = (u >= 0) & (u < 40) & (v >= 0) & (v < 30)
    ref = np.full((30, 40), np.inf)
    np.minimum.at(ref, (v[ok], u[ok]), pts[ok, 2])
    ref[np.isinf(ref)] = np.nan
    np.testing.assert_allclose(got, ref, rtol=1e-6)


def test_relative_error_convention_pin():
    """The decision's depth error per back-end (σ_z / z): literal values, the simulated level scales it."""
    from ttclab.config import PipelineConfig
    from ttclab.depth import relative_error

    assert relative_error("sensor") == 0.02
    assert relative_error("stereo-sgbm") == 0.05
    assert relative_error("unidepth") == 0.10
    sim = DepthConfig(simulated=SimulatedMonocularConfig(level=2.0))
    assert relative_error("simulated-monocular", sim) == pytest.approx(0.20)
    exact = DepthConfig(simulated=SimulatedMonocularConfig(level=0.0))
    assert relative_error("simulated-monocular", exact) == 0.02
    assert relative_error("cache", DepthConfig(cache=CacheConfig(inner="sensor"))) == 0.02
    assert relative_error("cache", DepthConfig(cache=CacheConfig(inner=None))) == 0.10
    with pytest.raises(DepthError, match="unknown depth back-end"):
        relative_error("lidar")
    # `default` leaves it to the back-end; `paper` keeps its own literal value
    d = PipelineConfig.preset("default", depth="sensor")
    assert d.decision.obstacles.depth_rel_sigma is None
    assert d.with_depth_error_model().decision.obstacles.depth_rel_sigma == 0.02
    monocular = PipelineConfig.preset("default").with_depth_error_model()
    assert monocular.decision.obstacles.depth_rel_sigma == 0.10
    p = PipelineConfig.preset("paper")
    assert p.with_depth_error_model() is p
    # accurate depth (sensor, stereo; <= 5 %) holds the SBA's per-frame scales at 1; monocular keeps 1.0
    sensor = d.with_depth_error_model()
    assert sensor.sba.scale_prior_lambda == sensor.decision.sba.scale_prior_lambda == 1e4
    assert sensor.with_depth_error_model() == sensor  # idempotent
    assert monocular.sba.scale_prior_lambda == 1.0
    stereo = PipelineConfig.preset("default", depth="stereo-sgbm").with_depth_error_model()
    assert stereo.sba.scale_prior_lambda == 1e4
    paper_sensor = PipelineConfig.preset("paper", depth="sensor").with_depth_error_model()
    assert paper_sensor.sba.scale_prior_lambda == 0.0
    with pytest.raises(ValueError, match="accurate_depth_scale_prior_lambda"):
        PipelineConfig(accurate_depth_scale_prior_lambda=-1.0)
