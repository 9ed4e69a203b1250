"""The whole per-frame loop: front-end → depth → tracks → scaled BA → TTC → decision, written to disk.

One configuration object, :class:`PipelineConfig`, nests every stage's config (features, depth, tracking,
SBA, decision, ground rule) plus the front-end and depth back-end names. It is saved as YAML next to every
output (``DIR/config.yaml``) and loads back (:meth:`PipelineConfig.load`), so any result can be rerun.
Two named configurations (DESIGN.md §1): :meth:`PipelineConfig.preset` ``"paper"`` — the paper's choices as
its text describes them (matching consecutive frames only, static-landmark lifting, its TTC definition, no
ground rule) — and ``"default"`` — ttclab's improved choices (n−2 matching bridging one-frame dropouts,
per-observation lifting with rotation-compensated relative motion, the traversable-ground rule).

Outputs of ``main(conf, seq_path, out_dir)``:

* ``frames.csv`` — one row per frame: ts_us, min_ttc_s (empty = no estimate: no track reached the TTC
  stage; ``inf`` = tracks, none approaching), alarm (0/1), primitive_x/z, chosen track, tracks in BA,
  the SBA certificate, the reason when there is no estimate, ms per stage;
* ``keypoints.parquet`` — one row per keypoint and frame: frame, ts_us, track_id, u, v, depth_m, status
  (``ttclab.tracking.Status``), ttc_s;
* ``config.yaml`` (the PipelineConfig) and ``run.json`` (sequence path / name / kind, status, frames).

Resumable: frames are processed in chunks of ``chunk_frames``; after each chunk its records are written to
``DIR/_work/`` and the loop state (track manager, the front-end's recent features) is checkpointed
atomically. A rerun of the same configuration on the same folder continues after the last checkpoint;
since every stage is deterministic the outputs equal those of an uninterrupted run (timing columns aside).
Depth maps are cached with the depth ``cache`` back-end and keypoints in a per-frame feature cache when
``cache_dir`` is set, so reruns and sweeps (:func:`sweep`) skip the expensive stages.

Scale-out: :func:`run_many` runs sequences in parallel with ``concurrent.futures.ProcessPoolExecutor``
(``--jobs N``) or on ``dask.distributed`` (a ``LocalCluster``, or a scheduler address for a cluster).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import hashlib
import json
import logging
import os
import pickle
import shutil
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from tqdm.auto import tqdm

from ttclab import __version__
from ttclab.depth import CacheConfig, DepthConfig, make_depth_backend
from ttclab.features import FeatureConfig, Features, make_frontend, match_to_history
from ttclab.ground import GroundConfig, fit_ground_plane, is_ground, lower_image_mask
from ttclab.sba import SBAConfig, solve_window
from ttclab.tracking import Status, TrackingConfig, TrackManager, sample_depth
from ttclab.ttc import DecisionConfig, select_frame_ttc, ttc_for_window

__all__ = [
    "FRAME_COLUMNS",
    "PipelineConfig",
    "add_cli_demo_args",
    "add_cli_run_args",
    "cli_demo",
    "cli_run",
    "demo",
    "load_keypoints",
    "main",
    "run_many",
    "sample_depth",
    "sweep",
]

log = logging.getLogger(__name__)


FRAME_COLUMNS = [
    "frame",
    "ts_us",
    "min_ttc_s",
    "alarm",
    "primitive_x",
    "primitive_z",
    "chosen_track",
    "n_keypoints",
    "n_matches",
    "n_tracks_ba",
    "n_inliers",
    "n_ground",
    "n_ttc_valid",
    "certified",
    "lambda_min",
    "duality_gap",
    "sba_rank",
    "sba_fallback",
    "reason",
]
STAGES = ["read", "depth", "detect", "match", "track", "ground", "sba", "ttc"]
KEYPOINT_COLUMNS = ["frame", "ts_us", "track_id", "u", "v", "depth_m", "status", "ttc_s"]


# --------------------------------------------------------------------------------------------------------
# configuration


@dataclass
class PipelineConfig:
    """Everything that determines a run (saved as ``config.yaml`` beside every output).

    Attributes:
        name: a label for the configuration ("default", "paper", or your own).
        frontend: keypoint front-end name (``ttclab.features.make_frontend``): orb, sift, xfeat-lighterglue,
            aliked-lightglue, superpoint-superglue.
        depth: depth back-end name (``ttclab.depth.make_depth_backend``): sensor, simulated-monocular,
            stereo-sgbm, cache, onnx, depth-anything-v2, unidepth.
        features: the front-end's FeatureConfig (``match_lags`` (1, 2) matches frame n−2 too).
        depth_conf: the DepthConfig (per-back-end sub-options).
        tracking: the track manager's rules (window, depth cap, jump, max lag).
        sba: the scaled bundle adjustment's options (the pipeline solves every window with these; the
            copy nested in ``decision.sba`` is only used by ``ttc_for_window`` when called without a result).
        decision: the TTC decision (lifting, rotation compensation, use of the SBA, CPA / alarm thresholds).
        ground: traversable-ground rule for the predictions (plane fitted to the predicted depth of the
            lower image; ``enabled=False`` in the paper preset).
        hybrid_lifting: with per-observation lifting, BA inliers take the static-landmark trajectory
            (ego-motion from the SBA, window-averaged depth) and only BA outliers (movers) their own
            per-observation one (:func:`merge_decisions`).
        sba_fallback: when the SBA has no estimate (e.g. fewer than ``sba.min_tracks`` tracks close to an
            obstacle that fills the view), decide on the raw lifted points (``use_sba=False``) instead
            of reporting no estimate; frames.csv marks such frames (``sba_fallback``). Off in the paper
            preset.
        match_filter: drop matches whose image motion disagrees with their ``match_filter_k`` nearest
            matches' median motion by more than max(``match_filter_px`` (pixels at 320 px image width,
            scaled with the width), ``match_filter_rel`` × its length) — see :func:`filter_matches_motion`.
            Off in the paper preset (the paper used SuperGlue's matches as they are).
        depth_sample: how a keypoint's depth is read from the depth map: ``"nearest"`` pixel or
            ``"median3"`` (median of the valid 3×3 neighbourhood: robust at object edges).
        ground_stride_px: pixel stride of the depth-map points fed to the ground-plane fit.
        cache_dir: folder for the depth cache (``ttclab.depth`` cache back-end) and the feature cache;
            None = no caching.
        cache_features: also cache keypoints (off: only depth is cached, e.g. to time the front-end).
        chunk_frames: frames per checkpoint (resume granularity).
        write_keypoints: write ``keypoints.parquet``.
        progress: tqdm progress bar.
    """

    name: str = "default"
    frontend: str = "orb"
    depth: str = "simulated-monocular"
    features: FeatureConfig = field(default_factory=lambda: FeatureConfig(match_lags=(1, 2)))
    depth_conf: DepthConfig = field(default_factory=DepthConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    sba: SBAConfig = field(default_factory=SBAConfig)
    decision: DecisionConfig = field(default_factory=DecisionConfig)
    ground: GroundConfig = field(default_factory=lambda: GroundConfig(enabled=True, source="fit"))
    hybrid_lifting: bool = False
    sba_fallback: bool = True
    match_filter: bool = True
    match_filter_k: int = 8
    match_filter_px: float = 8.0
    match_filter_rel: float = 0.5
    depth_sample: str = "nearest"
    ground_stride_px: int = 4
    cache_dir: str | None = None
    cache_features: bool = True
    chunk_frames: int = 50
    write_keypoints: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.depth_sample not in ("nearest", "median3"):
            raise ValueError(
                f"PipelineConfig.depth_sample must be 'nearest' or 'median3', got {self.depth_sample!r}"
            )
        if self.chunk_frames < 1:
            raise ValueError(f"PipelineConfig.chunk_frames must be >= 1, got {self.chunk_frames}")
        lags = tuple(int(x) for x in self.features.match_lags)
        if max(lags) > self.tracking.max_lag:
            raise ValueError(
                f"PipelineConfig: features.match_lags {lags} reach further back than tracking.max_lag="
                f"{self.tracking.max_lag}; the track manager would reject those matches"
            )

    # ---- named configurations
    @classmethod
    def preset(cls, name: str, **overrides) -> PipelineConfig:
        """The named configurations of DESIGN.md §1 (``"paper"`` | ``"default"``), then dotted overrides.

        ``paper``: consecutive-frame matching only (match_lags (1,), max_lag 1), a track needs all
        ``window`` frames, no ground rule, the decision's paper preset (static-landmark lifting, its TTC
        definition). The paper's SuperPoint+SuperGlue front-end needs user-supplied weights, so both presets
        use the same front-end by default (``frontend="superpoint-superglue"`` when the weights are there).
        ``default``: n−2 matching (bridges one-frame dropouts), the motion-smoothness match filter, the
        traversable-ground rule (plane fitted to the predicted depth), an SBA scale prior (λ = 1: depth is
        metric), the decision's default preset (per-observation lifting, rotation-compensated relative
        motion, robust BA) with hybrid lifting (BA inliers: static-landmark trajectories; measured on four
        synthetic scenes with simulated-monocular depth: 171 instead of 724 false positives at similar
        recall), and a confident alarm (the 2nd-smallest track TTC, each with the 2σ lower bound of its
        closing speed: ``DecisionConfig.min_support`` / ``velocity_confidence_k``).
        """
        from ttclab import ttc

        if name not in ("default", "paper"):
            raise ValueError(f"unknown PipelineConfig preset {name!r}; expected 'paper' or 'default'")
        be = ttc.preset(name)
        if name == "default":
            # metric depth: a scale prior keeps the SBA from shrinking later frames to absorb bad
            # correspondences (a fronto-parallel wall is otherwise nearly scale-degenerate)
            sba = dataclasses.replace(be.sba, scale_prior_lambda=1.0)
            conf = cls(
                name="default",
                features=FeatureConfig(match_lags=(1, 2)),
                tracking=be.tracking,
                sba=sba,
                # chosen on the tuning scene only (forest seed 0, simulated-monocular depth): alarm on the
                # 2nd-smallest TTC with the closing speed's 2σ lower bound — precision 0.16 -> 0.44,
                # recall 1.00 -> 0.85 there (docs/reproduce_m3ed.md)
                decision=dataclasses.replace(be.decision, sba=sba, velocity_confidence_k=2.0, min_support=2),
                ground=GroundConfig(enabled=True, source="fit"),
                match_filter=True,
                hybrid_lifting=True,
            )
        else:
            conf = cls(
                name="paper",
                features=FeatureConfig(match_lags=(1,)),
                tracking=be.tracking,
                sba=be.sba,
                decision=be.decision,
                ground=GroundConfig(enabled=False),
                match_filter=False,
                sba_fallback=False,
            )
        return conf.replace(**overrides) if overrides else conf

    # ---- (de)serialisation
    def to_dict(self) -> dict:
        """Plain nested dict (tuples as lists) — YAML/JSON-ready."""
        return _plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, d: dict) -> PipelineConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise a ValueError naming them."""
        return _build(cls, d, "PipelineConfig")

    def save(self, path: str | Path) -> Path:
        """Write as YAML (``.yaml``/``.yml``) or JSON (``.json``)."""
        path = Path(path)
        text = (
            json.dumps(self.to_dict(), indent=2)
            if path.suffix == ".json"
            else yaml.safe_dump(self.to_dict(), sort_keys=False)
        )
        _atomic_write_text(path, text)
        return path

    @classmethod
    def load(cls, path: str | Path) -> PipelineConfig:
        """Read a config written by :meth:`save` (or a hand-written subset: missing keys keep defaults;
        a top-level ``preset: paper|default`` key starts from that preset)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"pipeline config {path} does not exist")
        d = (
            json.loads(path.read_text()) if path.suffix == ".json" else yaml.safe_load(path.read_text())
        ) or {}
        if not isinstance(d, dict):
            raise ValueError(f"{path}: expected a mapping of PipelineConfig fields, got {type(d).__name__}")
        preset = d.pop("preset", None)
        if preset is None:
            return cls.from_dict(d)
        base = cls.preset(preset).to_dict()
        return cls.from_dict(_deep_merge(base, d))

    def replace(self, **dotted) -> PipelineConfig:
        """Copy with fields replaced; keys may be dotted paths (``"tracking.window"``, ``"depth_conf.
        simulated.level"``) — nested frozen dataclasses are rebuilt."""
        d = self.to_dict()
        for key, value in dotted.items():
            node = d
            parts = key.split(".")
            for p in parts[:-1]:
                if not isinstance(node.get(p), dict):
                    raise ValueError(f"PipelineConfig.replace: {key!r} is not a nested config field")
                node = node[p]
            if parts[-1] not in node:
                raise ValueError(f"PipelineConfig.replace: unknown field {key!r}")
            node[parts[-1]] = _plain(dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value)
        return type(self).from_dict(d)

    def digest(self) -> str:
        """Short hash of the result-determining fields (progress/chunking/caching excluded)."""
        d = self.to_dict()
        for k in ("progress", "chunk_frames", "cache_dir", "cache_features", "write_keypoints"):
            d.pop(k, None)
        return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return float(x)
    return x


def _deep_merge(a: dict, b: dict) -> dict:
    out = copy.deepcopy(a)
    for k, v in b.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _build(cls, d: dict, where: str):
    """Build dataclass ``cls`` from a plain dict, recursively; lists become tuples where the default is."""
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(d).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown}; valid: {sorted(names)}")
    kwargs = {}
    defaults = cls()
    for k, v in d.items():
        t = hints.get(k)
        default = getattr(defaults, k)
        if dataclasses.is_dataclass(default) and isinstance(v, dict):
            kwargs[k] = _build(type(default), v, f"{where}.{k}")
        elif isinstance(t, type) and dataclasses.is_dataclass(t) and isinstance(v, dict):
            kwargs[k] = _build(t, v, f"{where}.{k}")
        elif isinstance(v, str) and isinstance(default, float) and not isinstance(default, bool):
            try:  # YAML 1.1 reads "1e-7" (no dot) as a string
                kwargs[k] = float(v)
            except ValueError as e:
                raise ValueError(f"{where}.{k}: expected a number, got {v!r}") from e
        elif isinstance(v, list) and (isinstance(default, tuple) or "tuple" in str(t)):
            kwargs[k] = tuple(tuple(x) if isinstance(x, list) else x for x in v)
        else:
            kwargs[k] = v
    return cls(**kwargs)


