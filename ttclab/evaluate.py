"""Evaluation: the paper's Tables I–III, per-obstacle detection and the failure split.

Size: the scoring protocol (label sources, frame matching, counts, obstacles, failure split, result files,
CLI) is kept in one module so that it reads in one place; the tables' layout and formatting are in
:mod:`ttclab.tables`, run-folder reading in :mod:`ttclab.runs`.

Inputs are pipeline run folders (``frames.csv`` + ``run.json``, written by :mod:`ttclab.pipeline`) and the
per-frame ground-truth labels of the sequence each run was made on (:mod:`ttclab.labels`, or the
synthetic generator's analytic truth). Predictions are matched to labels by ``ts_us``; frames without
ground truth (``has_gt`` False) are excluded from every table and counted separately.

Definitions (docs/evaluation.md, the paper's Results section):

* a frame "needs evasive action" when its minimum TTC is below ``alarm_ttc_s`` (1 s);
* Table I: per sequence TP, FP, TN, FN, precision TP/(TP+FP), recall TP/(TP+FN); ``N/A`` when the
  denominator is 0 (the paper prints precision 0.00 when TP = 0 < FP, N/A when TP + FP = 0);
  the Total column is computed from the aggregated counts, not averaged;
* Table II: the total confusion matrix with row percentages, cells ``"38.38% (185)"``;
* Table III: TP frames, correct actions (predicted and ground-truth motion primitives with m·m_gt > 0),
  success rate;
* obstacles: maximal runs of ground-truth-positive frames, runs separated by at most
  ``obstacle_gap_frames`` non-positive frames merged; detected when at least one predicted positive
  falls inside the (merged) run;
* failure split of the false negatives, as the paper's discussion does it: no estimate at all (no track
  qualified for bundle adjustment / TTC) vs a wrong estimate (tracks were there, but the minimum TTC was
  ≥ the threshold or nothing was approaching).

Reference: Results section of the reproduced paper (precision 0.49, recall 0.38, action success 0.84,
20 of 22 obstacles on M3ED).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ttclab.provenance import source_digest
from ttclab.runs import load_predictions, read_run_meta
from ttclab.tables import (
    TABLE1_ROWS,
    TABLE3_ROWS,
    format_latex,
    format_markdown,
    ratio,
    table_actions,
    table_binary,
    table_confusion,
    to_csv,
)

__all__ = [
    "TABLE1_ROWS",
    "TABLE3_ROWS",
    "EvalConfig",
    "EvalResult",
    "action_counts",
    "add_cli_evaluate_args",
    "cli_evaluate",
    "confusion_counts",
    "evaluate_frames",
    "failure_split",
    "format_latex",
    "format_markdown",
    "load_labels",
    "load_predictions",
    "main",
    "match_frames",
    "obstacle_runs",
    "obstacles_table",
    "probability_sweep",
    "ratio",
    "rethreshold_alarms",
    "table_actions",
    "table_binary",
    "table_confusion",
]

log = logging.getLogger(__name__)



@dataclass
class EvalConfig:
    """How predictions are scored.

    Attributes:
        alarm_ttc_s: threshold of "needs evasive action" (frames with min TTC below it); used for the
            labels (re-derived from ``min_ttc_s`` so that one threshold serves both) and, when a run has no
            ``alarm`` column, for the predictions.
        obstacle_gap_frames: ground-truth positive runs separated by at most this many non-positive frames
            are one obstacle (the label of an obstacle flickers near the 1 s boundary).
        label_source: ``"groundtruth"`` (ttclab.labels labels from depth-gt + poses, what M3ED allows;
            the default) or, on synthetic scenes only, ``"truth-static"`` / ``"truth-true"`` (the
            generator's analytic min TTC under the static-world assumption / with the true object motion).
        labels: keyword overrides of ``ttclab.labels.LabelConfig`` (e.g. ``{"velocity":
            "paper-literal"}``); ``alarm_ttc_s`` above is applied on top.
        label_cache_dir: folder where computed labels are cached (one CSV per sequence and label config);
            None = ``<out_dir>/labels``.
        column: how a run is named in the tables: ``"sequence"`` (its sequence name, made unique with the
            run folder name if two runs share a sequence) or ``"run"`` (the run folder name).
        decimals: digits of the ratios in the LaTeX / Markdown tables (the paper uses 2).
    """

    alarm_ttc_s: float = 1.0
    obstacle_gap_frames: int = 5
    label_source: str = "groundtruth"
    labels: dict = field(default_factory=dict)
    label_cache_dir: str | None = None
    column: str = "sequence"
    decimals: int = 2

    def __post_init__(self) -> None:
        if self.label_source not in ("groundtruth", "truth-static", "truth-true"):
            raise ValueError(
                f"EvalConfig.label_source must be 'groundtruth', 'truth-static' or 'truth-true', "
                f"got {self.label_source!r}"
            )
        if self.column not in ("sequence", "run"):
            raise ValueError(f"EvalConfig.column must be 'sequence' or 'run', got {self.column!r}")
        if self.obstacle_gap_frames < 0:
            raise ValueError(f"EvalConfig.obstacle_gap_frames must be >= 0, got {self.obstacle_gap_frames}")


@dataclass
class EvalResult:
    """All tables of one evaluation (pandas DataFrames; ratios are floats, NaN = N/A).

    Attributes:
        table1: Table I, index = metric rows, columns = sequences + ``Total``.
        table2: Table II, index ``Actual Positive/Negative``, columns ``Pred Positive/Negative``, strings.
        table3: Table III, index = metric rows, columns = sequences + ``Total``.
        obstacles: one row per obstacle (sequence, start/end ts_us, frames, positives, detected, delay).
        obstacle_summary: per sequence + Total: obstacles, detected.
        failures: per sequence + Total: FN split into no estimate / wrong estimate (and its parts).
        counts: per sequence + Total: every count (tp, fp, tn, fn, frames, frames without gt, unmatched).
        frames: the matched per-frame table of all sequences (``sequence`` column).
    """

    table1: pd.DataFrame
    table2: pd.DataFrame
    table3: pd.DataFrame
    obstacles: pd.DataFrame
    obstacle_summary: pd.DataFrame
    failures: pd.DataFrame
    counts: pd.DataFrame
    frames: pd.DataFrame

    def headline(self) -> dict:
        """Totals as a flat dict: precision, recall, action success, obstacles detected / total, counts."""
        t1, t3, ob = self.table1["Total"], self.table3["Total"], self.obstacle_summary.loc["Total"]
        return {
            "precision": _float(t1["Precision"]),
            "recall": _float(t1["Recall"]),
            "action_success": _float(t3["Success Rate"]),
            "tp": int(t1["True Positives"]),
            "fp": int(t1["False Positives"]),
            "tn": int(t1["True Negatives"]),
            "fn": int(t1["False Negatives"]),
            "correct_actions": int(t3["Correct Actions"]),
            "obstacles": int(ob["obstacles"]),
            "obstacles_detected": int(ob["detected"]),
            "fn_no_estimate": int(self.failures.loc["Total", "no_estimate"]),
            "fn_wrong_estimate": int(self.failures.loc["Total", "wrong_estimate"]),
            "frames_without_gt": int(self.counts.loc["Total", "frames_without_gt"]),
            "n_no_gt": int(self.counts.loc["Total", "frames_without_gt"]),  # excluded from every table
        }


def _float(x) -> float:
    return float("nan") if x is None else float(x)



# --------------------------------------------------------------------------------------------------------
# loading


def _label_key(seq_path: str, conf: EvalConfig) -> str:
    code = source_digest("labels.py", "evaluate.py", "data", "geometry.py")  # the code that computes them
    payload = json.dumps([str(seq_path), conf.label_source, conf.labels, conf.alarm_ttc_s, code],
                         sort_keys=True)  # fmt: skip
    return hashlib.sha1(payload.encode()).hexdigest()[:12]


_LABEL_MEMO: dict[str, pd.DataFrame] = {}


def load_labels(seq_path: str | Path, conf: EvalConfig, cache_dir: str | Path | None = None) -> pd.DataFrame:
    """Per-frame labels of a sequence (ts_us, has_gt, min_ttc_s, positive, primitive_x, primitive_z).

    Computed once per (sequence, label config) and cached in memory and, if ``cache_dir`` is given, as CSV.
    """
    key = _label_key(str(seq_path), conf)
    if key in _LABEL_MEMO:
        return _LABEL_MEMO[key].copy()
    cache_file = None
    if cache_dir is not None:
        cache_file = Path(cache_dir) / f"{Path(str(seq_path)).name}_{key}.csv"
        if cache_file.is_file():
            df = pd.read_csv(cache_file)
            _LABEL_MEMO[key] = df
            return df.copy()
    from ttclab.data import open_sequence

    seq = open_sequence(seq_path)
    if conf.label_source == "groundtruth":
        from ttclab import labels

        df = labels.main(label_config(conf), seq, progress=False)
    else:
        df = labels_from_truth(seq, conf)
    df = df.copy()
    df["ts_us"] = df["ts_us"].astype(np.int64)
    if cache_file is not None:
        cache_file.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache_file.with_suffix(".tmp")
        df.to_csv(tmp, index=False)
        tmp.replace(cache_file)
    _LABEL_MEMO[key] = df
    return df.copy()


def label_config(conf: EvalConfig):
    """The ``ttclab.labels.LabelConfig`` of an evaluation: ``conf.labels`` overrides (a ``"preset"``
    key picks ``LabelConfig.preset(name)`` first; a ``"ground"`` dict becomes a GroundConfig), with
    ``alarm_ttc_s`` taken from the EvalConfig."""
    from dataclasses import replace

    from ttclab.labels import LabelConfig

    over = dict(conf.labels)
    base = LabelConfig.preset(over.pop("preset")) if "preset" in over else LabelConfig()
    if isinstance(over.get("ground"), dict):
        over["ground"] = replace(base.ground, **over["ground"])
    return replace(base, **over, alarm_ttc_s=conf.alarm_ttc_s)


def labels_from_truth(seq, conf: EvalConfig) -> pd.DataFrame:
    """Labels from a synthetic scene's analytic truth (``seq.truth``): min TTC over objects and the CPA of
    the minimising object's min-TTC point (``/ttc/cpa_true``), primitive via geometry.motion_primitive."""
    from ttclab.geometry import GeometryConfig, motion_primitive

    truth = getattr(seq, "truth", None)
    if truth is None:
        raise ValueError(
            f"label_source={conf.label_source!r} needs a synthetic scene; {seq.path} has no truth"
        )
    ttc = np.asarray(truth.ttc_static_s if conf.label_source == "truth-static" else truth.ttc_true_s, float)
    cpa = np.asarray(truth.cpa_true, float)
    n = len(seq.ts_us)
    if ttc.ndim != 2 or ttc.shape[0] != n:
        raise ValueError(f"{seq.path}: truth TTC has shape {ttc.shape}, expected ({n}, n_objects)")
    if ttc.shape[1] == 0:
        min_ttc = np.full(n, np.inf)
        cpa_min = np.full((n, 3), np.nan)
    else:
        ttc_f = np.where(np.isfinite(ttc), ttc, np.inf)
        j = np.argmin(ttc_f, axis=1)
        min_ttc = ttc_f[np.arange(n), j]
        cpa_min = cpa[np.arange(n), j]
    prim = motion_primitive(cpa_min, GeometryConfig().tie_cpa_m)
    finite = np.isfinite(min_ttc)
    prim[~finite] = np.nan
    return pd.DataFrame(
        {
            "ts_us": np.asarray(seq.ts_us, np.int64),
            "has_gt": True,
            "min_ttc_s": min_ttc,
            "positive": min_ttc < conf.alarm_ttc_s,
            "cpa_x": cpa_min[:, 0],
            "cpa_y": cpa_min[:, 1],
            "cpa_z": cpa_min[:, 2],
            "primitive_x": prim[:, 0],
            "primitive_z": prim[:, 1],
        }
    )


# --------------------------------------------------------------------------------------------------------
# per-frame matching and counting (pure functions on DataFrames)


def match_frames(pred: pd.DataFrame, labels: pd.DataFrame, alarm_ttc_s: float = 1.0) -> pd.DataFrame:
    """Join predictions and labels on ``ts_us`` (one row per label frame, in time order).

    Args:
        pred: ts_us, min_ttc_s, alarm, primitive_x, primitive_z (+ optional n_tracks_ba, reason).
        labels: ts_us, has_gt, min_ttc_s, positive (re-derived from min_ttc_s < alarm_ttc_s when
            min_ttc_s is there), primitive_x, primitive_z.
        alarm_ttc_s: threshold used for the labels and for predictions without an ``alarm`` column.

    Returns:
        DataFrame with ts_us, has_gt, matched (a prediction exists for the frame), gt_ttc_s, gt_positive,
        gt_mx, gt_mz, pred_ttc_s, pred_positive, pred_mx, pred_mz, has_estimate, evaluated
        (has_gt & matched).
    """
    for name, df, cols in (("predictions", pred, ("ts_us",)), ("labels", labels, ("ts_us", "has_gt"))):
        missing = [c for c in cols if c not in df]
        if missing:
            raise ValueError(f"match_frames: {name} lack columns {missing}")
    lab = pd.DataFrame({"ts_us": labels["ts_us"].astype(np.int64), "has_gt": labels["has_gt"].astype(bool)})
    if "min_ttc_s" in labels:
        lab["gt_ttc_s"] = pd.to_numeric(labels["min_ttc_s"], errors="coerce").astype(float).to_numpy()
        lab["gt_positive"] = (lab["gt_ttc_s"] < alarm_ttc_s).to_numpy()
    else:
        lab["gt_ttc_s"] = np.nan
        lab["gt_positive"] = labels["positive"].astype(bool).to_numpy()
    lab["gt_mx"] = labels.get("primitive_x", pd.Series(np.nan, index=labels.index)).astype(float).to_numpy()
    lab["gt_mz"] = labels.get("primitive_z", pd.Series(np.nan, index=labels.index)).astype(float).to_numpy()
    pr = pd.DataFrame({"ts_us": pred["ts_us"].astype(np.int64)})
    pr["pred_ttc_s"] = pd.to_numeric(pred["min_ttc_s"], errors="coerce").astype(float).to_numpy()
    if "alarm" in pred:
        pr["pred_positive"] = pred["alarm"].fillna(0).astype(int).astype(bool).to_numpy()
    else:
        pr["pred_positive"] = (pr["pred_ttc_s"] < alarm_ttc_s).to_numpy()
    pr["pred_mx"] = pred["primitive_x"].astype(float).to_numpy()
    pr["pred_mz"] = pred["primitive_z"].astype(float).to_numpy()
    # "no estimate at all": no track reached the TTC stage (NaN min TTC); inf = tracks, none approaching
    pr["has_estimate"] = pr["pred_ttc_s"].notna().to_numpy()
    pr["_matched"] = True
    out = lab.merge(pr, on="ts_us", how="left", validate="one_to_one").sort_values("ts_us", kind="stable")
    out["matched"] = out.pop("_matched").eq(True)
    out["pred_positive"] = out["pred_positive"].eq(True)
    out["has_estimate"] = out["has_estimate"].eq(True)
    out["evaluated"] = out["has_gt"] & out["matched"]
    return out.reset_index(drop=True)


def confusion_counts(frames: pd.DataFrame) -> dict[str, int]:
    """TP, FP, TN, FN over evaluated frames, plus frames, frames_without_gt, unmatched (gt, no prediction)."""
    ev = frames[frames["evaluated"]]
    gt, pp = ev["gt_positive"].to_numpy(bool), ev["pred_positive"].to_numpy(bool)
    return {
        "tp": int(np.sum(gt & pp)),
        "fp": int(np.sum(~gt & pp)),
        "tn": int(np.sum(~gt & ~pp)),
        "fn": int(np.sum(gt & ~pp)),
        "frames": len(frames),
        "frames_without_gt": int((~frames["has_gt"]).sum()),
        "unmatched": int((frames["has_gt"] & ~frames["matched"]).sum()),
    }


def action_counts(frames: pd.DataFrame) -> dict[str, int]:
    """TP frames and correct actions among them (m · m_gt > 0; a NaN primitive is never correct)."""
    ev = frames[frames["evaluated"] & frames["gt_positive"] & frames["pred_positive"]]
    dot = (
        ev["pred_mx"].to_numpy() * ev["gt_mx"].to_numpy() + ev["pred_mz"].to_numpy() * ev["gt_mz"].to_numpy()
    )
    return {"tp": len(ev), "correct": int(np.sum(np.nan_to_num(dot, nan=-1.0) > 0))}


def failure_split(frames: pd.DataFrame) -> dict[str, int]:
    """Split the false negatives as the paper's discussion does.

    Returns:
        dict with fn, no_estimate (no track reached the TTC stage: min TTC empty), wrong_estimate
        (= not_approaching + ttc_too_high), not_approaching (tracks, but none closing within the CPA limit:
        min TTC inf), ttc_too_high (a finite min TTC ≥ the threshold), and the false positives' count fp.
    """
    ev = frames[frames["evaluated"]]
    fn = ev[ev["gt_positive"] & ~ev["pred_positive"]]
    no_est = int((~fn["has_estimate"]).sum())
    inf = int((fn["has_estimate"] & np.isinf(fn["pred_ttc_s"].to_numpy())).sum())
    high = len(fn) - no_est - inf
    fp = int((~ev["gt_positive"] & ev["pred_positive"]).sum())
    return {
        "fn": len(fn),
        "no_estimate": no_est,
        "wrong_estimate": inf + high,
        "not_approaching": inf,
        "ttc_too_high": high,
        "fp": fp,
    }


def obstacle_runs(positive: np.ndarray, gap_frames: int = 0) -> list[tuple[int, int]]:
    """Maximal runs of True in a per-frame boolean series, merging runs separated by ≤ gap_frames Falses.

    Args:
        positive: (N,) bool, ground truth "needs evasive action" per frame (frames in time order).
        gap_frames: gaps of at most this many frames between two runs are bridged.

    Returns:
        list of (first, last) frame indices, inclusive, in order.

    Example: ``obstacle_runs([0,1,1,0,0,1,0,0,0,1], gap_frames=2) == [(1, 5), (9, 9)]``.
    """
    idx = np.flatnonzero(np.asarray(positive, dtype=bool))
    if len(idx) == 0:
        return []
    # a new run starts where the number of Falses since the previous True exceeds gap_frames
    breaks = np.flatnonzero(np.diff(idx) - 1 > gap_frames)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]])
    return [(int(s), int(e)) for s, e in zip(starts, ends)]


