"""Shared fixtures: small synthetic scenes (generated once per session) and the real TUM clip."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ttclab.paths import tum_clip_dir


@pytest.fixture(scope="session")
def make_scene(tmp_path_factory):
    """Factory: ``make_scene(preset, seed=0, **overrides) -> Path`` of a synthetic scene folder, cached."""
    cache: dict[str, Path] = {}

    def _make(preset: str, seed: int = 0, **overrides) -> Path:
        from ttclab import synthetic

        key = json.dumps([preset, seed, overrides], sort_keys=True, default=str)
        if key not in cache:
            conf = synthetic.preset_config(preset, seed=seed, **overrides)
            out = tmp_path_factory.mktemp(f"scene_{preset}_{seed}")
            cache[key] = synthetic.main(conf, out)
        return cache[key]

    return _make


@pytest.fixture(scope="session")
def tum_dir() -> Path:
    return tum_clip_dir()
