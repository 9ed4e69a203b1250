"""Evaluation maths on hand-made prediction / label frames (every expected value counted by hand)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from ttclab import evaluate
from ttclab.evaluate import EvalConfig


def _frames(gt_ttc, pred_ttc, alarm=None, gt_m=None, pred_m=None, has_gt=None, t0_us=0):
    """Build labels + predictions for len(gt_ttc) frames at 25 Hz (None in pred_ttc = no estimate)."""
    n = len(gt_ttc)
    ts = t0_us + 40000 * np.arange(n, dtype=np.int64)
    gt_m = np.array(gt_m if gt_m is not None else [(1.0, 0.0)] * n, float)
    pred_m = np.array(pred_m if pred_m is not None else [(1.0, 0.0)] * n, float)
    labels = pd.DataFrame(
        {
            "ts_us": ts,
            "has_gt": True if has_gt is None else has_gt,
            "min_ttc_s": np.array(gt_ttc, float),
            "positive": np.array(gt_ttc, float) < 1.0,
            "primitive_x": gt_m[:, 0],
            "primitive_z": gt_m[:, 1],
        }
    )
    p = np.array([np.nan if x is None else x for x in pred_ttc], float)
    pred = pd.DataFrame(
        {
            "ts_us": ts,
            "min_ttc_s": p,
            "alarm": (p < 1.0).astype(int) if alarm is None else alarm,
            "primitive_x": pred_m[:, 0],
            "primitive_z": pred_m[:, 1],
        }
    )
    return pred, labels


def test_confusion_counted_by_hand():
    # frame:     0    1    2    3     4    5    6    7
    gt = [0.5, 0.8, 0.9, 2.0, 3.0, 0.4, 5.0, np.inf]
    pr = [0.6, 1.5, None, 0.7, 4.0, np.inf, None, 0.2]
    # TP: 0;  FN: 1 (wrong, finite), 2 (no estimate), 5 (not approaching);  FP: 3, 7;  TN: 4, 6
    pred, labels = _frames(gt, pr)
    fr = evaluate.match_frames(pred, labels)
    c = evaluate.confusion_counts(fr)
    assert (c["tp"], c["fp"], c["tn"], c["fn"]) == (1, 2, 2, 3)
    fs = evaluate.failure_split(fr)
    assert fs == {
        "fn": 3,
        "no_estimate": 1,
        "wrong_estimate": 2,
        "not_approaching": 1,
        "ttc_too_high": 1,
        "fp": 2,
    }
    res = evaluate.evaluate_frames({"seqA": fr})
    t1 = res.table1
    assert list(t1.index) == evaluate.TABLE1_ROWS
    assert t1.loc["Precision", "seqA"] == pytest.approx(1 / 3)
    assert t1.loc["Recall", "seqA"] == pytest.approx(1 / 4)
    assert res.table2.loc["Actual Positive", "Pred Positive"] == "25.00% (1)"
    assert res.table2.loc["Actual Positive", "Pred Negative"] == "75.00% (3)"
    assert res.table2.loc["Actual Negative", "Pred Positive"] == "50.00% (2)"
    assert res.table2.loc["Actual Negative", "Pred Negative"] == "50.00% (2)"


def test_na_and_total_from_aggregated_counts():
    # seqA: no GT positives, one FP -> precision 0.00 (0/1), recall N/A (0/0)
    pa, la = _frames([2.0, 3.0, 4.0], [0.5, 2.0, 3.0])
    # seqB: no predicted positives, 2 FN -> precision N/A, recall 0.00
    pb, lb = _frames([0.5, 0.5, 4.0], [2.0, None, 3.0])
    # seqC: 3 TP, 1 FN -> precision 1, recall 0.75
    pc, lc = _frames([0.1, 0.2, 0.3, 0.4, 9.0], [0.2, 0.2, 0.9, 3.0, 9.0])
    m = evaluate.match_frames
    res = evaluate.evaluate_frames({"A": m(pa, la), "B": m(pb, lb), "C": m(pc, lc)})
    t1 = res.table1
    assert t1.loc["Precision", "A"] == 0.0 and math.isnan(t1.loc["Recall", "A"])
    assert math.isnan(t1.loc["Precision", "B"]) and t1.loc["Recall", "B"] == 0.0
    # Total: TP 3, FP 1, TN 2+1+1, FN 2+1 -> precision 3/4, recall 3/6 (not the mean of the columns)
    assert [t1.loc[r, "Total"] for r in evaluate.TABLE1_ROWS[:4]] == [3, 1, 4, 3]
    assert t1.loc["Precision", "Total"] == pytest.approx(0.75)
    assert t1.loc["Recall", "Total"] == pytest.approx(0.5)
    md = evaluate.format_markdown(t1)
    assert "| Precision | 0.00 | N/A | 1.00 | 0.75 |" in md
    assert "| Recall | N/A | 0.00 | 0.75 | 0.50 |" in md
    tex = evaluate.format_latex(t1)
    assert r"\begin{tabular}{l*{4}{c}}" in tex and "Precision & 0.00 & N/A & 1.00 & 0.75" in tex


def test_action_success_uses_dot_product_sign():
    gt_m = [(1, 0), (1, 0), (-1, 0), (0.6, 0.8), (1, 0)]
    pred_m = [(0.9, 0.1), (-1, 0), (-0.5, 0.5), (-0.7, 0.71), (np.nan, np.nan)]
    # dots: 0.9 > 0 ok, -1 wrong, 0.5 ok, -0.42+0.568=0.148 ok, NaN never correct -> 3 of 5
    pred, labels = _frames([0.5] * 5, [0.5] * 5, gt_m=gt_m, pred_m=pred_m)
    res = evaluate.evaluate_frames({"s": evaluate.match_frames(pred, labels)})
    assert list(res.table3.index) == evaluate.TABLE3_ROWS
    assert res.table3.loc["TP TTC < 1s", "s"] == 5
    assert res.table3.loc["Correct Actions", "s"] == 3
    assert res.table3.loc["Success Rate", "Total"] == pytest.approx(0.6)
    # no TP at all -> N/A
    pred, labels = _frames([0.5, 2.0], [2.0, 2.0])
    res = evaluate.evaluate_frames({"s": evaluate.match_frames(pred, labels)})
    assert math.isnan(res.table3.loc["Success Rate", "s"])


def test_obstacle_runs_with_gaps():
    pos = [0, 1, 1, 0, 0, 1, 0, 0, 0, 1]
    assert evaluate.obstacle_runs(pos, 0) == [(1, 2), (5, 5), (9, 9)]
    assert evaluate.obstacle_runs(pos, 2) == [(1, 5), (9, 9)]
    assert evaluate.obstacle_runs(pos, 3) == [(1, 9)]
    assert evaluate.obstacle_runs([0, 0, 0], 5) == []
    assert evaluate.obstacle_runs([1, 1, 1], 0) == [(0, 2)]


def test_obstacle_detection_and_frames_without_gt():
    gt = [5, 0.5, 0.6, 5, 5, 5, 5, 5, 5, 0.3, 0.2, 5, 0.9]
    pr = [5, 5, 0.7, 5, 5, 5, 5, 5, 5, 3.0, 3.0, 5, 5]
    has_gt = [True] * 13
    has_gt[11] = False  # excluded and counted; with the gap rule 12 joins the run 9..10
    pred, labels = _frames(gt, pr, has_gt=has_gt)
    fr = evaluate.match_frames(pred, labels)
    res = evaluate.evaluate_frames({"s": fr}, EvalConfig(obstacle_gap_frames=1))
    ob = res.obstacles
    # evaluated frames skip index 11: runs (1,2) detected at frame 2 (40 ms after start) and (9,10,12) missed
    assert len(ob) == 2
    assert ob["detected"].tolist() == [True, False]
    assert ob.loc[0, "first_detection_delay_s"] == pytest.approx(0.04)
    assert ob.loc[1, "frames"] == 3
    assert res.obstacle_summary.loc["Total", "obstacles"] == 2
    assert res.obstacle_summary.loc["Total", "detected"] == 1
    assert res.counts.loc["s", "frames_without_gt"] == 1
    c = res.counts.loc["s"]
    assert c["tp"] + c["fp"] + c["tn"] + c["fn"] == 12


def test_match_by_timestamp_not_row_order():
    pred, labels = _frames([0.5, 2.0, 0.5, 2.0], [0.5, 2.0, 2.0, 0.5])
    shuffled = pred.iloc[[3, 1, 0, 2]].reset_index(drop=True)
    # drop the prediction of frame 1: it is counted as unmatched, not as a negative
    shuffled = shuffled[shuffled["ts_us"] != 40000]
    fr = evaluate.match_frames(shuffled, labels)
    c = evaluate.confusion_counts(fr)
    assert (c["tp"], c["fp"], c["tn"], c["fn"], c["unmatched"]) == (1, 1, 0, 1, 1)


def test_labels_rederived_from_threshold():
    pred, labels = _frames([0.5, 1.5, 2.5], [0.5, 1.5, 2.5], alarm=[1, 1, 0])
    fr = evaluate.match_frames(pred, labels, alarm_ttc_s=2.0)
    assert fr["gt_positive"].tolist() == [True, True, False]
    c = evaluate.confusion_counts(fr)
    assert (c["tp"], c["fn"], c["tn"]) == (2, 0, 1)


def test_bad_input_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="frames.csv"):
        evaluate.load_predictions(tmp_path)
    pd.DataFrame({"ts_us": [0], "alarm": [0]}).to_csv(tmp_path / "frames.csv", index=False)
    with pytest.raises(ValueError, match="missing columns"):
        evaluate.load_predictions(tmp_path)
    with pytest.raises(FileNotFoundError, match="run.json"):
        evaluate.main(EvalConfig(), [tmp_path])
    with pytest.raises(ValueError, match="label_source"):
        EvalConfig(label_source="lidar")
    with pytest.raises(ValueError, match="no sequences"):
        evaluate.evaluate_frames({})


def test_empty_min_ttc_reads_as_no_estimate(tmp_path):
    (tmp_path / "frames.csv").write_text(
        "ts_us,min_ttc_s,alarm,primitive_x,primitive_z\n0,,0,,\n40000,inf,0,,\n80000,0.5,1,1.0,0.0\n"
    )
    df = evaluate.load_predictions(tmp_path)
    assert math.isnan(df.loc[0, "min_ttc_s"]) and math.isinf(df.loc[1, "min_ttc_s"])
    assert df["alarm"].tolist() == [False, False, True]


def test_write_tables(tmp_path):
    pred, labels = _frames([0.5, 0.5, 2.0, 2.0], [0.5, None, 0.5, 2.0])
    res = evaluate.evaluate_frames({"seq_x": evaluate.match_frames(pred, labels)})
    evaluate.write_tables(res, tmp_path)
    for stem in ("table1_binary", "table2_confusion", "table3_actions", "failures", "obstacles_summary"):
        for ext in ("csv", "tex", "md"):
            assert (tmp_path / f"{stem}.{ext}").is_file()
    t1 = pd.read_csv(tmp_path / "table1_binary.csv", index_col=0, keep_default_na=False, dtype=str)
    assert t1.loc["True Positives", "seq_x"] == "1" and t1.loc["Precision", "Total"] == "0.500000"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["fn_no_estimate"] == 1 and summary["obstacles"] == 1 and summary["obstacles_detected"] == 1
    assert r"seq\_x" in (tmp_path / "table1_binary.tex").read_text()


def test_rethreshold_alarms_counted_by_hand():
    pred, _ = _frames([0.5] * 4, [0.5, 0.8, 0.7, None], alarm=[1, 0, 0, 0])
    pred["p_alarm"] = [0.9, 0.6, np.nan, 0.95]  # frame 3: no estimate, so never an alarm
    assert evaluate.rethreshold_alarms(pred, 0.5)["alarm"].tolist() == [True, True, False, False]
    assert evaluate.rethreshold_alarms(pred, 0.7)["alarm"].tolist() == [True, False, False, False]
    assert pred["alarm"].tolist() == [1, 0, 0, 0]  # the input is left as it was
    with pytest.raises(ValueError, match="in \\(0, 1\\)"):
        evaluate.rethreshold_alarms(pred, 1.0)
    with pytest.raises(ValueError, match="no p_alarm column"):
        evaluate.rethreshold_alarms(pred.drop(columns="p_alarm"), 0.5)