def obstacles_table(frames: pd.DataFrame, gap_frames: int, sequence: str = "") -> pd.DataFrame:
    """One row per obstacle (maximal GT-positive run, gaps merged) of one sequence.

    Runs are taken over the frames with ground truth and a prediction (evaluated frames), in time order;
    an obstacle is detected when a predicted positive falls inside [first, last].
    """
    ev = frames[frames["evaluated"]].reset_index(drop=True)
    gt = ev["gt_positive"].to_numpy(bool)
    pp = ev["pred_positive"].to_numpy(bool)
    ts = ev["ts_us"].to_numpy(np.int64)
    rows = []
    for k, (s, e) in enumerate(obstacle_runs(gt, gap_frames)):
        hits = np.flatnonzero(pp[s : e + 1])
        rows.append(
            {
                "sequence": sequence,
                "obstacle": k,
                "start_ts_us": int(ts[s]),
                "end_ts_us": int(ts[e]),
                "frames": e - s + 1,
                "gt_positive_frames": int(gt[s : e + 1].sum()),
                "pred_positive_frames": int(pp[s : e + 1].sum()),
                "detected": bool(len(hits)),
                "first_detection_delay_s": (float(ts[s + hits[0]] - ts[s]) * 1e-6) if len(hits) else np.nan,
            }
        )
    cols = [
        "sequence",
        "obstacle",
        "start_ts_us",
        "end_ts_us",
        "frames",
        "gt_positive_frames",
        "pred_positive_frames",
        "detected",
        "first_detection_delay_s",
    ]
    return pd.DataFrame(rows, columns=cols)



