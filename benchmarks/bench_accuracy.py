"""Accuracy of the whole pipeline against ground truth and the issue's targets, on synthetic scenes and TUM.

    python benchmarks/bench_accuracy.py [--seeds 1 2 3] [--quick] [--jobs 2] [--work DIR] [--out DIR]
        [--configs default paper ...] [--depth simulated-monocular sensor] [--tum default ...]

Synthetic: the evaluation scene set of ``ttclab.experiments`` (``eval``: every evaluation preset, or with
``--quick`` the CI-sized ``eval-quick``) with each seed (the tuning scene, forest seed 0, is never
evaluated). Each configuration (``VARIANTS``) runs on all of them with each depth back-end (``--depth``:
``simulated-monocular`` = level-1 monocular depth, ``sensor`` = the scene's exact depth) and is scored
against both label sets: ``static-world`` (ttclab.labels from depth + poses, what M3ED allows) and
``true-motion`` (the generator's labels with the objects' own motion). Every seed is scored on its own;
the tables report the mean over seeds with the spread (min–max, std). Obstacles are ground-truth positive
runs; an obstacle is "moving" when the object that gives the truth minimum TTC over most of its frames is
a moving one (the truth file's ``/objects/moving``). With the static-world labels, "recall RGB view" is the
recall against the same labels restricted to the depth-gt points inside the RGB image
(``LabelConfig.rgb_fov_only``): the depth-gt camera sits beside the RGB camera (M3ED: the event camera) and
sees a trunk that has already left the RGB view.

Targets (issue 9, printed with PASS/FAIL for every configuration; they are set for ``default``):
simulated-monocular level 1: recall >= 0.70 at precision >= 0.70, action success >= 0.90, every obstacle
detected including the moving ones; exact depth: precision >= 0.90 and recall >= 0.90.

TUM (real, Kinect depth as the depth back-end, ground rule off: a handheld camera), for the ``--tum``
variants: frame alarms on fr1/xyz (first 37 frames) and fr1/rpy 480–539 (target: none), on xyz the
fraction of frames with an estimate whose frame TTC (frames.csv ``min_ttc_s``) is within 25 % of the
mocap truth frame TTC (5th-percentile pixel TTC of Kinect depth + mocap ego-motion, static world:
``LabelConfig.frame_quantile=0.05``; target >= 80 %), and the median relative error of per-keypoint TTCs.

Writes benchmarks/results/bench_accuracy.json (``_results.write_results``; ``--name`` another name): one
row per configuration, depth and label set with one sample per seed, plus the mean / std / totals as
parameters. The README's tables come from two runs: the eval-quick set (``--quick --seeds 2 3``, every
target row) and the full-length forest walk and stand-still scenes, whose events come late (``--seeds 2 3
--presets forest stand-still --configs default default-no-moving --tum --name bench_accuracy_long``).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
from _results import add_out_argument, write_results

from ttclab import evaluate, experiments, pipeline
from ttclab import labels as ttc_labels
from ttclab.config import PipelineConfig
from ttclab.data import clip_path, open_sequence

# name -> (preset, dotted overrides, description for the tables); add a configuration with one entry
VARIANTS: dict[str, tuple[str, dict, str]] = {
    "default": (
        "default",
        {},
        "ttclab `default` (ORB; obstacles with P(TTC < 1 s), optical expansion, dense depth)",
    ),
    "default-kth": (
        "default",
        {"decision.alarm_rule": "kth", "decision.min_support": 2, "decision.velocity_confidence_k": 2.0},
        "`default` with the previous confident alarm (2nd-smallest point TTC, 2σ closing-speed bound)",
    ),
    "default-no-expansion": (
        "default", {"decision.use_expansion": False}, "`default` without optical expansion"
    ),
    "default-no-dense": ("default", {"decision.dense_depth": False}, "`default` without dense depth"),
    "default-no-moving": (
        "default",
        {"decision.obstacles.moving_k": None},
        "`default` without the moving-body test (a body's depth-grid points always stay)",
    ),
    "default-line-velocity": (
        "default",
        {"decision.ego_acceleration_k": None},
        "`default` with the window-mean velocity (the camera's acceleration not removed)",
    ),
    "default-no-depth-time": (
        "default",
        {"decision.depth_time_model": False},
        "`default` taking sensor depth of moving objects as of the frame time (no depth-time model)",
    ),
    "default-memory": (
        "default",
        {"decision.memory.enabled": True},
        "`default` keeping an alarmed obstacle for 0.12 s once it leaves the image (obstacle memory)",
    ),
    "default-filter": (
        "default",
        {"decision.velocity_estimator": "filter"},
        "`default` with per-track Kalman filters for the tracks that follow their own motion",
    ),
    "default-orb-border-31": (
        "default", {"features.orb_edge_threshold": 31}, "`default` with OpenCV's 31-px ORB border"
    ),
    "default-no-lk": ("default", {"features.lk_continuation": False}, "`default` without LK continuation"),
    "default-no-refinement": (
        "default",
        {"translation_refinement": False},
        "`default` with the SBA's own camera poses (no refinement from the bearings)",
    ),
    "default-centres-only": (
        "default",
        {"reprojection.rotation": False, "reprojection.anchor": "sba"},
        "`default` refining only the camera centres (the SBA's rotations and landmarks kept)",
    ),
    "default-nearer-side": (
        "default",
        {"decision.obstacles.wide_primitive": "nearer-side"},
        "`default` evading a face across the path away from its part nearest in time (fit of η over bearing)",
    ),
    "paper": ("paper", {}, "ttclab `paper` preset (ORB)"),
}
DEFAULT_CONFIGS = ["default", "paper"]
DEFAULT_DEPTHS = ["simulated-monocular", "sensor"]
DEFAULT_TUM = ["default", "paper"]
LABEL_SETS = {"static-world": "groundtruth", "true-motion": "truth-true"}
# per-seed quantities of a synthetic row (means and spreads are taken over seeds)
RATES = ["precision", "recall", "action_success", "recall_rgb_view"]
COUNTS = ["tp", "fp", "tn", "fn", "obstacles", "obstacles_detected", "moving_obstacles",
          "moving_obstacles_detected", "fn_no_estimate", "fn_wrong_estimate"]  # fmt: skip
TUM_CLIPS = {"tum_fr1_xyz": "tum_fr1_xyz_first37", "tum_fr1_rpy": "tum_fr1_rpy_480_539"}
TUM_TTC_TOLERANCE = 0.25
TUM_TRUTH_QUANTILE = 0.05


def variant_config(name: str, depth: str, work: Path) -> PipelineConfig:
    """The PipelineConfig of a named variant (``VARIANTS``) with the given depth back-end."""
    if name not in VARIANTS:
        raise SystemExit(f"bench_accuracy: unknown configuration {name!r}; known: {sorted(VARIANTS)}")
    preset, over, _ = VARIANTS[name]
    conf = PipelineConfig.preset(preset, depth=depth, progress=False, cache_dir=str(work / "cache"))
    return conf.replace(**over) if over else conf


# ------------------------------------------------------------------------------------- scoring
def moving_obstacles(result: evaluate.EvalResult, scenes: dict[str, Path], label_source: str) -> pd.Series:
    """(n_obstacles,) bool: is each obstacle of ``result.obstacles`` a moving object?

    The object of an obstacle is the one with the smallest truth TTC (``/ttc/true_s`` for true-motion
    labels, ``/ttc/static_s`` otherwise) in most of the obstacle's frames.

    Args:
        result: an evaluation with ``column="run"`` (its sequence names are the scene folder names).
        scenes: scene folder name -> scene folder.
        label_source: the EvalConfig label source of ``result``.
    """
    key = "ttc/true_s" if label_source == "truth-true" else "ttc/static_s"
    out = []
    for _, ob in result.obstacles.iterrows():
        folder = scenes.get(ob["sequence"])
        if folder is None:
            raise ValueError(f"bench_accuracy: obstacle of unknown scene {ob['sequence']!r}")
        truth = next(Path(folder).glob("*_truth.h5"))
        with h5py.File(truth, "r") as f:
            ts = f["camera/ts_us"][()]
            ttc = f[key][()]
            moving = f["objects/moving"][()].astype(bool)
        sel = (ts >= ob["start_ts_us"]) & (ts <= ob["end_ts_us"])
        if ttc.shape[1] == 0 or not sel.any():
            out.append(False)
            continue
        obj = np.argmin(np.where(np.isfinite(ttc[sel]), ttc[sel], np.inf), axis=1)
        out.append(bool(moving[np.bincount(obj, minlength=len(moving)).argmax()]))
    return pd.Series(out, index=result.obstacles.index, dtype=bool)


def score(runs: list[Path], scenes: dict[str, Path], label_source: str, work: Path) -> dict:
    """Headline numbers of one seed's runs against one label set, with the moving obstacles."""
    ec = evaluate.EvalConfig(label_cache_dir=str(work / "labels"), label_source=label_source, column="run")
    res = evaluate.main(ec, runs)
    h = res.headline()
    mov = moving_obstacles(res, scenes, label_source)
    h["moving_obstacles"] = int(mov.sum())
    h["moving_obstacles_detected"] = int((mov & res.obstacles["detected"].astype(bool)).sum())
    h["frames"] = h["tp"] + h["fp"] + h["tn"] + h["fn"] + h["frames_without_gt"]
    h["missed"] = [f"{s}@{(a - t0) * 1e-6:.1f}s" for s, a, t0 in _missed(res)]
    h["action_by_preset"] = action_by_preset(res.frames)
    h["recall_rgb_view"] = math.nan
    if label_source == "groundtruth":
        # the depth-gt camera is not the RGB camera (M3ED: the event camera, beside it): how much of the
        # recall is lost to ground-truth points that the RGB image does not show
        ec_rgb = replace(ec, labels={**ec.labels, "rgb_fov_only": True})
        h["recall_rgb_view"] = evaluate.main(ec_rgb, runs).headline()["recall"]
    return h


