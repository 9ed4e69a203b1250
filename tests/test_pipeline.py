"""End to end: CLI run → evaluate on a synthetic wall approach, resume, dask, configuration round trip."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ttclab import decision, evaluate, experiments, pipeline
from ttclab.__main__ import main as cli
from ttclab.config import PipelineConfig
from ttclab.features.matching import filter_matches_motion
from ttclab.provenance import source_digest
from ttclab.tracking import sample_depth

# A fast wall approach: 2 m/s from 8 m, stopping 0.5 m before the wall (~137 frames at 320x200).
WALL = {"speed_mps": 2.0, "duration_s": 5.5}


@pytest.fixture(scope="module")
def wall(make_scene):
    return make_scene("wall-approach", seed=0, **WALL)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("pipeline_cache")


def _exact_depth_conf(cache_dir) -> PipelineConfig:
    """Default preset with the scene's analytic depth (simulated-monocular at level 0 = the truth)."""
    return PipelineConfig.preset(
        "default", depth="simulated-monocular", progress=False, cache_dir=str(cache_dir)
    ).replace(**{"depth_conf.simulated.level": 0.0})


def _frames_wo_timing(run_dir):
    df = pd.read_csv(run_dir / "frames.csv")
    return df[[c for c in df.columns if not c.startswith("ms_")]]


# ---------------------------------------------------------------------------------------------- config


def test_presets_differ_where_documented():
    paper, default = PipelineConfig.preset("paper"), PipelineConfig.preset("default")
    assert paper.ground.enabled is False and default.ground.enabled is True
    assert paper.decision.lifting == "static-landmark" and default.decision.lifting == "per-observation"
    assert tuple(paper.features.match_lags) == (1,) and tuple(default.features.match_lags) == (1, 2)
    assert paper.tracking.max_lag == 1 and default.tracking.max_lag == 2
    assert not paper.match_filter and default.match_filter
    assert not paper.hybrid_lifting and default.hybrid_lifting
    assert not paper.movers.enabled and default.movers.enabled
    with pytest.raises(ValueError, match="preset"):
        PipelineConfig.preset("best")


def test_config_roundtrip_yaml_json(tmp_path):
    conf = PipelineConfig.preset("default").replace(
        **{"tracking.window": 7, "depth": "sensor", "decision.geometry.cpa_max_m": 2.5}
    )
    assert conf.tracking.window == 7 and conf.decision.geometry.cpa_max_m == 2.5
    for name in ("c.yaml", "c.json"):
        conf.save(tmp_path / name)
        back = PipelineConfig.load(tmp_path / name)
        assert back == conf
        assert isinstance(back.features.match_lags, tuple)
    with pytest.raises(ValueError, match="unknown field"):
        conf.replace(**{"tracking.windw": 3})
    (tmp_path / "bad.yaml").write_text("tracking:\n  windw: 3\n")
    with pytest.raises(ValueError, match="windw"):
        PipelineConfig.load(tmp_path / "bad.yaml")
    (tmp_path / "partial.yaml").write_text("preset: paper\ntracking:\n  window: 3\n")
    part = PipelineConfig.load(tmp_path / "partial.yaml")
    assert part.tracking.window == 3 and part.decision.lifting == "static-landmark"


def test_named_config_files_are_the_presets(tmp_path):
    from importlib import resources

    for name in ("paper", "default"):
        # a user's copy of the shipped preset file loads to the preset itself
        copy = tmp_path / f"{name}.yaml"
        copy.write_text(resources.files("ttclab").joinpath("configs", f"{name}.yaml").read_text())
        assert PipelineConfig.load(copy) == PipelineConfig.preset(name)


