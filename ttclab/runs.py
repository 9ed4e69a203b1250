"""Run folders on disk: the output tables' columns, atomic writes, checkpoints, assembling, reading back.

A run folder holds ``frames.csv`` (one row per frame), ``keypoints.parquet`` (one row per keypoint and
frame), ``config.yaml`` (the PipelineConfig) and ``run.json`` (sequence, status, frames); while a run is
in progress its chunks and checkpoint live in ``_work/``.
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import logging
import os
import shutil
import socket
import zipfile
from pathlib import Path

import filelock
import numpy as np
import pandas as pd

__all__ = [
    "FRAME_COLUMNS",
    "KEYPOINT_COLUMNS",
    "RunFolderInUse",
    "assemble",
    "atomic_write_text",
    "check_out_dir",
    "fingerprint_changes",
    "lock_run_folder",
    "discard_outputs",
    "output_checksums",
    "previous_run",
    "verify_outputs",
    "drop_chunks_after",
    "load_keypoints",
    "load_predictions",
    "read_checkpoint",
    "read_run_meta",
    "write_checkpoint",
    "write_chunk",
]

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
    "p_alarm",
    "n_obstacles",
    "remembered",
]
KEYPOINT_COLUMNS = ["frame", "ts_us", "track_id", "u", "v", "depth_m", "status", "ttc_s"]


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace`` (never a half-written file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


CHECKPOINT_JSON = "state.json"
#: the checkpoint format before ttclab 0.x: never loaded (unpickling runs arbitrary code)
LEGACY_CHECKPOINT = "state.pkl"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_checkpoint(work: Path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write the loop state as data only: ``work/state.json`` (scalars) + ``work/state_<next>.npz``.

    The npz is written first under a name of its own, then the JSON that names it (with its sha256)
    replaces the previous one atomically, so an interruption anywhere leaves the previous complete
    checkpoint or the new one; older npz files are removed afterwards.

    Args:
        work: the run's ``_work`` folder.
        meta: JSON-ready scalars; must hold ``next_frame`` (int).
        arrays: numeric / bool / string arrays (no object arrays: they would need pickle).
    """
    name = f"state_{int(meta['next_frame']):06d}.npz"
    tmp = work / (name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, work / name)
    meta = {**meta, "format": "ttclab-checkpoint-1", "arrays": name, "arrays_sha256": _sha256(work / name)}
    atomic_write_text(work / CHECKPOINT_JSON, json.dumps(meta, indent=1))
    for p in work.glob("state_*.npz"):
        if p.name != name:
            p.unlink(missing_ok=True)