def evaluate_frames(per_sequence: dict[str, pd.DataFrame], conf: EvalConfig | None = None) -> EvalResult:
    """All tables from matched per-frame tables (``match_frames`` output), one per sequence (column)."""
    conf = conf or EvalConfig()
    if not per_sequence:
        raise ValueError("evaluate_frames: no sequences to evaluate")
    cc, ac, fs, obs, counts = {}, {}, {}, [], {}
    for name, fr in per_sequence.items():
        cc[name] = confusion_counts(fr)
        ac[name] = action_counts(fr)
        fs[name] = failure_split(fr)
        obs.append(obstacles_table(fr, conf.obstacle_gap_frames, name))
        counts[name] = cc[name]
    t1 = table_binary(cc)
    tot = {k: int(t1.loc[r, "Total"]) for k, r in zip(("tp", "fp", "tn", "fn"), TABLE1_ROWS[:4])}
    t2 = table_confusion(**tot)
    t3 = table_actions(ac)
    obstacles = pd.concat(obs, ignore_index=True) if obs else pd.DataFrame()
    osum = pd.DataFrame(
        {
            name: {
                "obstacles": int((obstacles["sequence"] == name).sum()),
                "detected": int(obstacles.loc[obstacles["sequence"] == name, "detected"].sum()),
            }
            for name in per_sequence
        }
    ).T
    osum.loc["Total"] = osum.sum()
    osum = osum.astype(int)
    fails = pd.DataFrame(fs).T
    fails.loc["Total"] = fails.sum()
    fails = fails.astype(int)
    cnt = pd.DataFrame(counts).T
    cnt.loc["Total"] = cnt.sum()
    cnt = cnt.astype(int)
    frames = pd.concat([fr.assign(sequence=name) for name, fr in per_sequence.items()], ignore_index=True)
    return EvalResult(t1, t2, t3, obstacles, osum, fails, cnt, frames)



