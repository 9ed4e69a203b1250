"""THE per-frame loop: front-end → depth → tracks → ground rule → scaled BA → TTC → decision.

There is one loop (:class:`_Runner.step`) and two ways to drive it:

* :func:`main` runs a sequence into a run folder (``ttclab.runs`` describes its files): ``frames.csv``
  (one row per frame: ts_us, min_ttc_s — empty = no estimate, ``inf`` = tracks but none approaching —,
  alarm, primitive_x/z, chosen track, tracks in BA, the SBA certificate, the no-estimate reason, ms per
  stage), ``keypoints.parquet`` (frame, ts_us, track_id, u, v, depth_m, status, ttc_s),
  ``config.yaml`` and ``run.json``. Resumable: after every ``chunk_frames`` frames the chunk's records
  and the loop state are checkpointed atomically in ``_work/``; since every stage is deterministic, a
  resumed run equals an uninterrupted one (timing columns aside).
* :func:`trace` runs the same loop in memory and keeps every intermediate result of every frame (tracks,
  window, SBA, decision) for inspection and teaching (notebook 04).

Configuration: :class:`ttclab.config.PipelineConfig`; sequences, sweeps, the demo: :mod:`ttclab.experiments`.

Size: the one loop, the state it carries from frame to frame and that state's checkpoint stay together
(a stage with state adds to all three).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import logging
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from ttclab import __version__
from ttclab.caches import FeatureCache, depth_backend, sequence_identity
from ttclab.config import PipelineConfig
from ttclab.decision import decide_frame, no_estimate, window_acceleration
from ttclab.depth import relative_error
from ttclab.egomotion import check_rotation, relative_rotation
from ttclab.expansion import optical_expansion
from ttclab.features import Features, make_frontend, match_to_history
from ttclab.features.matching import filter_matches_motion
from ttclab.geometry import lift_pixels
from ttclab.movers import mover_tracks, reject_movers
from ttclab.obstacle_memory import ObstacleMemory
from ttclab.obstacles import dense_candidates
from ttclab.provenance import source_digest
from ttclab.reprojection import refine_poses
from ttclab.runs import (
    assemble,
    atomic_write_text,
    check_out_dir,
    drop_chunks_after,
    lock_run_folder,
    output_checksums,
    previous_run,
    read_checkpoint,
    write_checkpoint,
    write_chunk,
)
from ttclab.sba import solve_window
from ttclab.track_filter import TrackFilterBank
from ttclab.tracking import Status, TrackManager, sample_depth
from ttclab.traversable import fit_ground_plane, is_ground, lower_image_mask

__all__ = ["STAGES", "main", "trace"]

log = logging.getLogger(__name__)

_KEYPOINT_DTYPES = {
    "frame": np.int64, "ts_us": np.int64, "track_id": np.int64, "u": np.float32, "v": np.float32,
    "depth_m": np.float32, "status": np.int8, "ttc_s": np.float32,
}  # fmt: skip
STAGES = ["read", "depth", "detect", "match", "track", "ground", "sba", "ttc"]



# --------------------------------------------------------------------------------------------------------
# the per-frame loop


@dataclasses.dataclass
class _State:
    """What the loop carries from frame to frame (checkpointed after every chunk)."""

    next_frame: int
    tracker: TrackManager
    history: list  # the front-end's Features of the last max(match_lags) frames, oldest first
    last_rgb_sha1: str | None = None  # digest of the last image (frozen-feed check)
    filters: TrackFilterBank | None = None  # per-track Kalman filters (decision.velocity_estimator "filter")
    memory: ObstacleMemory | None = None  # the last alarmed obstacle (decision.memory)


FROZEN_FRAME = "frozen-frame"
EGOMOTION_CHECK = "ego-motion-check"


def _frozen_frame(state: _State, img: np.ndarray) -> bool:
    """Whether ``img`` is bit-identical to the previous frame's image (a frozen camera feed: the driver
    repeats its last buffer). Updates the state's digest of the last image."""
    digest = hashlib.sha1(np.ascontiguousarray(img).tobytes()).hexdigest()
    frozen = digest == state.last_rgb_sha1
    state.last_rgb_sha1 = digest
    return frozen


