# The paper's choices as its text describes them (DESIGN.md §1):
# `python -m ttclab run SEQ --out DIR --config configs/paper.yaml`
# Starts from PipelineConfig.preset("paper"); the keys below restate its main choices.
preset: paper
name: paper
frontend: orb                      # the paper used SuperPoint+SuperGlue: set `superpoint-superglue` when you have the weights
depth: simulated-monocular         # the paper used UniDepth: `unidepth` or a precomputed `cache`
features:
  match_lags: [1]                  # consecutive frames only
match_filter: false
sba_fallback: false
tracking:
  window: 5                        # tracked for all of the last five frames
  min_observations: null
  depth_cap_m: 20.0
  jump_m: 2.0
  max_lag: 1
sba:
  weights: uniform
  robust_max_rounds: 0             # XM as is: no robust rejection
  scale_prior_lambda: 0.0
decision:
  lifting: static-landmark         # velocity of the post-BA keypoints (landmarks)
  frame: camera                    # TTC = d / max(-v, 0) with d, v in each camera's own axes
  geometry:
    cpa_max_m: 3.0
    alarm_ttc_s: 1.0
ground:
  enabled: false                   # no traversable-ground rule
