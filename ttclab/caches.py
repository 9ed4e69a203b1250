"""The caches of a run: depth maps and keypoints per frame, keyed by the sequence, the back-end options and
the back-end's code (``ttclab.provenance.source_digest``: an edited back-end never reads its old output).

Reruns and sweeps (``ttclab.experiments.sweep``) skip the expensive stages: depth maps go through the
depth ``cache`` back-end (``ttclab.depth``), keypoints through :class:`FeatureCache`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import zipfile
from pathlib import Path

import numpy as np

from ttclab.config import PipelineConfig, plain
from ttclab.depth import CacheConfig, make_depth_backend
from ttclab.features import FeatureConfig, Features
from ttclab.provenance import source_digest

__all__ = ["FeatureCache", "depth_backend", "depth_key", "sequence_identity"]

log = logging.getLogger(__name__)


class FeatureCache:
    """Per-frame keypoints on disk: ``<root>/features/<sequence>_<id>/<frontend>_<hash>/<ts_us>.npz``.

    Each entry holds keypoints, descriptors, scores and the image size; written atomically
    (temp file + ``os.replace``) so an interrupted run never leaves a corrupt entry.
    """

    def __init__(self, root: str | Path, seq_name: str, frontend: str, conf: FeatureConfig):
        key = dataclasses.asdict(conf)
        key.pop("match_lags", None)  # matching options do not change the detections
        key.pop("torch_threads", None)
        key.pop("device", None)
        key["_code"] = source_digest("features", "data")  # the detector's code and the image decoding
        digest = hashlib.sha1(json.dumps(plain(key), sort_keys=True).encode()).hexdigest()[:10]
        self.folder = Path(root) / "features" / seq_name / f"{frontend}_{digest}"

    def get(self, ts_us: int) -> Features | None:
        """The cached detections of frame ``ts_us``; None when absent or unreadable (a corrupt entry is
        logged with its path, removed, and recomputed by the caller)."""
        path = self.folder / f"{int(ts_us)}.npz"
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                return Features.from_arrays(z)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
            log.warning(
                "feature cache entry %s is corrupt (%s: %s): recomputing it", path, type(e).__name__, e
            )
            path.unlink(missing_ok=True)
            return None

    def put(self, ts_us: int, f: Features) -> None:
        """Write frame ``ts_us``'s detections atomically."""
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / f"{int(ts_us)}.npz"
        tmp = self.folder / f"{int(ts_us)}.tmp.npz"
        np.savez(tmp, **f.to_arrays())
        os.replace(tmp, path)


def sequence_identity(seq) -> str:
    """A short id of the sequence's files (resolved path + file sizes and mtimes): two scenes that share a
    name (e.g. regenerated synthetic scenes in different folders) never share cache entries."""
    p = Path(str(seq.path)).resolve()
    files = (
        sorted(p.glob("*")) if p.is_dir() else sorted(p.parent.glob(p.name + "*")) if not p.is_file() else [p]
    )
    stats = [(f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in files if f.is_file()]
    return hashlib.sha1(json.dumps([str(p), stats]).encode()).hexdigest()[:10]


def depth_backend(conf: PipelineConfig, seq):
    """The configured depth back-end, wrapped in the depth cache when ``cache_dir`` is set."""
    if conf.cache_dir is None or conf.depth == "cache":
        return make_depth_backend(conf.depth, conf.depth_conf)
    root = Path(conf.cache_dir) / "depth" / f"{seq.name}_{sequence_identity(seq)}"
    cache = CacheConfig(path=str(root), inner=conf.depth, key=depth_key(conf), write=True)
    return make_depth_backend("cache", dataclasses.replace(conf.depth_conf, cache=cache))


def depth_key(conf: PipelineConfig) -> str:
    """Cache key of the depth maps: back-end name + hash of its options (different noise levels must not
    share entries) and of the code that computes them (``ttclab.provenance``)."""
    sub = {
        "sensor": "sensor",
        "stereo-sgbm": "stereo",
        "simulated-monocular": "simulated",
        "onnx": "onnx",
        "depth-anything-v2": "depth_anything",
        "unidepth": "unidepth",
    }.get(conf.depth)
    opts = dataclasses.asdict(getattr(conf.depth_conf, sub)) if sub else {}
    if conf.depth == "simulated-monocular":
        opts["_sensor"] = dataclasses.asdict(conf.depth_conf.sensor)
    opts["_min_depth_m"] = conf.depth_conf.min_depth_m
    opts["_code"] = source_digest("depth", "data", "geometry.py")  # the back-ends, decoding, projection
    return f"{conf.depth}-" + hashlib.sha1(json.dumps(plain(opts), sort_keys=True).encode()).hexdigest()[:8]