def test_preset_values_pinned():
    """Convention pin: the presets' distinguishing choices (the YAML files are their only definition)."""
    d, p = PipelineConfig.preset("default"), PipelineConfig.preset("paper")
    assert (d.tracking.min_observations, d.tracking.min_age) == (3, 3)
    assert d.sba.scale_prior_lambda == d.decision.sba.scale_prior_lambda == 1.0
    assert d.decision.alarm_rule == "obstacle" and d.decision.use_expansion and d.decision.dense_depth
    assert (d.decision.obstacles.alarm_probability, d.decision.obstacles.min_tracks) == (0.5, 3)
    assert d.decision.obstacles.wide_primitive == "front-mean"
    assert (d.decision.ego_acceleration_k, d.decision.depth_time_model) == (4.0, True)
    assert (p.decision.ego_acceleration_k, p.decision.depth_time_model) == (None, False)
    assert (d.depth_sample, d.egomotion_check, d.hybrid_lifting) == ("edge-aware", True, True)
    assert d.features.match_lags == (1, 2) and d.tracking.max_lag == 2 and d.match_filter and d.ground.enabled
    assert d.features.lk_continuation and not p.features.lk_continuation
    assert p.features.match_lags == (1,) and p.tracking.max_lag == 1 and p.tracking.min_observations is None
    assert (p.sba.weights, p.sba.robust_max_rounds, p.decision.sba.weights) == ("uniform", 0, "uniform")
    assert (p.decision.lifting, p.decision.frame, p.decision.min_support) == ("static-landmark", "camera", 1)
    assert (p.decision.alarm_rule, p.depth_sample, p.tracking.min_age) == ("kth", "nearest", None)
    assert not (p.ground.enabled or p.match_filter or p.sba_fallback or p.hybrid_lifting or p.egomotion_check)


def test_default_alarm_probability_is_the_benchmarks_choice():
    # the preset's threshold is the one benchmarks/bench_alarm_probability.py chose on the tuning scenes
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "bench_alarm_probability.json"
    chosen = json.loads(path.read_text())["meta"]["chosen"]
    assert PipelineConfig.preset("default").decision.obstacles.alarm_probability == chosen


def test_alarm_probability_choice_is_the_best_tuning_f1_at_or_above_even_odds():
    # recomputed from the stored counts: F1 = 2TP / (2TP + FP + FN); thresholds below 0.5 never chosen
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "bench_alarm_probability.json"
    doc = json.loads(path.read_text())
    lo = doc["meta"]["min_threshold"]
    assert lo >= 0.5
    tuning = [r["params"] for r in doc["rows"] if r["params"]["group"] == "tuning"]
    f1 = {p["alarm_probability"]: 2 * p["tp"] / (2 * p["tp"] + p["fp"] + p["fn"]) for p in tuning}
    allowed = {t: v for t, v in f1.items() if t >= lo}
    best = max(allowed.values())
    assert doc["meta"]["chosen"] == max(t for t, v in allowed.items() if abs(v - best) < 1e-12)


def test_match_lags_beyond_max_lag_rejected():
    from ttclab.features import FeatureConfig
    from ttclab.tracking import TrackingConfig

    with pytest.raises(ValueError, match="max_lag"):
        PipelineConfig(features=FeatureConfig(match_lags=(1, 2)), tracking=TrackingConfig(max_lag=1))


# ---------------------------------------------------------------------------------------------- helpers


def test_sample_depth_nearest_and_median():
    d = np.arange(20, dtype=np.float32).reshape(4, 5)
    d[1, 1] = np.nan
    uv = np.array([[0.2, 0.4], [3.6, 2.4], [1.0, 1.0], [-1.0, 0.0], [4.4, 3.4]])
    out = sample_depth(d, uv, "nearest")
    # (u, v) -> row round(v), column round(u): (0,0)=0, (4,2)=14, (1,1)=NaN, outside=NaN, (4,3)=19
    np.testing.assert_array_equal(out[[0, 1, 4]], [0.0, 14.0, 19.0])
    assert np.isnan(out[2]) and np.isnan(out[3])
    med = sample_depth(d, uv, "median3")
    # the 3x3 block around (1,1) without the NaN: {0,1,2,5,7,10,11,12} -> median 6
    assert med[2] == pytest.approx(6.0)