def write_tables(result: EvalResult, out_dir: str | Path, conf: EvalConfig | None = None) -> dict[str, Path]:
    """Write every table as CSV, LaTeX and Markdown (+ obstacles.csv, frames.csv, summary.json, tables.md)."""
    conf = conf or EvalConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = conf.decimals
    thr = f"{conf.alarm_ttc_s:g}"
    specs = [
        (
            "table1_binary",
            result.table1,
            "Metric",
            f"Summary of performance in identifying frames with TTC under {thr} second across all sequences. "
            "The Total column reports metrics computed from aggregated counts across sequences.",
            "tab:ttc_binary_performance",
        ),
        (
            "table2_confusion",
            result.table2,
            "",
            f"Confusion Matrix for Prediction of Frames with TTC < {thr} s. "
            "Percentages are relative to the sum across each row.",
            "tab:confusion_matrix",
        ),
        (
            "table3_actions",
            result.table3,
            "Metric",
            "Summary of performance in predicting correct evasive actions for frames across all sequences "
            f"which were true positives for TTC under {thr} second.",
            "tab:evasive_action_performance",
        ),
        ("obstacles_summary", result.obstacle_summary, "Sequence", "Obstacles detected.", "tab:obstacles"),
        (
            "failures",
            result.failures,
            "Sequence",
            "Missed positives: no estimate vs wrong estimate.",
            "tab:failures",
        ),
        (
            "counts",
            result.counts,
            "Sequence",
            "Frame counts (frames without ground truth are excluded).",
            "tab:counts",
        ),
    ]
    paths: dict[str, Path] = {}
    md = []
    for name, table, idx_name, caption, label in specs:
        to_csv(table, out / f"{name}.csv", idx_name or "Actual")
        (out / f"{name}.tex").write_text(format_latex(table, caption, label, d, idx_name))
        text = format_markdown(table, d, idx_name)
        (out / f"{name}.md").write_text(text)
        md += [f"### {name}", "", text]
        paths[name] = out / f"{name}.csv"
    result.obstacles.to_csv(out / "obstacles.csv", index=False)
    result.frames.to_csv(out / "frames_matched.csv", index=False)
    (out / "tables.md").write_text("\n".join(md))
    (out / "summary.json").write_text(json.dumps(result.headline(), indent=2, default=float) + "\n")
    (out / "eval_config.json").write_text(json.dumps(asdict(conf), indent=2, default=str) + "\n")
    paths["obstacles"] = out / "obstacles.csv"
    paths["summary"] = out / "summary.json"
    return paths


