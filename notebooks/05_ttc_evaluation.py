# ---
# jupyter:
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 05 — TTC evaluation: the paper's Tables I–III, timelines, keypoints, failure analysis
#
# The whole pipeline (`ttclab.pipeline`: front-end → depth → tracks → scaled BA → TTC → decision) runs on
# synthetic scenes in the M3ED layout — one **tuning** scene (not evaluated, as the paper tunes on
# `spot_forest_easy_1` only) and **evaluation** scenes of several presets and seeds — in the two named
# configurations, `default` (ttclab) and `paper` (the paper as described). `ttclab.evaluate` scores them
# against the ground-truth labels (`ttclab.labels`: depth-gt + poses, static world, ground rule) with
# the paper's three tables, the per-obstacle count and the failure split the paper discusses (missed
# frames without any estimate vs with a wrong one). The real TUM fr1/xyz clip gives a per-keypoint check
# of the TTC against Kinect depth + mocap. Everything computed here comes from `ttclab` functions.
# A sequence of your own (`sequence_path`, an M3ED prefix, a TUM folder or a synthetic scene) and real
# M3ED sequences (`m3ed_paths`) are run and evaluated beside the synthetic evaluation scenes.

# %% tags=["parameters"]
sequence_path: str = ""  # a sequence (M3ED prefix, TUM folder, synthetic scene) evaluated too; empty: none
full: bool = False  # True: every preset with seeds 1 and 2 at full length (minutes per scene on 2 cores)
work_dir: str = ""  # scenes, caches and runs (reused when given); empty: a temporary folder, removed at the end
depth: str = "simulated-monocular"  # the depth back-end of both configurations (sensor is the oracle)
frontend: str = "orb"  # keypoint front-end of both configurations
tum_path: str = ""  # TUM folder of the per-keypoint check; empty: the shipped real clip; "skip": no TUM part
m3ed_paths: list = []  # real M3ED sequence prefixes (with _data/_depth_gt/_pose_gt.h5) evaluated too
jobs: int = 2  # parallel processes for scene synthesis and runs
fig_dir: str = ""  # figure folder; empty: $TTCLAB_FIGURES_DIR, else the repository's figures/

# %%
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd
from IPython.display import Markdown, display

from ttclab import evaluate, experiments, labels, pipeline, report
from ttclab.runs import load_keypoints
from ttclab.config import PipelineConfig
from ttclab.data import open_sequence
from ttclab.notebook_setup import existing_path, figures_dir, real_clip, work_folder


extra_sequences = [str(existing_path("sequence_path", sequence_path))] if sequence_path else []
extra_sequences += [str(existing_path("m3ed_paths", p)) for p in m3ed_paths]
# "skip": no TUM part; a folder; "": the shipped clip (skipped, with the reason, where it is not available)
tum = real_clip("TUM", "tum_path", tum_path)


FIG_DIR = figures_dir(fig_dir)

work = work_folder(work_dir, prefix="ttclab_nb05_")  # a temporary folder is removed at the end
# scene sets are defined once, in ttclab.experiments (the tuning scene is never evaluated)
if full:
    tuning_spec, eval_specs = experiments.scene_specs("tuning"), experiments.scene_specs("eval", seeds=(1, 2))
else:  # short scenes for CI (< 5 min): a 2 m/s wall approach and a crossing pedestrian
    tuning_spec, eval_specs = experiments.scene_specs("tuning-short"), experiments.scene_specs("ci")
scenes = experiments.synthesize_scenes(tuning_spec + eval_specs, work / "scenes", jobs=jobs)
tuning, evals = scenes[0], scenes[1:]
print("tuning:", tuning.name, "| evaluation:", [s.name for s in evals])

# %% [markdown]
# ## Run both configurations and evaluate
# Runs are resumable and cached (`work/cache`): rerunning the notebook only evaluates.

# %%
ec = evaluate.EvalConfig(label_cache_dir=str(work / "labels"))
results, runs = {}, {}
for name in ("default", "paper"):
    conf = PipelineConfig.preset(name, depth=depth, frontend=frontend, progress=False,
                                          cache_dir=str(work / "cache"))
    runs[name] = experiments.run_many(conf, list(evals) + extra_sequences, work / "runs" / name, jobs=jobs,
                                   overwrite=True)
    results[name] = evaluate.main(ec, runs[name], work / "eval" / name)
summary = pd.DataFrame({n: r.headline() for n, r in results.items()}).T
summary[["precision", "recall", "action_success", "tp", "fp", "tn", "fn", "obstacles", "obstacles_detected",
         "fn_no_estimate", "fn_wrong_estimate"]]

# %% [markdown]
# ## Table I — frames that need evasive action (TTC < 1 s), per sequence and in total

# %%
for name, res in results.items():
    display(Markdown(f"**{name}**\n\n" + evaluate.format_markdown(res.table1)))

# %% [markdown]
# ## Table II — confusion matrix (row percentages) and Table III — correct evasive actions

# %%
for name, res in results.items():
    display(Markdown(f"**{name}**\n\n" + evaluate.format_markdown(res.table2, index_name="")
                     + "\n" + evaluate.format_markdown(res.table3)))
    h = res.headline()
    print(f"{name}: obstacles detected {h['obstacles_detected']} of {h['obstacles']}")

# %% [markdown]
# ## Predicted vs ground-truth minimum TTC per frame
# Black: ground truth (labels), blue dots: the pipeline's frame minimum, red crosses: predicted alarms,
# shaded: ground-truth positive frames; values above 5 s (and ∞) are drawn at the top.

