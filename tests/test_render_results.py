"""Numbers that come from files: benchmarks/_results.write_results and scripts/render_results.py."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


results = _load("_results", ROOT / "benchmarks" / "_results.py")
render = _load("render_results", ROOT / "scripts" / "render_results.py")


def _accuracy_rows():
    common = {
        "data": "synthetic",
        "depth": "simulated-monocular",
        "scenes": "forest",
        "seeds": "1",
        "n_scenes": 2,
        "quick": False,
    }
    return [
        {
            **common,
            "config": "default",
            "description": "cfg A",
            "labels": "static-world",
            "frames": 100,
            "precision": [0.25],
            "recall": [0.5],
            "action_success": [0.875],
            "tp": [2],
            "fp": [6],
            "tn": [90],
            "fn": [2],
            "obstacles": [2],
            "obstacles_detected": [1],
            "fn_no_estimate": [0],
            "fn_wrong_estimate": [2],
        },
        {
            **common,
            "config": "default",
            "description": "cfg A",
            "labels": "true-motion",
            "frames": 100,
            "precision": [0.5],
            "recall": [0.25],
            "action_success": [0.75],
            "tp": [1],
            "fp": [1],
            "tn": [95],
            "fn": [3],
            "obstacles": [3],
            "obstacles_detected": [1],
            "fn_no_estimate": [1],
            "fn_wrong_estimate": [2],
        },
        {
            **common,
            "config": "paper",
            "description": "cfg B",
            "labels": "true-motion",
            "frames": 100,
            "precision": [0.1],
            "recall": [0.1],
            "action_success": [0.1],
            "tp": [1],
            "fp": [9],
            "tn": [81],
            "fn": [9],
            "obstacles": [3],
            "obstacles_detected": [0],
            "fn_no_estimate": [9],
            "fn_wrong_estimate": [0],
        },
        {
            "data": "tum_fr1_xyz",
            "config": "default",
            "description": "cfg A",
            "depth": "sensor",
            "labels": "Kinect",
            "keypoint_ttcs": [1234],
            "median_rel_error": [0.2804],
            "median_ttc_s": [4.246],
            "median_ttc_gt_s": [3.326],
        },
    ]


def test_write_results_file_layout(tmp_path):
    rows = [{"tracks": 50, "solver": "x", "ms": [3.0, 1.0, 2.0, float("nan")], "cost": [0.5]}]
    path = results.write_results("bench_unit", rows, repeats=4, meta={"seed": 0}, out_dir=tmp_path)
    assert path == tmp_path / "bench_unit.json"
    doc = json.loads(path.read_text())
    assert doc["name"] == "bench_unit" and doc["repeats"] == 4 and doc["meta"] == {"seed": 0}
    assert doc["rows"][0]["params"] == {"tracks": 50, "solver": "x"}
    assert doc["rows"][0]["stats"]["ms"] == {"min": 1.0, "median": 2.0, "max": 3.0, "n": 3, "n_missing": 1}
    assert doc["rows"][0]["stats"]["cost"] == {"min": 0.5, "median": 0.5, "max": 0.5, "n": 1}
    m = doc["machine"]
    assert m["cores"] >= 1 and len(m["load_average_start"]) == 3 and len(m["load_average_end"]) == 3
    assert m["cpu_model"]
    for key in ("python", "numpy", "scipy", "opencv", "torch", "ttclab"):
        assert key in doc["versions"]
    assert doc["command"].startswith("python ")
    assert doc["date_utc"].endswith("Z")
    with pytest.raises(TypeError, match="parameter value"):
        results.write_results("bench_bad", [{"p": {"a": 1}}], repeats=1, out_dir=tmp_path)


def test_render_accuracy_tables_from_json(tmp_path):
    results.write_results("bench_accuracy", _accuracy_rows(), repeats=1, out_dir=tmp_path)
    load = render.Results(tmp_path)
    text = "intro\n<!-- results:accuracy -->\nstale 0.99\n<!-- /results:accuracy -->\nafter\n"
    out = render.render_text(text, load)
    assert out.startswith("intro\n<!-- results:accuracy -->\n") and out.endswith(
        "<!-- /results:accuracy -->\nafter\n"
    )
    assert "stale 0.99" not in out
    lines = out.splitlines()
    assert "| configuration | data | precision | recall | action success | obstacles |" in lines
    # the paper's numbers are citations, labelled as such
    assert any(
        ln.startswith("| paper (")
        and "cited from the paper" in ln
        and "| 0.49 | 0.38 | 0.84 | 20 of 22 |" in ln
        for ln in lines
    )
    a_static = [ln for ln in lines if ln.startswith("| cfg A") and "static-world" in ln]
    assert len(a_static) == 1 and a_static[0].endswith("| 0.25 | 0.50 | 0.88 | 1 of 2 |")
    assert "2 scenes (100 frames, seed 1)" in a_static[0]
    # true-motion rows only for the first configuration in the README table
    assert any(
        ln.startswith("| cfg A") and "true-motion" in ln and "| 0.50 | 0.25 | 0.75 | 1 of 3 |" in ln
        for ln in lines
    )
    assert not any(ln.startswith("| cfg B") for ln in lines)
    assert "`python " in out and "Measured by" in out

    full = render.render_text("<!-- results:accuracy_full -->\n<!-- /results:accuracy_full -->\n", load)
    b = [ln for ln in full.splitlines() if ln.startswith("| cfg B")]
    assert len(b) == 1 and "| 1 / 9 / 81 / 9 | 9 / 0 |" in b[0] and "0 of 3" in b[0]
    tum = render.render_text("<!-- results:tum_keypoint -->\n<!-- /results:tum_keypoint -->\n", load)
    assert "| cfg A (`default`) | 28.0 % | 1 234 | 4.25 s vs 3.33 s |" in tum
    results.write_results("bench_accuracy_long", _accuracy_rows()[:3], repeats=1, out_dir=tmp_path)
    long = render.render_text("<!-- results:accuracy_long -->\n<!-- /results:accuracy_long -->\n", load)
    b = [ln for ln in long.splitlines() if ln.startswith("| `paper`")]
    assert len(b) == 1 and b[0].endswith("| 0.10 | 0.10 | 0.10 | 0 of 3 | 1 / 9 / 81 / 9 |")
    assert "true-motion labels" in b[0] and sum(ln.startswith("| `") for ln in long.splitlines()) == 3


def test_render_backend_stages_as_shares_of_paper(tmp_path):
    """Medians over the repeats, and each stage's share of `paper`'s median total (hand-worked)."""
    stages = ("track_update_ms", "window_ms", "sba_ms", "refine_ms", "expansion_ms", "decision_ms")
    rows = []
    per_stage = {"default": [0.5, 0.1, 2.0, 1.0, 0.5, 1.0], "paper": [0.5, 0.1, 1.5, 0.0, 0.0, 0.4]}
    for preset, ms in per_stage.items():
        row = {"tracks": 500, "window": 5, "preset": preset, "threads": 1}
        row.update({k: [v, 3 * v, v] for k, v in zip(stages, ms)})  # median = v
        row["total_ms"] = [sum(ms)] * 3
        rows.append(row)
    results.write_results("bench_backend", rows, repeats=3, out_dir=tmp_path)
    out = render.render_text("<!-- results:backend_stages -->\n<!-- /results:backend_stages -->\n",
                             render.Results(tmp_path))  # fmt: skip
    lines = out.splitlines()
    assert "| SBA (+ movers) | 2.00 (0.80) | 1.50 (0.60) |" in lines  # paper's total: 2.5 ms
    assert "| total | 5.10 (2.04) | 2.50 (1.00) |" in lines


def test_render_errors(tmp_path):
    load = render.Results(tmp_path)
    with pytest.raises(SystemExit, match="bench_accuracy.json not found"):
        render.render_text("<!-- results:accuracy -->\n<!-- /results:accuracy -->\n", load)
    with pytest.raises(SystemExit, match="unknown results block 'nope'"):
        render.render_text("<!-- results:nope -->\n<!-- /results:nope -->\n", load)


def test_check_mode(tmp_path):
    results.write_results("bench_accuracy", _accuracy_rows(), repeats=1, out_dir=tmp_path / "res")
    md = tmp_path / "doc.md"
    md.write_text("<!-- results:tum_keypoint -->\nold\n<!-- /results:tum_keypoint -->\n")
    args = ["--results", str(tmp_path / "res"), str(md)]
    assert render.main(["--check", *args]) == 1
    assert "old" in md.read_text()  # --check writes nothing
    assert render.main(args) == 0
    assert render.main(["--check", *args]) == 0


def test_committed_tables_are_up_to_date():
    """README.md and docs/ match benchmarks/results/*.json (re-render after running a benchmark)."""
    assert render.main(["--check"]) == 0
