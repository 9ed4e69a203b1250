"""CI-sized target checks: the `default` preset with exact depth on the "eval-quick" scenes (one seed).

Assertions every correct TTC system must meet, not tuned numbers: it raises no alarm while nothing closes
(the robot stands and the pedestrian is still more than 3 s away), and it detects (raises at least one
alarm during the ground-truth positive run of) the pedestrian walking at the robot and the obstacle that
fills the view at the end of an approach. Scored against the generator's true-motion labels, the only ones
that see the pedestrian's own motion.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ttclab import evaluate, experiments
from ttclab.config import PipelineConfig

pytestmark = pytest.mark.slow

PRESETS = ("stand-still", "approaching-pedestrian", "filling-view")


@pytest.fixture(scope="module")
def quick_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("targets_small")
    specs = [s for s in experiments.scene_specs("eval-quick", seeds=(1,)) if s[0] in PRESETS]
    assert sorted(s[0] for s in specs) == sorted(PRESETS)
    scenes = experiments.synthesize_scenes(specs, root / "scenes", jobs=2)
    conf = PipelineConfig.preset("default", depth="sensor", progress=False, cache_dir=str(root / "cache"))
    runs = experiments.run_many(conf, scenes, root / "runs", jobs=2, names=[s.name for s in scenes])
    ec = evaluate.EvalConfig(label_source="truth-true", column="run", label_cache_dir=str(root / "labels"))
    return {s[0]: run for s, run in zip(specs, runs)}, evaluate.main(ec, runs)


def test_no_alarm_while_nothing_closes(quick_runs):
    runs, _ = quick_runs
    frames = pd.read_csv(runs["stand-still"] / "frames.csv")
    assert len(frames) == 100
    assert int(frames["alarm"].fillna(0).astype(int).sum()) == 0


@pytest.mark.parametrize("preset", ["approaching-pedestrian", "filling-view"])
def test_obstacle_detected(quick_runs, preset):
    runs, res = quick_runs
    ob = res.obstacles[res.obstacles["sequence"] == runs[preset].name]
    assert len(ob) >= 1, f"{preset}: the scene has no ground-truth positive run"
    assert ob["detected"].all(), ob.to_string()


def test_alarm_threshold_sweep_reproduces_the_runs(quick_runs):
    # the stored P(TTC < 1 s) re-thresholded at the preset's own value gives back the stored alarms, and
    # a higher threshold never alarms on more frames
    runs, _ = quick_runs
    thr = PipelineConfig.preset("default").decision.obstacles.alarm_probability
    for run in runs.values():
        pred = evaluate.load_predictions(run)
        assert evaluate.rethreshold_alarms(pred, thr)["alarm"].tolist() == pred["alarm"].tolist(), run.name
    labels = str(next(iter(runs.values())).parents[1] / "labels")  # the fixture's label cache
    ec = evaluate.EvalConfig(label_source="truth-true", column="run", label_cache_dir=labels)
    sweep = evaluate.probability_sweep(ec, list(runs.values()), [0.2, thr, 0.9])
    alarms = (sweep["tp"] + sweep["fp"]).to_numpy()
    assert (np.diff(alarms) <= 0).all(), sweep.to_string()
    at_thr = evaluate.main(ec, list(runs.values())).headline()
    assert (int(sweep["tp"][1]), int(sweep["fp"][1])) == (at_thr["tp"], at_thr["fp"])