def test_motion_filter_drops_jumps_keeps_coherent_mover():
    rng = np.random.default_rng(0)
    p0 = rng.uniform(0, 300, size=(60, 2))
    p1 = p0 + np.array([3.0, 1.0]) + rng.normal(0, 0.3, size=p0.shape)
    p1[:10] = p0[:10] + np.array([-15.0, 0.0])  # a coherent cluster moving differently...
    p0[:10] = rng.uniform(0, 20, size=(10, 2))  # ...kept together in one image corner
    p1[:10] = p0[:10] + np.array([-15.0, 0.0])
    p1[50] = p0[50] + np.array([80.0, -40.0])  # two descriptor mismatches
    p1[51] = p0[51] + np.array([-60.0, 70.0])
    pairs = np.stack([np.arange(60), np.arange(60)], axis=1)
    kept = filter_matches_motion(p0, p1, pairs, k=6, tol_px=5.0, tol_rel=0.5)
    assert 50 not in kept[:, 0] and 51 not in kept[:, 0]
    assert set(range(10)) <= set(kept[:, 0].tolist())
    assert len(kept) >= 56


# ---------------------------------------------------------------------------------------------- end to end


def test_cli_run_evaluate_wall_approach(wall, tmp_path, cache_dir, capsys):
    """Exact depth on an analytic wall approach: the alarms are the labelled frames, up to the boundary."""
    from ttclab.data import open_sequence

    run, ev = tmp_path / "run", tmp_path / "eval"
    _exact_depth_conf(cache_dir).save(tmp_path / "exact.yaml")
    argv = ["run", str(wall), "--out", str(run), "--config", str(tmp_path / "exact.yaml"), "--no-progress"]
    assert cli(argv) == 0
    frames = pd.read_csv(run / "frames.csv")
    for col in ("ts_us", "min_ttc_s", "alarm", "primitive_x", "primitive_z"):
        assert col in frames
    seq = open_sequence(wall)
    assert len(frames) == len(seq) and (frames["ts_us"].to_numpy() == seq.ts_us).all()
    # no estimate <=> empty min_ttc_s and alarm 0 (the first min_age - 1 frames have no eligible track)
    young = _exact_depth_conf(cache_dir).tracking.min_age - 1
    assert frames["min_ttc_s"].iloc[:young].isna().all() and (frames["alarm"].iloc[:young] == 0).all()
    assert json.loads((run / "run.json").read_text())["status"] == "complete"
    assert PipelineConfig.load(run / "config.yaml") == _exact_depth_conf(cache_dir)
    kp = pd.read_parquet(run / "keypoints.parquet")
    assert {"frame", "track_id", "u", "v", "status", "ttc_s"} <= set(kp.columns)

    assert cli(["evaluate", str(run), "--out", str(ev)]) == 0
    capsys.readouterr()
    t1 = pd.read_csv(ev / "table1_binary.csv", index_col=0)
    tp, fp, tn, fn = (int(t1.loc[r, "Total"]) for r in evaluate.TABLE1_ROWS[:4])
    assert tp + fp + tn + fn == len(seq)  # every frame of a synthetic scene has ground truth

    # independent truth: the generator's analytic static-world min TTC of the wall
    truth = np.asarray(seq.truth.min_ttc_static_s, float)
    pos = truth < 1.0
    assert 5 <= pos.sum() <= 40  # the scene has one alarm episode
    alarm = frames["alarm"].to_numpy(bool)
    far_from_boundary = np.abs(truth - 1.0) > 0.15
    # away from the 1 s boundary, prediction and truth agree on at least 95 % of the frames
    agree = (alarm == pos)[far_from_boundary]
    assert agree.mean() >= 0.95, agree.mean()
    assert tp >= 0.8 * pos.sum()
    summary = json.loads((ev / "summary.json").read_text())
    assert summary["obstacles"] == 1 and summary["obstacles_detected"] == 1
    assert (ev / "table1_binary.tex").is_file() and (ev / "table3_actions.md").is_file()
    # report: figures of the evaluation (its runs are found from frames_matched.csv)
    assert cli(["report", str(ev), "--out", str(tmp_path / "fig")]) == 0
    pngs = sorted(p.name for p in (tmp_path / "fig").glob("*.png"))
    assert pngs == ["failure_split.png", "keypoints_run.png", "timeline_run.png"]