def scene_preset(run_or_scene: str) -> str:
    """The scene preset of a run or scene folder name (``wall-approach_s2_594229`` → ``wall-approach``)."""
    return Path(run_or_scene).name.rsplit("_", 2)[0]


def action_by_preset(frames: pd.DataFrame) -> dict[str, tuple[int, int]]:
    """(TP frames, correct primitives among them) per scene preset (``evaluate.action_counts``)."""
    out: dict[str, tuple[int, int]] = {}
    for run, fr in frames.groupby("run"):
        c = evaluate.action_counts(fr)
        tp, ok = out.get(scene_preset(run), (0, 0))
        out[scene_preset(run)] = (tp + c["tp"], ok + c["correct"])
    return out


def _missed(res: evaluate.EvalResult):
    first = res.frames.groupby("sequence")["ts_us"].min()
    ob = res.obstacles[~res.obstacles["detected"].astype(bool)]
    return [(r["sequence"], int(r["start_ts_us"]), int(first[r["sequence"]])) for _, r in ob.iterrows()]


def _mean_spread(values: list[float]) -> tuple[float, float, float, float]:
    """mean, std (population), min, max of the finite values (NaN when there are none)."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    if not len(v):
        return (math.nan,) * 4
    return float(v.mean()), float(v.std()), float(v.min()), float(v.max())


def _fmt(values: list[float]) -> str:
    m, _, lo, hi = _mean_spread(values)
    if not math.isfinite(m):
        return "n/a"
    return f"{m:.2f}" if len(values) == 1 or lo == hi else f"{m:.2f} ({lo:.2f}–{hi:.2f})"


def targets(depth: str, per_seed: list[dict]) -> list[tuple[str, bool]]:
    """The issue's targets for one configuration, depth and label set, on the means over seeds."""
    mean = {k: _mean_spread([h[k] for h in per_seed])[0] for k in RATES}
    tot = {k: sum(h[k] for h in per_seed) for k in COUNTS}
    if depth == "sensor":
        return [("precision >= 0.90", mean["precision"] >= 0.90), ("recall >= 0.90", mean["recall"] >= 0.90)]
    return [
        ("recall >= 0.70 at precision >= 0.70", mean["recall"] >= 0.70 and mean["precision"] >= 0.70),
        ("action success >= 0.90", mean["action_success"] >= 0.90),
        (f"every obstacle detected ({tot['obstacles_detected']} of {tot['obstacles']})",
         tot["obstacles_detected"] == tot["obstacles"]),
        (f"every moving obstacle detected ({tot['moving_obstacles_detected']} of {tot['moving_obstacles']})",
         tot["moving_obstacles_detected"] == tot["moving_obstacles"]),
    ]  # fmt: skip


