"""The ``cache`` depth back-end: depth maps read from / written to an on-disk store.

* :class:`DepthCache` — crash-safe store, one small HDF5 file per (sequence, back-end key, timestamp);
* :class:`CachedDepth` — wraps another back-end: read on hit, compute (and store) on miss;
* :func:`precompute` — fill a cache for frames of a sequence (resumable), e.g. learned depth computed
  where its weights are.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import uuid
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ttclab import __version__
from ttclab.depth.base import DepthBackend, DepthConfig, DepthError, _image_hw, make_depth_backend

__all__ = ["CachedDepth", "DepthCache", "precompute"]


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

    def moving_content_offset_us(self, seq, i: int) -> int:
        return self.inner.moving_content_offset_us(seq, i) if self.inner is not None else 0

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
