"""Regenerate every table of measured numbers in README.md and docs/ from benchmarks/results/*.json.

A table lives between marker lines in the Markdown::

    <!-- results:NAME -->
    ... (generated: do not edit) ...
    <!-- /results:NAME -->

and ``RENDERERS[NAME]`` renders it (one small function per table) from the JSON files that the benchmark
scripts write (``benchmarks/_results.py``). Each rendered block ends with a caption naming the command,
date, machine and load average of the measurement.

    python scripts/render_results.py            # rewrite the blocks in place
    python scripts/render_results.py --check    # exit 1 if any file would change (CI / tests)
        [--results DIR] [FILE ...]              # other result folder / Markdown files
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FILES = ("README.md", "docs/reproduce_m3ed.md")
BLOCK = re.compile(r"(<!-- results:([\w-]+) -->\n)(.*?)(<!-- /results:\2 -->)", re.S)

# the paper's own numbers (Tables I-III on M3ED): citations, not measurements of ttclab
PAPER = {
    "precision": "0.49",
    "recall": "0.38",
    "action_success": "0.84",
    "obstacles": "20 of 22",
    "counts": "185 / 190 / 39 913 / 297",
}


class Results:
    """Loads ``<dir>/<name>.json`` on demand; a missing or malformed file is a clear error."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._cache: dict[str, dict] = {}

    def __call__(self, name: str) -> dict:
        if name not in self._cache:
            path = self.folder / f"{name}.json"
            if not path.is_file():
                raise SystemExit(
                    f"render_results: {path} not found; run the benchmark that writes it "
                    f"(python benchmarks/{name}.py) or pass --results DIR"
                )
            try:
                doc = json.loads(path.read_text())
            except json.JSONDecodeError as e:
                raise SystemExit(f"render_results: {path} is not valid JSON ({e})") from None
            for key in ("rows", "command", "machine", "date_utc"):
                if key not in doc:
                    raise SystemExit(f"render_results: {path} has no {key!r} field (not a results file?)")
            self._cache[name] = doc
        return self._cache[name]


# ----------------------------------------------------------------------------- helpers
def med(row: dict, quantity: str) -> float:
    """Median of a measured quantity of a row (NaN when absent or not measured)."""
    st = row["stats"].get(quantity)
    return math.nan if st is None or st["median"] is None else float(st["median"])


def num(x: float, digits: int = 2) -> str:
    """Fixed decimals; 'n/a' for NaN."""
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def sig(x: float, n: int = 2) -> str:
    """About ``n`` significant digits, no exponent for everyday magnitudes (0.31, 4.4, 59, 1 418)."""
    if x is None or not math.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    mag = math.floor(math.log10(abs(x)))
    d = max(0, n - 1 - mag)
    return f"{x:,.{d}f}".replace(",", " ")