# --------------------------------------------------------------------------------------------------------
# small helpers


def _atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _atomic_pickle(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)


def filter_matches_motion(
    kp_prev: np.ndarray,
    kp_cur: np.ndarray,
    pairs: np.ndarray,
    k: int = 8,
    tol_px: float = 8.0,
    tol_rel: float = 0.5,
) -> np.ndarray:
    """Drop matches whose image motion disagrees with their neighbours' (motion smoothness).

    A correct match moves like the matches around it (Bian et al., "GMS: Grid-based Motion Statistics
    for Fast, Ultra-robust Feature Correspondence", CVPR 2017, use the same smoothness prior); a
    descriptor mismatch on repetitive texture jumps far from it. Unlike an epipolar (fundamental-matrix)
    check this keeps coherently moving obstacles (a pedestrian's matches agree with each other).

    Args:
        kp_prev: (N0, 2) keypoints of the earlier frame (pixels).
        kp_cur: (N1, 2) keypoints of the current frame.
        pairs: (M, 2) int matches (index in kp_prev, index in kp_cur).
        k: neighbours (nearest matches in the current image) whose median motion is the reference.
        tol_px: absolute tolerance on the motion difference (pixels).
        tol_rel: relative tolerance (fraction of the reference motion's length): parallax grows with it.

    Returns:
        (M',) the kept pairs (M', 2); all pairs when there are too few matches to judge (< k + 1).
    """
    from scipy.spatial import cKDTree

    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    if len(pairs) <= k:
        return pairs
    p0 = np.asarray(kp_prev, np.float64)[pairs[:, 0]]
    p1 = np.asarray(kp_cur, np.float64)[pairs[:, 1]]
    d = p1 - p0
    _, nn = cKDTree(p1).query(p1, k=k + 1)  # first neighbour = the match itself
    ref = np.median(d[nn[:, 1:]], axis=1)
    err = np.linalg.norm(d - ref, axis=1)
    keep = err <= np.maximum(tol_px, tol_rel * np.linalg.norm(ref, axis=1))
    return pairs[keep]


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
        digest = hashlib.sha1(json.dumps(_plain(key), sort_keys=True).encode()).hexdigest()[:10]
        self.folder = Path(root) / "features" / seq_name / f"{frontend}_{digest}"

    def get(self, ts_us: int) -> Features | None:
        path = self.folder / f"{int(ts_us)}.npz"
        if not path.is_file():
            return None
        with np.load(path) as z:
            extra = {k[6:]: z[k] for k in z.files if k.startswith("extra_")}
            return Features(
                z["keypoints"],
                z["descriptors"],
                z["scores"],
                tuple(int(v) for v in z["image_size"]),
                extra=extra,
                gray=z["gray"] if "gray" in z.files else None,
            )

    def put(self, ts_us: int, f: Features) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / f"{int(ts_us)}.npz"
        tmp = self.folder / f"{int(ts_us)}.tmp.npz"
        arrays = {
            "keypoints": f.keypoints,
            "descriptors": f.descriptors,
            "scores": f.scores,
            "image_size": np.asarray(f.image_size, np.int64),
            **{f"extra_{k}": np.asarray(v) for k, v in (f.extra or {}).items()},
        }
        if getattr(f, "gray", None) is not None:
            arrays["gray"] = f.gray
        np.savez(tmp, **arrays)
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


