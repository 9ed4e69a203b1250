"""Depth back-ends: dense metric z-depth in the RGB camera of every frame.

One interface, ``make_depth_backend(name, conf).predict(seq, i) -> (H, W) float32`` metres, NaN = invalid,
over these back-ends:

* ``sensor`` — the dataset's own depth, the oracle. M3ED / synthetic: the nearest ``depth_gt`` frame moved
  to the RGB frame's time with the ground-truth poses (``seq.depth_points_at(i)``, static world, DESIGN §3)
  and splatted into the RGB image with a z-buffer (nearest point wins per pixel), then optionally small
  holes filled. TUM: the Kinect depth PNG / 5000 associated with RGB frame i (registered to RGB: returned
  exactly as read).
* ``stereo-sgbm`` — OpenCV ``stereoRectify`` + semi-global block matching (Hirschmüller, TPAMI 2008) on
  M3ED's OVC grayscale stereo pair, converted to metric depth (Z = f·B/d) and reprojected into the RGB
  camera. Weight-free.
* ``simulated-monocular`` — ground truth (analytic truth depth on synthetic scenes, else ``sensor``) passed
  through a seeded error model of monocular metric-depth networks (scale bias, per-frame scale jitter,
  spatially correlated depth-proportional noise, smearing across depth edges, far-range compression); see
  :class:`SimulatedMonocularConfig` for the model and its default (UniDepth-class) level.
* ``cache`` — depth maps read from / written to an h5 cache, wrapping another back-end (compute on miss);
  see :class:`DepthCache` for the on-disk layout and :func:`precompute`.
* ``onnx``, ``depth-anything-v2``, ``unidepth`` — learned monocular models (:mod:`ttclab.depth_models`).

What is verified on real data here, and what is not: ``sensor`` is checked on the real TUM clip (equal to
PNG/5000) and its M3ED-layout path on synthetic scenes against analytic depth; ``stereo-sgbm`` is checked
on synthetic stereo pairs against analytic depth; ``simulated-monocular`` is checked against its own
configured error statistics. ``onnx``, ``depth-anything-v2`` and ``unidepth`` are *plumbing-tested only*
(tiny exported ONNX nets, randomly initialised transformers models, a fake ``unidepth`` module): no
pretrained monocular-depth weights can be obtained on the machines that build ttclab (RESOURCES.md), so
their accuracy on real images is not measured here. Precompute their depth where the weights are
(:func:`precompute` into a cache) and run everything else from the cache.

Usage::

    backend = make_depth_backend("stereo-sgbm")
    depth_m = backend.predict(seq, 10)                 # (H, W) float32, NaN = invalid
    table = depth_metrics(depth_m, make_depth_backend("sensor").predict(seq, 10))

Torch / onnxruntime / transformers are imported lazily, only by the learned back-ends.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import uuid
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from ttclab import __version__
from ttclab.geometry import project_points

__all__ = [
    "BACKENDS",
    "CacheConfig",
    "DepthAnythingV2Config",
    "DepthBackend",
    "DepthCache",
    "DepthConfig",
    "DepthError",
    "OnnxDepthConfig",
    "SensorDepthConfig",
    "SimulatedMonocularConfig",
    "StereoSGBMConfig",
    "UniDepthConfig",
    "depth_metrics",
    "evaluate_backends",
    "fill_small_holes",
    "main",
    "make_depth_backend",
    "plot_depth_metrics",
    "plot_depth_trio",
    "precompute",
    "splat_depth",
]


class DepthError(ValueError):
    """A depth back-end cannot produce depth for this input (missing data, bad config, missing package)."""


# --------------------------------------------------------------------------------------------- configs
@dataclass
class SensorDepthConfig:
    """Options of the ``sensor`` back-end.

    Attributes:
        max_offset_us: largest |t_depth − t_rgb| for which a depth_gt frame is used (M3ED depth is 10 Hz, so
            60 ms always finds one inside the sequence); beyond it the frame has no depth (all NaN).
        fill_holes_px: radius of the hole filling after the z-buffer splat (0 = off). A NaN pixel whose
            (2r+1)² neighbourhood holds at least ``fill_min_neighbours`` valid depths takes their minimum
            (the nearest surface, as a z-buffer would); this closes the pinholes left by splatting a point
            cloud of similar resolution and never invents depth far from a measurement.
        fill_min_neighbours: see ``fill_holes_px``.
        tum_max_offset_us: TUM: largest |t_depth − t_rgb| of the associated depth frame (TUM's associate.py
            uses 20 ms; the Kinect streams run at 30 Hz).
    """

    max_offset_us: int = 60_000
    fill_holes_px: int = 1
    fill_min_neighbours: int = 4
    tum_max_offset_us: int = 20_000


@dataclass
class StereoSGBMConfig:
    """Options of the ``stereo-sgbm`` back-end (OpenCV ``StereoSGBM``; see its documentation).

    Attributes:
        num_disparities: disparity search range in pixels (multiple of 16); ``None`` = the smallest
            multiple of 16 reaching ``min_depth_m`` (f·B / min_depth_m): 176 px at M3ED's full resolution
            (f ≈ 1030 px, B ≈ 0.12 m), 80 px at 640×400. Columns left of it have no disparity, so a
            range larger than needed only costs coverage and time.
        min_depth_m: nearest depth the automatic search range must reach.
        block_size: matched block size (odd).
        p1_factor / p2_factor: smoothness penalties P1 = p1_factor·block_size², P2 = p2_factor·block_size²
            (OpenCV's recommended 8 and 32 for one channel).
        uniqueness_ratio: percent margin the best cost must beat the second best by.
        speckle_window_size: largest connected region (pixels) treated as speckle and removed (0 = off).
        speckle_range: largest disparity variation (pixels) inside one connected region.
        disp12_max_diff: left-right consistency tolerance in pixels (−1 = off).
        mode: ``"sgbm"`` (5 directions), ``"sgbm_3way"`` (faster), ``"hh"`` (8 directions, slowest).
        wls: WLS post-filtering (needs opencv-contrib's ``ximgproc``, absent here): off by default; True
            raises a clear error when the module is missing.
        min_disparity_px: disparities below this are invalid (depth would exceed f·B/min_disparity_px).
        max_depth_m: depths beyond this are set invalid (stereo is unreliable far away, paper §I).
        rectify_alpha: ``stereoRectify`` free-scaling parameter (0 = only valid pixels).
        min_texture_std: invalidate disparities where the grey-level std over the block (rectified left
            image) is below this (0 = off). SGBM fills textureless sky and smooth ground from neighbouring
            structure; on the synthetic forest a threshold of 4 lowers AbsRel from 0.13 to 0.09 but keeps
            only a third of the pixels, hence off by default.
    """

    num_disparities: int | None = None
    min_depth_m: float = 0.75
    block_size: int = 5
    p1_factor: int = 8
    p2_factor: int = 32
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 2
    disp12_max_diff: int = 1
    mode: str = "sgbm_3way"
    wls: bool = False
    min_disparity_px: float = 1.0
    max_depth_m: float = 60.0
    rectify_alpha: float = 0.0
    min_texture_std: float = 0.0


@dataclass
class SimulatedMonocularConfig:
    """Error model that makes ground-truth depth behave like a monocular metric-depth network.

    With D the true z-depth map of frame i, the prediction is (``level`` = λ multiplies every error term)::

        n      = smooth unit-variance Gaussian field (white noise blurred with σ = noise_corr_frac·W)
        D1     = D · (1 + λ·scale_bias) · exp(λ·scale_jitter·ξ_i) · (1 + λ·noise_rel·n)     ξ_i ~ N(0, 1)
        D2     = D1 inside a band of ±edge_px·λ pixels around depth discontinuities replaced by a blend
                 (weight λ·edge_mix) of D1 with its local Gaussian average: foreground bleeds into the
                 background and vice versa ("flying pixels")
        D̂      = D2                                 for D2 ≤ far_knee_m
               = far_knee_m · (D2/far_knee_m)^(1 − λ·far_compress)   beyond it (far range compressed)
        D̂      ← min(D̂, max_depth_m)                (saturation of the metric head)

    ξ_i is drawn from ``numpy.random.default_rng([seed, crc32(sequence name), i])``: deterministic per
    (seed, sequence, frame), independent across frames (the per-frame scale flicker that the scaled bundle
    adjustment exists to absorb). The noise field is n = √(1−f)·n_slow(t) + √f·n_i: n_slow varies smoothly
    with the frame time over ``noise_corr_time_s`` (key fields drawn from
    ``[seed, crc32(name), 0x5EED, k]``), n_i is independent per frame, f = ``noise_frame_fraction``; each
    has unit variance, so the per-frame error statistics (AbsRel) do not depend on the temporal model.
    ``noise_corr_time_s=0`` gives fully independent frames (the harshest setting, an ablation row).

    Default level. Published zero-shot errors of UniDepth-class models outdoors are AbsRel ≈ 0.07–0.10
    (UniDepth: Piccinelli et al., "UniDepth: Universal Monocular Metric Depth Estimation", CVPR 2024;
    UniDepthV2: Piccinelli et al., "UniDepthV2: Universal Monocular Metric Depth Estimation Made Simpler",
    2025; e.g. KITTI/DDAD/nuScenes-type driving scenes). The defaults give a median scale bias of 4 %, a
    per-frame scale jitter of 3 % (std), ≈ 6.4 % mean absolute correlated noise (0.8 · noise_rel) and edge
    and far-range errors on top: at level 1, AbsRel ≈ 0.088 on the synthetic forest scene and ≈ 0.075 on
    wall-approach (≤ 80 m; checked in ``tests/test_depth.py``). level = 0 returns the ground truth unchanged.

    Attributes:
        level: multiplier λ of every error term (ablations: 0, 0.5, 1, 2 …).
        seed: base seed.
        scale_bias: global multiplicative scale error (+0.04: depth over-estimated by 4 %).
        scale_jitter: std of the per-frame log-scale error.
        noise_rel: std of the depth-proportional smooth noise.
        noise_corr_frac: correlation length of the noise as a fraction of the image width.
        noise_corr_time_s: correlation time of the noise field (0 = independent every frame). A network
            sees nearly the same image in consecutive frames, so its errors are mostly consistent from
            frame to frame (that is why video-depth flicker is a *small* part of AbsRel); the field is
            blended between independent key fields every ``noise_corr_time_s`` with weights
            (cos, sin)(π/2 · phase), which keeps unit variance at every time.
        noise_frame_fraction: share of the noise *variance* that is independent in every frame (flicker).
        edge_px: half-width of the smeared band at depth edges, pixels at 640 px image width (scaled with W).
        edge_mix: weight of the blurred depth inside the band (1 = fully smeared).
        edge_ratio: a pixel is on a depth edge when max/min depth over its 3×3 neighbourhood exceeds this.
        far_knee_m: range beyond which depth is compressed.
        far_compress: exponent reduction beyond the knee (0 = none).
        max_depth_m: predictions saturate here (metric heads have a maximum, e.g. 80 m for the outdoor
            Depth Anything V2 models); applied at every level > 0.
        source: ``"auto"`` (analytic truth on synthetic scenes, else sensor), ``"truth"`` or ``"sensor"``.
    """

    level: float = 1.0
    seed: int = 0
    scale_bias: float = 0.04
    scale_jitter: float = 0.03
    noise_rel: float = 0.08
    noise_corr_frac: float = 0.02
    noise_corr_time_s: float = 1.0
    noise_frame_fraction: float = 0.1
    edge_px: float = 3.0
    edge_mix: float = 1.0
    edge_ratio: float = 1.15
    far_knee_m: float = 20.0
    far_compress: float = 0.15
    max_depth_m: float = 80.0
    source: str = "auto"


@dataclass
class CacheConfig:
    """Options of the ``cache`` back-end (see :class:`DepthCache` for the layout).

    Attributes:
        path: cache root folder (created on first write).
        inner: name of the wrapped back-end computed on a miss; ``None`` = read-only cache (a miss raises
            :class:`DepthError` naming the missing file).
        key: back-end key of the entries (default: the inner back-end's name); set it to read a cache
            written by another configuration, e.g. ``"unidepth"`` precomputed on a GPU machine.
        write: store computed maps (False: compute on miss without storing).
    """

    path: str | None = None
    inner: str | None = "sensor"
    key: str | None = None
    write: bool = True


@dataclass
class OnnxDepthConfig:
    """Options of the ``onnx`` back-end (any single-image ONNX depth model through onnxruntime).

    Attributes:
        model_path: the ``.onnx`` file.
        input_size: (H, W) the image is resized to; ``None`` = the model's static input shape.
        mean / std: per-channel normalisation applied after scaling pixels by ``pixel_scale``.
        pixel_scale: factor applied to uint8 pixels first (1/255 → [0, 1]).
        channel_order: ``"rgb"`` or ``"bgr"`` channel order expected by the model.
        input_name: model input (default: the first); output_index: which output holds the depth.
        output: what the output means —
            ``"metric"``: z-depth in metres (depth = scale·o + shift);
            ``"inverse"``: metric inverse depth in 1/m (depth = 1 / (scale·o + shift));
            ``"disparity"``: stereo-style disparity in pixels of the network input (depth = baseline_m ·
            fx_px / disparity, with the disparity rescaled to the original image width and fx the RGB
            camera's focal length);
            ``"relative"``: affine-invariant inverse depth (MiDaS / Depth Anything relative); metric only
            after a per-frame least-squares fit of scale and shift in inverse depth to the ``sensor``
            depth (``align_relative_to_sensor``) — an oracle-aided mode for ablations, said as such.
        scale / shift: affine map of the raw output (see ``output``).
        baseline_m: stereo baseline for ``"disparity"``.
        align_relative_to_sensor: see ``output == "relative"``.
        num_threads: onnxruntime intra-op threads (0 = onnxruntime's default).
        providers: onnxruntime execution providers.
    """

    model_path: str | None = None
    input_size: tuple[int, int] | None = None
    mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    std: tuple[float, float, float] = (0.229, 0.224, 0.225)
    pixel_scale: float = 1.0 / 255.0
    channel_order: str = "rgb"
    input_name: str | None = None
    output_index: int = 0
    output: str = "metric"
    scale: float = 1.0
    shift: float = 0.0
    baseline_m: float | None = None
    align_relative_to_sensor: bool = False
    num_threads: int = 0
    providers: tuple[str, ...] = ("CPUExecutionProvider",)


@dataclass
class DepthAnythingV2Config:
    """Options of the ``depth-anything-v2`` back-end (metric Depth Anything V2 through ``transformers``).

    Depth Anything V2: Yang et al., "Depth Anything V2", NeurIPS 2024. Published metric checkpoints, e.g.
    ``depth-anything/Depth-Anything-V2-Metric-Outdoor-Small-hf`` (max_depth 80 m) or ``…-Indoor-…`` (20 m),
    are loaded from a local folder or the Hugging Face cache with ``local_files_only=True``: never
    downloaded.

    Attributes:
        model: local folder (``save_pretrained`` layout) or a Hugging Face repo id present in the HF cache.
        input_size: target of the image processor's shorter side fit (Depth Anything resizes keeping the
            aspect ratio to multiples of 14; 518 is the published size); ``None`` = the saved processor's.
        device: torch device.
        num_threads: torch intra-op threads (0 = leave torch's setting).
    """

    model: str | None = None
    input_size: int | None = 518
    device: str = "cpu"
    num_threads: int = 0


@dataclass
class UniDepthConfig:
    """Options of the ``unidepth`` back-end (the UniDepth package, V1 or V2 API).

    UniDepth is not on PyPI and its weights are CC BY-NC 4.0: install it from
    https://github.com/lpiccinelli-eth/UniDepth and put the weights in the Hugging Face cache (or a folder).

    Attributes:
        model: a ``from_pretrained`` id or folder, e.g. ``lpiccinelli/unidepth-v2-vits14``.
        version: ``"v2"`` (``UniDepthV2``) or ``"v1"`` (``UniDepthV1``).
        use_intrinsics: pass the RGB camera's K to ``infer`` (else UniDepth predicts the camera itself).
        resolution_level: UniDepthV2's ``resolution_level`` (0–9) if set.
        device: torch device.
    """

    model: str = "lpiccinelli/unidepth-v2-vits14"
    version: str = "v2"
    use_intrinsics: bool = True
    resolution_level: int | None = None
    device: str = "cpu"


@dataclass
class DepthConfig:
    """Configuration of every depth back-end; each back-end reads its own sub-config.

    Attributes:
        sensor / stereo / simulated / cache / onnx / depth_anything / unidepth: per-back-end options.
        min_depth_m: depths below this are set invalid in every back-end's output (0 = keep all positive).
    """

    sensor: SensorDepthConfig = field(default_factory=SensorDepthConfig)
    stereo: StereoSGBMConfig = field(default_factory=StereoSGBMConfig)
    simulated: SimulatedMonocularConfig = field(default_factory=SimulatedMonocularConfig)
    cache: CacheConfig = field(default_factory=CacheConfig)
    onnx: OnnxDepthConfig = field(default_factory=OnnxDepthConfig)
    depth_anything: DepthAnythingV2Config = field(default_factory=DepthAnythingV2Config)
    unidepth: UniDepthConfig = field(default_factory=UniDepthConfig)
    min_depth_m: float = 0.0


# ------------------------------------------------------------------------------------------- helpers
def _check_frame(seq, i: int) -> int:
    n = len(seq)
    if not -n <= int(i) < n:
        raise IndexError(f"frame {i} out of range for sequence {getattr(seq, 'name', '?')} with {n} frames")
    return int(i) % n


def _image_hw(seq) -> tuple[int, int]:
    w, h = seq.image_size
    return int(h), int(w)


def _finalise(depth_m: np.ndarray, conf: DepthConfig) -> np.ndarray:
    """float32, NaN for non-finite / non-positive / too-close values."""
    d = np.asarray(depth_m, dtype=np.float32).copy()
    bad = ~np.isfinite(d) | (d <= max(conf.min_depth_m, 0.0))
    d[bad] = np.nan
    return d


def _apply_T(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """T @ [p; 1] for (N, 3) points by columns (no BLAS call: it oversubscribes shared CPUs)."""
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    return np.stack([T[r, 0] * x + T[r, 1] * y + T[r, 2] * z + T[r, 3] for r in range(3)], axis=1)


def _project_radtan(points: np.ndarray, K: np.ndarray, dist: np.ndarray | None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's pinhole + radial-tangential projection (k1, k2, p1, p2[, k3]), vectorised in numpy.

    Same model as ``cv2.projectPoints`` (OpenCV camera-calibration docs), several times faster on large
    point clouds. Points with z ≤ 0 get NaN pixels. Returns (uv (N, 2), z (N,)).
    """
    if dist is not None and len(dist) not in (0, 4, 5):
        return project_points(points, K, dist)  # rational / thin-prism models: OpenCV's own
    z = points[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        front = z > 1e-9
        x = np.where(front, points[:, 0] / z, np.nan)
        y = np.where(front, points[:, 1] / z, np.nan)
    if dist is not None and np.any(dist):
        d = np.zeros(5)
        d[: len(dist)] = np.asarray(dist, np.float64)
        k1, k2, p1, p2, k3 = d
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        x, y = (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)
    u = K[0, 0] * x + K[0, 1] * y + K[0, 2]
    v = K[1, 1] * y + K[1, 2]
    return np.stack([u, v], axis=1), z


def splat_depth(
    points_cam: np.ndarray, K: np.ndarray, dist: np.ndarray | None, image_hw: tuple[int, int]
) -> np.ndarray:
    """Render camera-frame points into a z-depth image with a z-buffer: the nearest point wins per pixel.

    Args:
        points_cam: (P, 3) points in the camera frame (metres, OpenCV axes).
        K: (3, 3) intrinsics; dist: distortion coefficients of the camera (or None).
        image_hw: (H, W) of the output.

    Returns:
        (H, W) float32 z-depth in metres, NaN where no point falls.
    """
    h, w = image_hw
    out = np.full(h * w, np.nan, dtype=np.float32)
    points_cam = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    if len(points_cam) == 0:
        return out.reshape(h, w)
    uv, z = _project_radtan(points_cam, K, dist)
    u = np.floor(uv[:, 0] + 0.5)  # nearest pixel centre (pixel (u, v) covers [u-0.5, u+0.5))
    v = np.floor(uv[:, 1] + 0.5)
    ok = np.isfinite(u) & np.isfinite(v) & (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    flat = (v[ok] * w + u[ok]).astype(np.int64)
    z = z[ok]
    if len(flat) == 0:
        return out.reshape(h, w)
    # one sort key: pixel index + depth as a fraction in [0, 1) -> by pixel, then by depth; the first of
    # each pixel run is the nearest point (several times faster than lexsort on two keys)
    key = flat.astype(np.float64) + z / (float(z.max()) * (1 + 1e-9) + 1e-300)
    order = np.argsort(key)
    flat, z = flat[order], z[order]
    first = np.ones(len(flat), dtype=bool)
    first[1:] = flat[1:] != flat[:-1]
    out[flat[first]] = z[first]
    return out.reshape(h, w)


def fill_small_holes(depth_m: np.ndarray, radius_px: int = 1, min_neighbours: int = 4) -> np.ndarray:
    """Fill NaN pixels with the minimum valid depth of their (2r+1)² neighbourhood (see SensorDepthConfig).

    Args:
        depth_m: (H, W) depth, NaN = invalid.
        radius_px: neighbourhood radius r (0 returns a copy).
        min_neighbours: fill only where at least this many neighbours are valid.

    Returns:
        (H, W) float32 depth with small holes closed; measured pixels unchanged.
    """
    d = np.asarray(depth_m, dtype=np.float32)
    if radius_px <= 0:
        return d.copy()
    valid = np.isfinite(d)
    ksize = 2 * int(radius_px) + 1
    kernel = np.ones((ksize, ksize), np.uint8)
    big = np.where(valid, d, np.float32(np.finfo(np.float32).max)).astype(np.float32)
    nearest = cv2.erode(big, kernel, borderType=cv2.BORDER_REPLICATE)
    count = cv2.boxFilter(valid.astype(np.float32), -1, (ksize, ksize), normalize=False,
                          borderType=cv2.BORDER_CONSTANT)
    fill = ~valid & (count >= min_neighbours - 0.5)
    out = d.copy()
    out[fill] = nearest[fill]
    return out


# ------------------------------------------------------------------------------------------- backends
class DepthBackend:
    """Base class: ``predict(seq, i) -> (H, W) float32`` metric z-depth in the RGB camera, NaN = invalid."""

    name: str = "base"

    def __init__(self, conf: DepthConfig | None = None):
        self.conf = conf if conf is not None else DepthConfig()

    def predict(self, seq, i: int) -> np.ndarray:
        i = _check_frame(seq, i)
        return _finalise(self._predict(seq, i), self.conf)

    def _predict(self, seq, i: int) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def config_dict(self) -> dict:
        """The options that determine this back-end's output (stored beside cached maps)."""
        return {"name": self.name}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


class SensorDepth(DepthBackend):
    """The dataset's own depth in the RGB camera (the oracle); see the module docstring."""

    name = "sensor"

    def config_dict(self) -> dict:
        return {"name": self.name, **asdict(self.conf.sensor)}

    def _predict(self, seq, i: int) -> np.ndarray:
        sc = self.conf.sensor
        h, w = _image_hw(seq)
        if not getattr(seq, "has_depth_gt", False):
            raise DepthError(f"sequence {seq.name} ({seq.path}) has no depth ground truth: the 'sensor' "
                             "back-end needs <seq>_depth_gt.h5 (M3ED / synthetic) or depth/ PNGs (TUM)")
        if seq.kind == "tum":
            return self._tum(seq, i, (h, w), sc)
        pts = seq.depth_points_at(i, max_offset_us=sc.max_offset_us)
        if pts is None:
            return np.full((h, w), np.nan, np.float32)
        depth = splat_depth(pts, seq.K, seq.dist, (h, w))
        return fill_small_holes(depth, sc.fill_holes_px, sc.fill_min_neighbours)

    @staticmethod
    def _tum(seq, i: int, hw: tuple[int, int], sc: SensorDepthConfig) -> np.ndarray:
        depth_ts = np.asarray(seq.depth_ts_us, dtype=np.int64)
        if len(depth_ts) == 0:
            return np.full(hw, np.nan, np.float32)
        j = int(np.argmin(np.abs(depth_ts - int(seq.ts_us[i]))))
        if abs(int(depth_ts[j]) - int(seq.ts_us[i])) > sc.tum_max_offset_us:
            return np.full(hw, np.nan, np.float32)
        frame = seq.depth_gt(j)
        d = np.asarray(frame.depth_m, dtype=np.float32)
        registered = d.shape == hw and np.allclose(np.asarray(seq.rgb_T_depth), np.eye(4), atol=1e-9)
        if registered:  # TUM depth is registered to the RGB image: use it exactly as read
            return d
        return splat_depth(seq.depth_points_in_rgb(j), seq.K, seq.dist, hw)


class StereoSGBMDepth(DepthBackend):
    """OpenCV SGBM on the OVC stereo pair, metric depth reprojected into the RGB camera.

    Geometry: ``T_to_prophesee_left`` of each camera maps its points into the left event camera, so
    right_T_left = inv(T_right) @ T_left (the R, T that ``cv2.stereoRectify`` expects) and
    rgb_T_left = inv(T_rgb) @ T_left. After rectification a left pixel (u, v) with disparity d has depth
    Z = f·B/d in the rectified left frame (f, B from the rectified projection P2: P2[0,3] = −f·B), is lifted
    there, rotated back by R1ᵀ into the left camera, moved into the RGB camera and splatted with a z-buffer.
    Verified on synthetic stereo pairs against analytic depth (tests/test_depth.py).
    """

    name = "stereo-sgbm"
    _MODES = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
              "hh": cv2.STEREO_SGBM_MODE_HH}

    def __init__(self, conf: DepthConfig | None = None):
        super().__init__(conf)
        sc = self.conf.stereo
        if sc.mode not in self._MODES:
            raise DepthError(f"StereoSGBMConfig.mode must be one of {sorted(self._MODES)}, got {sc.mode!r}")
        if sc.num_disparities is not None and (sc.num_disparities <= 0 or sc.num_disparities % 16):
            raise DepthError(f"StereoSGBMConfig.num_disparities must be a positive multiple of 16, "
                             f"got {sc.num_disparities}")
        if sc.block_size < 1 or sc.block_size % 2 == 0:
            raise DepthError(f"StereoSGBMConfig.block_size must be odd and >= 1, got {sc.block_size}")
        if sc.wls and not hasattr(cv2, "ximgproc"):
            raise DepthError("StereoSGBMConfig.wls=True needs cv2.ximgproc (opencv-contrib-python), which is "
                             "not installed; set wls=False")
        self._matchers: dict[int, Any] = {}
        self._rect: dict[str, Any] = {}

    def _matcher(self, num_disparities: int):
        sc = self.conf.stereo
        if num_disparities in self._matchers:
            return self._matchers[num_disparities]
        self._matchers[num_disparities] = m = cv2.StereoSGBM_create(
            minDisparity=0, numDisparities=num_disparities, blockSize=sc.block_size,
            P1=sc.p1_factor * sc.block_size**2, P2=sc.p2_factor * sc.block_size**2,
            disp12MaxDiff=sc.disp12_max_diff, uniquenessRatio=sc.uniqueness_ratio,
            speckleWindowSize=sc.speckle_window_size, speckleRange=sc.speckle_range,
            mode=self._MODES[sc.mode],
        )
        return m

    def config_dict(self) -> dict:
        return {"name": self.name, **asdict(self.conf.stereo)}

    def _rectification(self, seq) -> dict[str, Any]:
        key = str(getattr(seq, "path", id(seq)))
        if key in self._rect:
            return self._rect[key]
        lc, rc = seq.left_calib, seq.right_calib
        size = tuple(int(x) for x in lc.resolution)
        if tuple(int(x) for x in rc.resolution) != size:
            raise DepthError(f"{seq.name}: left/right stereo resolutions differ ({lc.resolution} vs "
                             f"{rc.resolution})")
        right_T_left = np.linalg.inv(np.asarray(rc.T_to_prophesee_left)) @ np.asarray(lc.T_to_prophesee_left)
        K1, K2 = (np.ascontiguousarray(c.K, dtype=np.float64) for c in (lc, rc))
        D1, D2 = (np.ascontiguousarray(c.dist if c.dist is not None else np.zeros(4), dtype=np.float64)
                  for c in (lc, rc))
        R1, R2, P1, P2, _Q, _roi1, _roi2 = cv2.stereoRectify(
            K1, D1, K2, D2, size, np.ascontiguousarray(right_T_left[:3, :3]),
            np.ascontiguousarray(right_T_left[:3, 3]).reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=self.conf.stereo.rectify_alpha,
        )
        fb = -P2[0, 3]  # = f·B (> 0 when the right camera sits to the right)
        if fb <= 0:
            raise DepthError(f"{seq.name}: rectified stereo baseline is not horizontal-positive (P2[0,3]="
                             f"{P2[0, 3]:.3g}); check left/right calib T_to_prophesee_left")
        maps = [cv2.initUndistortRectifyMap(K, D, R, P, size, cv2.CV_16SC2)
                for K, D, R, P in ((K1, D1, R1, P1), (K2, D2, R2, P2))]
        rgb_T_left = np.linalg.inv(np.asarray(seq.rgb_calib.T_to_prophesee_left)) @ np.asarray(
            lc.T_to_prophesee_left)
        nd = self.conf.stereo.num_disparities
        if nd is None:
            nd = int(np.ceil(fb / max(self.conf.stereo.min_depth_m, 1e-3) / 16.0)) * 16
            nd = int(np.clip(nd, 16, max(16, (size[0] // 2) // 16 * 16)))
        rect = {"maps": maps, "P1": P1, "R1": R1, "fb": fb, "size": size, "rgb_T_left": rgb_T_left,
                "num_disparities": nd}
        self._rect[key] = rect
        return rect

    def disparity(self, seq, i: int) -> tuple[np.ndarray, dict[str, Any]]:
        """Rectified-left disparity (H, W) float32 pixels (NaN invalid) and the rectification record."""
        if not getattr(seq, "has_stereo", False):
            raise DepthError(f"sequence {seq.name} ({seq.path}) has no stereo pair (/ovc/left, /ovc/right): "
                             "the 'stereo-sgbm' back-end needs M3ED-layout data")
        rect = self._rectification(seq)
        left, right = seq.stereo(i)
        left = cv2.remap(np.ascontiguousarray(left), *rect["maps"][0], cv2.INTER_LINEAR)
        right = cv2.remap(np.ascontiguousarray(right), *rect["maps"][1], cv2.INTER_LINEAR)
        matcher = self._matcher(rect["num_disparities"])
        disp = matcher.compute(left, right).astype(np.float32) / 16.0  # fixed point, 4 fraction bits
        disp[disp < self.conf.stereo.min_disparity_px] = np.nan
        if self.conf.stereo.min_texture_std > 0:
            k = (self.conf.stereo.block_size,) * 2
            g = left.astype(np.float32)
            var = cv2.blur(g * g, k) - cv2.blur(g, k) ** 2
            disp[np.sqrt(np.maximum(var, 0)) < self.conf.stereo.min_texture_std] = np.nan
        return disp, rect

    def _predict(self, seq, i: int) -> np.ndarray:
        disp, rect = self.disparity(seq, i)
        v, u = np.nonzero(np.isfinite(disp))
        z = rect["fb"] / disp[v, u].astype(np.float64)
        keep = z <= self.conf.stereo.max_depth_m
        u, v, z = u[keep], v[keep], z[keep]
        P1 = rect["P1"]
        x = (u - P1[0, 2]) / P1[0, 0] * z
        y = (v - P1[1, 2]) / P1[1, 1] * z
        # R1 maps left → rectified, so p_left = R1ᵀ p_rect; then into the RGB camera
        left_T_rect = np.eye(4)
        left_T_rect[:3, :3] = rect["R1"].T
        pts_rgb = _apply_T(rect["rgb_T_left"] @ left_T_rect, np.stack([x, y, z], axis=1))
        return splat_depth(pts_rgb, seq.K, seq.dist, _image_hw(seq))


class SimulatedMonocularDepth(DepthBackend):
    """Ground truth passed through the monocular error model of :class:`SimulatedMonocularConfig`."""

    name = "simulated-monocular"

    def __init__(self, conf: DepthConfig | None = None):
        super().__init__(conf)
        if self.conf.simulated.source not in ("auto", "truth", "sensor"):
            raise DepthError(f"SimulatedMonocularConfig.source must be auto|truth|sensor, got "
                             f"{self.conf.simulated.source!r}")
        self._sensor = SensorDepth(self.conf)

    def config_dict(self) -> dict:
        return {"name": self.name, **asdict(self.conf.simulated)}

    def source_depth(self, seq, i: int) -> np.ndarray:
        """The ground truth the error model starts from (H, W) float32."""
        src = self.conf.simulated.source
        truth = getattr(seq, "truth", None)
        if src == "truth" and truth is None:
            raise DepthError(f"sequence {seq.name} has no analytic truth (not synthetic): "
                             "use source='sensor'")
        if truth is not None and src in ("auto", "truth"):
            return np.asarray(truth.rgb_depth_m(i), dtype=np.float32)
        return self._sensor.predict(seq, i)

    def _rng(self, seq, i: int) -> np.random.Generator:
        name_hash = zlib.crc32(str(getattr(seq, "name", "")).encode())
        return np.random.default_rng([int(self.conf.simulated.seed), name_hash, int(i)])

    def frame_scale(self, seq, i: int) -> float:
        """The multiplicative scale error of frame i: (1 + λ·bias) · exp(λ·jitter·ξ_i)."""
        sc = self.conf.simulated
        xi = self._rng(seq, _check_frame(seq, i)).standard_normal()
        return float((1 + sc.level * sc.scale_bias) * np.exp(sc.level * sc.scale_jitter * xi))

    def _predict(self, seq, i: int) -> np.ndarray:
        depth = self.source_depth(seq, i)
        rng = self._rng(seq, i)
        sc = self.conf.simulated
        if sc.noise_corr_time_s <= 0 or sc.noise_frame_fraction >= 1:
            return self.corrupt(depth, rng)
        # temporally correlated field: blend of two key fields + the frame's own independent part
        name_hash = zlib.crc32(str(getattr(seq, "name", "")).encode())
        t_s = (int(seq.ts_us[i]) - int(seq.ts_us[0])) * 1e-6 / sc.noise_corr_time_s
        k, phase = int(np.floor(t_s)), t_s - np.floor(t_s)
        keys = [
            self._unit_field(np.random.default_rng([int(sc.seed), name_hash, 0x5EED, kk]), depth.shape)
            for kk in (k, k + 1)
        ]
        slow = np.cos(0.5 * np.pi * phase) * keys[0] + np.sin(0.5 * np.pi * phase) * keys[1]
        f = float(np.clip(sc.noise_frame_fraction, 0.0, 1.0))
        fast_rng = self._rng(seq, i)
        fast_rng.standard_normal()  # ξ_i, drawn by corrupt() from its own copy
        fast = self._unit_field(fast_rng, depth.shape)
        return self.corrupt(depth, rng, field=np.sqrt(1 - f) * slow + np.sqrt(f) * fast)

    def _unit_field(self, rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
        """A smooth unit-variance Gaussian field (white noise blurred with σ = noise_corr_frac·W)."""
        h, w = shape
        white = rng.standard_normal((h, w)).astype(np.float32)
        sigma = max(self.conf.simulated.noise_corr_frac * w, 0.3)
        field_ = cv2.GaussianBlur(white, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
        return field_ / max(float(field_.std()), 1e-12)

    def corrupt(
        self, depth_m: np.ndarray, rng: np.random.Generator, field: np.ndarray | None = None
    ) -> np.ndarray:
        """Apply the error model to a depth map with the given generator (draw order: ξ, then n).

        ``field`` replaces the frame's own noise field n (the temporally correlated one of ``_predict``).
        """
        sc = self.conf.simulated
        lam = float(sc.level)
        d = np.asarray(depth_m, dtype=np.float64)
        h, w = d.shape
        xi = rng.standard_normal()
        if lam == 0:
            return d.astype(np.float32)
        valid = np.isfinite(d) & (d > 0)
        field_ = self._unit_field(rng, (h, w)) if field is None else field
        scale = (1 + lam * sc.scale_bias) * np.exp(lam * sc.scale_jitter * xi)
        out = d * scale * np.clip(1 + lam * sc.noise_rel * field_, 0.05, None)
        band = lam * sc.edge_px * w / 640.0
        if band > 0 and sc.edge_mix > 0:
            out = self._smear_edges(out, valid, band, min(lam * sc.edge_mix, 1.0), sc.edge_ratio)
        if sc.far_compress > 0 and lam > 0:
            knee = sc.far_knee_m
            far = valid & (out > knee)
            gamma = max(1 - lam * sc.far_compress, 0.05)
            out[far] = knee * (out[far] / knee) ** gamma
        if sc.max_depth_m:
            out = np.minimum(out, sc.max_depth_m)
        out[~valid] = np.nan
        return out.astype(np.float32)

    @staticmethod
    def _smear_edges(d: np.ndarray, valid: np.ndarray, band_px: float, mix: float,
                     ratio: float) -> np.ndarray:
        k3 = np.ones((3, 3), np.uint8)
        big = np.where(valid, d, 0).astype(np.float32)
        small = np.where(valid, d, 1e30).astype(np.float32)
        dmax, dmin = cv2.dilate(big, k3), cv2.erode(small, k3)
        # sky / invalid neighbours count as an edge too: networks bleed depth into the sky border
        edge = valid & ((dmax > ratio * dmin) | (cv2.erode(valid.astype(np.uint8), k3) == 0))
        r = max(int(np.ceil(band_px)), 1)
        band = cv2.dilate(edge.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                                                           (2 * r + 1, 2 * r + 1))) > 0
        band &= valid
        # normalised convolution: the local average of valid depths only
        num = cv2.GaussianBlur(np.where(valid, d, 0).astype(np.float32), (0, 0), band_px)
        den = cv2.GaussianBlur(valid.astype(np.float32), (0, 0), band_px)
        blurred = num / np.maximum(den, 1e-6)
        out = d.copy()
        out[band] = (1 - mix) * d[band] + mix * blurred[band]
        return out


# ------------------------------------------------------------------------------------------- cache
_SAFE = re.compile(r"[^A-Za-z0-9_.\-]+")


def _safe(name: str) -> str:
    return _SAFE.sub("_", str(name)) or "_"


class DepthCache:
    """A crash-safe on-disk store of depth maps keyed by (sequence, back-end key, timestamp).

    Layout (one small HDF5 file per map, so that a killed writer can only lose the map being written)::

        <root>/<sequence name>/<backend key>/<ts_us as 16 digits>.h5
            /depth_m   f4 (H, W) metres, NaN = invalid, gzip-compressed
            attrs: sequence, backend, ts_us, frame, config_json, ttclab_version

    Each map is written to ``.<name>.<random>.tmp`` in the same folder and moved into place with
    ``os.replace`` (atomic on POSIX and Windows), so readers never see a partial file and a run interrupted
    mid-write leaves a readable cache (at worst a stray ``.tmp`` file, ignored and overwritten later).
    Copy the folder to move precomputed depth (e.g. from a GPU machine) anywhere.
    """

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)

    def path(self, seq_name: str, key: str, ts_us: int) -> Path:
        return self.root / _safe(seq_name) / _safe(key) / f"{int(ts_us):016d}.h5"

    def has(self, seq_name: str, key: str, ts_us: int) -> bool:
        return self.path(seq_name, key, ts_us).is_file()

    def read(self, seq_name: str, key: str, ts_us: int) -> np.ndarray:
        import h5py

        p = self.path(seq_name, key, ts_us)
        try:
            with h5py.File(p, "r") as f:
                return np.asarray(f["depth_m"][...], dtype=np.float32)
        except (OSError, KeyError) as e:
            raise DepthError(f"depth cache entry {p} is unreadable or lacks /depth_m: {e}") from e

    def write(self, seq_name: str, key: str, ts_us: int, depth_m: np.ndarray, frame: int = -1,
              config: dict | None = None) -> Path:
        import h5py

        p = self.path(seq_name, key, ts_us)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.parent / f".{p.name}.{uuid.uuid4().hex[:8]}.tmp"
        try:
            with h5py.File(tmp, "w") as f:
                f.create_dataset("depth_m", data=np.asarray(depth_m, np.float32), compression="gzip",
                                 compression_opts=4, shuffle=True)
                f.attrs.update({"sequence": str(seq_name), "backend": str(key), "ts_us": int(ts_us),
                                "frame": int(frame), "config_json": json.dumps(config or {}, default=str),
                                "ttclab_version": __version__})
            os.replace(tmp, p)
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        return p

    def entries(self, seq_name: str, key: str) -> list[int]:
        """Timestamps (µs) stored for a sequence and back-end key, sorted."""
        folder = self.root / _safe(seq_name) / _safe(key)
        if not folder.is_dir():
            return []
        return sorted(int(p.stem) for p in folder.glob("*.h5") if p.stem.isdigit())


class CachedDepth(DepthBackend):
    """Wraps a back-end with a :class:`DepthCache`: read on hit, compute (and store) on miss.

    Attributes:
        hits / misses: counters (for tests and logs).
    """

    name = "cache"

    def __init__(self, conf: DepthConfig | None = None, inner: DepthBackend | None = None):
        super().__init__(conf)
        cc = self.conf.cache
        if cc.path is None:
            raise DepthError("CacheConfig.path is required for the 'cache' depth back-end")
        if inner is None and cc.inner is not None:
            if cc.inner == "cache":
                raise DepthError("the 'cache' back-end cannot wrap itself (CacheConfig.inner='cache')")
            inner = make_depth_backend(cc.inner, self.conf)
        self.inner = inner
        self.key = cc.key or (inner.name if inner is not None else None)
        if self.key is None:
            raise DepthError("a read-only depth cache (CacheConfig.inner=None) needs CacheConfig.key")
        self.store = DepthCache(cc.path)
        self.hits = 0
        self.misses = 0

    def config_dict(self) -> dict:
        return self.inner.config_dict() if self.inner is not None else {"name": self.key}

    def _predict(self, seq, i: int) -> np.ndarray:
        ts = int(seq.ts_us[i])
        if self.store.has(seq.name, self.key, ts):
            self.hits += 1
            depth = self.store.read(seq.name, self.key, ts)
            if depth.shape != _image_hw(seq):
                raise DepthError(f"depth cache entry {self.store.path(seq.name, self.key, ts)} has shape "
                                 f"{depth.shape}, but {seq.name} has (H, W) = {_image_hw(seq)}")
            return depth
        self.misses += 1
        if self.inner is None:
            raise DepthError(f"depth cache miss: {self.store.path(seq.name, self.key, ts)} does not exist "
                             f"(sequence {seq.name}, frame {i}) and the cache is read-only "
                             "(no inner back-end)")
        depth = self.inner.predict(seq, i)
        if self.conf.cache.write:
            self.store.write(seq.name, self.key, ts, depth, frame=i, config=self.inner.config_dict())
        return depth


def precompute(seq, backend: DepthBackend, cache_path: str | os.PathLike, frames: Iterable[int] | None = None,
               key: str | None = None, overwrite: bool = False, progress: bool = True) -> int:
    """Compute a back-end's depth for frames of a sequence into a :class:`DepthCache` (resumable).

    Args:
        seq: a ``ttclab.data.Sequence``.
        backend: any depth back-end (e.g. ``unidepth`` on a GPU machine).
        cache_path: cache root folder.
        frames: frame indices (default all).
        key: back-end key in the cache (default ``backend.name``).
        overwrite: recompute entries that exist.
        progress: show a tqdm bar.

    Returns:
        The number of maps computed (existing entries are skipped, so a killed run resumes).
    """
    from tqdm.auto import tqdm

    store = DepthCache(cache_path)
    key = key or backend.name
    frames = range(len(seq)) if frames is None else list(frames)
    n = 0
    for i in tqdm(frames, desc=f"depth {key} {seq.name}", disable=not progress):
        ts = int(seq.ts_us[i])
        if not overwrite and store.has(seq.name, key, ts):
            continue
        store.write(seq.name, key, ts, backend.predict(seq, i), frame=int(i), config=backend.config_dict())
        n += 1
    return n


# ------------------------------------------------------------------------------------------- factory
def _learned(cls_name: str):
    def make(conf: DepthConfig) -> DepthBackend:
        from ttclab import depth_models

        return getattr(depth_models, cls_name)(conf)

    return make


BACKENDS: dict[str, Any] = {
    "sensor": SensorDepth,
    "stereo-sgbm": StereoSGBMDepth,
    "simulated-monocular": SimulatedMonocularDepth,
    "cache": CachedDepth,
    "onnx": _learned("OnnxDepth"),
    "depth-anything-v2": _learned("DepthAnythingV2Depth"),
    "unidepth": _learned("UniDepthDepth"),
}


def make_depth_backend(name: str, conf: DepthConfig | None = None) -> DepthBackend:
    """Build a depth back-end by name (see ``BACKENDS``).

    Args:
        name: one of ``sensor``, ``stereo-sgbm``, ``simulated-monocular``, ``cache``, ``onnx``,
            ``depth-anything-v2``, ``unidepth``.
        conf: the configuration (defaults if None).

    Returns:
        A :class:`DepthBackend`.
    """
    if name not in BACKENDS:
        raise DepthError(f"unknown depth back-end {name!r}; choose one of {sorted(BACKENDS)}")
    return BACKENDS[name](conf if conf is not None else DepthConfig())


# ------------------------------------------------------------------------------------------- metrics
_METRIC_COLUMNS = ["n", "abs_rel", "rmse_m", "delta1", "scale_bias", "coverage"]


def _bin_label(lo: float, hi: float) -> str:
    return f">{lo:g} m" if np.isinf(hi) else f"{lo:g}-{hi:g} m"


def depth_metrics(pred: np.ndarray, gt: np.ndarray, bins: Sequence[float] = (0, 5, 10, 20, np.inf),
                  max_depth_m: float | None = None) -> pd.DataFrame:
    """Standard monocular-depth errors of a prediction against ground truth, overall and per range bin.

    Pixels count where both maps are finite and positive (ground truth NaN = no ground truth). Bins are by
    ground-truth depth, [lo, hi). Definitions (Eigen et al., NeurIPS 2014): AbsRel = mean |p − g| / g;
    RMSE = sqrt(mean (p − g)²); δ<1.25 = fraction with max(p/g, g/p) < 1.25; scale bias = median(g / p)
    (1 = unbiased, > 1 = prediction too near); coverage = fraction of ground-truth pixels with a prediction.

    Args:
        pred, gt: depth maps of equal shape (any shape: stack frames to pool them), metres, NaN = invalid.
        bins: increasing bin edges in metres.
        max_depth_m: optionally ignore ground truth beyond this.

    Returns:
        DataFrame indexed by ``range`` ("all", "0-5 m", …) with columns n, abs_rel, rmse_m, delta1,
        scale_bias, coverage (NaN when a bin is empty).
    """
    p = np.asarray(pred, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    if p.shape != g.shape:
        raise ValueError(f"depth_metrics: prediction shape {p.shape} differs from ground truth {g.shape}")
    edges = np.asarray(bins, dtype=np.float64)
    if edges.ndim != 1 or len(edges) < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError(f"depth_metrics: bins must be increasing edges, got {bins}")
    gt_ok = np.isfinite(g) & (g > 0)
    if max_depth_m is not None:
        gt_ok &= g <= max_depth_m
    both = gt_ok & np.isfinite(p) & (p > 0)
    rows, names = [], []

    def row(sel_gt: np.ndarray) -> dict:
        sel = sel_gt & both
        n_gt, n = int(sel_gt.sum()), int(sel.sum())
        if n == 0:
            return {"n": 0, **{c: np.nan for c in _METRIC_COLUMNS[1:-1]},
                    "coverage": 0.0 if n_gt else np.nan}
        pp, gg = p[sel], g[sel]
        ratio = pp / gg
        return {"n": n, "abs_rel": float(np.mean(np.abs(pp - gg) / gg)),
                "rmse_m": float(np.sqrt(np.mean((pp - gg) ** 2))),
                "delta1": float(np.mean(np.maximum(ratio, 1 / ratio) < 1.25)),
                "scale_bias": float(np.median(gg / pp)), "coverage": n / n_gt}

    names.append("all")
    rows.append(row(gt_ok))
    for lo, hi in zip(edges[:-1], edges[1:]):
        names.append(_bin_label(lo, hi))
        rows.append(row(gt_ok & (g >= lo) & (g < hi)))
    out = pd.DataFrame(rows, index=pd.Index(names, name="range"), columns=_METRIC_COLUMNS)
    out["n"] = out["n"].astype(np.int64)
    return out


def evaluate_backends(seq, backends: dict[str, DepthBackend], frames: Iterable[int],
                      reference: DepthBackend | None = None,
                      bins: Sequence[float] = (0, 5, 10, 20, np.inf),
                      max_depth_m: float | None = None) -> pd.DataFrame:
    """Pool :func:`depth_metrics` over frames for several back-ends against a reference.

    Args:
        seq: the sequence.
        backends: name -> back-end to evaluate.
        frames: frame indices.
        reference: ground truth back-end; default analytic truth on synthetic scenes, else ``sensor``.
        bins: range bins (metres).
        max_depth_m: ignore ground truth beyond this (e.g. 80 m: the LiDAR / network range).

    Returns:
        Long DataFrame with columns backend, range, n, abs_rel, rmse_m, delta1, scale_bias, coverage.
    """
    frames = list(frames)
    if reference is None:
        reference = _TruthDepth() if getattr(seq, "truth", None) is not None else SensorDepth()
    gts = np.stack([reference.predict(seq, i) for i in frames])
    tables = []
    for name, be in backends.items():
        preds = np.stack([be.predict(seq, i) for i in frames])
        t = depth_metrics(preds, gts, bins=bins, max_depth_m=max_depth_m).reset_index()
        t.insert(0, "backend", name)
        tables.append(t)
    return pd.concat(tables, ignore_index=True)


class _TruthDepth(DepthBackend):
    """Analytic truth depth of a synthetic scene as a back-end (the evaluation reference)."""

    name = "truth"

    def _predict(self, seq, i: int) -> np.ndarray:
        if getattr(seq, "truth", None) is None:
            raise DepthError(f"sequence {seq.name} has no analytic truth (not synthetic)")
        return np.asarray(seq.truth.rgb_depth_m(i), dtype=np.float32)




def plot_depth_metrics(table: pd.DataFrame, path: str | os.PathLike | None = None, title: str = "",
                       metrics: Sequence[str] = ("abs_rel", "rmse_m", "delta1", "scale_bias")):
    """Bar plots of :func:`evaluate_backends` output: one panel per metric, range bins × back-ends.

    Args:
        table: long table with columns backend, range and the metric columns.
        path: save the figure there (PNG) if given.
        title: figure title.
        metrics: metric columns to plot.

    Returns:
        The matplotlib Figure.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6))
    axes = np.atleast_1d(axes)
    order = list(dict.fromkeys(table["range"]))
    for ax, m in zip(axes, metrics):
        wide = table.pivot(index="range", columns="backend", values=m).reindex(order)
        wide = wide[list(dict.fromkeys(table["backend"]))]
        wide.plot.bar(ax=ax, rot=30, legend=ax is axes[0], width=0.8)
        ax.set_title(m)
        ax.set_xlabel("ground-truth range")
        if m in ("delta1", "scale_bias"):
            ax.axhline(1.0, color="k", lw=0.8, ls="--")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig


def plot_depth_trio(rgb: np.ndarray, pred: np.ndarray, gt: np.ndarray, path: str | os.PathLike | None = None,
                    pred_title: str = "predicted depth", gt_title: str = "ground-truth depth",
                    max_depth_m: float | None = None):
    """The paper's trio: RGB, predicted depth, ground-truth depth (white = no ground truth).

    Args:
        rgb: (H, W, 3) uint8 RGB; pred, gt: (H, W) depth in metres, NaN = invalid (drawn white).
        path: save the figure there (PNG) if given.
        pred_title, gt_title: panel titles.
        max_depth_m: colour scale maximum (default: 98th percentile of the ground truth).

    Returns:
        The matplotlib Figure.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if max_depth_m is not None:
        vmax = float(max_depth_m)
    else:
        vmax = float(np.nanpercentile(gt, 98)) if np.isfinite(gt).any() else 10.0
    cmap = plt.get_cmap("turbo").copy()
    cmap.set_bad("white")
    h, w = np.asarray(gt).shape[:2]
    fig, axes = plt.subplots(1, 3, figsize=(13, 13 / 3 * h / w + 0.6), layout="constrained")
    axes[0].imshow(rgb)
    axes[0].set_title("RGB")
    for ax, d, t in ((axes[1], pred, pred_title), (axes[2], gt, gt_title)):
        im = ax.imshow(np.ma.masked_invalid(d), cmap=cmap, vmin=0, vmax=vmax)
        ax.set_title(t)
    for ax in axes:
        ax.set_axis_off()
    fig.colorbar(im, ax=axes.tolist(), label="z-depth (m)", shrink=0.8, pad=0.01)
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig


def main(conf: DepthConfig, seq, backend: str, frames: Iterable[int] | None = None,
         cache_path: str | os.PathLike | None = None) -> pd.DataFrame:
    """Evaluate one back-end on a sequence (optionally caching its maps): pooled :func:`depth_metrics`.

    Args:
        conf: configuration.
        seq: a ``ttclab.data.Sequence``.
        backend: back-end name.
        frames: frame indices (default all).
        cache_path: if given, wrap the back-end in a cache there.

    Returns:
        The metrics table (see :func:`evaluate_backends`).
    """
    if cache_path is not None:
        conf = replace(conf, cache=replace(conf.cache, path=str(cache_path), inner=backend))
        be = make_depth_backend("cache", conf)
    else:
        be = make_depth_backend(backend, conf)
    frames = range(len(seq)) if frames is None else frames
    return evaluate_backends(seq, {backend: be}, frames)
