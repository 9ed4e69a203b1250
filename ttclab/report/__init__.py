"""Figures for pipeline runs and evaluations (matplotlib, Agg backend; nothing here computes results).

* :func:`plot_ttc_timeline` — per-frame predicted vs ground-truth minimum TTC with the alarm threshold,
  predicted alarms and ground-truth positive frames shaded;
* :func:`plot_keypoint_status` — one frame with its keypoints coloured by ``ttclab.tracking.Status``
  (the paper's keypoint figures; colours from ``STATUS_COLOURS``);
* :func:`plot_stage_times` — median milliseconds per pipeline stage;
* :func:`plot_failure_split` — missed positives split into "no estimate" vs "wrong estimate";
* :func:`plot_sweep` — precision / recall / action success against a swept parameter;
* :func:`plot_probability_sweep` — precision / recall / F1 against the obstacle rule's alarm threshold
  (``ttclab.evaluate.probability_sweep`` output), the preset's threshold marked.

``main(run_dirs, eval_dir, fig_dir)`` writes all of them for a set of runs; ``python -m ttclab report DIR``
does it for a run folder or an evaluation folder.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

__all__ = [
    "add_cli_report_args",
    "cli_report",
    "main",
    "plot_failure_split",
    "plot_keypoint_status",
    "plot_probability_sweep",
    "plot_stage_times",
    "plot_sweep",
    "plot_ttc_timeline",
]


def plot_ttc_timeline(
    frames: pd.DataFrame, ax=None, alarm_ttc_s: float = 1.0, ylim_s: float = 5.0, title: str = ""
):
    """Predicted vs ground-truth min TTC over time.

    Args:
        frames: a matched table (``ttclab.evaluate.match_frames``: ts_us, pred_ttc_s, gt_ttc_s,
            pred_positive, gt_positive) or a run's frames.csv (ts_us, min_ttc_s, alarm).
        ax: matplotlib axes (a new figure if None).
        alarm_ttc_s: threshold line.
        ylim_s: TTCs above are clipped to the top of the plot (∞ = nothing approaching).
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(9, 3))
    t = (frames["ts_us"].to_numpy() - frames["ts_us"].to_numpy()[0]) * 1e-6
    pred = frames["pred_ttc_s"] if "pred_ttc_s" in frames else frames["min_ttc_s"]
    alarm = frames["pred_positive"] if "pred_positive" in frames else frames["alarm"].astype(bool)
    if "gt_ttc_s" in frames:
        gt = np.clip(frames["gt_ttc_s"].to_numpy(float), 0, ylim_s)
        pos = frames["gt_positive"].to_numpy(bool) & frames.get("has_gt", True)
        ax.fill_between(t, 0, ylim_s, where=pos, color="#f44336", alpha=0.12, step="mid", label="GT positive")
        ax.plot(t, gt, color="k", lw=1.2, label="ground truth")
    p = np.clip(pred.to_numpy(float), 0, ylim_s)
    ax.plot(t, p, ".", ms=3, color="#1976d2", label="predicted (min over keypoints)")
    a = alarm.to_numpy(bool)
    ax.plot(t[a], p[a], "x", ms=5, color="#d32f2f", label="predicted alarm")
    ax.axhline(alarm_ttc_s, color="#d32f2f", ls="--", lw=1)
    ax.set_ylim(0, ylim_s * 1.02)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("min TTC (s)")
    if title:
        ax.set_title(title)
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    return ax


def plot_keypoint_status(
    image_rgb: np.ndarray, keypoints: pd.DataFrame, ax=None, title: str = "", size: float = 14
):
    """A frame with its keypoints coloured by status (the paper's figures).

    Args:
        image_rgb: (H, W, 3) uint8 frame.
        keypoints: one frame's rows of ``keypoints.parquet`` (u, v, status).
    """
    from ttclab.tracking import STATUS_COLOURS, Status

    if ax is None:
        _, ax = plt.subplots(figsize=(8, 5))
    ax.imshow(image_rgb)
    st = keypoints["status"].to_numpy(np.int64)
    for s in sorted(set(st.tolist())):
        m = st == s
        name = Status(s).name
        ax.scatter(
            keypoints["u"].to_numpy()[m],
            keypoints["v"].to_numpy()[m],
            s=size,
            c=STATUS_COLOURS[Status(s)],
            edgecolors="k",
            linewidths=0.3,
            label=f"{name} ({m.sum()})",
        )
    ax.set_axis_off()
    ax.legend(loc="lower left", fontsize=6, ncol=3, framealpha=0.8)
    if title:
        ax.set_title(title)
    return ax


