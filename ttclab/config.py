"""The one configuration of a run: :class:`PipelineConfig`, its serializer, and the named presets.

Every stage's config (features, depth, tracking, SBA, decision, ground rule) nests in one
``PipelineConfig``; it is saved as YAML beside every output (``DIR/config.yaml``) and loads back
(:meth:`PipelineConfig.load`). The named configurations ``paper`` and ``default`` are defined in ONE
place, the YAML files ``ttclab/configs/<name>.yaml`` (``ttclab.presets.preset_dict``);
``PipelineConfig.preset`` and ``ttclab.labels.LabelConfig.preset`` both read them.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ttclab.decision import DecisionConfig
from ttclab.depth import DepthConfig
from ttclab.egomotion import EgomotionCheckConfig
from ttclab.features import FeatureConfig
from ttclab.movers import MoverConfig
from ttclab.presets import PRESETS, preset_dict
from ttclab.reprojection import ReprojectionConfig
from ttclab.runs import atomic_write_text
from ttclab.sba import SBAConfig
from ttclab.tracking import DEPTH_SAMPLE_MODES, TrackingConfig
from ttclab.traversable import GroundConfig

__all__ = ["PRESETS", "PipelineConfig", "deep_merge", "plain", "preset_dict"]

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
            per-observation one (:func:`ttclab.decision.hybrid_ttc_for_window`, one pass).
        sba_fallback: when the SBA has no estimate (e.g. fewer than ``sba.min_tracks`` tracks close to an
            obstacle that fills the view), decide on the raw lifted points (``use_sba=False``) instead
            of reporting no estimate; frames.csv marks such frames (``sba_fallback``). Off in the paper
            preset.
        match_filter: drop matches whose image motion disagrees with their ``match_filter_k`` nearest
            matches' median motion by more than max(``match_filter_px`` (pixels at 320 px image width,
            scaled with the width), ``match_filter_rel`` × its length) — see :func:`filter_matches_motion`.
            Off in the paper preset (the paper used SuperGlue's matches as they are).
        depth_sample: how a keypoint's depth is read from the depth map: ``"nearest"`` pixel or
            ``"median3"`` (median of the valid 3×3 neighbourhood: robust at object edges) or
            ``"edge-aware"`` (no depth for keypoints on a depth discontinuity, ``sample_depth``).
        egomotion_check: compare the SBA's rotation between the last two frames with the rotation the
            matches' homography implies (``ttclab.egomotion.check_rotation``); a disagreement makes the frame
            a defined "no estimate" (reason ``ego-motion-check``) instead of a decision on broken poses.
        egomotion: settings of that check.
        translation_refinement: re-estimate the SBA's camera centres (and, with ``reprojection.rotation``,
            rotations) from the inlier tracks' bearings (``ttclab.reprojection``): per-frame depth errors (a
            monocular network's scale jitter, a depth frame taken at another time) then no longer move the
            centres along the viewing direction, and far points' bearings fix the rotation that noisy
            3D–3D depth leaves off. Off in the paper preset.
        reprojection: settings of that refinement.
        movers: drop a rigid mover that carries most of the window's tracks from the SBA
            (``ttclab.movers``; only with depth accurate enough to tell it from the static world): its
            tracks then keep their own motion in the decision. Off in the paper preset.
        accurate_depth_scale_prior_lambda: the SBA's per-frame scale prior (``sba.scale_prior_lambda``) for a
            depth back-end whose relative error (``ttclab.depth.relative_error``) is at most
            ``accurate_depth_max_rel_error`` (a depth sensor, stereo): such depth has no per-frame scale
            error, and a free scale of 0.2 % at the far points' 16 m reads as 0.3 m/s of ego speed over a
            5-frame window. Applied by :meth:`with_depth_error_model`; None: ``sba``'s prior for every
            back-end (the paper preset).
        accurate_depth_max_rel_error: see ``accurate_depth_scale_prior_lambda``.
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
    egomotion_check: bool = False
    egomotion: EgomotionCheckConfig = field(default_factory=EgomotionCheckConfig)
    translation_refinement: bool = False
    reprojection: ReprojectionConfig = field(default_factory=ReprojectionConfig)
    movers: MoverConfig = field(default_factory=MoverConfig)
    accurate_depth_scale_prior_lambda: float | None = None
    accurate_depth_max_rel_error: float = 0.05
    ground_stride_px: int = 4
    cache_dir: str | None = None
    cache_features: bool = True
    chunk_frames: int = 50
    write_keypoints: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.depth_sample not in DEPTH_SAMPLE_MODES:
            raise ValueError(
                f"PipelineConfig.depth_sample must be one of {DEPTH_SAMPLE_MODES}, got {self.depth_sample!r}"
            )
        for name in ("chunk_frames", "ground_stride_px", "match_filter_k"):
            if getattr(self, name) < 1:
                v = getattr(self, name)
                raise ValueError(f"PipelineConfig.{name}: expected an integer >= 1, got {v!r}")
        if not self.match_filter_px > 0:
            raise ValueError(
                f"PipelineConfig.match_filter_px: expected a number > 0, got {self.match_filter_px!r}"
            )
        lam = self.accurate_depth_scale_prior_lambda
        if lam is not None and not lam >= 0:
            raise ValueError(
                f"PipelineConfig.accurate_depth_scale_prior_lambda: expected None or >= 0, got {lam!r}"
            )
        if not self.accurate_depth_max_rel_error >= 0:
            raise ValueError(
                "PipelineConfig.accurate_depth_max_rel_error: expected a number >= 0, got "
                f"{self.accurate_depth_max_rel_error!r}"
            )
        if not self.match_filter_rel >= 0:
            raise ValueError(
                f"PipelineConfig.match_filter_rel: expected a number >= 0, got {self.match_filter_rel!r}"
            )
        lags = tuple(int(x) for x in self.features.match_lags)
        if max(lags) > self.tracking.max_lag:
            raise ValueError(
                f"PipelineConfig: features.match_lags {lags} reach further back than tracking.max_lag="
                f"{self.tracking.max_lag}; the track manager would reject those matches"
            )

    # ---- named configurations
    @classmethod
    def preset(cls, name: str, **overrides) -> PipelineConfig:
        """The named configurations of docs/design.md (``"paper"`` | ``"default"``), then dotted overrides.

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
        conf = cls.from_dict(deep_merge(cls().to_dict(), preset_dict(name)))
        return conf.replace(**overrides) if overrides else conf

    # ---- (de)serialisation
    def to_dict(self) -> dict:
        """Plain nested dict (tuples as lists) — YAML/JSON-ready."""
        return plain(dataclasses.asdict(self))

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
        atomic_write_text(path, text)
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
        d.pop("labels", None)  # a preset file's ground-truth label section (ttclab.labels.LabelConfig.preset)
        preset = d.pop("preset", None)
        if preset is None:
            return cls.from_dict(d)
        base = cls.preset(preset).to_dict()
        return cls.from_dict(deep_merge(base, d))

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
            node[parts[-1]] = plain(dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value)
        return type(self).from_dict(d)

    def with_depth_error_model(self) -> PipelineConfig:
        """Copy with the settings that follow the depth back-end's error model (``ttclab.depth``'s
        ``relative_error``): the decision's depth error (``decision.obstacles.depth_rel_sigma``, when None)
        and, for accurate depth, the SBA's scale prior (``accurate_depth_scale_prior_lambda``). Idempotent."""
        from ttclab.depth import relative_error

        err = relative_error(self.depth, self.depth_conf)
        over = {}
        if self.decision.obstacles.depth_rel_sigma is None:
            over["decision.obstacles.depth_rel_sigma"] = err
        lam = self.accurate_depth_scale_prior_lambda
        if lam is not None and err <= self.accurate_depth_max_rel_error:
            for key, sba in (("sba", self.sba), ("decision.sba", self.decision.sba)):
                if sba.scale_prior_lambda != lam:
                    over[f"{key}.scale_prior_lambda"] = float(lam)
        return self.replace(**over) if over else self

    def digest(self) -> str:
        """Short hash of the result-determining fields (progress/chunking/caching excluded)."""
        d = self.to_dict()
        for k in ("progress", "chunk_frames", "cache_dir", "cache_features", "write_keypoints"):
            d.pop(k, None)
        return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