# --------------------------------------------------------------------------------------------------------
# entry points


def _column_names(run_dirs: list[Path], metas: list[dict], conf: EvalConfig) -> list[str]:
    if conf.column == "run":
        names = [p.name for p in run_dirs]
    else:
        names = [m.get("sequence_name") or Path(m["sequence"]).name for m in metas]
        dup = {n for n in names if names.count(n) > 1}
        names = [f"{n} ({p.name})" if n in dup else n for n, p in zip(names, run_dirs)]
    if len(set(names)) != len(names):
        raise ValueError(f"evaluate: two runs have the same column name: {names}")
    return names


def _load_runs(conf: EvalConfig, run_dirs, cache):
    """(column name, run folder, run.json, predictions, labels) of every run folder."""
    run_dirs = [Path(p) for p in ([run_dirs] if isinstance(run_dirs, (str, Path)) else run_dirs)]
    if not run_dirs:
        raise ValueError("evaluate: no run folders given")
    metas = [read_run_meta(p) for p in run_dirs]
    names = _column_names(run_dirs, metas, conf)
    return [(name, run, meta, load_predictions(run), load_labels(meta["sequence"], conf, cache))
            for name, run, meta in zip(names, run_dirs, metas)]  # fmt: skip


def _match_run(run: Path, meta: dict, pred: pd.DataFrame, labels: pd.DataFrame, conf: EvalConfig):
    fr = match_frames(pred, labels, conf.alarm_ttc_s)
    fr["run"] = str(run.resolve())
    unmatched = int((fr["has_gt"] & ~fr["matched"]).sum())
    partial_by_request = meta.get("frames_requested", meta.get("n_frames")) != meta.get("n_frames")
    if unmatched and not partial_by_request:
        log.warning("%s: %d ground-truth frames have no prediction (run incomplete?)", run, unmatched)
    return fr