def test_resume_gives_identical_outputs(wall, tmp_path, cache_dir):
    conf = _exact_depth_conf(cache_dir).replace(chunk_frames=8)
    full = pipeline.main(conf, wall, tmp_path / "full", frames=30)
    part = tmp_path / "part"
    pipeline.main(conf, wall, part, frames=30, stop_after=13)  # killed in the middle of the 2nd chunk
    meta = json.loads((part / "run.json").read_text())
    assert meta["status"] == "partial" and meta["frames_done"] == 8
    assert not (part / "frames.csv").exists()
    pipeline.main(conf, wall, part, frames=30, stop_after=9)  # a second interruption
    pipeline.main(conf, wall, part, frames=30)
    assert json.loads((part / "run.json").read_text())["status"] == "complete"
    pd.testing.assert_frame_equal(_frames_wo_timing(full), _frames_wo_timing(part))
    pd.testing.assert_frame_equal(
        pd.read_parquet(full / "keypoints.parquet"), pd.read_parquet(part / "keypoints.parquet")
    )
    # a different configuration in the same folder is refused
    with pytest.raises(ValueError, match="another configuration"):
        pipeline.main(conf.replace(**{"tracking.window": 4}), wall, part, frames=30)


def test_a_finished_run_of_other_code_is_not_reused(wall, tmp_path, cache_dir, monkeypatch):
    """A run folder made by other ttclab code (another source digest) is refused, or rerun with
    ``overwrite``; the same code skips its finished run."""
    conf = _exact_depth_conf(cache_dir)
    out = pipeline.main(conf, wall, tmp_path / "run", frames=12)
    digest = json.loads((out / "run.json").read_text())["config_digest"]
    assert digest == f"{conf.digest()}+{source_digest()}"
    mtime = (out / "frames.csv").stat().st_mtime_ns
    pipeline.main(conf, wall, out, frames=12)  # same code: the finished run is kept
    assert (out / "frames.csv").stat().st_mtime_ns == mtime
    monkeypatch.setattr(pipeline, "source_digest", lambda: "0123456789ab")  # as if the code had changed
    with pytest.raises(ValueError, match="ttclab code"):
        pipeline.main(conf, wall, out, frames=12)
    pipeline.main(conf, wall, out, frames=12, overwrite=True)
    assert json.loads((out / "run.json").read_text())["config_digest"] == f"{conf.digest()}+0123456789ab"
    assert (out / "frames.csv").stat().st_mtime_ns != mtime


def test_dask_executor_matches_serial(wall, tmp_path, cache_dir):
    conf = _exact_depth_conf(cache_dir)
    seqs = [wall, wall]
    names = ["a", "b"]
    serial = experiments.run_many(conf, seqs, tmp_path / "serial", frames=20, names=names)
    dask_runs = experiments.run_many(
        conf, seqs, tmp_path / "dask", frames=20, names=names, executor="dask", jobs=1
    )
    ec = evaluate.EvalConfig(column="run", label_cache_dir=str(tmp_path / "labels"))
    r1 = evaluate.main(ec, serial)
    r2 = evaluate.main(ec, dask_runs)
    pd.testing.assert_frame_equal(r1.table1, r2.table1)
    pd.testing.assert_frame_equal(r1.table3, r2.table3)
    for a, b in zip(serial, dask_runs):
        pd.testing.assert_frame_equal(_frames_wo_timing(a), _frames_wo_timing(b))


def test_window_carries_the_depth_times_of_the_sensor_depth(wall, cache_dir):
    """With the depth-time model, every window knows when its frames' sensor depth (a 10 Hz depth frame
    moved to the RGB time) was measured; a back-end that sees the frame itself has none to tell."""
    from ttclab.data import open_sequence

    seq = open_sequence(wall)
    conf = PipelineConfig.preset("default", depth="sensor", progress=False, cache_dir=str(cache_dir))
    out = pipeline.trace(conf, seq, frames=range(8))
    win = out[-1]["window"]
    frames = out[-1]["window_frames"]
    np.testing.assert_allclose(win.depth_offset_s, [seq.nearest_depth(int(j))[1] * 1e-6 for j in frames])
    assert np.any(win.depth_offset_s != 0)
    mono = pipeline.trace(conf.replace(depth="simulated-monocular"), seq, frames=range(8))
    assert not np.any(mono[-1]["window"].depth_offset_s)
    off = conf.replace(**{"decision.depth_time_model": False})
    assert pipeline.trace(off, seq, frames=range(8))[-1]["window"].depth_offset_s is None


