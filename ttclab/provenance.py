"""What produced a result: a digest of ttclab's own source code.

Runs and caches are reused when their inputs and settings match; the code that made them must match too,
or a rerun after a change to an algorithm silently returns the old numbers. A finished run records
``config digest + source digest`` (``ttclab.pipeline.main``), the depth and keypoint caches fold the
digest of the code that computes them into their keys (``ttclab.caches``), and so do the label caches
(``ttclab.evaluate.load_labels``). Any edit of those files, comments included, invalidates what they made:
caches are a speed-up, a stale number is a wrong result.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

__all__ = ["source_digest"]

PACKAGE_DIR = Path(__file__).resolve().parent


def source_digest(*parts: str, root: str | Path | None = None) -> str:
    """12-hex-digit digest of the Python sources of ``parts`` of the package.

    Args:
        parts: files or folders relative to the package (``"depth"``, ``"geometry.py"``); none = the
            whole package. A folder stands for every ``*.py`` file below it.
        root: the package folder (default: ttclab's own).

    Returns:
        the digest of the sorted (relative path, file bytes) pairs. ValueError when a part does not exist.
    """
    return _digest(tuple(parts), str(Path(root).resolve() if root is not None else PACKAGE_DIR))


@functools.lru_cache(maxsize=64)
def _digest(parts: tuple[str, ...], root: str) -> str:
    base = Path(root)
    files: set[Path] = set()
    for part in parts or (".",):
        p = base / part
        if p.is_dir():
            files.update(p.rglob("*.py"))
        elif p.is_file():
            files.add(p)
        else:
            raise ValueError(f"source_digest: {part!r} is neither a file nor a folder of {base}")
    h = hashlib.sha1()
    for f in sorted(files):
        h.update(f.relative_to(base).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:12]
