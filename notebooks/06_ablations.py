# ---
# jupyter:
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 06 — Ablations: what each choice of the pipeline is worth
#
# One parameter at a time, starting from the `default` configuration (`ttclab.experiments.sweep`: one
# pipeline run per value on the evaluation scenes, scored with `ttclab.evaluate`): window length (asked
# first: the paper's main recall lever), CPA threshold, depth cap, jump threshold, depth back-end and
# simulated-monocular noise level, keypoint front-end, per-observation vs static-landmark lifting (and the
# hybrid of both), SBA on/off, the confident alarm of the k-th-smallest rule (k, closing-speed lower bound),
# and one row per estimator of the `default`: spatially distributed keypoints, LK continuation and young
# tracks at close range, optical expansion, per-track Kalman filter vs window line, the obstacle rule vs the
# k-th-smallest point TTC, dense static-world depth (and the moving-body test that takes a walking body out of
# it), edge-aware depth sampling and the ego-motion check.
# Precision, recall and action success per value, as plots and one table.
# The default settings are small so the notebook runs in CI (< 5 min; the sweeps share the runs of identical configurations); `full=True` runs the real study.

# %% tags=["parameters"]
full: bool = False  # True: the real study (every preset, seeds 1 and 2, full ranges); False: a CI-sized run
work_dir: str = ""  # scenes, caches and runs (give a folder to reuse finished runs); empty: a temporary folder
depth: str = "simulated-monocular"  # depth back-end of the base configuration
windows: list = [3, 5]  # sliding-window lengths in frames (full: 3 to 10)
cpa_values: list = []  # CPA thresholds in m, e.g. [1.0, 2.0, 3.0, 4.0]; empty: no sweep
depth_caps: list = []  # depth caps in m, e.g. [5.0, 10.0, 20.0]; empty: no sweep
jump_values: list = []  # track jump thresholds in m, e.g. [0.5, 1.0, 2.0, 4.0]; empty: no sweep
depth_backends: list = []  # depth back-ends, e.g. ["sensor", "simulated-monocular", "stereo-sgbm"]; empty: no sweep
noise_levels: list = []  # simulated-monocular noise levels, e.g. [0.0, 0.5, 1.0, 2.0]; empty: no sweep
frontends: list = []  # keypoint front-ends, e.g. ["orb", "sift", "xfeat-lighterglue"]; empty: no sweep
liftings: list = []  # e.g. ["per-observation", "static-landmark"] (with the base's hybrid_lifting, see hybrid)
hybrid: list = [False, True]  # hybrid lifting off / on
sba_on_off: list = [True, False]  # scaled bundle adjustment on / off
min_supports: list = []  # kth rule: frame TTC as the k-th smallest track TTC, e.g. [1, 2, 3, 5]; empty: no sweep
confidence_ks: list = []  # kth rule: closing-speed lower bound k·SE(v_z), e.g. [0.0, 1.0, 2.0, 3.0]
alarm_rules: list = ["kth", "obstacle"]  # frame rule: k-th smallest point TTC vs obstacles with P(TTC < 1 s)
distributions: list = []  # keypoint selection, e.g. ["none", "grid", "anms"]; empty: no sweep
orb_edge_thresholds: list = []  # ORB's keypoint-free border in px, e.g. [31, 19] (OpenCV's, the default's); empty: no sweep
lk_continuation: list = []  # LK continuation under scale change, e.g. [False, True]; empty: no sweep
min_ages: list = []  # frames a track needs (and observations of the window), e.g. [3, 5]; empty: no sweep
expansion: list = []  # optical-expansion cue, e.g. [False, True]; empty: no sweep
velocity_estimators: list = []  # e.g. ["window", "filter"] (per-track Kalman); empty: no sweep
dense_depth: list = []  # dense static-world depth candidates, e.g. [False, True]; empty: no sweep
depth_samples: list = []  # e.g. ["nearest", "edge-aware"]; empty: no sweep
egomotion_checks: list = []  # ego-motion rotation check, e.g. [False, True]; empty: no sweep
translation_refinements: list = []  # SBA poses re-estimated from bearings, e.g. [False, True]; empty: no sweep
pose_refinements: list = []  # what the bearings refine, e.g. ["centres", "poses", "anchored"]; empty: no sweep
wide_primitives: list = []  # primitive of a face across the path, e.g. ["front-mean", "nearer-side"]; empty: no sweep
movers: list = []  # drop a rigid mover that carries the SBA (accurate depth only), e.g. [False, True]; empty: no sweep
moving_ks: list = []  # moving bodies out of the depth grid: test threshold in σ, e.g. [None, 3.0] (None: off); empty: no sweep
ego_acceleration_ks: list = []  # camera acceleration removed where > k σ, e.g. [None, 4.0] (None: the line); empty: no sweep
depth_time_models: list = []  # sensor depth of moving objects moved to the frame times, e.g. [False, True]; empty: no sweep
memories: list = []  # an alarmed obstacle kept for 0.12 s once it leaves the image, e.g. [False, True]; empty: no sweep
mover_path_rms: list = []  # the mover test's path check (m RMS; None: off), e.g. [None, 0.05]; empty: no sweep
frames: int = 0  # frames per scene; 0: all (the wall reaches TTC < 1 s only after ~4 s)
jobs: int = 2  # parallel processes for scene synthesis and runs
fig_dir: str = ""  # figure folder; empty: $TTCLAB_FIGURES_DIR, else the repository's figures/

