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
* ``onnx``, ``depth-anything-v2``, ``unidepth`` — learned monocular models (:mod:`ttclab.depth.learned`).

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

Layout: :mod:`~ttclab.depth.base` (errors, configurations, ``DepthBackend``, splatting helpers, the
registry and :func:`make_depth_backend`), one module per back-end (:mod:`~ttclab.depth.sensor`,
:mod:`~ttclab.depth.stereo`, :mod:`~ttclab.depth.simulated`, :mod:`~ttclab.depth.cache`,
:mod:`~ttclab.depth.learned`), :mod:`~ttclab.depth.metrics` (accuracy tables). This module fills the
registry and holds :func:`main`. The figures are in :mod:`ttclab.report.depth`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import replace

import pandas as pd

from ttclab.depth.base import (
    BACKENDS,
    CacheConfig,
    DepthAnythingV2Config,
    DepthBackend,
    DepthConfig,
    DepthError,
    OnnxDepthConfig,
    SensorDepthConfig,
    SimulatedMonocularConfig,
    StereoSGBMConfig,
    UniDepthConfig,
    fill_small_holes,
    make_depth_backend,
    relative_error,
    splat_depth,
)
from ttclab.depth.cache import CachedDepth, DepthCache, precompute
from ttclab.depth.learned import (
    DepthAnythingV2Depth,
    OnnxDepth,
    UniDepthDepth,
    fit_inverse_affine,
    uncertainty_to_weight,
)
from ttclab.depth.metrics import depth_metrics, evaluate_backends
from ttclab.depth.sensor import SensorDepth
from ttclab.depth.simulated import SimulatedMonocularDepth
from ttclab.depth.stereo import StereoSGBMDepth

__all__ = [
    "BACKENDS",
    "CacheConfig",
    "CachedDepth",
    "DepthAnythingV2Config",
    "DepthAnythingV2Depth",
    "DepthBackend",
    "DepthCache",
    "DepthConfig",
    "DepthError",
    "OnnxDepth",
    "OnnxDepthConfig",
    "SensorDepth",
    "SensorDepthConfig",
    "SimulatedMonocularConfig",
    "SimulatedMonocularDepth",
    "StereoSGBMConfig",
    "StereoSGBMDepth",
    "UniDepthConfig",
    "UniDepthDepth",
    "depth_metrics",
    "evaluate_backends",
    "fill_small_holes",
    "fit_inverse_affine",
    "main",
    "make_depth_backend",
    "precompute",
    "relative_error",
    "splat_depth",
    "uncertainty_to_weight",
]

BACKENDS.update(
    {
        "sensor": SensorDepth,
        "stereo-sgbm": StereoSGBMDepth,
        "simulated-monocular": SimulatedMonocularDepth,
        "cache": CachedDepth,
        "onnx": OnnxDepth,
        "depth-anything-v2": DepthAnythingV2Depth,
        "unidepth": UniDepthDepth,
    }
)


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