def _depth_backend(conf: PipelineConfig, seq):
    """The configured depth back-end, wrapped in the depth cache when ``cache_dir`` is set."""
    if conf.cache_dir is None or conf.depth == "cache":
        return make_depth_backend(conf.depth, conf.depth_conf)
    root = Path(conf.cache_dir) / "depth" / f"{seq.name}_{sequence_identity(seq)}"
    cache = CacheConfig(path=str(root), inner=conf.depth, key=_depth_key(conf), write=True)
    return make_depth_backend("cache", dataclasses.replace(conf.depth_conf, cache=cache))


def _depth_key(conf: PipelineConfig) -> str:
    """Cache key of the depth maps: back-end name + hash of its options (different noise levels must not
    share entries)."""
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
    return f"{conf.depth}-" + hashlib.sha1(json.dumps(_plain(opts), sort_keys=True).encode()).hexdigest()[:8]


# --------------------------------------------------------------------------------------------------------
# the per-frame loop


@dataclass
class _State:
    """What the loop carries from frame to frame (checkpointed after every chunk)."""

    next_frame: int
    tracker: TrackManager
    history: list  # the front-end's Features of the last max(match_lags) frames, oldest first


class _Runner:
    def __init__(self, conf: PipelineConfig, seq):
        self.conf = conf
        self.seq = seq
        self.frontend = make_frontend(conf.frontend, conf.features)
        self.depth = _depth_backend(conf, seq)
        self.fcache = None
        if conf.cache_dir is not None and conf.cache_features:
            self.fcache = FeatureCache(
                conf.cache_dir, f"{seq.name}_{sequence_identity(seq)}", conf.frontend, conf.features
            )
        self.K = np.asarray(seq.K, np.float64)
        self.dist = np.asarray(seq.dist, np.float64) if seq.dist is not None else None
        self.lags = tuple(int(x) for x in conf.features.match_lags)
        W, H = seq.image_size
        self.image_size = (int(W), int(H))
        # pixel grid of the ground fit (lower image only, strided): lifted once per frame
        s = max(1, int(conf.ground_stride_px))
        vs, us = np.mgrid[int(conf.ground.lower_image_start * H) : H : s, 0:W:s]
        self._ground_uv = np.stack([us.ravel(), vs.ravel()], axis=1).astype(np.float64)

    def new_state(self) -> _State:
        return _State(0, TrackManager(self.conf.tracking), [])

    def step(self, state: _State, i: int) -> tuple[dict, pd.DataFrame]:
        conf, seq = self.conf, self.seq
        ms = dict.fromkeys(STAGES, 0.0)
        t0 = time.perf_counter()
        ts = int(seq.ts_us[i])
        feats = self.fcache.get(ts) if self.fcache is not None else None
        if feats is None:
            img = seq.rgb(i)
            t1 = time.perf_counter()
            ms["read"] = (t1 - t0) * 1e3
            feats = self.frontend.detect(img)
            ms["detect"] = (time.perf_counter() - t1) * 1e3
            if self.fcache is not None:
                self.fcache.put(ts, feats)
            # matching may refine the current keypoints in place (LK): keep the cached detections pristine
            feats = copy.deepcopy(feats)
        else:
            ms["read"] = (time.perf_counter() - t0) * 1e3
        t = time.perf_counter()
        depth = self.depth.predict(seq, i)
        ms["depth"] = (time.perf_counter() - t) * 1e3

        t = time.perf_counter()
        matches = match_to_history(self.frontend, state.history, feats, self.lags)
        if conf.match_filter:
            tol = conf.match_filter_px * self.image_size[0] / 320.0
            matches = {
                lag: filter_matches_motion(
                    state.history[-lag].keypoints,
                    feats.keypoints,
                    pr,
                    conf.match_filter_k,
                    tol,
                    conf.match_filter_rel,
                )
                for lag, pr in matches.items()
            }
        ms["match"] = (time.perf_counter() - t) * 1e3

        t = time.perf_counter()
        uv = np.asarray(feats.keypoints, np.float64).reshape(-1, 2)
        d_kp = sample_depth(depth, uv, conf.depth_sample)
        tf = state.tracker.update(ts, uv, d_kp, matches, self.K, self.dist)
        win = state.tracker.window()
        ms["track"] = (time.perf_counter() - t) * 1e3

        # traversable ground: plane fitted to the predicted depth of the lower image (fails open: None)
        t = time.perf_counter()
        ground_ids = np.zeros(0, np.int64)
        if conf.ground.enabled and win.n_tracks:
            plane = self._fit_ground(depth)
            if plane is not None:
                cur = win.points_cam[:, -1]
                g = is_ground(cur, plane, conf.ground) & np.isfinite(cur).all(axis=1)
                ground_ids = win.track_ids[g]
        ms["ground"] = (time.perf_counter() - t) * 1e3

        sba_res = None
        t = time.perf_counter()
        if conf.decision.use_sba and win.n_tracks:
            sba_res = solve_window(win.points_cam, win.mask, conf.sba)
        ms["sba"] = (time.perf_counter() - t) * 1e3

        t = time.perf_counter()
        dec = _decide(win, conf.decision, sba_res, ground_ids, hybrid=conf.hybrid_lifting)
        fallback = False
        if (
            conf.sba_fallback
            and sba_res is not None
            and not sba_res.ok
            and win.n_tracks
            and conf.decision.lifting == "per-observation"
        ):
            # too few tracks for the SBA: raw lifted points (no de-rotation) beat no estimate at all
            raw = dataclasses.replace(conf.decision, use_sba=False)
            dec = _decide(win, raw, None, ground_ids)
            fallback = dec.has_estimate
        ms["ttc"] = (time.perf_counter() - t) * 1e3

        state.history.append(feats)
        del state.history[: max(0, len(state.history) - max(self.lags))]
        state.next_frame = i + 1
        rec, kp = _records(i, ts, feats, d_kp, tf, win, dec, sba_res, ground_ids, matches, conf)
        rec["sba_fallback"] = int(fallback)
        rec.update({f"ms_{k}": v for k, v in ms.items()})
        rec["ms_total"] = (time.perf_counter() - t0) * 1e3
        return rec, kp

    def _fit_ground(self, depth: np.ndarray):
        from ttclab.geometry import lift_pixels

        u = self._ground_uv
        d = depth[u[:, 1].astype(np.int64), u[:, 0].astype(np.int64)].astype(np.float64)
        ok = np.isfinite(d) & (d > 0) & (d <= self.conf.tracking.depth_cap_m)
        if ok.sum() < 3:
            return None
        pts = lift_pixels(u[ok], d[ok], self.K, self.dist)
        lower = lower_image_mask(pts, self.K, self.image_size, self.conf.ground)
        return fit_ground_plane(pts, self.conf.ground, lower_mask=lower)


