"""The identity of a sequence's input files: a fingerprint (to detect changed inputs) and a content digest.

The fingerprint reads at most 2 MiB per file (the first and the last MiB), so it is cheap even for large
M3ED files; it catches replaced, truncated, appended and re-written files, and any change within the
first or last MiB, but not a same-size change confined to the middle of a large file (the HDF5 checksums
of ttclab's own files cover that on read). The content digest hashes decoded arrays instead (a few frames
and the clocks), so it does not depend on how the files were compressed.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from ttclab.data.base import Sequence

CHUNK_BYTES = 1 << 20  # 1 MiB hashed at each end of a file


def _head_tail_sha256(path: Path, size: int) -> tuple[str, str]:
    """sha256 hex of the first and of the last ``CHUNK_BYTES`` of a file (the whole file when smaller)."""
    with open(path, "rb") as f:
        head = f.read(CHUNK_BYTES)
        if size <= CHUNK_BYTES:
            tail = head
        else:
            f.seek(size - CHUNK_BYTES)
            tail = f.read(CHUNK_BYTES)
    return hashlib.sha256(head).hexdigest(), hashlib.sha256(tail).hexdigest()


def sequence_fingerprint(seq: Sequence) -> dict[str, Any]:
    """What identifies a sequence's inputs: its files (with times) and its frame clock.

    Args:
        seq: an open ``ttclab.data.Sequence``.

    Returns:
        A JSON-ready dict: ``kind``, ``name``, ``path``, ``n_frames``, ``first_ts_us``, ``last_ts_us`` and
        ``files``: one ``{"role", "name", "size", "mtime_ns", "sha256_head", "sha256_tail"}`` per file, in
        role order (role: ``"data"``, ``"depth_gt"`` … for M3ED; the path inside the folder for TUM).
    """
    files = []
    for role, path in sorted(seq.source_files().items()):
        st = path.stat()
        head, tail = _head_tail_sha256(path, st.st_size)
        files.append(
            {
                "role": role,
                "name": path.name,
                "size": int(st.st_size),
                "mtime_ns": int(st.st_mtime_ns),
                "sha256_head": head,
                "sha256_tail": tail,
            }
        )
    n = len(seq)
    return {
        "kind": seq.kind,
        "name": seq.name,
        "path": str(seq.path),
        "n_frames": n,
        "first_ts_us": int(seq.ts_us[0]) if n else None,
        "last_ts_us": int(seq.ts_us[-1]) if n else None,
        "files": files,
    }


def content_digest(seq: Sequence, n_sample_frames: int = 3) -> str:
    """sha256 hex of what the sequence decodes to, wherever it is and whatever its files are called.

    Hashed: the kind, the frame and depth clocks, the RGB calibration, the pose samples, and the decoded
    pixels of ``n_sample_frames`` RGB frames and of the first and last ground-truth depth frame (spread
    evenly, first and last included). Decoded, not file bytes: HDF5's LZF filter leaves part of its
    hash table uninitialised, so the same pixels written twice can compress to different bytes, and a seed
    taken from the bytes (``depth.simulated``) would change each time a scene is regenerated.

    Args:
        seq: an open ``ttclab.data.Sequence``.
        n_sample_frames: how many RGB frames are decoded and hashed (≥ 1).

    Returns:
        64 hex characters.
    """
    if n_sample_frames < 1:
        raise ValueError(f"content_digest: n_sample_frames must be >= 1, got {n_sample_frames}")
    h = hashlib.sha256()

    def put(tag: str, a) -> None:
        a = np.ascontiguousarray(a)
        h.update(f"{tag}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())

    h.update(str(seq.kind).encode())
    put("ts_us", np.asarray(seq.ts_us, np.int64))
    put("depth_ts_us", np.asarray(seq.depth_ts_us, np.int64))
    put("K", np.asarray(seq.K, np.float64))
    put("dist", np.asarray(seq.dist, np.float64))
    put("size", np.asarray(seq.image_size, np.int64))
    poses = getattr(seq, "_poses", None)
    if poses is not None:
        put("pose_ts_us", poses.ts_us)
        put("world_T_cam", poses.world_T_frame)
    n = len(seq)
    for i in sorted({round(x) for x in np.linspace(0, n - 1, n_sample_frames)} if n else set()):
        put(f"rgb{i}", seq.rgb(i))
    nd = len(seq.depth_ts_us)
    for j in sorted({0, nd - 1} if nd else set()):
        put(f"depth{j}", seq.depth_gt(j).depth_m)
    return h.hexdigest()
