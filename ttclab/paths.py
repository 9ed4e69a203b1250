"""Where the shared reference data lives (``../shared`` beside the repository, or ``$TTCLAB_SHARED``)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    """The shared folder: ``$TTCLAB_SHARED`` if set, else ``<repo>/../shared``."""
    env = os.environ.get("TTCLAB_SHARED")
    return Path(env) if env else REPO_ROOT.parent / "shared"


def tum_clip_dir() -> Path:
    """The 37-frame real TUM RGB-D fr1/xyz clip shipped in the shared folder."""
    path = shared_dir() / "data" / "tum_fr1_xyz_first37"
    if not (path / "rgb.txt").is_file():
        raise FileNotFoundError(
            f"TUM clip not found at {path} (expected rgb.txt there); set TTCLAB_SHARED to the shared folder"
        )
    return path