def _decide(win, dconf, sba_res, ground_ids: np.ndarray, hybrid: bool = False):
    """ttc_for_window with the ground tracks excluded from the decision (they still served the SBA).

    ``hybrid``: BA inliers (static world) take the static-landmark trajectory — their relative motion is the
    ego-motion the SBA estimated from all tracks, and the landmark averages the window's depth noise — while
    BA outliers (independently moving points, or bad depth) keep their own per-observation trajectory.
    """
    exclude = np.isin(win.track_ids, ground_ids) if len(ground_ids) else None
    dec = ttc_for_window(win, dconf, sba_res, exclude=exclude)
    if not hybrid or sba_res is None or not sba_res.ok or not dec.has_estimate:
        return dec
    static = ttc_for_window(
        win, dataclasses.replace(dconf, lifting="static-landmark"), sba_res, exclude=exclude
    )
    if not static.has_estimate:
        return dec
    return merge_decisions(static, dec, np.asarray(sba_res.inliers, bool), dconf.geometry, dconf.min_support)


def merge_decisions(static, moving, use_static: np.ndarray, geometry, min_support: int = 1):
    """Per track, take ``static``'s TTC / CPA / status where ``use_static`` else ``moving``'s; then the frame
    TTC, chosen track, primitive and alarm of the merged tracks (same window, same track order)."""
    pick = np.asarray(use_static, bool)
    status = np.where(pick, static.status, moving.status).astype(np.int8)
    status[status == Status.MIN_TTC] = Status.TTC_VALID
    ttc_s = np.where(pick, static.ttc_s, moving.ttc_s)
    cpa = np.where(pick[:, None], static.cpa, moving.cpa)
    min_ttc, chosen, prim = select_frame_ttc(status, ttc_s, cpa, moving.track_ids, geometry, min_support)
    return dataclasses.replace(
        moving,
        status=status,
        ttc_s=ttc_s,
        cpa=cpa,
        velocity=np.where(pick[:, None], static.velocity, moving.velocity),
        position=np.where(pick[:, None], static.position, moving.position),
        min_ttc_s=min_ttc,
        chosen_track_id=chosen,
        primitive=prim,
        alarm=bool(min_ttc < geometry.alarm_ttc_s),
    )


