"""The obstacle rule's alarm threshold, chosen on the tuning scenes: precision / recall / F1 against it.

    python benchmarks/bench_alarm_probability.py [--tuning-seeds 1] [--check-seeds 2 3] [--quick]
        [--depth simulated-monocular] [--jobs 2] [--work DIR] [--out DIR]

Runs the ``default`` configuration once on the tuning scenes: the tuning scene (forest seed 0, the
``tuning`` set) and ttclab's evaluation set (``eval``, or ``eval-quick`` with ``--quick``) with the tuning
seeds. Every frame stores P(TTC < 1 s) of its most threatening obstacle (frames.csv ``p_alarm``), so one
run scores every threshold (``ttclab.evaluate.probability_sweep``). Prints precision, recall, F1 and action
success at each threshold of the grid (true-motion labels) and the choice: the threshold of the highest F1
on the tuning scenes (ties: the higher threshold) among those of at least ``--min-threshold`` (0.5). Below
0.5 the rule alarms on ignorance: P(TTC < 1 s) tends to 0.5 as the obstacle's error grows, so a frame
whose estimate says "probably not closing, but unsure" would alarm (TUM fr1/rpy frame 39, P 0.35–0.38,
where nothing approaches). The ``--check-seeds`` columns are printed beside it for
information only and never enter the choice; the preset's value (``decision.obstacles.alarm_probability``
in ttclab/configs/default.yaml) is the choice of this script.

Writes benchmarks/results/bench_alarm_probability.json: one row per threshold and scene group (tuning,
check), with the counts; the chosen threshold in the meta (`chosen`).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import add_out_argument, write_results
from bench_accuracy import variant_config

from ttclab import evaluate, experiments

GRID = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


def run_group(specs: list[tuple], conf, work: Path, jobs: int) -> list[Path]:
    """Synthesize the scenes of ``specs`` and run ``conf`` on them (complete runs are reused)."""
    scenes = experiments.synthesize_scenes(specs, work / "scenes", jobs=jobs)
    tag = f"default_{conf.depth}"
    # a reused work folder: finished runs of this configuration and code are kept, others replaced
    return experiments.run_many(conf, scenes, work / "runs" / tag, jobs=jobs, names=[s.name for s in scenes],
                                overwrite=True)


def choose(sweep, min_threshold: float = 0.5) -> float:
    """The threshold of the highest F1 among those >= ``min_threshold`` (the higher threshold on a tie)."""
    thr = sweep["alarm_probability"].to_numpy(float)
    f1 = np.where(thr >= min_threshold - 1e-12, sweep["f1"].to_numpy(float), np.nan)
    if not np.isfinite(f1).any():
        raise SystemExit(f"bench_alarm_probability: no threshold of the grid is >= {min_threshold}")
    best = np.flatnonzero(np.isclose(f1, np.nanmax(f1), rtol=0, atol=1e-12))
    return float(thr[best[-1]])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tuning-seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--check-seeds", type=int, nargs="*", default=[2, 3])
    ap.add_argument("--quick", action="store_true", help="the CI-sized eval-quick set (<= 4 s, 256x160)")
    ap.add_argument("--depth", default="simulated-monocular")
    ap.add_argument("--min-threshold", type=float, default=0.5,
                    help="lowest threshold the choice may take (below 0.5 the rule alarms on ignorance)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--work", default=None, help="work folder, kept (default: a temporary folder, removed)")
    add_out_argument(ap)
    args = ap.parse_args(argv)
    if set(args.tuning_seeds) & set(args.check_seeds):
        raise SystemExit("bench_alarm_probability: a seed cannot be both a tuning and a check seed")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work or tmp)
        t0 = time.perf_counter()
        scene_set = "eval-quick" if args.quick else "eval"
        conf = variant_config("default", args.depth, work)
        labels = str(work / "labels")
        ec = evaluate.EvalConfig(label_cache_dir=labels, label_source="truth-true", column="run")
        groups = {"tuning": experiments.scene_specs("tuning")
                  + experiments.scene_specs(scene_set, seeds=tuple(args.tuning_seeds))}  # fmt: skip
        if args.check_seeds:
            groups["check"] = experiments.scene_specs(scene_set, seeds=tuple(args.check_seeds))
        sweeps = {g: evaluate.probability_sweep(ec, run_group(s, conf, work, args.jobs), GRID)
                  for g, s in groups.items()}  # fmt: skip
        seconds = time.perf_counter() - t0
    chosen = choose(sweeps["tuning"], args.min_threshold)
    print(f"\n`default`, {args.depth} depth, true-motion labels; tuning: forest seed 0 + {scene_set} seeds "
          f"{args.tuning_seeds}; check (not used for the choice): {scene_set} seeds {args.check_seeds}\n")
    head = f"{'P(TTC<1s) >':>12} | {'tuning P':>8} {'R':>6} {'F1':>6} {'action':>6}"
    if "check" in sweeps:
        head += f" | {'check P':>7} {'R':>6} {'F1':>6} {'action':>6}"
    print(head)
    for i, thr in enumerate(GRID):
        line = ""
        for g in sweeps:
            r = sweeps[g].iloc[i]
            line += f" | {r.precision:>8.3f} {r.recall:>6.3f} {r.f1:>6.3f} {r.action_success:>6.3f}"
        mark = f"   <- chosen (highest tuning F1 at >= {args.min_threshold:g})" if thr == chosen else ""
        print(f"{thr:>12.2f}{line}{mark}")
    print(f"\nchosen alarm_probability: {chosen:g}; the preset has "
          f"{conf.decision.obstacles.alarm_probability:g}")
    rows = [{"group": g, "alarm_probability": float(r.alarm_probability),
             **{k: [float(r[k])] for k in ("precision", "recall", "f1", "action_success")},
             "tp": int(r.tp), "fp": int(r.fp), "fn": int(r.fn), "obstacles": int(r.obstacles),
             "obstacles_detected": int(r.obstacles_detected)}
            for g, sw in sweeps.items() for _, r in sw.iterrows()]  # fmt: skip
    write_results("bench_alarm_probability", rows, repeats=1, out_dir=args.out,
                  meta={"note": "one run per scene (deterministic); every threshold scored from its p_alarm",
                        "chosen": chosen, "min_threshold": args.min_threshold,
                        "scene_set": scene_set, "tuning_seeds": args.tuning_seeds, "depth": args.depth,
                        "check_seeds": args.check_seeds, "seconds": seconds})  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