def _frozen_record(i: int, ts: int) -> dict:
    """The frames.csv row of a frozen frame: no estimate (reason ``frozen-frame``), no alarm; the frame
    is not fed to the tracker (it carries no new information and would fake a standstill)."""
    nan = float("nan")
    return {
        "frame": i, "ts_us": ts, "min_ttc_s": nan, "alarm": 0, "primitive_x": nan, "primitive_z": nan,
        "chosen_track": -1, "n_keypoints": 0, "n_matches": 0, "n_tracks_ba": 0, "n_inliers": 0,
        "n_ground": 0, "n_ttc_valid": 0, "certified": 0, "lambda_min": nan, "duality_gap": nan,
        "sba_rank": 0, "reason": FROZEN_FRAME, "p_alarm": nan, "n_obstacles": 0, "sba_fallback": 0,
        "remembered": 0,
    }  # fmt: skip


def _save_state(work: Path, state: _State, config_digest: str) -> None:
    """Checkpoint ``state`` as data only (``runs.write_checkpoint``: JSON scalars + one npz)."""
    tm = state.tracker.state_dict()
    arrays = {f"tracker_{k}": v for k, v in tm["arrays"].items()}
    for j, f in enumerate(state.history):
        arrays.update(f.to_arrays(prefix=f"hist{j}_"))
    if state.filters is not None:
        arrays.update({f"filters_{k}": v for k, v in state.filters.state_dict().items()})
        arrays["filters_focal_px"] = np.asarray(state.filters.focal_px)
    if state.memory is not None:
        arrays.update({f"memory_{k}": v for k, v in state.memory.state_dict().items()})
    meta = {
        "next_frame": int(state.next_frame),
        "config_digest": config_digest,
        "n_history": len(state.history),
        "last_rgb_sha1": state.last_rgb_sha1,
        "tracker": tm["scalars"],
    }
    write_checkpoint(work, meta, arrays)


def _load_state(work: Path, conf: PipelineConfig, config_digest: str) -> _State | None:
    """The checkpoint in ``work`` (None when there is none); ValueError naming the file when it does not
    belong to this configuration or cannot be read."""
    got = read_checkpoint(work)
    if got is None:
        return None
    meta, arrays = got
    where = work / "state.json"
    if meta.get("config_digest") != config_digest:
        raise ValueError(
            f"{where}: checkpoint of other settings/code ({meta.get('config_digest')} vs {config_digest}); "
            "rerun with --overwrite or use another --out folder"
        )
    try:
        tracker = TrackManager.from_state_dict(
            {
                "scalars": meta["tracker"],
                "arrays": {k[8:]: v for k, v in arrays.items() if k.startswith("tracker_")},
            },
            conf.tracking,
        )
        history = [Features.from_arrays(arrays, prefix=f"hist{j}_") for j in range(int(meta["n_history"]))]
        filters = None
        if "filters_ids" in arrays:
            filters = TrackFilterBank(conf.decision.track_filter, focal_px=float(arrays["filters_focal_px"]))
            filters.load_state_dict({k[8:]: v for k, v in arrays.items() if k.startswith("filters_")})
        memory = _new_memory(conf)
        if memory is not None:
            memory.load_state_dict({k[7:]: v for k, v in arrays.items() if k.startswith("memory_")})
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(
            f"{where}: corrupt checkpoint ({type(e).__name__}: {e}); rerun with --overwrite or use another "
            "--out folder"
        ) from e
    return _State(int(meta["next_frame"]), tracker, history, meta.get("last_rgb_sha1"), filters, memory)


def _new_memory(conf: PipelineConfig) -> ObstacleMemory | None:
    d = conf.decision
    return ObstacleMemory(d.memory) if d.memory.enabled and d.alarm_rule == "obstacle" else None