def plot_stage_times(frames: pd.DataFrame, ax=None, title: str = ""):
    """Median ms per stage (columns ``ms_<stage>`` of frames.csv)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3))
    cols = [c for c in frames.columns if c.startswith("ms_") and c != "ms_total"]
    med = frames[cols].median()
    ax.bar([c[3:] for c in cols], med.to_numpy(), color="#607d8b")
    tot = frames["ms_total"].median() if "ms_total" in frames else med.sum()
    ax.set_ylabel("median ms / frame")
    ax.set_title(title or f"per-stage time (total {tot:.1f} ms, {1e3 / max(tot, 1e-9):.1f} fps)")
    return ax


def plot_failure_split(failures: pd.DataFrame, ax=None, title: str = "Missed positives"):
    """Stacked bars per sequence: FN without any estimate vs with a wrong estimate."""
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 3))
    f = failures.drop(index="Total", errors="ignore")
    x = np.arange(len(f))
    ax.bar(x, f["no_estimate"], color="#9e9e9e", label="no estimate (no track reached TTC)")
    ax.bar(
        x, f["not_approaching"], bottom=f["no_estimate"], color="#1a237e", label="estimate: not approaching"
    )
    ax.bar(
        x,
        f["ttc_too_high"],
        bottom=f["no_estimate"] + f["not_approaching"],
        color="#ffb300",
        label="estimate: TTC ≥ threshold",
    )
    ax.set_xticks(x, [str(i) for i in f.index], rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("frames")
    ax.set_title(title)
    ax.legend(fontsize=7)
    return ax


def plot_sweep(df: pd.DataFrame, ax=None, title: str = ""):
    """Precision / recall / action success vs the swept value (``ttclab.experiments.sweep`` output)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 3))
    labels = [str(v) for v in df["value"]]
    x = np.arange(len(df))
    for col, mk in (("precision", "o-"), ("recall", "s-"), ("action_success", "^-")):
        ax.plot(x, df[col].to_numpy(float), mk, label=col.replace("_", " "))
    ax.set_xticks(x, labels, rotation=30 if max(len(s) for s in labels) > 4 else 0, fontsize=7)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(str(df["param"].iloc[0]) if len(df) else "")
    ax.set_title(title)
    ax.legend(fontsize=7)
    return ax


def plot_probability_sweep(sweep: pd.DataFrame, ax=None, chosen: float | None = None, title: str = ""):
    """Precision, recall and F1 against the alarm threshold on P(TTC < 1 s); ``chosen`` drawn as a line."""
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 3))
    x = sweep["alarm_probability"].to_numpy(float)
    for col, mk in (("precision", "o-"), ("recall", "s-"), ("f1", "^--")):
        ax.plot(x, sweep[col].to_numpy(float), mk, label=col if col != "f1" else "F1")
    if chosen is not None:
        ax.axvline(chosen, color="k", lw=1, ls=":", label=f"preset ({chosen:g})")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("alarm when P(TTC < 1 s) >")
    ax.set_title(title)
    ax.legend(fontsize=7)
    return ax


def save_figure(fig, name: str, fig_dir: str | Path | None = None, show: bool = True) -> Path:
    """Save a notebook figure as ``figures/<name>`` (or ``fig_dir/<name>``), close it, show the PNG.

    Args:
        fig: the matplotlib figure.
        name: file name, e.g. ``"00_cpa.png"`` (notebook number first).
        fig_dir: target folder; default ``$TTCLAB_FIGURES_DIR``, else ``figures/`` of the working directory.
        show: display the saved PNG (in a notebook) so what is shown is exactly what was written.
    """
    path = Path(fig_dir or os.environ.get("TTCLAB_FIGURES_DIR", "figures")) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    if show:
        try:
            from IPython.display import Image, display
        except ImportError:  # pragma: no cover - plain python
            return path
        display(Image(filename=str(path)))
    return path