def read_checkpoint(work: Path) -> tuple[dict, dict[str, np.ndarray]] | None:
    """The checkpoint written by :func:`write_checkpoint`, or None when there is none.

    Raises:
        ValueError: the checkpoint is corrupt, was tampered with, holds object (pickled) arrays, or is the
            old pickle format (never unpickled); the message names the file and suggests ``--overwrite``.
    """
    legacy = work / LEGACY_CHECKPOINT
    path = work / CHECKPOINT_JSON
    hint = "; rerun with --overwrite (or use another --out folder) to start this run again"
    if legacy.exists():
        raise ValueError(
            f"{legacy}: a checkpoint in the old pickle format; it is not loaded (unpickling can run "
            f"arbitrary code){hint}"
        )
    if not path.is_file():
        return None
    try:
        meta = json.loads(path.read_text())
        npz = work / str(meta["arrays"])
        int(meta["next_frame"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: corrupt checkpoint ({type(e).__name__}: {e}){hint}") from e
    if Path(str(meta["arrays"])).name != str(meta["arrays"]) or not npz.is_file():
        raise ValueError(f"{path}: names the array file {meta['arrays']!r}, which is not in {work}{hint}")
    if _sha256(npz) != meta.get("arrays_sha256"):
        raise ValueError(f"{npz}: checksum differs from the one in {path} (corrupt or changed){hint}")
    try:
        with np.load(npz, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(f"{npz}: corrupt checkpoint arrays ({type(e).__name__}: {e}){hint}") from e
    return meta, arrays


def write_chunk(work: Path, start: int, recs: list[dict], kps: list[pd.DataFrame] | None) -> None:
    """Write one chunk's frame records (and keypoint rows, unless None) atomically into ``work``."""
    pd.DataFrame(recs).to_csv(work / f"frames_{start:06d}.csv.tmp", index=False)
    os.replace(work / f"frames_{start:06d}.csv.tmp", work / f"frames_{start:06d}.csv")
    if kps is not None:
        kdf = pd.concat(kps, ignore_index=True) if kps else pd.DataFrame(columns=KEYPOINT_COLUMNS)
        kdf.to_parquet(work / f"keypoints_{start:06d}.parquet.tmp", index=False)
        os.replace(work / f"keypoints_{start:06d}.parquet.tmp", work / f"keypoints_{start:06d}.parquet")


def drop_chunks_after(work: Path, next_frame: int) -> None:
    """Delete chunk files starting at or after ``next_frame`` (written after the last checkpoint)."""
    for pattern in ("frames_*.csv", "keypoints_*.parquet"):
        for p in work.glob(pattern):
            if int(p.name.split("_")[1].split(".")[0]) >= next_frame:
                p.unlink()


def assemble(out: Path, work: Path, write_keypoints: bool = True) -> None:
    """Concatenate the chunk files in ``work`` into ``out/frames.csv`` (and ``keypoints.parquet``)."""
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
    if write_keypoints:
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
        raise FileNotFoundError(
            f"{path} does not exist (the run was made with write_keypoints: false in its config.yaml)"
        )
    filters = [("frame", "==", int(frame))] if frame is not None else None
    return pd.read_parquet(path, filters=filters)


def load_predictions(run_dir: str | Path) -> pd.DataFrame:
    """Read ``run_dir/frames.csv`` (the pipeline's per-frame records).

    Returns:
        DataFrame with at least ts_us (int64), min_ttc_s (float, NaN = no estimate, inf = nothing
        approaching), alarm (bool), primitive_x, primitive_z (float).

    Raises:
        FileNotFoundError / ValueError naming the file and the missing columns.
    """
    path = Path(run_dir) / "frames.csv"
    if not path.is_file():
        raise FileNotFoundError(
            f"no predictions: {path} does not exist (is {run_dir} a `ttclab run` folder?)"
        )
    if (Path(run_dir) / "run.json").is_file():
        problems = verify_outputs(run_dir)
        if problems:
            raise ValueError(
                f"corrupt run {run_dir}: {'; '.join(problems)}; rerun it (`ttclab run <sequence> --out "
                f"{run_dir}` redoes a corrupt complete run)"
            )
    df = pd.read_csv(path)
    missing = [c for c in ("ts_us", "min_ttc_s", "alarm", "primitive_x", "primitive_z") if c not in df]
    if missing:
        raise ValueError(
            f"{path}: missing columns {missing}; expected ts_us,min_ttc_s,alarm,primitive_x,primitive_z"
        )
    if df["ts_us"].duplicated().any():
        raise ValueError(f"{path}: duplicate ts_us values (a run folder must hold one pass over a sequence)")
    df["ts_us"] = df["ts_us"].astype(np.int64)
    df["min_ttc_s"] = pd.to_numeric(df["min_ttc_s"], errors="coerce").astype(float)
    df["alarm"] = df["alarm"].fillna(0).astype(int).astype(bool)
    return df


def read_run_meta(run_dir: str | Path) -> dict:
    """``run_dir/run.json``: which sequence the run was made on (path, name, kind) and its status."""
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: cannot tell which sequence {run_dir} was run on")
    try:
        meta = json.loads(path.read_text())
    except ValueError as e:
        raise ValueError(f"{path}: not a valid run.json ({e})") from e
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: not a valid run.json (expected a JSON object)")
    return meta


# --------------------------------------------------------------------------------------------------------
# run-folder checks: --out, the lock, the input fingerprint, the outputs' checksums

LOCK_NAME = ".lock"
LOCK_OWNER_NAME = ".lock.owner.json"


def check_out_dir(out: Path) -> None:
    """Refuse an ``--out`` that cannot hold a run folder, before anything is written.

    Raises:
        NotADirectoryError: ``out`` (or one of its parents) is an existing file.
        PermissionError: the folder (or the nearest existing parent, where it would be created) is not
            writable.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out} is an existing file, not a folder")
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise NotADirectoryError(f"--out {out}: {probe} is an existing file, not a folder")
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        what = "folder" if probe == out else f"parent folder {probe} (where it would be created)"
        raise PermissionError(f"--out {out}: the {what} is not writable")


class RunFolderInUse(filelock.Timeout):
    """Another process holds the run folder's lock (the message says which: pid, host, since when)."""

    def __init__(self, lock_file: str, message: str) -> None:
        super().__init__(lock_file)
        self.message = message

    def __str__(self) -> str:
        return self.message


@contextlib.contextmanager
def lock_run_folder(out: Path):
    """Hold ``out/.lock`` (filelock, no waiting) while a run writes into ``out``.

    The holder's pid, host and start time go to ``out/.lock.owner.json`` so that a second run can say who
    holds the folder.

    Raises:
        RunFolderInUse: the folder is locked by another run.
    """
    out = Path(out)
    lock = filelock.FileLock(str(out / LOCK_NAME), timeout=0)
    owner = out / LOCK_OWNER_NAME
    try:
        lock.acquire()
    except filelock.Timeout:
        try:
            info = json.loads(owner.read_text())
            who = f"pid {info['pid']} on host {info['host']} since {info['since']}"
        except (OSError, ValueError, KeyError):
            who = "another process (no owner information yet)"
        raise RunFolderInUse(
            str(out / LOCK_NAME), f"run folder {out} is in use by {who}; wait for it or use another --out"
        ) from None
    try:
        since = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        info = {"pid": os.getpid(), "host": socket.gethostname(), "since": since}
        atomic_write_text(owner, json.dumps(info))
        yield
    finally:
        owner.unlink(missing_ok=True)
        lock.release()


def fingerprint_changes(old: dict, new: dict) -> list[str]:
    """What differs between two ``ttclab.data.sequence_fingerprint`` results, one line per file / field."""
    changes = []
    for key in ("kind", "n_frames", "first_ts_us", "last_ts_us"):
        if old.get(key) != new.get(key):
            changes.append(f"{key}: {old.get(key)} -> {new.get(key)}")
    old_files = {f["role"]: f for f in old.get("files", [])}
    new_files = {f["role"]: f for f in new.get("files", [])}
    for role in sorted(set(old_files) | set(new_files)):
        a, b = old_files.get(role), new_files.get(role)
        if a is None or b is None:
            changes.append(f"{(a or b)['name']}: {'added' if a is None else 'removed'}")
            continue
        diff = [
            label
            for label, keys in (
                ("size", ("size",)),
                ("mtime", ("mtime_ns",)),
                ("hash", ("sha256_head", "sha256_tail")),
            )
            if any(a.get(k) != b.get(k) for k in keys)
        ]
        if diff:
            changes.append(f"{b['name']}: {'/'.join(diff)} differ")
    return changes


def output_checksums(out: Path) -> dict:
    """sha256 and row count of ``frames.csv`` (+ sha256 of ``keypoints.parquet``), stored in run.json."""
    out = Path(out)
    frames = out / "frames.csv"
    with open(frames, "rb") as f:
        rows = max(0, sum(1 for _ in f) - 1)  # minus the header
    sums = {"frames_csv_sha256": _sha256(frames), "frames_csv_rows": rows}
    if (out / "keypoints.parquet").is_file():
        sums["keypoints_parquet_sha256"] = _sha256(out / "keypoints.parquet")
    return sums


def verify_outputs(run_dir: str | Path, meta: dict | None = None) -> list[str]:
    """What is wrong with a complete run's output files compared to the checksums in its run.json
    (empty list = intact; runs written before checksums were stored are not checked)."""
    run_dir = Path(run_dir)
    meta = read_run_meta(run_dir) if meta is None else meta
    problems = []
    frames = run_dir / "frames.csv"
    if "frames_csv_sha256" in meta:
        if not frames.is_file():
            return [f"{frames} is missing"]
        got = output_checksums(run_dir)
        if got["frames_csv_rows"] != meta.get("frames_csv_rows"):
            problems.append(
                f"{frames} has {got['frames_csv_rows']} rows, run.json says {meta.get('frames_csv_rows')}"
            )
        elif got["frames_csv_sha256"] != meta["frames_csv_sha256"]:
            problems.append(f"{frames}: sha256 differs from the one in run.json")
        kp = meta.get("keypoints_parquet_sha256")
        if kp is not None and got.get("keypoints_parquet_sha256") != kp:
            problems.append(
                f"{run_dir / 'keypoints.parquet'}: missing or sha256 differs from the one in run.json"
            )
    return problems


def discard_outputs(out: Path) -> None:
    """Delete a run's outputs and checkpoint (run.json and config.yaml are rewritten by the next run)."""
    shutil.rmtree(out / "_work", ignore_errors=True)
    for f in ("frames.csv", "keypoints.parquet"):
        (out / f).unlink(missing_ok=True)


def previous_run(out: Path, digest: str, n_total: int, fingerprint: dict, overwrite: bool) -> str:
    """What ``out`` holds: ``"complete"`` (an intact finished run of this configuration, code and input), or
    ``"resume"`` (nothing, or a resumable run); a run of another configuration / code / input is refused
    (discarded with ``overwrite``). ``digest`` covers the configuration and the code
    (``ttclab.provenance.source_digest``)."""
    if not (out / "run.json").is_file():
        return "resume"
    try:
        meta = read_run_meta(out)
    except ValueError:
        if not overwrite:
            raise
        discard_outputs(out)
        return "resume"
    if meta.get("config_digest") != digest or meta.get("frames_requested") != n_total:
        if not overwrite:
            raise ValueError(
                f"{out} holds a run of another configuration, ttclab code or frame range (config+code "
                f"{meta.get('config_digest')} vs {digest}, frames {meta.get('frames_requested')} vs "
                f"{n_total}); use another --out folder or --overwrite"
            )
        discard_outputs(out)
        return "resume"
    old = meta.get("sequence_fingerprint")
    changes = fingerprint_changes(old, fingerprint) if old is not None else []
    if changes:
        if not overwrite:
            raise ValueError(
                f"{out}: the input files changed since this run started: {'; '.join(changes)}; use "
                "--overwrite or another --out"
            )
        discard_outputs(out)
        return "resume"
    if meta.get("status") == "complete" and (out / "frames.csv").is_file():
        problems = verify_outputs(out, meta)
        if not problems:
            return "complete"
        logging.getLogger(__name__).warning(
            "%s: corrupt complete run (%s): running it again", out, "; ".join(problems)
        )
        discard_outputs(out)
    return "resume"