class _Runner:
    def __init__(self, conf: PipelineConfig, seq):
        self.conf = conf = conf.with_depth_error_model()  # the decision's depth error from the back-end
        self.depth_rel_error, self.seq = relative_error(conf.depth, conf.depth_conf), seq
        self.frontend = make_frontend(conf.frontend, conf.features)
        self.depth = depth_backend(conf, seq)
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
        self._dense_uv, self._dense_step = None, 0

    def new_state(self) -> _State:
        filters = None
        if self.conf.decision.velocity_estimator == "filter":
            filters = TrackFilterBank(self.conf.decision.track_filter, focal_px=float(self.K[0, 0]))
        return _State(0, TrackManager(self.conf.tracking), [], filters=filters, memory=_new_memory(self.conf))

    def step(self, state: _State, i: int, keep: bool = False) -> tuple[dict, pd.DataFrame, dict | None]:
        """Process frame ``i``: the frame record, its keypoint rows and (``keep``) every intermediate."""
        conf, seq = self.conf, self.seq
        ms = dict.fromkeys(STAGES, 0.0)
        t0 = time.perf_counter()
        ts = int(seq.ts_us[i])
        img = seq.rgb(i)
        if _frozen_frame(state, img):
            state.next_frame = i + 1
            rec = _frozen_record(i, ts)
            rec.update({f"ms_{k}": v for k, v in ms.items()}, ms_read=(time.perf_counter() - t0) * 1e3)
            rec["ms_total"] = (time.perf_counter() - t0) * 1e3
            kp = pd.DataFrame({c: pd.Series(dtype=t) for c, t in _KEYPOINT_DTYPES.items()})
            return rec, kp, (dict(i=i, ts_us=ts, record=rec, frozen=True) if keep else None)
        feats = self.fcache.get(ts) if self.fcache is not None else None
        if feats is None:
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
            matches = {lag: filter_matches_motion(state.history[-lag].keypoints, feats.keypoints, pr,
                                                  conf.match_filter_k, tol, conf.match_filter_rel)
                       for lag, pr in matches.items()}  # fmt: skip
        ms["match"] = (time.perf_counter() - t) * 1e3

        t = time.perf_counter()
        uv = np.asarray(feats.keypoints, np.float64).reshape(-1, 2)
        d_kp = sample_depth(depth, uv, conf.depth_sample)
        tf = state.tracker.update(ts, uv, d_kp, matches, self.K, self.dist)
        win = state.tracker.window()
        if conf.decision.depth_time_model:  # when the depth of what moves on its own was measured
            off = [self.depth.moving_content_offset_us(seq, j) for j in np.searchsorted(seq.ts_us, win.ts_us)]
            win = dataclasses.replace(win, depth_offset_s=1e-6 * np.asarray(off, np.float64))
        ms["track"] = (time.perf_counter() - t) * 1e3

        # traversable ground: plane fitted to the predicted depth of the lower image (fails open: None)
        t = time.perf_counter()
        ground_ids = np.zeros(0, np.int64)
        plane = None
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
            if conf.movers.applies(self.depth_rel_error):
                sba_res = reject_movers(win.points_cam, win.mask, sba_res, conf.sba, conf.movers)
            if conf.translation_refinement and sba_res.ok:  # poses from bearings, not per-frame depth
                sba_res = refine_poses(sba_res, win.uv, win.mask, self.K, self.dist, conf.reprojection,
                                       points_cam=win.points_cam, depth_rel_error=self.depth_rel_error)
        ms["sba"] = (time.perf_counter() - t) * 1e3

        t = time.perf_counter()
        filtered = None
        if state.filters is not None:
            ok_sba = sba_res is not None and sba_res.ok and len(sba_res.R) >= 2
            R_rel = sba_res.R[-1].T @ sba_res.R[-2] if ok_sba else None
            q_now = lift_pixels(uv, d_kp, self.K, self.dist)
            state.filters.update(ts, tf.track_ids, q_now, R_rel, reset=tf.status == Status.REINITIALISED)
            filtered = state.filters.estimates(win.track_ids)
        expansion = None
        if conf.decision.use_expansion and conf.decision.alarm_rule == "obstacle" and win.n_tracks:
            R = sba_res.R if sba_res is not None and sba_res.ok else None
            expansion = optical_expansion(
                win.uv, win.t_s, win.depth_m[:, -1], self.K, self.dist, self.image_size[0], R,
                conf.decision.expansion,
            )  # fmt: skip
        dense = None
        dense_on = conf.decision.dense_depth and conf.decision.alarm_rule == "obstacle"
        if dense_on and sba_res is not None and sba_res.ok:
            dense = self._dense_candidates(depth, win, sba_res, plane)
        dec = decide_frame(
            win, conf.decision, sba_res, ground_ids, hybrid=conf.hybrid_lifting, expansion=expansion,
            filtered=filtered, dense=dense,
        )
        fallback = False
        if (conf.sba_fallback and sba_res is not None and not sba_res.ok and win.n_tracks
                and conf.decision.lifting == "per-observation"):  # fmt: skip
            # too few tracks for the SBA: raw lifted points (no de-rotation) beat no estimate at all
            raw = dataclasses.replace(conf.decision, use_sba=False)
            dec = decide_frame(win, raw, None, ground_ids, expansion=expansion, filtered=filtered)
            fallback = dec.has_estimate
        checkable = sba_res is not None and sba_res.ok and win.n_frames >= 2 and dec.has_estimate
        if conf.egomotion_check and checkable:
            static = np.asarray(sba_res.inliers, bool)  # the static world the SBA rotation rests on
            ok, _ = check_rotation(
                win.uv[static, -2], win.uv[static, -1], self.K, self.dist, relative_rotation(sba_res.R),
                conf.egomotion, depth_m=win.depth_m[static, -1],
                translation_m=float(np.linalg.norm(sba_res.t[-1] - sba_res.t[-2])),
            )  # fmt: skip
            if not ok:  # the poses the decision rests on disagree with the image motion
                dec = no_estimate(win, EGOMOTION_CHECK, dec.status, sba_res)
        if state.memory is not None:  # an alarmed obstacle that has just left the image
            R_rel = sba_res.R[-2].T @ sba_res.R[-1] if checkable and len(sba_res.R) >= 2 else None
            dec = state.memory.step(dec, R_rel, self.K, self.image_size, conf.decision.geometry,
                                    conf.decision.obstacles.alarm_probability)  # fmt: skip
        ms["ttc"] = (time.perf_counter() - t) * 1e3

        state.history.append(feats)
        del state.history[: max(0, len(state.history) - max(self.lags))]
        state.next_frame = i + 1
        rec, kp = _records(i, ts, feats, d_kp, tf, win, dec, sba_res, ground_ids, matches, conf)
        rec["sba_fallback"] = int(fallback)
        rec.update({f"ms_{k}": v for k, v in ms.items()})
        rec["ms_total"] = (time.perf_counter() - t0) * 1e3
        kept = None
        if keep:
            kept = dict(
                i=i, ts_us=ts, uv=uv, depth_m=d_kp, frame=tf, window=win, sba=sba_res, decision=dec,
                status=kp["status"].to_numpy(), ground_ids=ground_ids, matches=matches, record=rec,
                window_frames=np.searchsorted(seq.ts_us, win.ts_us), expansion=expansion, dense=dense,
            )  # fmt: skip
        return rec, kp, kept

    def _dense_candidates(self, depth: np.ndarray, win, sba_res, plane):
        """Static-world candidates of a coarse depth grid (``ttclab.obstacles.dense_candidates``)."""
        W, H = self.image_size
        step = max(2, int(round(self.conf.decision.dense_stride_frac * W)))
        if self._dense_uv is None or self._dense_step != step:
            vs, us = np.mgrid[step // 2 : H : step, step // 2 : W : step]
            self._dense_uv, self._dense_step = np.stack([us.ravel(), vs.ravel()], 1).astype(np.float64), step
        if plane is None and self.conf.ground.enabled:
            return None  # without a ground plane the ground ahead would look like an obstacle at every pixel
        movers = win.points_cam[mover_tracks(sba_res), -1]  # they move on their own, and so do their pixels
        oc = self.conf.decision.obstacles
        return dense_candidates(
            depth, self._dense_uv, self.K, self.dist, self.conf.tracking.depth_cap_m, plane, self.conf.ground,
            win.t_s, sba_res.t, sba_res.R[-1], self.conf.decision.dense_max_rel_error,
            movers[np.isfinite(movers).all(axis=1)], (oc.link_m, oc.link_rel),
            window_acceleration(win, sba_res, self.conf.decision))  # fmt: skip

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
        "p_alarm": float(dec.p_alarm),
        "n_obstacles": int(dec.obstacles.n_obstacles) if dec.obstacles is not None else 0,
        "remembered": int(dec.remembered),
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
    require_ground_truth: bool = True,
    on_frame=None,
) -> Path:
    """Run the pipeline on one sequence and write ``frames.csv`` / ``keypoints.parquet`` into ``out_dir``.

    Everything is checked before anything is written (the sequence opens, the front-end and depth
    back-end build, the frame range, ``out_dir``): a failed start leaves ``out_dir`` as it was. The run
    folder is locked while the run writes (``runs.lock_run_folder``); run.json records the input files'
    fingerprint (``ttclab.data.sequence_fingerprint``) and, once complete, the outputs' checksums.

    Args:
        conf: the configuration (saved as ``out_dir/config.yaml``).
        seq_path: an M3ED prefix / folder, a synthetic scene folder or a TUM folder (``open_sequence``).
        out_dir: output folder (created). A folder holding a checkpoint of the same configuration and the
            same input files is resumed; one holding an intact finished run of it is left as is (a
            corrupt one — frames.csv not matching the checksums in run.json — is run again).
        frames: process only the first ``frames`` frames (None = all; else >= 1).
        stop_after: stop after processing this many frames in this call (simulates an interruption;
            the run stays resumable). For tests and time-boxed jobs.
        overwrite: discard a previous run in ``out_dir`` of a different configuration, of changed input
            files, or with a corrupt checkpoint, instead of failing.
        require_ground_truth: open the sequence only when its ground truth is there (False: a sequence
            with only ``_data.h5`` runs; the pipeline itself never reads ground truth unless the depth
            back-end does).
        on_frame: called with 1 after every processed frame (an overall progress bar); when given, the
            run's own tqdm bar is not shown.

    Returns:
        ``out_dir``.

    Raises:
        ValueError / DataError / FileNotFoundError / NotADirectoryError / PermissionError: bad input,
            named; ``runs.RunFolderInUse``: another run holds ``out_dir``.
    """
    from ttclab.data import open_sequence, sequence_fingerprint

    out = Path(out_dir)
    if frames is not None and (isinstance(frames, bool) or int(frames) < 1):
        raise ValueError(f"--frames must be an integer >= 1, got {frames!r}")
    check_out_dir(out)
    seq = open_sequence(seq_path, require_ground_truth=require_ground_truth)
    if len(seq) == 0:
        raise ValueError(f"sequence {seq.name} ({seq_path}) has 0 frames: nothing to run")
    n_total = len(seq) if frames is None else min(int(frames), len(seq))
    runner = _Runner(conf, seq)  # builds the front-end and the depth back-end: bad names / weights fail here
    fingerprint = sequence_fingerprint(seq)
    digest = f"{conf.digest()}+{source_digest()}"  # the configuration and the code that runs it
    out.mkdir(parents=True, exist_ok=True)
    with lock_run_folder(out):
        return _run_locked(conf, runner, seq, seq_path, out, n_total, digest, fingerprint,
                           stop_after, overwrite, on_frame)  # fmt: skip