def rethreshold_alarms(pred: pd.DataFrame, alarm_probability: float) -> pd.DataFrame:
    """Predictions with the obstacle rule's alarm re-decided at another ``alarm_probability``.

    A frame alarms when it has an estimate (``min_ttc_s`` not NaN) and its stored P(TTC < alarm TTC)
    (frames.csv ``p_alarm``) exceeds the threshold, as ``ttclab.decision.obstacle_rule`` decides it; every
    other column is kept. One run therefore scores every threshold.

    Raises:
        ValueError: when the predictions have no ``p_alarm`` column or the threshold is not in (0, 1).
    """
    if not 0 < alarm_probability < 1:
        raise ValueError(f"rethreshold_alarms: alarm_probability must be in (0, 1), got {alarm_probability}")
    if "p_alarm" not in pred:
        raise ValueError("rethreshold_alarms: the predictions have no p_alarm column (a run of an older "
                         "ttclab, or frames.csv written by hand); rerun it")  # fmt: skip
    p = pd.to_numeric(pred["p_alarm"], errors="coerce").to_numpy(np.float64)
    has_estimate = ~np.isnan(pred["min_ttc_s"].to_numpy(np.float64))
    return pred.assign(alarm=has_estimate & (np.nan_to_num(p, nan=-1.0) > alarm_probability))