# ---------------------------------------------------------------------------------------- main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--quick", action="store_true", help="the CI-sized eval-quick set (<= 4 s, 256x160)")
    ap.add_argument("--presets", nargs="+", default=None, help="only these presets of the scene set")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--work", default=None, help="work folder, kept (default: a temporary folder, removed); "
                    "a reused one keeps scenes, caches and the finished runs of the same settings and code")
    ap.add_argument("--configs", nargs="+", default=DEFAULT_CONFIGS, help=f"of {sorted(VARIANTS)}")
    ap.add_argument("--depth", nargs="+", default=DEFAULT_DEPTHS, help="depth back-ends (synthetic runs)")
    ap.add_argument("--tum", nargs="*", default=DEFAULT_TUM, help="variants run on TUM (none: skip)")
    ap.add_argument("--name", default="bench_accuracy",
                    help="result file name (<name>.json; bench_accuracy_long: the full-length scenes)")
    add_out_argument(ap)
    args = ap.parse_args()
    for name in [*args.configs, *args.tum]:
        variant_config(name, "sensor", Path("."))  # unknown names fail before any work
    if args.work is None:  # a temporary work folder is removed at the end
        with tempfile.TemporaryDirectory(prefix="ttclab_bench_accuracy_") as tmp:
            return run_all(args, Path(tmp))
    return run_all(args, Path(args.work))


