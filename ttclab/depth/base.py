"""Shared pieces of the depth back-ends: errors, configurations, the ``DepthBackend`` base class, helpers.

* :class:`DepthError`; :class:`DepthConfig` and the per-back-end configurations it holds
  (:class:`SensorDepthConfig`, :class:`StereoSGBMConfig`, :class:`SimulatedMonocularConfig`,
  :class:`CacheConfig`, :class:`OnnxDepthConfig`, :class:`DepthAnythingV2Config`, :class:`UniDepthConfig`);
* :class:`DepthBackend`: ``predict(seq, i)`` = frame check + the back-end's ``_predict`` + ``_finalise``;
* geometry helpers: :func:`splat_depth` (z-buffer rendering of points), :func:`fill_small_holes`,
  ``_project_radtan`` (vectorised OpenCV projection), ``_apply_T``;
* the back-end registry: ``BACKENDS`` (name -> constructor) and :func:`make_depth_backend`. The registry
  lives here so that the ``cache`` back-end can build the back-end it wraps without importing the
  package; :mod:`ttclab.depth` (the package ``__init__``) fills it with every back-end on import, which
  happens before any of its modules is used.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from ttclab.geometry import project_points

__all__ = [
    "BACKENDS",
    "CacheConfig",
    "DepthAnythingV2Config",
    "DepthBackend",
    "DepthConfig",
    "DepthError",
    "OnnxDepthConfig",
    "SensorDepthConfig",
    "SimulatedMonocularConfig",
    "StereoSGBMConfig",
    "UniDepthConfig",
    "fill_small_holes",
    "make_depth_backend",
    "relative_error",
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

    ξ_i is drawn from ``numpy.random.default_rng([seed, content(sequence), ts_us_i])``: deterministic per
    (seed, sequence content, frame time), independent across frames (the per-frame scale flicker that the
    scaled bundle adjustment exists to absorb); content = ``ttclab.data.content_digest``, so the same data
    under another folder or file name gets the same noise. The noise field is n = √(1−f)·n_slow(t) + √f·n_i:
    n_slow varies smoothly with the frame time over ``noise_corr_time_s`` (key fields drawn from
    ``[seed, content(sequence), 0x5EED, k]``), n_i is independent per frame, f = ``noise_frame_fraction``;
    each has unit variance, so the per-frame error statistics (AbsRel) do not depend on the temporal model.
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

    def __post_init__(self) -> None:
        for name in (
            "level", "scale_jitter", "noise_rel", "noise_corr_frac", "noise_corr_time_s", "edge_px",
            "edge_mix", "far_compress",
        ):  # fmt: skip
            v = getattr(self, name)
            if not v >= 0:  # also catches NaN
                raise ValueError(f"SimulatedMonocularConfig.{name}: expected a number >= 0, got {v!r}")
        for name in ("far_knee_m", "max_depth_m", "edge_ratio"):
            v = getattr(self, name)
            if not v > 0:
                raise ValueError(f"SimulatedMonocularConfig.{name}: expected a number > 0, got {v!r}")
        if not 0 <= self.noise_frame_fraction <= 1:
            raise ValueError(
                "SimulatedMonocularConfig.noise_frame_fraction: expected a number in [0, 1], got "
                f"{self.noise_frame_fraction!r}"
            )
        if not 1 + self.level * self.scale_bias > 0:
            raise ValueError(
                f"SimulatedMonocularConfig.scale_bias: expected 1 + level * scale_bias > 0 (a positive depth "
                f"scale), got scale_bias={self.scale_bias!r} with level={self.level!r}"
            )
        if self.source not in ("auto", "truth", "sensor"):
            raise ValueError(
                f"SimulatedMonocularConfig.source: expected 'auto', 'truth' or 'sensor', got {self.source!r}"
            )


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

    def moving_content_offset_us(self, seq, i: int) -> int:
        """When the depth of what moves on its own was measured, relative to RGB frame i (µs; 0 = at the
        frame time, as for a network that sees the frame itself). A back-end that moves an older depth frame
        to the frame time with the camera poses (static world) overrides it."""
        return 0

    def config_dict(self) -> dict:
        """The options that determine this back-end's output (stored beside cached maps)."""
        return {"name": self.name}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


# ------------------------------------------------------------------------------------------- factory
# name -> constructor taking a DepthConfig; filled by ttclab/depth/__init__.py (every back-end module
# imports this one, so they cannot be listed here without an import cycle)
BACKENDS: dict[str, Any] = {}


def make_depth_backend(name: str, conf: DepthConfig | None = None) -> DepthBackend:
    """Build a depth back-end by name (see ``BACKENDS``, filled by :mod:`ttclab.depth` on import).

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


# relative depth error σ_z / z of each back-end (the decision's error model, ``relative_error``)
_SENSOR_REL_ERROR = 0.02  # LiDAR / Kinect depth at a few metres: 1–2 % (Kinect: σ_z ≈ 1.5 cm at 2 m)
_STEREO_REL_ERROR = 0.05  # SGBM at M3ED's OVC baseline: quarter-pixel disparity noise at ~5 m
_NETWORK_REL_ERROR = 0.10  # zero-shot metric networks outdoors: AbsRel 0.07–0.10 (SimulatedMonocularConfig)


def relative_error(name: str, conf: DepthConfig | None = None) -> float:
    """The relative depth error σ_z / z of a back-end: the measurement noise of the TTC stage's error model.

    ``sensor`` 0.02, ``stereo-sgbm`` 0.05, the learned networks 0.10 (their published AbsRel),
    ``simulated-monocular`` 0.10 × its level (floored at the sensor's), ``cache`` that of its inner
    back-end (a read-only cache of unknown origin: a network's).

    Args:
        name: a back-end name (``BACKENDS``).
        conf: the configuration (its ``simulated.level`` and ``cache.inner``).
    """
    conf = conf if conf is not None else DepthConfig()
    if name not in BACKENDS:
        raise DepthError(f"unknown depth back-end {name!r}; choose one of {sorted(BACKENDS)}")
    if name == "sensor":
        return _SENSOR_REL_ERROR
    if name == "stereo-sgbm":
        return _STEREO_REL_ERROR
    if name == "simulated-monocular":
        return max(_NETWORK_REL_ERROR * float(conf.simulated.level), _SENSOR_REL_ERROR)
    if name == "cache":
        inner = conf.cache.inner
        return relative_error(inner, conf) if inner not in (None, "cache") else _NETWORK_REL_ERROR
    return _NETWORK_REL_ERROR