def _records(i, ts, feats, d_kp, tf, win, dec, sba_res, ground_ids, matches, conf):
    """Per-frame record (dict) and per-keypoint records (DataFrame) of one processed frame."""
    min_ttc = float(dec.min_ttc_s) if dec.has_estimate else np.nan
    prim = np.asarray(dec.primitive, np.float64).reshape(2)
    cert = sba_res.certificate if sba_res is not None else None
    dst = np.asarray(dec.status, np.int64)
    rec = {
        "frame": i,
        "ts_us": ts,
        "min_ttc_s": min_ttc,
        "alarm": int(bool(dec.alarm) and dec.has_estimate),
        "primitive_x": float(prim[0]),
        "primitive_z": float(prim[1]),
        "chosen_track": int(dec.chosen_track_id),
        "n_keypoints": len(feats),
        "n_matches": int(sum(len(v) for v in matches.values())),
        "n_tracks_ba": int(win.n_tracks),
        "n_inliers": int(np.sum(sba_res.inliers)) if sba_res is not None and sba_res.ok else 0,
        "n_ground": len(ground_ids),
        "n_ttc_valid": int(np.sum((dst == Status.TTC_VALID) | (dst == Status.MIN_TTC))),
        "certified": int(bool(cert.certified)) if cert is not None else 0,
        "lambda_min": float(cert.lambda_min) if cert is not None else np.nan,
        "duality_gap": float(cert.duality_gap) if cert is not None else np.nan,
        "sba_rank": int(sba_res.rank) if sba_res is not None else 0,
        "reason": str(dec.reason or ""),
    }
    # per-keypoint: the tracker's status, overridden by the decision's for tracks that reached it
    tids = np.asarray(tf.track_ids, np.int64)
    status = np.asarray(tf.status, np.int64).copy()
    ttc_kp = np.full(len(tids), np.nan)
    dec_ids = np.asarray(dec.track_ids, np.int64)
    if len(dec_ids):
        order = np.argsort(dec_ids)
        pos = np.minimum(np.searchsorted(dec_ids[order], tids), len(dec_ids) - 1)
        hit = dec_ids[order][pos] == tids
        status[hit] = dst[order][pos[hit]]
        ttc_kp[hit] = np.asarray(dec.ttc_s, np.float64)[order][pos[hit]]
    kp = pd.DataFrame(
        {
            "frame": np.full(len(tids), i, np.int64),
            "ts_us": np.full(len(tids), ts, np.int64),
            "track_id": tids,
            "u": np.asarray(feats.keypoints, np.float32)[:, 0] if len(tids) else np.zeros(0, np.float32),
            "v": np.asarray(feats.keypoints, np.float32)[:, 1] if len(tids) else np.zeros(0, np.float32),
            "depth_m": np.asarray(d_kp, np.float32),
            "status": status.astype(np.int8),
            "ttc_s": ttc_kp.astype(np.float32),
        }
    )
    return rec, kp


# --------------------------------------------------------------------------------------------------------
# one sequence


def _seq_meta(seq, seq_path) -> dict:
    return {
        "sequence": str(Path(seq_path).resolve()) if Path(str(seq_path)).exists() else str(seq_path),
        "sequence_name": seq.name,
        "kind": seq.kind,
        "n_frames": len(seq),
    }