# %%
import shutil

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

from ttclab import evaluate, experiments, report
from ttclab.config import PipelineConfig
from ttclab.notebook_setup import figures_dir, work_folder


FIG_DIR = figures_dir(fig_dir)

work = work_folder(work_dir, prefix="ttclab_nb06_")  # a temporary folder is removed at the end
if full:
    windows = windows if len(windows) > 3 else list(range(3, 11))
    cpa_values = cpa_values or [1.0, 2.0, 3.0, 4.0]
    depth_caps = depth_caps or [5.0, 10.0, 20.0, 40.0]
    jump_values = jump_values or [0.5, 1.0, 2.0, 4.0]
    depth_backends = depth_backends or ["sensor", "simulated-monocular", "stereo-sgbm"]
    noise_levels = noise_levels or [0.0, 0.25, 0.5, 1.0, 2.0]
    frontends = frontends or ["orb", "sift", "xfeat-lighterglue"]
    liftings = liftings or ["per-observation", "static-landmark"]
    min_supports = min_supports or [1, 2, 3, 5]
    confidence_ks = confidence_ks or [0.0, 1.0, 2.0, 3.0]
    expansion = expansion or [False, True]
    distributions = distributions or ["none", "grid", "anms"]
    orb_edge_thresholds = orb_edge_thresholds or [31, 19]
    lk_continuation = lk_continuation or [False, True]
    min_ages = min_ages or [3, 5]
    velocity_estimators = velocity_estimators or ["window", "filter"]
    dense_depth = dense_depth or [False, True]
    depth_samples = depth_samples or ["nearest", "edge-aware"]
    egomotion_checks = egomotion_checks or [False, True]
    translation_refinements = translation_refinements or [False, True]
    pose_refinements = pose_refinements or ["centres", "poses", "anchored"]
    movers = movers or [False, True]
    moving_ks = moving_ks or [None, 3.0]
    ego_acceleration_ks = ego_acceleration_ks or [None, 4.0]
    depth_time_models = depth_time_models or [False, True]
    memories = memories or [False, True]
    mover_path_rms = mover_path_rms or [None, 0.05]
    wide_primitives = wide_primitives or ["front-mean", "nearer-side"]
    frames = 0
    specs = experiments.scene_specs("eval", seeds=(1, 2))  # scene sets: ttclab.experiments
else:
    specs = experiments.scene_specs("ci-wall")
scenes = experiments.synthesize_scenes(specs, work / "scenes", jobs=jobs)
base = PipelineConfig.preset("default", depth=depth, progress=False, cache_dir=str(work / "cache"))
ec = evaluate.EvalConfig(label_cache_dir=str(work / "labels"))
print("scenes:", [s.name for s in scenes])