def probability_sweep(conf: EvalConfig, run_dirs, thresholds) -> pd.DataFrame:
    """Precision, recall, F1 and action success at each alarm threshold (:func:`rethreshold_alarms`).

    Returns:
        DataFrame, one row per threshold: alarm_probability, precision, recall, f1, action_success, tp, fp,
        fn, obstacles, obstacles_detected.
    """
    loaded = _load_runs(conf, run_dirs, conf.label_cache_dir)
    rows = []
    for thr in thresholds:
        per_seq = {name: _match_run(run, meta, rethreshold_alarms(pred, float(thr)), labels, conf)
                   for name, run, meta, pred, labels in loaded}  # fmt: skip
        h = evaluate_frames(per_seq, conf).headline()
        p, r = h["precision"], h["recall"]
        f1 = 2 * p * r / (p + r) if np.isfinite(p) and np.isfinite(r) and p + r > 0 else float("nan")
        rows.append({"alarm_probability": float(thr), "precision": p, "recall": r, "f1": f1,
                     "action_success": h["action_success"], "tp": h["tp"], "fp": h["fp"], "fn": h["fn"],
                     "obstacles": h["obstacles"], "obstacles_detected": h["obstacles_detected"]})  # fmt: skip
    return pd.DataFrame(rows)


def main(conf: EvalConfig, run_dirs, out_dir: str | Path | None = None) -> EvalResult:
    """Evaluate pipeline runs against ground-truth labels and (if ``out_dir``) write all tables.

    Args:
        conf: scoring configuration.
        run_dirs: folders written by ``ttclab run`` / ``ttclab.pipeline.main`` (frames.csv + run.json).
        out_dir: where tables go (CSV, LaTeX, Markdown, summary.json); None = compute only.

    Returns:
        the EvalResult with every table.
    """
    cache = conf.label_cache_dir or (Path(out_dir) / "labels" if out_dir is not None else None)
    per_seq = {name: _match_run(run, meta, pred, labels, conf)
               for name, run, meta, pred, labels in _load_runs(conf, run_dirs, cache)}  # fmt: skip
    result = evaluate_frames(per_seq, conf)
    if out_dir is not None:
        write_tables(result, out_dir, conf)
    return result