# %%
fig, axes = plt.subplots(len(evals), 2, figsize=(15, 3.0 * len(evals)), squeeze=False)
for col, name in enumerate(("default", "paper")):
    fr = results[name].frames
    for row, run in enumerate(runs[name][: len(evals)]):
        sub = fr[fr["run"] == str(Path(run).resolve())]
        report.plot_ttc_timeline(sub, axes[row, col], title=f"{Path(run).name} [{name}]")
fig.tight_layout()
fig.savefig(FIG_DIR / "05_ttc_timelines.png", dpi=110)

# %% [markdown]
# ## The alarm threshold
# `default` alarms when P(TTC < 1 s) of the most threatening obstacle exceeds
# `decision.obstacles.alarm_probability`. Every frame stores that probability (frames.csv `p_alarm`), so the
# same runs score every threshold (`evaluate.probability_sweep`). The preset's value was chosen on the
# tuning scenes by `benchmarks/bench_alarm_probability.py` (highest F1), not on these.

# %%
chosen = PipelineConfig.preset("default").decision.obstacles.alarm_probability
thresholds = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
sweep = evaluate.probability_sweep(ec, runs["default"][: len(evals)], thresholds)
fig, ax = plt.subplots(figsize=(6, 3.4))
report.plot_probability_sweep(sweep, ax, chosen=chosen, title=f"default, {depth} depth: evaluation scenes")
fig.tight_layout()
fig.savefig(FIG_DIR / "05_alarm_threshold.png", dpi=110)
sweep.round(3)

# %% [markdown]
# ## Keypoints coloured by status (the paper's figure)
# On the frame of the default run's first true positive (else its lowest predicted TTC): every keypoint with
# its `ttclab.tracking.Status` colour (`STATUS_COLOURS`).

# %%
run0 = Path(runs["default"][0])
fr0 = results["default"].frames
fr0 = fr0[fr0["run"] == str(run0.resolve())].reset_index(drop=True)
frames0 = pd.read_csv(run0 / "frames.csv")
tp = frames0.index[(fr0["gt_positive"] & fr0["pred_positive"]).to_numpy()]
i = int(tp[0]) if len(tp) else int(frames0["min_ttc_s"].fillna(float("inf")).idxmin())
seq0 = open_sequence(evals[0])
fig, ax = plt.subplots(figsize=(9, 5.6))
report.plot_keypoint_status(seq0.rgb(i), load_keypoints(run0, i), ax,
                            title=f"{seq0.name} frame {i}: predicted min TTC "
                                  f"{frames0['min_ttc_s'][i]:.2f} s, ground truth {fr0['gt_ttc_s'][i]:.2f} s")
fig.tight_layout()
fig.savefig(FIG_DIR / "05_keypoint_status.png", dpi=110)

# %% [markdown]
# ## Failure analysis, as the paper splits it
# Missed positive frames (FN) **without any estimate** (no track qualified for the BA / TTC: tracks too
# short, re-initialised by the 2 m jump rule, or too few for the SBA) vs **with a wrong estimate** (tracks
# were there, but nothing approached within the CPA limit or the minimum TTC was ≥ 1 s). False positives
# are counted beside them.

# %%
for name, res in results.items():
    display(Markdown(f"**{name}**\n\n" + evaluate.format_markdown(res.failures, index_name="Sequence")))
fig, axes = plt.subplots(1, 2, figsize=(13, 3.4))
for ax, (name, res) in zip(axes, results.items()):
    report.plot_failure_split(res.failures, ax, title=f"missed positives [{name}]")
fig.tight_layout()
fig.savefig(FIG_DIR / "05_failure_split.png", dpi=110)

# %% [markdown]
# ## Real data: per-keypoint TTC on TUM fr1/xyz vs Kinect depth + mocap
# The handheld camera moves towards a desk; with the dataset's own (Kinect) depth the check isolates the
# geometry (tracks, SBA, TTC). Ground truth per keypoint: its Kinect depth and the mocap ego-velocity
# (`labels.keypoint_ttc_errors`). Target: median relative error ≤ 15 %.

# %%
if tum is not None:
    variants = {"default (hybrid lifting)": {}, "per-observation only": {"hybrid_lifting": False},
                "static-landmark": {"decision.lifting": "static-landmark"}}
    for label, over in variants.items():
        conf = PipelineConfig.preset("default", depth="sensor", progress=False,
                                              cache_dir=str(work / "cache"))
        conf = conf.replace(**{"ground.enabled": False, **over})
        run = pipeline.main(conf, tum, work / "runs" / f"tum_{label.split()[0]}", overwrite=True)
        err = labels.keypoint_ttc_errors(run)
        print(f"TUM, {label}: {len(err)} keypoint TTCs, median relative error "
              f"{100 * err['rel_error'].median():.1f} %, median TTC {err['ttc_s'].median():.2f} s "
              f"(ground truth {err['ttc_gt_s'].median():.2f} s)")
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.scatter(err["ttc_gt_s"], err["ttc_s"], s=3, alpha=0.3)
    ax.plot([0, 6], [0, 6], "k--", lw=1)
    ax.set_xlim(0, 6)
    ax.set_ylim(0, 6)
    ax.set_xlabel("ground-truth TTC (s)")
    ax.set_ylabel("predicted TTC (s)")
    ax.set_title("TUM fr1/xyz, per keypoint (static-landmark lifting)")
    fig.tight_layout()
    fig.savefig(FIG_DIR / "05_tum_keypoint_ttc.png", dpi=110)

# %%
if not work_dir:  # remove this notebook's temporary folder
    shutil.rmtree(work, ignore_errors=True)