def test_bad_inputs(tmp_path):
    from ttclab.data import DataError

    with pytest.raises((DataError, FileNotFoundError)):
        pipeline.main(PipelineConfig.preset("default"), tmp_path / "nothing_here", tmp_path / "out")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        PipelineConfig.load(tmp_path / "missing.yaml")
    with pytest.raises(ValueError, match="executor"):
        experiments.run_many(PipelineConfig(), [tmp_path], tmp_path / "o", executor="slurm")


def test_merge_decisions_takes_static_for_inliers_and_own_motion_for_outliers():
    from ttclab.decision import FrameDecision
    from ttclab.geometry import GeometryConfig
    from ttclab.tracking import Status

    V = int(Status.TTC_VALID)

    def dec(ttc, cpa_x):
        n = len(ttc)
        st = np.array([V if np.isfinite(t) else int(Status.RECEDING) for t in ttc], np.int8)
        cpa = np.stack([np.asarray(cpa_x, float), np.zeros(n), np.full(n, 0.5)], axis=1)
        return FrameDecision(
            ts_us=0,
            track_ids=np.array([10, 11, 12]),
            status=st,
            ttc_s=np.asarray(ttc, float),
            cpa=cpa,
            velocity=np.zeros((n, 3)),
            position=np.zeros((n, 3)),
            min_ttc_s=float(np.min(ttc)),
            chosen_track_id=-1,
            primitive=np.full(2, np.nan),
            alarm=False,
        )

    static = dec([0.4, 2.0, 3.0], [0.5, 0.5, 0.5])  # static-landmark view: track 10 looks imminent
    moving = dec([5.0, 1.5, 0.8], [-0.5, -0.5, -0.5])  # per-observation view
    # tracks 10, 11 are BA inliers (static view), 12 an outlier (its own motion): min = 0.4 s of track 10
    m = decision.merge_decisions(static, moving, np.array([True, True, False]), GeometryConfig())
    assert m.chosen_track_id == 10 and m.min_ttc_s == pytest.approx(0.4) and m.alarm
    # away from the chosen track's CPA (x, z) = (0.5, 0.5): m = -(0.5, 0.5) / |.|
    np.testing.assert_allclose(m.primitive, [-(0.5**0.5), -(0.5**0.5)])
    # track 10 an outlier instead: its own motion says 5 s; the minimum is outlier 12 at 0.8 s
    m = decision.merge_decisions(static, moving, np.array([False, True, False]), GeometryConfig())
    assert m.chosen_track_id == 12 and m.min_ttc_s == pytest.approx(0.8)
    assert list(m.status) == [V, V, int(Status.MIN_TTC)]
    np.testing.assert_allclose(m.primitive, [0.5**0.5, -(0.5**0.5)])  # CPA (-0.5, 0.5) of track 12


def test_sweep_runs_each_distinct_configuration_once(wall, tmp_path, cache_dir):
    """A value equal to the base configuration (or repeated) reuses that run; the rows agree exactly."""
    from ttclab import experiments

    base = PipelineConfig.preset("default", depth="sensor", progress=False, cache_dir=str(cache_dir))
    jump = base.tracking.jump_m
    df = experiments.sweep(base, "tracking.jump_m", [jump, jump, 0.5 * jump], [wall], tmp_path, frames=30)
    assert len(list((tmp_path / "_runs").iterdir())) == 2
    # the same run read twice: even its timing column agrees (a second run would not)
    cols = ["precision", "recall", "tp", "fp", "fn", "ms_per_frame"]
    np.testing.assert_array_equal(df.loc[0, cols].to_numpy(float), df.loc[1, cols].to_numpy(float))
    again = experiments.sweep(base, "decision.geometry.cpa_max_m", [base.decision.geometry.cpa_max_m], [wall],
                              tmp_path, frames=30)  # fmt: skip
    assert len(list((tmp_path / "_runs").iterdir())) == 2  # the base configuration's run, reused
    np.testing.assert_array_equal(again.loc[0, cols].to_numpy(float), df.loc[0, cols].to_numpy(float))