# %%
# every sweep: (dotted parameter, values); a window w keeps the default's "w-1 of w frames" rule
POSE_REFINEMENTS = {"centres": (False, "sba"), "poses": (True, "sba"), "anchored": (True, "current")}
sweeps = [
    ("tracking.window+tracking.min_observations", [(w, max(2, w - 1)) for w in windows]),
    ("decision.geometry.cpa_max_m", cpa_values),
    ("tracking.depth_cap_m+decision.geometry.depth_cap_m", [(d, d) for d in depth_caps]),
    ("tracking.jump_m", jump_values),
    ("depth", depth_backends),
    ("depth_conf.simulated.level", noise_levels),
    ("frontend", frontends),
    ("decision.lifting", liftings),
    ("hybrid_lifting", hybrid),
    ("decision.use_sba", sba_on_off),
    # the k-th-smallest rule's own knobs (the default uses the obstacle rule: these rows switch it back)
    ("decision.alarm_rule+decision.min_support", [("kth", k) for k in min_supports]),
    ("decision.alarm_rule+decision.velocity_confidence_k", [("kth", k) for k in confidence_ks]),
    # issue-9 estimators, one row per part
    ("features.distribution", distributions),  # keypoints where the obstacles are ...
    ("features.orb_edge_threshold", orb_edge_thresholds),  # ... up to the image border, where they leave the view
    ("features.lk_continuation", lk_continuation),  # tracks that survive close range ...
    ("tracking.min_age+tracking.min_observations", [(a, a) for a in min_ages]),  # ... with the samples they have
    ("decision.use_expansion", expansion),  # optical expansion
    ("decision.velocity_estimator", velocity_estimators),  # whole-life Kalman filter vs window line
    ("decision.ego_acceleration_k", ego_acceleration_ks),  # ... and the velocity of now while speeding up / braking
    ("decision.depth_time_model", depth_time_models),  # ... and of movers whose 10 Hz sensor depth is older
    ("decision.alarm_rule", alarm_rules),  # obstacles, not points
    ("decision.memory.enabled", memories),  # ... that stay obstacles for a moment once they leave the view
    ("decision.dense_depth", dense_depth),  # static-world TTC of every depth-grid pixel
    ("depth_sample", depth_samples),  # real rotation: depth edges ...
    ("egomotion_check", egomotion_checks),  # ... and the ego-motion sanity check
    ("translation_refinement", translation_refinements),  # camera poses from bearings, not per-frame depth
    # ... centres only (the SBA's rotations), rotations too, and anchored on the current frame's points
    ("reprojection.rotation+reprojection.anchor", [POSE_REFINEMENTS[p] for p in pose_refinements]),
    ("movers.enabled", movers),  # moving obstacles that carry most tracks: the SBA without them ...
    ("movers.max_rest_path_rms_m", mover_path_rms),  # ... unless the rest cannot fix the camera's path
    ("decision.obstacles.moving_k", moving_ks),  # ... and bodies whose own motion the depth grid hides
    ("decision.obstacles.wide_primitive", wide_primitives),  # the side of a wall approached head-on
]
tables = []
for param, values in sweeps:
    if not values:
        continue
    tables.append(experiments.sweep(base, param, values, scenes, work / "sweeps", ec, jobs=jobs, frames=frames or None))
results = pd.concat(tables, ignore_index=True)
cols = ["param", "value", "precision", "recall", "action_success", "tp", "fp", "fn", "obstacles_detected",
        "obstacles", "fn_no_estimate", "fn_wrong_estimate", "ms_per_frame"]
results[cols]

# %% [markdown]
# ## Precision / recall / action success vs each parameter

# %%
params = list(results["param"].unique())
ncol = 3
nrow = (len(params) + ncol - 1) // ncol
fig, axes = plt.subplots(nrow, ncol, figsize=(5 * ncol, 3.3 * nrow), squeeze=False)
for ax, param in zip(axes.ravel(), params):
    report.plot_sweep(results[results["param"] == param], ax, title=param.split("+")[0])
for ax in axes.ravel()[len(params):]:
    ax.set_axis_off()
fig.tight_layout()
fig.savefig(FIG_DIR / "06_ablations.png", dpi=110)

# %% [markdown]
# ## The table (also written as CSV / Markdown next to the runs)

# %%
results[cols].to_csv(work / "ablations.csv", index=False)
print(evaluate.format_markdown(results[cols].set_index("param")))

# %%
if not work_dir:  # remove this notebook's temporary folder
    shutil.rmtree(work, ignore_errors=True)