def run_all(args: argparse.Namespace, work: Path) -> None:
    """Everything of ``main`` in the work folder ``work``."""
    scene_set = "eval-quick" if args.quick else "eval"
    t0 = time.perf_counter()
    by_seed: dict[int, list[Path]] = {}
    presets: list[str] = []
    for seed in args.seeds:
        specs = experiments.scene_specs(scene_set, seeds=(seed,))
        if args.presets:
            specs = [s for s in specs if s[0] in args.presets]
            if not specs:
                raise SystemExit(f"bench_accuracy: none of {args.presets} is in scene set {scene_set!r}")
        presets = [s[0] for s in specs]
        by_seed[seed] = experiments.synthesize_scenes(specs, work / "scenes", jobs=args.jobs)
    scenes = {p.name: p for folders in by_seed.values() for p in folders}
    print(f"scene set {scene_set}: {len(scenes)} scenes ({', '.join(presets)}; seeds {args.seeds}), "
          f"generated in {time.perf_counter() - t0:.0f} s; the tuning scene forest seed 0 is not evaluated")
    result_rows, report = [], []
    for name in args.configs:
        for depth in args.depth:
            conf = variant_config(name, depth, work)
            t = time.perf_counter()
            runs = {
                seed: experiments.run_many(conf, folders, work / "runs" / f"{name}_{depth}", jobs=args.jobs,
                                           names=[s.name for s in folders], overwrite=True)
                for seed, folders in by_seed.items()
            }  # fmt: skip
            seconds = time.perf_counter() - t
            for labels, source in LABEL_SETS.items():
                per_seed = [score(runs[s], scenes, source, work) for s in args.seeds]
                row = _result_row(name, depth, labels, scene_set, presets, args.seeds, per_seed, seconds)
                result_rows.append(row)
                report.append((name, depth, labels, per_seed))
    _print_synthetic(report)
    result_rows += tum_rows(args.tum, work)
    write_results(
        args.name, result_rows, repeats=len(args.seeds), out_dir=args.out,
        meta={"note": "one sample per seed (deterministic: seeded scenes and depth noise); TUM rows: one run",
              "scene_set": scene_set, "seeds": list(args.seeds), "jobs": args.jobs},
    )  # fmt: skip