def main(
    conf: PipelineConfig,
    seq_path: str | Path,
    out_dir: str | Path,
    *,
    frames: int | None = None,
    stop_after: int | None = None,
    overwrite: bool = False,
) -> Path:
    """Run the pipeline on one sequence and write ``frames.csv`` / ``keypoints.parquet`` into ``out_dir``.

    Args:
        conf: the configuration (saved as ``out_dir/config.yaml``).
        seq_path: an M3ED prefix / folder, a synthetic scene folder or a TUM folder (``open_sequence``).
        out_dir: output folder (created). A folder holding a checkpoint of the same configuration is
            resumed; one holding a finished run of it is left as is.
        frames: process only the first ``frames`` frames (None = all).
        stop_after: stop after processing this many frames in this call (simulates an interruption;
            the run stays resumable). For tests and time-boxed jobs.
        overwrite: discard a previous run of a different configuration in ``out_dir`` instead of failing.

    Returns:
        ``out_dir``.
    """
    from ttclab.data import open_sequence

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    seq = open_sequence(seq_path)
    n_total = len(seq) if frames is None else min(int(frames), len(seq))
    digest = conf.digest()
    meta_path = out / "run.json"
    work = out / "_work"
    if meta_path.is_file():
        meta = json.loads(meta_path.read_text())
        same = meta.get("config_digest") == digest and meta.get("frames_requested") == n_total
        if not same and not overwrite:
            raise ValueError(
                f"{out} holds a run of another configuration or frame range (config "
                f"{meta.get('config_digest')} vs {digest}); use another --out folder or overwrite=True"
            )
        if same and meta.get("status") == "complete" and (out / "frames.csv").is_file():
            log.info("%s: already complete, skipped", out)
            return out
        if not same:
            shutil.rmtree(work, ignore_errors=True)
            for f in ("frames.csv", "keypoints.parquet"):
                (out / f).unlink(missing_ok=True)
    conf.save(out / "config.yaml")
    meta = {
        **_seq_meta(seq, seq_path),
        "config_name": conf.name,
        "config_digest": digest,
        "frames_requested": n_total,
        "status": "running",
        "frames_done": 0,
        "ttclab_version": __version__,
    }
    _atomic_write_text(meta_path, json.dumps(meta, indent=2))

    runner = _Runner(conf, seq)
    work.mkdir(exist_ok=True)
    ckpt = work / "state.pkl"
    if ckpt.is_file():
        with open(ckpt, "rb") as f:
            state: _State = pickle.load(f)
        # drop chunk files written after the checkpoint (an interruption between chunk and checkpoint)
        for p in work.glob("frames_*.csv"):
            if int(p.stem.split("_")[1]) >= state.next_frame:
                p.unlink()
        for p in work.glob("keypoints_*.parquet"):
            if int(p.stem.split("_")[1]) >= state.next_frame:
                p.unlink()
    else:
        state = runner.new_state()
    done_here = 0
    bar = tqdm(
        total=n_total,
        initial=state.next_frame,
        desc=f"ttc {seq.name} [{conf.name}]",
        unit="frame",
        disable=not conf.progress,
        leave=False,
    )
    try:
        while state.next_frame < n_total:
            start = state.next_frame
            stop = min(n_total, start + conf.chunk_frames)
            recs, kps = [], []
            for i in range(start, stop):
                if stop_after is not None and done_here >= stop_after:
                    break
                rec, kp = runner.step(state, i)
                recs.append(rec)
                kps.append(kp)
                done_here += 1
                bar.update(1)
            if state.next_frame < stop:  # interrupted inside the chunk: drop it, resume from the checkpoint
                break
            pd.DataFrame(recs).to_csv(work / f"frames_{start:06d}.csv.tmp", index=False)
            os.replace(work / f"frames_{start:06d}.csv.tmp", work / f"frames_{start:06d}.csv")
            if conf.write_keypoints:
                kdf = pd.concat(kps, ignore_index=True) if kps else pd.DataFrame(columns=KEYPOINT_COLUMNS)
                kdf.to_parquet(work / f"keypoints_{start:06d}.parquet.tmp", index=False)
                os.replace(
                    work / f"keypoints_{start:06d}.parquet.tmp", work / f"keypoints_{start:06d}.parquet"
                )
            _atomic_pickle(ckpt, state)
            meta["frames_done"] = state.next_frame
            _atomic_write_text(meta_path, json.dumps(meta, indent=2))
    finally:
        bar.close()
    if state.next_frame < n_total:
        meta["status"] = "partial"
        _atomic_write_text(meta_path, json.dumps(meta, indent=2))
        return out
    _assemble(out, work, conf)
    meta.update(status="complete", frames_done=n_total)
    _atomic_write_text(meta_path, json.dumps(meta, indent=2))
    shutil.rmtree(work, ignore_errors=True)
    return out


def _assemble(out: Path, work: Path, conf: PipelineConfig) -> None:
    chunks = sorted(work.glob("frames_*.csv"))
    df = (
        pd.concat([pd.read_csv(p, keep_default_na=False, na_values=[""]) for p in chunks], ignore_index=True)
        if chunks
        else pd.DataFrame(columns=FRAME_COLUMNS)
    )
    df["reason"] = df["reason"].fillna("")
    cols = [c for c in FRAME_COLUMNS if c in df] + [c for c in df if c not in FRAME_COLUMNS]
    tmp = out / "frames.csv.tmp"
    # empty min_ttc_s = no estimate, "inf" = tracks but nothing approaching
    df[cols].to_csv(tmp, index=False, na_rep="")
    os.replace(tmp, out / "frames.csv")
    if conf.write_keypoints:
        kch = sorted(work.glob("keypoints_*.parquet"))
        kdf = (
            pd.concat([pd.read_parquet(p) for p in kch], ignore_index=True)
            if kch
            else pd.DataFrame(columns=KEYPOINT_COLUMNS)
        )
        kdf.to_parquet(out / "keypoints.parquet.tmp", index=False)
        os.replace(out / "keypoints.parquet.tmp", out / "keypoints.parquet")


def load_keypoints(run_dir: str | Path, frame: int | None = None) -> pd.DataFrame:
    """``run_dir/keypoints.parquet`` (optionally one frame's rows)."""
    path = Path(run_dir) / "keypoints.parquet"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist (run with write_keypoints=True)")
    filters = [("frame", "==", int(frame))] if frame is not None else None
    return pd.read_parquet(path, filters=filters)


# --------------------------------------------------------------------------------------------------------
# several sequences: processes or dask


def _run_one(args) -> str:
    conf_dict, seq_path, out_dir, frames, overwrite = args
    return str(
        main(PipelineConfig.from_dict(conf_dict), seq_path, out_dir, frames=frames, overwrite=overwrite)
    )