def _run_locked(conf, runner, seq, seq_path, out, n_total, digest, fingerprint, stop_after, overwrite,
                on_frame) -> Path:  # fmt: skip
    """The body of :func:`main`, with the run folder locked."""
    meta_path, work = out / "run.json", out / "_work"
    if previous_run(out, digest, n_total, fingerprint, overwrite) == "complete":
        log.info("%s: already complete, skipped", out)
        return out
    try:
        state = _load_state(work, conf, digest)
    except ValueError:
        if not overwrite:
            raise
        shutil.rmtree(work, ignore_errors=True)
        state = None
    if state is not None:
        # drop chunk files written after the checkpoint (an interruption between chunk and checkpoint)
        drop_chunks_after(work, state.next_frame)
    else:
        state = runner.new_state()
    conf.save(out / "config.yaml")
    meta = {
        **_seq_meta(seq, seq_path),
        "config_name": conf.name,
        "config_digest": digest,
        "frames_requested": n_total,
        "status": "running",
        "frames_done": state.next_frame,  # frames written (from the checkpoint): never reset on restart
        "ttclab_version": __version__,
        "sequence_fingerprint": fingerprint,
    }
    atomic_write_text(meta_path, json.dumps(meta, indent=2))
    work.mkdir(exist_ok=True)
    done_here = 0
    bar = tqdm(
        total=n_total,
        initial=state.next_frame,
        desc=f"ttc {seq.name} [{conf.name}]",
        unit="frame",
        disable=not conf.progress or on_frame is not None,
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
                rec, kp, _ = runner.step(state, i)
                recs.append(rec)
                kps.append(kp)
                done_here += 1
                bar.update(1)
                if on_frame is not None:
                    on_frame(1)
            if state.next_frame < stop:  # interrupted inside the chunk: drop it, resume from the checkpoint
                break
            write_chunk(work, start, recs, kps if conf.write_keypoints else None)
            _save_state(work, state, digest)
            meta["frames_done"] = state.next_frame
            atomic_write_text(meta_path, json.dumps(meta, indent=2))
        if state.next_frame < n_total:
            meta["status"] = "partial"
            atomic_write_text(meta_path, json.dumps(meta, indent=2))
            return out
        assemble(out, work, conf.write_keypoints)
    except BaseException as e:  # a crash (or Ctrl-C): say so in run.json, keep the checkpoint, re-raise
        meta.update(status="failed", error=f"{type(e).__name__}: {e}")
        atomic_write_text(meta_path, json.dumps(meta, indent=2))
        raise
    finally:
        bar.close()
    meta.update(status="complete", frames_done=n_total, **output_checksums(out))
    atomic_write_text(meta_path, json.dumps(meta, indent=2))
    shutil.rmtree(work, ignore_errors=True)
    return out


def trace(conf: PipelineConfig, seq, frames=None) -> list[dict]:
    """Run the per-frame loop in memory over ``frames`` and keep every intermediate result.

    The same loop as :func:`main` (same configuration, same outputs per frame); nothing is written unless
    the configuration's ``cache_dir`` is set.

    Args:
        conf: the configuration.
        seq: a ``ttclab.data.Sequence`` or a path for ``open_sequence``.
        frames: consecutive frame indices starting anywhere (default: all frames). Tracks start empty at
            the first one.

    Returns:
        one dict per frame: i, ts_us, uv (N, 2) keypoints, depth_m (N,) their depth, frame (the
        tracker's ``TrackFrame``), window (``TrackWindow``), sba (``SBAResult`` | None), decision
        (``FrameDecision``), status (N,) per-keypoint ``Status``, ground_ids, matches, record (the
        frames.csv row), window_frames (W,) the window's frame indices, expansion and dense (or None).
    """
    from ttclab.data import open_sequence

    if isinstance(seq, (str, Path)):
        seq = open_sequence(seq)
    frames = list(range(len(seq)) if frames is None else frames)
    if any(b != a + 1 for a, b in zip(frames, frames[1:])):
        raise ValueError("pipeline.trace: frames must be consecutive indices (the tracker follows them)")
    runner = _Runner(conf, seq)
    state = runner.new_state()
    out = []
    for i in tqdm(frames, desc=f"trace {seq.name}", unit="frame", disable=not conf.progress, leave=False):
        out.append(runner.step(state, i, keep=True)[2])
    return out