def _result_row(name, depth, labels, scene_set, presets, seeds, per_seed, seconds) -> dict:
    row = {
        "data": "synthetic", "config": name, "description": VARIANTS[name][2], "depth": depth,
        "labels": labels, "scene_set": scene_set, "scenes": ", ".join(presets),
        "seeds": " ".join(map(str, seeds)), "n_scenes": len(presets) * len(seeds),
        "frames": int(sum(h["frames"] for h in per_seed)), "quick": scene_set == "eval-quick",
    }  # fmt: skip
    for k in RATES:
        m, sd, _, _ = _mean_spread([h[k] for h in per_seed])
        row[f"{k}_mean"], row[f"{k}_std"] = (None if math.isnan(m) else m), (None if math.isnan(sd) else sd)
    for k in COUNTS:
        row[f"{k}_total"] = int(sum(h[k] for h in per_seed))
    for k in RATES + COUNTS:
        row[k] = [h[k] for h in per_seed]
    for preset in presets:  # totals over seeds: where the wrong primitives are
        counts = [h["action_by_preset"].get(preset, (0, 0)) for h in per_seed]
        row[f"action_tp__{preset}"] = int(sum(c[0] for c in counts))
        row[f"action_correct__{preset}"] = int(sum(c[1] for c in counts))
    row["run_seconds"] = [seconds]
    row["targets"] = "; ".join(f"{t}: {'PASS' if ok else 'FAIL'}" for t, ok in targets(depth, per_seed))
    return row


def _print_synthetic(report) -> None:
    print("\n== synthetic evaluation scenes: mean over seeds (min–max)")
    head = f"{'configuration':22s} {'depth':20s} {'labels':13s} {'precision':17s} {'recall':17s} " \
           f"{'action':17s} {'recall RGB view':17s} {'obstacles':10s} {'moving':8s}"  # fmt: skip
    print(head)
    for name, depth, labels, per_seed in report:
        tot = {k: sum(h[k] for h in per_seed) for k in COUNTS}
        print(f"{name:22s} {depth:20s} {labels:13s} " + " ".join(f"{_fmt([h[k] for h in per_seed]):17s}"
              for k in RATES) + f" {tot['obstacles_detected']:>3d} of {tot['obstacles']:<3d} "
              f"{tot['moving_obstacles_detected']:>2d} of {tot['moving_obstacles']}")  # fmt: skip
    print("\n== targets (issue 9; set for `default`)")
    for name, depth, labels, per_seed in report:
        res = targets(depth, per_seed)
        verdict = "; ".join(f"{t}: {'PASS' if ok else 'FAIL'}" for t, ok in res)
        print(f"{name}, {depth} depth, {labels} labels: {verdict}")
        missed = sorted({m for h in per_seed for m in h["missed"]})
        if missed:
            print(f"    missed obstacles: {', '.join(missed)}")