def run_many(
    conf: PipelineConfig,
    seq_paths,
    out_root: str | Path,
    *,
    jobs: int = 1,
    executor: str = "process",
    scheduler: str | None = None,
    frames: int | None = None,
    names: list[str] | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Run the pipeline on several sequences, in parallel.

    Args:
        conf: the configuration (every sequence gets the same).
        seq_paths: sequences (paths accepted by ``open_sequence``).
        out_root: each sequence writes ``out_root/<name>`` (name = the sequence folder/prefix name).
        jobs: parallel workers (1 = serial in this process).
        executor: ``"process"`` (``concurrent.futures.ProcessPoolExecutor``) or ``"dask"``
            (``dask.distributed``: a ``LocalCluster`` with ``jobs`` workers, or ``scheduler``).
        scheduler: a dask scheduler address (``"tcp://host:8786"``) or a ``distributed.Client``.
        frames: only the first ``frames`` frames of every sequence.
        names: output folder names (default: derived from the paths, made unique).
        overwrite: replace runs of another configuration found in the output folders (else an error).

    Returns:
        the run folders, in the order of ``seq_paths``.
    """
    seq_paths = [str(p) for p in seq_paths]
    if names is None:
        names = [Path(p).name or Path(p).parent.name for p in seq_paths]
        seen: dict[str, int] = {}
        for k, n in enumerate(names):
            seen[n] = seen.get(n, 0) + 1
            if seen[n] > 1:
                names[k] = f"{n}_{seen[n]}"
    outs = [Path(out_root) / n for n in names]
    # the bar of each worker would interleave; keep it in the serial case only
    cd = conf.to_dict() if jobs == 1 and executor != "dask" else conf.replace(progress=False).to_dict()
    tasks = [(cd, p, str(o), frames, overwrite) for p, o in zip(seq_paths, outs)]
    if executor == "dask":
        return [Path(r) for r in _run_dask(tasks, jobs, scheduler)]
    if executor != "process":
        raise ValueError(f"run_many: executor must be 'process' or 'dask', got {executor!r}")
    if jobs <= 1 or len(tasks) == 1:
        return [Path(_run_one(t)) for t in tasks]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    # spawn: torch / OpenCV thread pools do not survive fork well
    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
        return [Path(r) for r in ex.map(_run_one, tasks)]


def _run_dask(tasks, jobs: int, scheduler) -> list[str]:
    from distributed import Client, LocalCluster

    if scheduler is not None and not isinstance(scheduler, str):
        client, own = scheduler, False
    elif scheduler:
        client, own = Client(scheduler), True
    else:
        cluster = LocalCluster(
            n_workers=max(1, jobs), threads_per_worker=1, processes=jobs > 1, dashboard_address=None
        )
        client, own = Client(cluster), True
    try:
        futures = client.map(_run_one, tasks, pure=False)
        return client.gather(futures)
    finally:
        if own:
            cluster = getattr(client, "cluster", None)
            client.close()
            if cluster is not None:
                cluster.close()


# --------------------------------------------------------------------------------------------------------
# sweeps (ablations)


def _value_label(v) -> str:
    s = json.dumps(_plain(v)) if not isinstance(v, str) else v
    return "".join(c if c.isalnum() or c in "-._" else "_" for c in s)[:40]


def sweep(
    base_conf: PipelineConfig,
    param: str,
    values,
    seq_paths,
    out_root: str | Path,
    eval_conf=None,
    *,
    jobs: int = 1,
    executor: str = "process",
    frames: int | None = None,
    extra: dict | None = None,
    overwrite: bool = True,
) -> pd.DataFrame:
    """Run an ablation: one pipeline run per value of one (dotted) parameter, evaluated on all sequences.

    Args:
        base_conf: the configuration the sweep starts from.
        param: a dotted PipelineConfig field (``"tracking.window"``, ``"decision.geometry.cpa_max_m"``,
            ``"depth"``, ``"depth_conf.simulated.level"``, ...), or several joined by ``+`` set together
            (e.g. ``"tracking.window+sba.min_tracks"``: each value is then a tuple).
        values: the values to try.
        seq_paths: sequences to run (evaluation sequences).
        out_root: runs go to ``out_root/<param>=<value>/<sequence>``; finished runs are reused.
        eval_conf: ``ttclab.evaluate.EvalConfig`` (default ``EvalConfig()``).
        jobs, executor, frames: as in :func:`run_many`.
        overwrite: replace earlier runs of another base configuration in ``out_root`` (finished runs of
            the same configuration are always reused).
        extra: fixed dotted overrides applied to every run of the sweep.

    Returns:
        DataFrame, one row per value: param, value, precision, recall, action_success, tp, fp, tn, fn,
        obstacles, obstacles_detected, fn_no_estimate, fn_wrong_estimate, ms_per_frame.
    """
    from ttclab import evaluate

    eval_conf = eval_conf or evaluate.EvalConfig()
    keys = param.split("+")
    rows = []
    for v in values:
        vals = v if len(keys) > 1 else (v,)
        if len(vals) != len(keys):
            raise ValueError(f"sweep: parameter {param!r} needs {len(keys)} values per entry, got {v!r}")
        conf = base_conf.replace(**(extra or {}), **dict(zip(keys, vals)))
        run_root = Path(out_root) / f"{param.replace('+', '_')}={_value_label(v)}"
        runs = run_many(
            conf, seq_paths, run_root, jobs=jobs, executor=executor, frames=frames, overwrite=overwrite
        )
        ev_conf = dataclasses.replace(
            eval_conf, label_cache_dir=eval_conf.label_cache_dir or str(Path(out_root) / "_labels")
        )
        res = evaluate.main(ev_conf, runs, run_root / "_eval")
        ms = pd.concat([pd.read_csv(r / "frames.csv", usecols=["ms_total"]) for r in runs])["ms_total"]
        rows.append(
            {
                "param": param,
                "value": v if not isinstance(v, (list, tuple)) else str(v),
                **res.headline(),
                "ms_per_frame": float(ms.median()),
            }
        )
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------------------
# synthetic scene sets (notebooks, demo, benchmarks)


def _synth_one(args) -> str:
    from ttclab import synthetic

    preset, seed, overrides, folder = args
    conf = synthetic.preset_config(preset, seed=seed, **{"progress": False, **overrides})
    return str(synthetic.main(conf, folder))


def synthesize_scenes(specs, root: str | Path, *, jobs: int = 1, **overrides) -> list[Path]:
    """Generate (or reuse) synthetic scenes with ``ttclab.synthetic``, in parallel processes.

    Args:
        specs: ``[(preset, seed), ...]`` or ``(preset, seed, {overrides of this scene})``.
        root: scenes go to ``root/<preset>_s<seed>_<hash of overrides>``; a folder that already holds a
            finished scene (its ``*_truth.h5``) is reused.
        jobs: parallel processes.
        **overrides: SyntheticConfig fields for every scene (duration_s, resolution_scale, speed_mps, ...).

    Returns:
        the scene folders, in the order of ``specs``.
    """
    tasks, out = [], []
    for spec in specs:
        preset, seed = spec[0], int(spec[1])
        over = {**overrides, **(spec[2] if len(spec) > 2 else {})}
        tag = hashlib.sha1(json.dumps(over, sort_keys=True, default=str).encode()).hexdigest()[:6]
        folder = Path(root) / f"{preset}_s{seed}_{tag}"
        out.append(folder)
        if not (folder.is_dir() and any(folder.glob("*_truth.h5"))):
            tasks.append((preset, seed, over, str(folder)))
    if tasks:
        if jobs <= 1 or len(tasks) == 1:
            for t in tasks:
                _synth_one(t)
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
                list(ex.map(_synth_one, tasks))
    return out


# --------------------------------------------------------------------------------------------------------
# demo: the main job on embedded data


DEMO_SCENES = (
    ("wall-approach", 1, {"speed_mps": 2.0, "duration_s": 5.5}),
    ("forest", 1, {"duration_s": 7.0}),
    ("crossing-pedestrian", 1, {"duration_s": 6.0}),
)


def demo(
    out_dir: str | Path,
    *,
    scenes=DEMO_SCENES,
    duration_s: float | None = None,
    jobs: int = 2,
    frontend: str | None = None,
    depth: str | None = None,
) -> dict:
    """Synthesize a small set of scenes, run the ``default`` and ``paper`` configurations, evaluate, report.

    Args:
        out_dir: everything goes here: ``scenes/``, ``runs/<config>/<scene>/``, ``eval/<config>/``,
            ``figures/``, ``cache/``, and ``summary.csv`` (headline numbers of both configurations).
        scenes: synthetic scenes ``(preset, seed, overrides)`` (default: a short wall approach, forest and
            crossing pedestrian at 320×200).
        duration_s: optional duration override of every scene (shorter = faster).
        jobs: parallel processes over scenes.
        frontend, depth: override the front-end / depth back-end of both configurations.

    Returns:
        dict config name -> EvalResult headline.
    """
    from ttclab import evaluate, report

    out = Path(out_dir)
    over = {"duration_s": duration_s} if duration_s else {}
    scenes = synthesize_scenes(scenes, out / "scenes", jobs=jobs, **over)
    summary = {}
    for name in ("default", "paper"):
        over = {"cache_dir": str(out / "cache")}
        if frontend:
            over["frontend"] = frontend
        if depth:
            over["depth"] = depth
        conf = PipelineConfig.preset(name, **over)
        runs = run_many(
            conf, scenes, out / "runs" / name, jobs=jobs, names=[Path(s).name for s in scenes], overwrite=True
        )
        ev_conf = evaluate.EvalConfig(label_cache_dir=str(out / "labels"))
        res = evaluate.main(ev_conf, runs, out / "eval" / name)
        report.main(runs, out / "eval" / name, out / "figures" / name)
        summary[name] = res.headline()
    pd.DataFrame(summary).T.to_csv(out / "summary.csv", index_label="config")
    return summary


# --------------------------------------------------------------------------------------------------------
# CLI


def _conf_from_args(args) -> PipelineConfig:
    conf = PipelineConfig.load(args.config) if args.config else PipelineConfig.preset(args.preset)
    over = {}
    if args.depth:
        over["depth"] = args.depth
    if args.features:
        over["frontend"] = args.features
    if args.window:
        over["tracking.window"] = args.window
    if args.cache:
        over["cache_dir"] = args.cache
    if args.no_progress:
        over["progress"] = False
    return conf.replace(**over) if over else conf


def add_cli_run_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "seq", nargs="+", help="sequence(s): M3ED prefix/folder, synthetic scene folder, TUM folder"
    )
    parser.add_argument("--out", required=True, help="output folder (one sequence) or root (several)")
    parser.add_argument("--config", help="PipelineConfig YAML/JSON (e.g. configs/paper.yaml)")
    parser.add_argument(
        "--preset",
        default="default",
        choices=["default", "paper"],
        help="named configuration when --config is not given",
    )
    parser.add_argument(
        "--depth", help="depth back-end (sensor, simulated-monocular, stereo-sgbm, cache, ...)"
    )
    parser.add_argument(
        "--features", help="keypoint front-end (orb, sift, xfeat-lighterglue, aliked-lightglue)"
    )
    parser.add_argument("--window", type=int, help="sliding-window length in frames")
    parser.add_argument("--frames", type=int, help="only the first N frames")
    parser.add_argument("--cache", help="depth + feature cache folder")
    parser.add_argument("--jobs", type=int, default=1, help="parallel processes over sequences")
    parser.add_argument("--executor", default="process", choices=["process", "dask"])
    parser.add_argument("--scheduler", help="dask scheduler address (with --executor dask)")
    parser.add_argument("--overwrite", action="store_true", help="replace a run of another configuration")
    parser.add_argument("--no-progress", action="store_true")


def cli_run(args: argparse.Namespace) -> int:
    conf = _conf_from_args(args)
    if len(args.seq) == 1 and args.executor == "process":
        out = main(conf, args.seq[0], args.out, frames=args.frames, overwrite=args.overwrite)
        outs = [out]
    else:
        outs = run_many(
            conf,
            args.seq,
            args.out,
            jobs=args.jobs,
            executor=args.executor,
            scheduler=args.scheduler,
            frames=args.frames,
        )
    for o in outs:
        df = pd.read_csv(Path(o) / "frames.csv")
        print(
            f"{o}: {len(df)} frames, {int(df['alarm'].sum())} alarms, "
            f"{int(df['min_ttc_s'].notna().sum())} with an estimate, "
            f"median {df['ms_total'].median():.1f} ms/frame"
        )
    return 0


def add_cli_demo_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--duration", type=float, default=None, help="scene duration override (s)")
    parser.add_argument("--features", default=None)
    parser.add_argument("--depth", default=None)


def cli_demo(args: argparse.Namespace) -> int:
    summary = demo(
        args.out, duration_s=args.duration, jobs=args.jobs, frontend=args.features, depth=args.depth
    )
    for name, h in summary.items():
        print(
            f"{name:8s} precision {h['precision']:.2f} recall {h['recall']:.2f} action success "
            f"{h['action_success']:.2f} obstacles {h['obstacles_detected']}/{h['obstacles']} "
            f"(TP {h['tp']} FP {h['fp']} TN {h['tn']} FN {h['fn']})"
        )
    print(f"tables in {Path(args.out) / 'eval'}, figures in {Path(args.out) / 'figures'}")
    return 0