def plain(x):
    """Plain Python values (dicts, lists, floats) of a nested config structure: YAML/JSON-ready."""
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return float(x)
    return x


def deep_merge(a: dict, b: dict) -> dict:
    """``a`` updated by ``b`` recursively (nested dicts merged, everything else replaced); a copy."""
    out = copy.deepcopy(a)
    for k, v in b.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


_NONE = type(None)


def _describe(t) -> str:
    """Human description of a type hint, for error messages."""
    origin, args = typing.get_origin(t), typing.get_args(t)
    if origin in (typing.Union, types.UnionType):
        inner = [_describe(a) for a in args if a is not _NONE]
        return " or ".join(inner) + (" or null" if _NONE in args else "")
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0]).removeprefix('a ').removeprefix('an ')}s"
        return f"a list of {len(args)} values ({', '.join(_describe(a) for a in args)})"
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(
        t, getattr(t, "__name__", str(t))
    )


class _Mismatch(Exception):
    """A value does not have the type of its field (turned into a ValueError naming the key path)."""


def _coerce(t, v):
    """``v`` checked against the type hint ``t`` (and converted where lossless: list -> tuple, numeric
    string -> float, numpy scalar -> Python scalar, path -> str); :class:`_Mismatch` when it does not fit."""
    origin, args = typing.get_origin(t), typing.get_args(t)
    if origin in (typing.Union, types.UnionType):
        if v is None:
            if _NONE in args:
                return None
            raise _Mismatch
        for a in args:
            if a is _NONE:
                continue
            try:
                return _coerce(a, v)
            except _Mismatch:
                pass
        raise _Mismatch
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            raise _Mismatch
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], x) for x in v)
        if len(v) != len(args):
            raise _Mismatch
        return tuple(_coerce(a, x) for a, x in zip(args, v))
    if t is bool:
        if isinstance(v, (bool, np.bool_)):
            return bool(v)
        raise _Mismatch
    if t is int:
        if isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)):
            return int(v)
        raise _Mismatch
    if t is float:
        if isinstance(v, (bool, np.bool_)):
            raise _Mismatch
        if isinstance(v, np.generic) and isinstance(v.item(), (int, float)):
            return v.item()
        if isinstance(v, (int, float)):
            return v  # an int stays an int (the digest of saved configs must not change)
        if isinstance(v, str):
            try:  # YAML 1.1 reads "1e-7" (no dot) as a string
                return float(v)
            except ValueError:
                raise _Mismatch from None
        raise _Mismatch
    if t is str:
        if isinstance(v, str):
            return v
        if isinstance(v, os.PathLike):
            return os.fspath(v)
        raise _Mismatch
    if isinstance(t, type) and isinstance(v, t):
        return v
    raise _Mismatch


