# ttclab's improved configuration (DESIGN.md §1): `python -m ttclab run SEQ --out DIR --config configs/default.yaml`
# Starts from PipelineConfig.preset("default"); the keys below restate its main choices (every run also
# writes its complete configuration to DIR/config.yaml, which loads back with PipelineConfig.load).
preset: default
name: default
frontend: orb                      # ORB + ratio/cross-check matching; xfeat-lighterglue / aliked-lightglue are learned options
depth: simulated-monocular         # UniDepth-class error model on the sensor depth; use `unidepth`/`cache` on real M3ED
features:
  match_lags: [1, 2]               # also match frame n-2: bridges one-frame dropouts
match_filter: true                 # motion-smoothness filter against descriptor mismatches
hybrid_lifting: true               # BA inliers: static-landmark trajectory (SBA ego-motion); BA outliers (movers): per-observation
sba_fallback: true                 # too few tracks for the SBA: decide on the raw lifted points
tracking:
  window: 5
  depth_cap_m: 20.0
  jump_m: 2.0
  max_lag: 2
  min_observations: 4              # 4 of the last 5 frames (one dropout tolerated)
sba:
  scale_prior_lambda: 1.0          # metric depth: keep per-frame scales near 1
decision:
  lifting: per-observation         # each observation's own lifted point, de-rotated and scaled by the SBA
  frame: current                   # rotation-compensated relative motion
  min_support: 2                   # frame TTC = 2nd-smallest track TTC (the minimum of many noisy TTCs is biased low)
  velocity_confidence_k: 2.0       # TTC from the closing speed's 2-sigma lower bound (LS slope standard error)
  geometry:
    cpa_max_m: 3.0
    alarm_ttc_s: 1.0
ground:
  enabled: true                    # traversable-ground rule, plane fitted to the predicted depth
  source: fit
  height_tolerance_m: 0.15