# ----------------------------------------------------------------------------------------- TUM
def tum_frame_ttc_agreement(run: Path, seq, tolerance: float = TUM_TTC_TOLERANCE) -> dict:
    """On a TUM run: how often the frame TTC is within ``tolerance`` of the mocap truth frame TTC.

    Truth: the 5th-percentile pixel TTC of Kinect depth + mocap ego-motion (static world, ground rule off:
    ``ttclab.labels`` with ``frame_quantile``). A frame counts when the run has an estimate (``min_ttc_s``
    not NaN) and the frame has ground truth; it agrees when ``|pred − truth| ≤ tolerance · truth`` (an
    infinite prediction or truth never agrees unless both are infinite).

    Returns:
        dict with frames, frames_with_estimate, within (count) and fraction_within (NaN without frames).
    """
    base = ttc_labels.LabelConfig()
    lconf = replace(base, frame_quantile=TUM_TRUTH_QUANTILE, ground=replace(base.ground, enabled=False))
    lab = ttc_labels.main(lconf, seq, progress=False)
    pred = pd.read_csv(run / "frames.csv", usecols=["ts_us", "min_ttc_s", "alarm"])
    m = lab.merge(pred, on="ts_us", how="inner", suffixes=("_gt", ""))
    est = m["min_ttc_s"].notna() & m["has_gt"].astype(bool)
    p, g = m.loc[est, "min_ttc_s"].to_numpy(float), m.loc[est, "min_ttc_s_gt"].to_numpy(float)
    both_inf = np.isinf(p) & np.isinf(g)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = both_inf | (np.isfinite(p) & np.isfinite(g) & (np.abs(p - g) <= tolerance * g))
    n = int(est.sum())
    return {"frames": len(m), "frames_with_estimate": n, "within": int(ok.sum()),
            "fraction_within": float(ok.mean()) if n else math.nan}  # fmt: skip


def tum_rows(variants: list[str], work: Path) -> list[dict]:
    """Run each variant on the TUM clips (Kinect depth, ground rule off); print and return result rows."""
    rows = []
    for name in variants:
        conf = variant_config(name, "sensor", work).replace(**{"ground.enabled": False})
        for data, clip in TUM_CLIPS.items():
            path = clip_path(clip)
            run = pipeline.main(conf, path, work / "runs" / f"{data}_{name}_sensor", overwrite=True)
            frames = pd.read_csv(run / "frames.csv", usecols=["alarm", "min_ttc_s"])
            alarms = int(frames["alarm"].fillna(0).astype(int).sum())
            row = {"data": data, "config": name, "description": VARIANTS[name][2], "depth": "sensor",
                   "labels": "Kinect depth + mocap", "clip": clip, "frames": len(frames),
                   "alarms": [alarms]}  # fmt: skip
            line = f"{data} ({clip}, {len(frames)} frames), {name} + Kinect depth: {alarms} alarms " \
                   f"(target 0: {'PASS' if alarms == 0 else 'FAIL'})"  # fmt: skip
            if data == "tum_fr1_xyz":
                with open_sequence(path) as seq:
                    agree = tum_frame_ttc_agreement(run, seq)
                    err = ttc_labels.keypoint_ttc_errors(run, seq)
                med = float(err["rel_error"].median()) if len(err) else math.nan
                fr = agree["fraction_within"]
                row.update({
                    "frames_with_estimate": agree["frames_with_estimate"],
                    "frame_ttc_within_25pct": [fr], "keypoint_ttcs": [len(err)], "median_rel_error": [med],
                    "median_ttc_s": [float(err["ttc_s"].median()) if len(err) else math.nan],
                    "median_ttc_gt_s": [float(err["ttc_gt_s"].median()) if len(err) else math.nan],
                })  # fmt: skip
                line += (
                    f"; frame TTC within 25 % of the mocap truth (5th-percentile pixel TTC) on "
                    f"{agree['within']} of {agree['frames_with_estimate']} frames with an estimate "
                    f"({100 * fr:.0f} %, target >= 80 %: {'PASS' if fr >= 0.8 else 'FAIL'}); keypoint TTC "
                    f"median relative error {100 * med:.1f} % ({len(err)} keypoints)"
                )
            row["targets"] = line.split(": ", 1)[1]
            print(line)
            rows.append(row)
    return rows


if __name__ == "__main__":
    main()
