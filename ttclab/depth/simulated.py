"""The ``simulated-monocular`` depth back-end: ground truth through a monocular-network error model.

Analytic truth depth on synthetic scenes (else ``sensor``) passed through a seeded error model of
monocular metric-depth networks (scale bias, per-frame scale jitter, spatially correlated
depth-proportional noise, smearing across depth edges, far-range compression); see
:class:`ttclab.depth.base.SimulatedMonocularConfig` for the model and its default (UniDepth-class) level.
"""

from __future__ import annotations

import zlib
from dataclasses import asdict

import cv2
import numpy as np

from ttclab.depth.base import DepthBackend, DepthConfig, DepthError, _check_frame
from ttclab.depth.sensor import SensorDepth

__all__ = ["SimulatedMonocularDepth"]


class SimulatedMonocularDepth(DepthBackend):
    """Ground truth passed through the monocular error model of :class:`SimulatedMonocularConfig`."""

    name = "simulated-monocular"

    def __init__(self, conf: DepthConfig | None = None):
        super().__init__(conf)
        if self.conf.simulated.source not in ("auto", "truth", "sensor"):
            raise DepthError(f"SimulatedMonocularConfig.source must be auto|truth|sensor, got "
                             f"{self.conf.simulated.source!r}")
        self._sensor = SensorDepth(self.conf)

    def config_dict(self) -> dict:
        return {"name": self.name, **asdict(self.conf.simulated)}

    def source_depth(self, seq, i: int) -> np.ndarray:
        """The ground truth the error model starts from (H, W) float32."""
        src = self.conf.simulated.source
        truth = getattr(seq, "truth", None)
        if src == "truth" and truth is None:
            raise DepthError(f"sequence {seq.name} has no analytic truth (not synthetic): "
                             "use source='sensor'")
        if truth is not None and src in ("auto", "truth"):
            return np.asarray(truth.rgb_depth_m(i), dtype=np.float32)
        return self._sensor.predict(seq, i)

    def moving_content_offset_us(self, seq, i: int) -> int:
        """That of the sensor depth it starts from (0 on synthetic scenes: their truth is of the frame)."""
        truth = getattr(seq, "truth", None)
        if truth is not None and self.conf.simulated.source in ("auto", "truth"):
            return 0
        return self._sensor.moving_content_offset_us(seq, i)

    def _content_seed(self, seq) -> int:
        """An integer of the sequence's content identity (``ttclab.data.content_digest``: the same data
        under any folder or file name gives the same noise), computed once per sequence. Objects that are
        not file-backed sequences (no ``source_files``) fall back to a hash of their name."""
        cached = getattr(self, "_seed_of", None)
        if cached is not None and cached[0] is seq:
            return cached[1]
        if hasattr(seq, "source_files"):
            from ttclab.data import content_digest

            value = int(content_digest(seq)[:16], 16)
        else:
            value = zlib.crc32(str(getattr(seq, "name", "")).encode())
        self._seed_of = (seq, value)
        return value

    def _rng(self, seq, i: int) -> np.random.Generator:
        """The generator of frame i: seeded by (seed, the sequence's content, the frame's ts_us)."""
        ts_us = int(seq.ts_us[i]) % (1 << 64)  # seeds are non-negative
        return np.random.default_rng([int(self.conf.simulated.seed), self._content_seed(seq), ts_us])

    def frame_scale(self, seq, i: int) -> float:
        """The multiplicative scale error of frame i: (1 + λ·bias) · exp(λ·jitter·ξ_i)."""
        sc = self.conf.simulated
        xi = self._rng(seq, _check_frame(seq, i)).standard_normal()
        return float((1 + sc.level * sc.scale_bias) * np.exp(sc.level * sc.scale_jitter * xi))

    def _predict(self, seq, i: int) -> np.ndarray:
        depth = self.source_depth(seq, i)
        rng = self._rng(seq, i)
        sc = self.conf.simulated
        if sc.noise_corr_time_s <= 0 or sc.noise_frame_fraction >= 1:
            return self.corrupt(depth, rng)
        # temporally correlated field: blend of two key fields + the frame's own independent part
        content_seed = self._content_seed(seq)
        t_s = (int(seq.ts_us[i]) - int(seq.ts_us[0])) * 1e-6 / sc.noise_corr_time_s
        k, phase = int(np.floor(t_s)), t_s - np.floor(t_s)
        keys = [
            self._unit_field(np.random.default_rng([int(sc.seed), content_seed, 0x5EED, kk]), depth.shape)
            for kk in (k, k + 1)
        ]
        slow = np.cos(0.5 * np.pi * phase) * keys[0] + np.sin(0.5 * np.pi * phase) * keys[1]
        f = float(np.clip(sc.noise_frame_fraction, 0.0, 1.0))
        fast_rng = self._rng(seq, i)
        fast_rng.standard_normal()  # ξ_i, drawn by corrupt() from its own copy
        fast = self._unit_field(fast_rng, depth.shape)
        return self.corrupt(depth, rng, field=np.sqrt(1 - f) * slow + np.sqrt(f) * fast)

    def _unit_field(self, rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
        """A smooth unit-variance Gaussian field (white noise blurred with σ = noise_corr_frac·W)."""
        h, w = shape
        white = rng.standard_normal((h, w)).astype(np.float32)
        sigma = max(self.conf.simulated.noise_corr_frac * w, 0.3)
        field_ = cv2.GaussianBlur(white, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
        return field_ / max(float(field_.std()), 1e-12)

    def corrupt(
        self, depth_m: np.ndarray, rng: np.random.Generator, field: np.ndarray | None = None
    ) -> np.ndarray:
        """Apply the error model to a depth map with the given generator (draw order: ξ, then n).

        ``field`` replaces the frame's own noise field n (the temporally correlated one of ``_predict``).
        """
        sc = self.conf.simulated
        lam = float(sc.level)
        d = np.asarray(depth_m, dtype=np.float64)
        h, w = d.shape
        xi = rng.standard_normal()
        if lam == 0:
            return d.astype(np.float32)
        valid = np.isfinite(d) & (d > 0)
        field_ = self._unit_field(rng, (h, w)) if field is None else field
        scale = (1 + lam * sc.scale_bias) * np.exp(lam * sc.scale_jitter * xi)
        out = d * scale * np.clip(1 + lam * sc.noise_rel * field_, 0.05, None)
        band = lam * sc.edge_px * w / 640.0
        if band > 0 and sc.edge_mix > 0:
            out = self._smear_edges(out, valid, band, min(lam * sc.edge_mix, 1.0), sc.edge_ratio)
        if sc.far_compress > 0 and lam > 0:
            knee = sc.far_knee_m
            far = valid & (out > knee)
            gamma = max(1 - lam * sc.far_compress, 0.05)
            out[far] = knee * (out[far] / knee) ** gamma
        if sc.max_depth_m:
            out = np.minimum(out, sc.max_depth_m)
        out[~valid] = np.nan
        return out.astype(np.float32)

    @staticmethod
    def _smear_edges(d: np.ndarray, valid: np.ndarray, band_px: float, mix: float,
                     ratio: float) -> np.ndarray:
        k3 = np.ones((3, 3), np.uint8)
        big = np.where(valid, d, 0).astype(np.float32)
        small = np.where(valid, d, 1e30).astype(np.float32)
        dmax, dmin = cv2.dilate(big, k3), cv2.erode(small, k3)
        # sky / invalid neighbours count as an edge too: networks bleed depth into the sky border
        edge = valid & ((dmax > ratio * dmin) | (cv2.erode(valid.astype(np.uint8), k3) == 0))
        r = max(int(np.ceil(band_px)), 1)
        band = cv2.dilate(edge.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                                                           (2 * r + 1, 2 * r + 1))) > 0
        band &= valid
        # normalised convolution: the local average of valid depths only
        num = cv2.GaussianBlur(np.where(valid, d, 0).astype(np.float32), (0, 0), band_px)
        den = cv2.GaussianBlur(valid.astype(np.float32), (0, 0), band_px)
        blurred = num / np.maximum(den, 1e-6)
        out = d.copy()
        out[band] = (1 - mix) * d[band] + mix * blurred[band]
        return out