def _build(cls, d: dict, where: str):
    """Build dataclass ``cls`` from a plain dict, recursively, checking every value against the field's
    type hint.

    Raises:
        ValueError: unknown keys, a value of the wrong type (``<where>.<key>: expected <type>, got
            <value>``) or out of range (the dataclass's own check, re-worded with the key path).
    """
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(d).__name__} {d!r}")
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
        sub = type(default) if dataclasses.is_dataclass(default) else t
        if isinstance(sub, type) and dataclasses.is_dataclass(sub):
            if isinstance(v, sub):
                kwargs[k] = v
            elif isinstance(v, dict):
                kwargs[k] = _build(sub, v, f"{where}.{k}")
            else:
                raise ValueError(f"{where}.{k}: expected a mapping of {sub.__name__} fields, got {v!r}")
            continue
        try:
            kwargs[k] = _coerce(t, v)
        except _Mismatch:
            raise ValueError(f"{where}.{k}: expected {_describe(t)}, got {v!r}") from None
    try:
        return cls(**kwargs)
    except ValueError as e:
        msg = str(e)
        prefix = cls.__name__ + "."
        if where != cls.__name__ and msg.startswith(prefix):  # name the key path, not the class
            raise ValueError(where + "." + msg[len(prefix) :]) from None
        if where != cls.__name__ and msg.startswith(cls.__name__):
            raise ValueError(where + msg[len(cls.__name__) :]) from None
        raise