def add_cli_evaluate_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", help="run folders written by `ttclab run`")
    parser.add_argument("--out", required=True, help="output folder for the tables")
    parser.add_argument("--alarm", type=float, default=EvalConfig.alarm_ttc_s, help="TTC threshold in s")
    parser.add_argument(
        "--gap-frames",
        type=int,
        default=EvalConfig.obstacle_gap_frames,
        help="merge ground-truth positive runs separated by at most this many frames",
    )
    parser.add_argument(
        "--labels",
        default="groundtruth",
        choices=["groundtruth", "truth-static", "truth-true"],
        help="label source (truth-* only on synthetic scenes)",
    )
    parser.add_argument("--velocity", default=None, help="LabelConfig.velocity override (e.g. paper-literal)")
    parser.add_argument("--no-ground-rule", action="store_true", help="labels without the ground rule")
    parser.add_argument("--column", default="sequence", choices=["sequence", "run"])


def cli_evaluate(args: argparse.Namespace) -> int:
    labels: dict = {}
    if args.velocity:
        labels["velocity"] = args.velocity
    if args.no_ground_rule:
        labels["ground"] = {"enabled": False}
    conf = EvalConfig(
        alarm_ttc_s=args.alarm,
        obstacle_gap_frames=args.gap_frames,
        label_source=args.labels,
        labels=labels,
        column=args.column,
    )
    result = main(conf, args.runs, args.out)
    print(format_markdown(result.table1, conf.decimals))
    print(format_markdown(result.table2, conf.decimals, ""))
    print(format_markdown(result.table3, conf.decimals))
    h = result.headline()
    print(
        f"obstacles detected: {h['obstacles_detected']} of {h['obstacles']}; missed positives: "
        f"{h['fn_no_estimate']} without any estimate, {h['fn_wrong_estimate']} with a wrong estimate; "
        f"{h['frames_without_gt']} frames without ground truth excluded"
    )
    print(f"tables written to {args.out}")
    return 0

