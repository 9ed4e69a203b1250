# ttclab's improved configuration — THE definition of the `default` preset (PipelineConfig.preset("default")).
# Keys override the PipelineConfig dataclass defaults; run with `ttclab run SEQ --out DIR --preset default`
# or copy this file, edit it and pass `--config FILE`. Every run writes its complete configuration to
# DIR/config.yaml, which loads back with PipelineConfig.load.
name: default
frontend: orb                      # ORB + ratio/cross-check matching; xfeat-lighterglue / aliked-lightglue are learned options
depth: simulated-monocular         # UniDepth-class error model on the sensor depth; use `unidepth`/`cache` on real M3ED
features:
  match_lags: [1, 2]               # also match frame n-2: bridges one-frame dropouts
  lk_continuation: true            # tracks survive close range: predicted position + scale, pyramidal LK
  orb_edge_threshold: 19           # ORB keypoints up to 19 px from the border (OpenCV's 31 drops the image
                                   # edges, where passing obstacles leave the view)
match_filter: true                 # motion-smoothness filter against descriptor mismatches
hybrid_lifting: true               # BA inliers: static-landmark trajectory (SBA ego-motion); BA outliers (movers): per-observation
sba_fallback: true                 # too few tracks for the SBA: decide on the raw lifted points
depth_sample: edge-aware           # no depth for a keypoint on a depth discontinuity (the TUM false alarms' cause)
egomotion_check: true              # BA rotation vs the matches' homography rotation: a broken frame is "no estimate"
egomotion:
  max_disagreement_deg: 6.0
translation_refinement: true       # SBA camera poses re-estimated from the bearings (ttclab.reprojection)
reprojection:
  rotation: true                   # rotations too: far points' bearings fix them, noisy 3D-3D depth does not
  anchor: current                  # resected against the current frame's lifted points, not the BA's poses
movers:
  enabled: true                    # a rigid mover that carries the SBA is dropped from it (ttclab.movers);
                                   # only with depth of <= 5 % relative error (sensor, TUM's Kinect)
accurate_depth_scale_prior_lambda: 1.0e4  # depth of <= 5 % relative error (sensor, Kinect, stereo) has no
                                   # per-frame scale error: the SBA's scales are held at 1 (sba's 1.0 is for
                                   # monocular networks, whose per-frame scale jitters)
tracking:
  window: 5
  depth_cap_m: 20.0
  jump_m: 2.0
  max_lag: 2
  min_observations: 3              # 3 of the last 5 frames ...
  min_age: 3                       # ... and 3 frames old: young tracks of a near obstacle enter the decision
sba: &sba
  weights: inverse_depth_sq        # depth-relative weights (monocular depth error grows with depth)
  robust_max_rounds: 3             # robust BA: reject moving points and bad depth
  scale_prior_lambda: 1.0          # metric depth: keep per-frame scales near 1
decision:
  lifting: per-observation         # each observation's own lifted point, de-rotated and scaled by the SBA
  frame: current                   # rotation-compensated relative motion
  use_sba: true
  # obstacles, not points (ttclab.obstacles): tracks grouped into obstacles, the alarm from P(TTC < 1 s);
  # chosen on the tuning scene (forest seed 0) and ttclab's own scenes with seed 1 (seeds 2, 3 held out)
  alarm_rule: obstacle
  use_expansion: true              # fuse the depth-independent optical-expansion TTC cue (ttclab.expansion)
  dense_depth: true                # every pixel of a coarse depth grid is a static-world candidate
  dense_max_rel_error: 0.3         # ... when the ego closing speed is known to 30 % (and 0.1 m/s)
  velocity_estimator: window       # least-squares line over the window ("filter": per-track Kalman, an ablation)
  ego_acceleration_k: 4.0          # the camera's acceleration (quadratic fit of the SBA centres, kept where > 4 sigma)
                                   # is removed before the line fit: velocities of now, not of the window's middle
  depth_time_model: true           # a 10 Hz depth frame moved to the RGB time shows what moves on its own where it was
                                   # then: such samples are moved to the frame times (ttclab.depth_sync)
  memory:                          # an alarmed obstacle that leaves the image (passed at close range) keeps the alarm
    enabled: false                 # for up to 0.12 s (ttclab.obstacle_memory): off, it trades precision for recall
    max_age_s: 0.12                # 1:1 (eval-quick seeds 2 3, sensor: P 0.95 -> 0.88, R 0.86 -> 0.90; "default-memory")
  obstacles:
    alarm_probability: 0.5         # alarm when P(TTC < 1 s) of the most threatening obstacle exceeds this;
                                   # the highest F1 on the tuning scenes at >= 0.5 (benchmarks/bench_alarm_probability.py)
    depth_rel_sigma: null          # the depth back-end's error model (ttclab.depth.relative_error): 0.1 for a
                                   # monocular network (simulated-monocular level 1), 0.02 for sensor depth
    min_tracks: 3                  # an obstacle is at least 3 tracks / depth points
    moving_k: 3.0                  # a body whose tracks' own motion and expansion both contradict its depth-grid
    moving_cue_k: 2.0              # points (static world) loses them: fused > 3 sigma, each cue > 2 sigma
    wide_primitive: front-mean     # a face across the path too: away from its front's mean CPA ("nearer-side":
                                   # an ablation whose gain on the tuning seeds did not hold on held-out ones)
  min_support: 1                   # (kth rule only: frame TTC = k-th smallest track TTC)
  velocity_confidence_k: 0.0       # (kth rule only: closing speed's k-sigma lower bound)
  sba: *sba                        # the decision's own copy of the solver settings (used when it runs the BA itself)
  geometry:
    cpa_max_m: 3.0
    alarm_ttc_s: 1.0
ground:
  enabled: true                    # traversable-ground rule, plane fitted to the predicted depth
  source: fit
  height_tolerance_m: 0.15

# ground-truth labels of this preset (ttclab.labels.LabelConfig.preset("default"))
labels:
  velocity: static-world           # relative velocity of every depth-gt point from the ground-truth ego-motion
  ground:
    enabled: true                  # the same traversable-ground rule as the prediction
    source: auto