def _savefig(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(run_dirs, eval_dir: str | Path | None, fig_dir: str | Path, prefix: str = "") -> list[Path]:
    """Write the figures of a set of runs (and of their evaluation, if ``eval_dir`` holds one).

    Args:
        run_dirs: pipeline run folders.
        eval_dir: an evaluation folder (``frames_matched.csv``, ``failures.csv``) or None.
        fig_dir: output folder for the PNGs.
        prefix: file-name prefix (e.g. ``"05_"``).

    Returns:
        the written files.
    """
    from ttclab.runs import load_keypoints

    fig_dir = Path(fig_dir)
    run_dirs = [Path(r) for r in ([run_dirs] if isinstance(run_dirs, (str, Path)) else run_dirs)]
    written = []
    matched = None
    if eval_dir is not None and (Path(eval_dir) / "frames_matched.csv").is_file():
        matched = pd.read_csv(Path(eval_dir) / "frames_matched.csv")
    for run in run_dirs:
        frames = pd.read_csv(run / "frames.csv")
        meta = json.loads((run / "run.json").read_text())
        name = meta.get("sequence_name", run.name)
        fig, axes = plt.subplots(1, 2, figsize=(13, 3.2), gridspec_kw={"width_ratios": [3, 1]})
        src = frames
        if matched is not None and "run" in matched:
            sub = matched[matched["run"] == str(run.resolve())]
            if len(sub):
                src = sub
        plot_ttc_timeline(src, axes[0], title=f"{name} [{meta.get('config_name', '')}]")
        plot_stage_times(frames, axes[1])
        written.append(_savefig(fig, fig_dir / f"{prefix}timeline_{run.name}.png"))
        # the keypoint figure on the frame with the lowest predicted TTC (else the middle frame)
        if (run / "keypoints.parquet").is_file():
            from ttclab.data import open_sequence

            ttc = frames["min_ttc_s"].to_numpy(float)
            fin = np.isfinite(ttc)
            i = (
                int(frames["frame"].to_numpy()[np.argmin(np.where(fin, ttc, np.inf))])
                if fin.any()
                else int(len(frames) // 2)
            )
            seq = open_sequence(meta["sequence"])
            kp = load_keypoints(run, i)
            fig, ax = plt.subplots(figsize=(8, 5))
            plot_keypoint_status(seq.rgb(i), kp, ax, title=f"{name} frame {i}: min TTC {ttc[i]:.2f} s")
            written.append(_savefig(fig, fig_dir / f"{prefix}keypoints_{run.name}.png"))
    if eval_dir is not None and (Path(eval_dir) / "failures.csv").is_file():
        fails = pd.read_csv(Path(eval_dir) / "failures.csv", index_col=0)
        fig, ax = plt.subplots(figsize=(7, 3))
        plot_failure_split(fails, ax)
        written.append(_savefig(fig, fig_dir / f"{prefix}failure_split.png"))
    return written


def add_cli_report_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", help="a run folder (frames.csv) or an evaluation folder (frames_matched.csv)")
    parser.add_argument(
        "--runs",
        nargs="*",
        default=None,
        help="run folders of an evaluation folder (default: those it was computed from)",
    )
    parser.add_argument("--out", default=None, help="figure folder (default DIR/figures)")


def cli_report(args: argparse.Namespace) -> int:
    d = Path(args.dir)
    out = Path(args.out) if args.out else d / "figures"
    if (d / "frames.csv").is_file() and (d / "run.json").is_file():
        files = main([d], None, out)
    elif (d / "frames_matched.csv").is_file():
        runs = args.runs
        if not runs:  # the evaluation remembers its run folders
            runs = [
                r
                for r in pd.read_csv(d / "frames_matched.csv", usecols=["run"])["run"].unique()
                if Path(r).is_dir()
            ]
        files = main(runs, d, out)
    else:
        raise FileNotFoundError(
            f"{d} is neither a run folder (frames.csv + run.json) nor an evaluation folder "
            "(frames_matched.csv)"
        )
    for f in files:
        print(f)
    return 0