def count(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{int(round(x)):,}".replace(",", " ")


def rows(doc: dict, **where) -> list[dict]:
    """Rows whose parameters equal every given value."""
    return [r for r in doc["rows"] if all(r["params"].get(k) == v for k, v in where.items())]


def table(header: list[str], body: list[list[str]], align: list[str] | None = None) -> str:
    align = align or ["---"] * len(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines)


def caption(*docs: dict) -> str:
    """Where the numbers come from: command, date, machine, load average (per results file)."""
    parts = []
    for d in docs:
        m = d["machine"]
        la0, la1 = m["load_average_start"][0], m["load_average_end"][0]
        shared = ", machine shared with other jobs" if max(la0, la1) > 0.8 * m["cores"] else ""
        parts.append(
            f"`{d['command']}` ({d['date_utc'][:10]}, {m['cpu_model']}, {m['cores']} cores, load average "
            f"{la0:.1f} → {la1:.1f}{shared})"
        )
    return "Measured by " + "; ".join(parts) + ". Regenerate: `python scripts/render_results.py`."


# ----------------------------------------------------------------------------- accuracy tables
def _synthetic_data(r: dict) -> str:
    p = r["params"]
    seeds = str(p["seeds"])
    seed_text = f"seeds {seeds}" if len(seeds.split()) > 1 else f"seed {seeds}"
    if "scene_set" in p:  # multi-seed layout: a named scene set of ttclab.experiments
        size = ", ≤ 4 s scenes at 256×160" if p["scene_set"] == "eval-quick" else ""
        quick = f", `{p['scene_set']}` set{size}"
    else:
        quick = ", 6 s scenes at 256×160" if p.get("quick") else ""
    return (
        f"synthetic, {p['n_scenes']} scenes ({count(p['frames'])} frames, {seed_text}{quick}), "
        f"{p['depth']} depth, {p['labels']} labels"
    )


def spread(r: dict, quantity: str) -> str:
    """A rate over seeds: ``mean ± std`` when the row has several seeds (``<quantity>_mean`` / ``_std``
    parameters), else the single value."""
    st = r["stats"].get(quantity)
    mean, std = r["params"].get(f"{quantity}_mean"), r["params"].get(f"{quantity}_std")
    if st is None or st["n"] <= 1 or mean is None or std is None:
        return num(med(r, quantity))
    return f"{mean:.2f} ± {std:.2f}"


def _obstacles(r: dict) -> str:
    p = r["params"]
    if "obstacles_total" in p:  # multi-seed layout: totals over seeds, moving obstacles among them
        text = f"{count(p['obstacles_detected_total'])} of {count(p['obstacles_total'])}"
        if "moving_obstacles_total" in p:
            moving = (count(p["moving_obstacles_detected_total"]), count(p["moving_obstacles_total"]))
            text += f" (moving: {moving[0]} of {moving[1]})"
        return text
    return f"{count(med(r, 'obstacles_detected'))} of {count(med(r, 'obstacles'))}"


def _counts(r: dict) -> str:
    p = r["params"]
    keys = ("tp", "fp", "tn", "fn")
    if all(f"{k}_total" in p for k in keys):
        return " / ".join(count(p[f"{k}_total"]) for k in keys)
    return " / ".join(count(med(r, k)) for k in keys)


def _fn_split(r: dict) -> str:
    p = r["params"]
    if "fn_no_estimate_total" in p:
        return f"{count(p['fn_no_estimate_total'])} / {count(p['fn_wrong_estimate_total'])}"
    return f"{count(med(r, 'fn_no_estimate'))} / {count(med(r, 'fn_wrong_estimate'))}"


def _spread_note(doc: dict) -> str:
    multi = any(r["stats"].get("precision", {}).get("n", 0) > 1 for r in doc["rows"])
    return "Rates: mean ± std over seeds (each seed scored on its own); counts: totals. " if multi else ""


def render_accuracy(load: Callable[[str], dict]) -> str:
    """README "Results": the paper beside ttclab (static-world labels; true-motion for the first config)."""
    doc = load("bench_accuracy")
    syn = rows(doc, data="synthetic")
    body = [
        [
            "paper (SuperPoint+SuperGlue, UniDepth, XM) — *cited from the paper*",
            "M3ED, 12 Spot sequences",
            PAPER["precision"],
            PAPER["recall"],
            PAPER["action_success"],
            PAPER["obstacles"],
        ]
    ]
    first = syn[0]["params"]["config"] if syn else None
    for r in syn:
        p = r["params"]
        if p["labels"] != "static-world" and p["config"] != first:
            continue
        body.append(
            [
                p["description"],
                _synthetic_data(r),
                spread(r, "precision"),
                spread(r, "recall"),
                spread(r, "action_success"),
                _obstacles(r),
            ]
        )
    head = ["configuration", "data", "precision", "recall", "action success", "obstacles"]
    text = table(head, body, ["---", "---", ":-:", ":-:", ":-:", ":-:"])
    return text + "\n\n" + _spread_note(doc) + caption(doc)


def _rgb_view_recall(r: dict) -> str:
    """Recall against the labels of the depth-gt points inside the RGB image ("—" where not measured)."""
    return spread(r, "recall_rgb_view") if math.isfinite(med(r, "recall_rgb_view")) else "—"


def render_accuracy_full(load: Callable[[str], dict]) -> str:
    """docs/reproduce_m3ed.md: every configuration and label set, with the counts and the FN split."""
    doc = load("bench_accuracy")
    body = [
        [
            "paper (SuperPoint+SuperGlue, UniDepth, XM) — *cited from the paper*",
            "M3ED, 12 Spot evaluation sequences",
            PAPER["precision"],
            PAPER["recall"],
            PAPER["action_success"],
            PAPER["obstacles"],
            PAPER["counts"],
            "—",
        ]
    ]
    for r in rows(doc, data="synthetic"):
        p = r["params"]
        body.append(
            [
                f"{p['description']} (`{p['config']}`)",
                _synthetic_data(r),
                spread(r, "precision"),
                spread(r, "recall"),
                _rgb_view_recall(r),
                spread(r, "action_success"),
                _obstacles(r),
                _counts(r),
                _fn_split(r),
            ]
        )
    head = [
        "configuration",
        "data",
        "precision",
        "recall",
        "recall, RGB view",
        "action success",
        "obstacles",
        "TP / FP / TN / FN",
        "FN: no estimate / wrong",
    ]
    align = ["---", "---", ":-:", ":-:", ":-:", ":-:", ":-:", ":-:", ":-:"]
    return table(head, body, align) + "\n\n" + _spread_note(doc) + caption(doc)


def render_accuracy_long(load: Callable[[str], dict]) -> str:
    """README: the full-length scenes whose pedestrians come late (every configuration, depth, label set)."""
    doc = load("bench_accuracy_long")
    body = [
        [
            f"`{r['params']['config']}`",
            _synthetic_data(r),
            spread(r, "precision"),
            spread(r, "recall"),
            spread(r, "action_success"),
            _obstacles(r),
            _counts(r),
        ]
        for r in rows(doc, data="synthetic")
    ]
    head = ["configuration", "data", "precision", "recall", "action success", "obstacles",
            "TP / FP / TN / FN"]  # fmt: skip
    align = ["---", "---", ":-:", ":-:", ":-:", ":-:", ":-:"]
    return table(head, body, align) + "\n\n" + _spread_note(doc) + caption(doc)


def render_tum_keypoint(load: Callable[[str], dict]) -> str:
    """Per-keypoint TTC on TUM fr1/xyz (real) against Kinect depth + mocap."""
    doc = load("bench_accuracy")
    body = []
    # newer results also hold frame alarms (xyz and rpy) and the frame-TTC agreement with the mocap truth
    extra = any("alarms" in r["stats"] for r in rows(doc, data="tum_fr1_xyz"))
    for r in rows(doc, data="tum_fr1_xyz"):
        line = [
            f"{r['params']['description']} (`{r['params']['config']}`)",
            f"{100 * med(r, 'median_rel_error'):.1f} %",
            count(med(r, "keypoint_ttcs")),
            f"{med(r, 'median_ttc_s'):.2f} s vs {med(r, 'median_ttc_gt_s'):.2f} s",
        ]
        if extra:
            rpy = rows(doc, data="tum_fr1_rpy", config=r["params"]["config"])
            within = med(r, "frame_ttc_within_25pct")
            line += [
                "n/a" if not math.isfinite(within) else f"{100 * within:.0f} %",
                f"{count(med(r, 'alarms'))} / {count(med(rpy[0], 'alarms')) if rpy else 'n/a'}",
            ]
        body.append(line)
    head = [
        "configuration (Kinect depth as depth back-end, ground rule off)",
        "median relative error",
        "keypoint TTCs",
        "median TTC vs ground truth",
    ]
    align = ["---", ":-:", ":-:", ":-:"]
    target = "Target: median relative error ≤ 15 %. "
    if extra:
        head += ["frame TTC within 25 % of mocap truth (xyz)", "alarms xyz / rpy"]
        align += [":-:", ":-:"]
        target = (
            "Targets: median relative error ≤ 15 %; frame TTC within 25 % of the mocap truth (5th-percentile "
            "pixel TTC) on ≥ 80 % of the frames with an estimate; zero alarms on xyz and rpy. "
        )
    return table(head, body, align) + "\n\n" + target + caption(doc)


# ----------------------------------------------------------------------------- speed tables
def render_sba(load: Callable[[str], dict]) -> str:
    """The like-for-like SBA table (bench_sba): same start, matched stopping."""
    doc = load("bench_sba")
    tol = doc["meta"].get("rel_tol", 1e-8)
    body = []
    for r in doc["rows"]:
        p = r["params"]
        start = p["start"] if p["start"] != "random" else f"random (seed {p['start_seed']})"
        c, lm, sp = med(r, "cert_ms"), med(r, "reduced_lm_ms"), med(r, "scipy_ms")
        body.append(
            [
                str(p["tracks"]),
                str(p["window"]),
                start,
                sig(med(r, "cert_robust_ms")),
                sig(c),
                f"{p['rank']} / {'yes' if p['certified'] else 'no'}",
                sig(lm) if math.isfinite(lm) else "not reached",
                sig(sp) if math.isfinite(sp) else "not reached",
                sig(sp / lm) if math.isfinite(sp / lm) else "—",
                sig(c / lm) if math.isfinite(c / lm) else "—",
                f"{med(r, 'reduced_lm_cost_excess'):.0e} / {med(r, 'scipy_cost_excess'):.0e}",
            ]
        )
    head = [
        "tracks",
        "window",
        "start",
        "certified + robust loop ms",
        "certified ms",
        "rank / certified",
        "reduced LM ms",
        "full scipy ms",
        "elimination buys (scipy / LM)",
        "certification costs (cert / LM)",
        "final cost excess LM / scipy",
    ]
    align = [":-:"] * 3 + ["-:"] * 8
    note = (
        f"Times are medians of {doc['repeats']} runs (scipy: {doc['meta'].get('local_repeats')}), "
        "one thread. "
        f"All three solvers minimise the same cost on the same inlier tracks from the same start; a local "
        f"solver's time is the time until its cost is within {tol:g} relative of the best cost any solver "
        f'reached on that window ("not reached": it stopped in a local minimum or at its limit); the '
        f'certified solver\'s time is its whole run, certificate included. "certified + robust loop" is the '
        f"pipeline's call (outlier rounds on) on the full window. Cost excess = final cost / best − 1. "
    )
    return table(head, body, align) + "\n\n" + note + caption(doc)


def _sba_summary(doc: dict) -> str:
    um = [r for r in doc["rows"] if r["params"]["start"] == "umeyama"]
    cert = [med(r, "cert_robust_ms") for r in um]
    elim = [med(r, "scipy_ms") / med(r, "reduced_lm_ms") for r in um]
    ccost = [med(r, "cert_ms") / med(r, "reduced_lm_ms") for r in um]
    n_cert = sum(1 for r in doc["rows"] if r["params"]["certified"])
    tr = sorted({r["params"]["tracks"] for r in um})
    wi = sorted({r["params"]["window"] for r in um})
    fin = [x for x in elim if math.isfinite(x)]
    return (
        f"{sig(min(cert))}–{sig(max(cert))} ms per window ({tr[0]}–{tr[-1]} tracks, window {wi[0]}–{wi[-1]}, "
        f"robust loop on), certified in {n_cert} of {len(doc['rows'])} solves; "
        "from the same closed-form start "
        f"landmark elimination buys {sig(min(fin))}–{sig(max(fin))}× (full scipy with analytic Jacobian / "
        f"reduced LM) and certification costs {sig(min(ccost))}–{sig(max(ccost))}× (certified / reduced LM); "
        f"table below"
    )


def _backend_summary(doc: dict) -> str:
    rows = {r["params"].get("preset", "default"): r for r in doc["rows"]}
    r = rows.get("default", doc["rows"][0])
    p = r["params"]
    stages = [("sba_ms", "SBA"), ("refine_ms", "pose refinement"), ("expansion_ms", "optical expansion"),
              ("decision_ms", "decision")]  # fmt: skip
    parts = ", ".join(f"{name} {sig(med(r, key))}" for key, name in stages if key in r["stats"])
    out = (
        f"{sig(med(r, 'total_ms'))} ms median per frame for `{p.get('preset', 'default')}` ({p['tracks']} "
        f"tracks, window {p['window']}, one thread; {parts} ms)"
    )
    if "paper" in rows and r is not rows["paper"]:
        pp = rows["paper"]
        ratio = med(r, "total_ms") / med(pp, "total_ms")
        out += f"; `paper` {sig(med(pp, 'total_ms'))} ms in the same run (`default` / `paper` = {ratio:.2f}×)"
    if p.get("preset", "default") == "default":
        out += " (target: ≤ 3 ms)"
    return out


def _features_summary(doc: dict) -> str:
    parts = [
        f"{r['params']['frontend']} {sig(med(r, 'detect_ms'))} + {sig(med(r, 'match_ms'))} ms"
        for r in doc["rows"]
    ]
    return ", ".join(parts) + " (detect + match)"


def _pipeline_summary(doc: dict) -> str:
    parts = []
    for r in doc["rows"]:
        ms = med(r, "ms_total")
        parts.append(f"{r['params']['frontend']} {sig(ms)} ms = {sig(1e3 / ms)} fps")
    gpu = "GPU: not measured" if not doc["meta"].get("cuda") else "CUDA present"
    return "; ".join(parts) + f" (target ≥ 5 fps); {gpu}"


def _depth_summary(doc: dict) -> str:
    return ", ".join(
        f"{r['params']['backend']} {r['params']['input']} {sig(med(r, 'ms'))} ms" for r in doc["rows"]
    )


def _synthetic_summary(doc: dict) -> str:
    return ", ".join(
        f"{sig(med(r, 'wall_ms_per_frame'))} ms/frame at {r['params']['rgb_size']}" for r in doc["rows"]
    )


def render_benchmarks(load: Callable[[str], dict]) -> str:
    """README "Benchmarks": one line per benchmark, each with its command and measurement conditions."""
    spec = [
        ("bench_sba", "certified SBA vs local solvers (like for like)", _sba_summary),
        ("bench_backend", "geometry back-end per frame (synthetic stream)", _backend_summary),
        ("bench_features", "keypoints at 640×400 (TUM frames resized)", _features_summary),
        (
            "bench_pipeline",
            "whole pipeline per frame (synthetic forest, cached simulated-monocular depth)",
            _pipeline_summary,
        ),
        (
            "bench_depth",
            "depth back-ends (Depth Anything V2 Small: random weights, onnxruntime)",
            _depth_summary,
        ),
        ("bench_synthetic", "synthetic scene generation", _synthetic_summary),
    ]
    body = []
    for name, what, fn in spec:
        d = load(name)
        m = d["machine"]
        la = f"{m['load_average_start'][0]:.1f} → {m['load_average_end'][0]:.1f}"
        body.append(
            [what, fn(d), f"`{d['command']}`", f"{d['date_utc'][:10]}, {m['cores']} cores, load {la}"]
        )
    head = ["what", "result (median of repeats)", "command", "measured (date, cores, load average)"]
    return table(head, body) + "\n\nRegenerate: `python scripts/render_results.py`."


def render_pipeline(load: Callable[[str], dict]) -> str:
    """docs: per-stage median ms of the whole pipeline, per front-end."""
    doc = load("bench_pipeline")
    stages = [k for k in doc["rows"][0]["stats"] if k.startswith("ms_")] if doc["rows"] else []
    body = []
    for r in doc["rows"]:
        ms = med(r, "ms_total")
        body.append([r["params"]["frontend"]] + [sig(med(r, s)) for s in stages] + [sig(1e3 / ms)])
    head = ["front-end"] + [s.removeprefix("ms_") + " ms" for s in stages] + ["fps"]
    p = doc["rows"][0]["params"] if doc["rows"] else {}
    note = (
        f"Synthetic forest at scale {p.get('scale')}, {p.get('frames')} frames, depth "
        f"{p.get('depth')}; medians over the frames after the first window. GPU: "
        f"{'CUDA present' if doc['meta'].get('cuda') else 'not measured (no GPU)'}. "
    )
    return table(head, body, ["---"] + ["-:"] * (len(head) - 1)) + "\n\n" + note + caption(doc)


def render_alarm_probability(load: Callable[[str], dict]) -> str:
    """docs: precision / recall / F1 against the obstacle rule's alarm threshold (tuning vs check)."""
    doc = load("bench_alarm_probability")
    meta = doc["meta"]
    groups = [g for g in ("tuning", "check") if rows(doc, group=g)]
    body = []
    for r in rows(doc, group=groups[0]) if groups else []:
        thr = r["params"]["alarm_probability"]
        cells = [f"{thr:g}" + (" (chosen)" if thr == meta.get("chosen") else "")]
        for g in groups:
            (c,) = rows(doc, group=g, alarm_probability=thr)
            digits = {"precision": 2, "recall": 2, "f1": 3, "action_success": 2}  # F1 decides: 3 decimals
            cells += [num(med(c, k), d) for k, d in digits.items()]
        body.append(cells)
    head = ["P(TTC < 1 s) >"] + [f"{g} {k}" for g in groups for k in ("P", "R", "F1", "action")]
    lo = meta.get("min_threshold")
    floor = f" among the thresholds ≥ {lo:g} (below 0.5 the rule alarms on ignorance)" if lo else ""
    note = (
        f"`default`, {meta.get('depth')} depth, true-motion labels, every threshold scored from the same "
        f"runs' stored P(TTC < 1 s). Tuning: forest seed 0 + `{meta.get('scene_set')}` seeds "
        f"{' '.join(map(str, meta.get('tuning_seeds', [])))}; check (never used for the choice): seeds "
        f"{' '.join(map(str, meta.get('check_seeds', [])))}; counts pooled over the scenes. Chosen: the "
        f"highest tuning F1{floor}, {meta.get('chosen'):g} (the `default` preset's value). "
    )
    return table(head, body, ["---"] + ["-:"] * (len(head) - 1)) + "\n\n" + note + caption(doc)


def render_action_by_scene(load: Callable[[str], dict]) -> str:
    """README: correct primitives per scene preset of the first configuration (totals over seeds)."""
    doc = load("bench_accuracy")
    syn = [r for r in rows(doc, data="synthetic") if r["params"]["labels"] == "true-motion"]
    if not syn or not any(k.startswith("action_tp__") for k in syn[0]["params"]):
        return "*(not measured: rerun `benchmarks/bench_accuracy.py`)*"
    first = syn[0]["params"]["config"]
    cols = [r for r in syn if r["params"]["config"] == first]
    presets = [k.split("__", 1)[1] for k in cols[0]["params"] if k.startswith("action_tp__")]
    body = []
    for preset in presets:
        cells = [f"`{preset}`"]
        for r in cols:
            tp, ok = r["params"].get(f"action_tp__{preset}"), r["params"].get(f"action_correct__{preset}")
            cells.append(f"{ok} of {tp}" if tp else "—")
        body.append(cells)
    head = ["scene"] + [f"`{first}`, {r['params']['depth']} depth" for r in cols]
    note = (
        f"Correct primitives (m · m_gt > 0) among the true-positive frames, true-motion labels, totals over "
        f"seeds {cols[0]['params']['seeds']}. "
    )
    return table(head, body, ["---"] + [":-:"] * len(cols)) + "\n\n" + note + caption(doc)


def render_backend_stages(load: Callable[[str], dict]) -> str:
    """README: the back-end's stages per preset, in ms and as shares of `paper`'s total of the same run."""
    doc = load("bench_backend")
    by = {r["params"].get("preset", "default"): r for r in doc["rows"]}
    if "paper" not in by or len(by) < 2:
        return "*(not measured: rerun `benchmarks/bench_backend.py` with the `paper` preset)*"
    stages = [("track_update_ms", "track update"), ("window_ms", "window"), ("sba_ms", "SBA (+ movers)"),
              ("refine_ms", "pose refinement"), ("expansion_ms", "optical expansion"),
              ("decision_ms", "decision"), ("total_ms", "total")]  # fmt: skip
    presets = [p for p in by if p != "paper"] + ["paper"]
    base = med(by["paper"], "total_ms")
    body = [[name] + [f"{med(by[p], key):.2f} ({med(by[p], key) / base:.2f})" for p in presets]
            for key, name in stages if all(key in by[p]["stats"] for p in presets)]  # fmt: skip
    head = ["stage"] + [f"`{p}` ms (share of `paper`'s total)" for p in presets]
    note = (
        f"Median ms per frame over {by['paper']['stats']['total_ms']['n']} frames, "
        f"{by['paper']['params']['tracks']} tracks, window {by['paper']['params']['window']}, one thread; "
        "the presets run interleaved frame by frame on the same stream. "
    )
    return table(head, body, ["---"] + [":-:"] * len(presets)) + "\n\n" + note + caption(doc)


RENDERERS: dict[str, Callable[[Callable[[str], dict]], str]] = {
    "accuracy": render_accuracy,
    "backend_stages": render_backend_stages,
    "action_by_scene": render_action_by_scene,
    "accuracy_full": render_accuracy_full,
    "accuracy_long": render_accuracy_long,
    "tum_keypoint": render_tum_keypoint,
    "sba": render_sba,
    "benchmarks": render_benchmarks,
    "pipeline": render_pipeline,
    "alarm_probability": render_alarm_probability,
}


# ----------------------------------------------------------------------------- driver
def render_text(text: str, load: Callable[[str], dict], source: str = "<text>") -> str:
    """Replace the content of every results block of ``text``; unknown block names are an error."""

    def sub(m: re.Match) -> str:
        name = m.group(2)
        if name not in RENDERERS:
            raise SystemExit(
                f"render_results: {source}: unknown results block {name!r}; known: {sorted(RENDERERS)}"
            )
        return f"{m.group(1)}{RENDERERS[name](load).rstrip()}\n{m.group(4)}"

    return BLOCK.sub(sub, text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", help=f"Markdown files (default: {' '.join(DEFAULT_FILES)})")
    ap.add_argument("--results", default=str(REPO_ROOT / "benchmarks" / "results"), help="folder of *.json")
    ap.add_argument("--check", action="store_true", help="exit 1 if any file would change; write nothing")
    args = ap.parse_args(argv)
    load = Results(Path(args.results))
    files = [Path(f) for f in args.files] or [REPO_ROOT / f for f in DEFAULT_FILES]
    stale = []
    for path in files:
        if not path.is_file():
            raise SystemExit(f"render_results: {path} not found")
        old = path.read_text()
        new = render_text(old, load, str(path))
        if new != old:
            stale.append(path)
            if not args.check:
                path.write_text(new)
    for path in stale:
        print(f"{'would change' if args.check else 'updated'}: {path}")
    return 1 if (args.check and stale) else 0


if __name__ == "__main__":
    sys.exit(main())
