"""Experiments over many sequences: scene sets (defined once), parallel runs, sweeps, the demo.

* :data:`SCENE_SETS` / :func:`scene_specs` — the synthetic scene sets used by the demo, the notebooks and the
  benchmarks (a tuning scene is never evaluated, as the paper tunes on ``spot_forest_easy_1`` only);
* :func:`synthesize_scenes` — generate (or reuse) them in parallel processes;
* :func:`run_many` — one pipeline run per sequence, in processes (``--jobs N``) or on ``dask.distributed``;
* :func:`sweep` — an ablation: one run per value of a (dotted) config field, evaluated;
* :func:`demo` — the main job on embedded data: synthesize, run both presets, evaluate, report.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
from pathlib import Path

import pandas as pd

from ttclab.batch import BatchFailed, RunOutcome, output_names, run_batch, run_many, summary_table
from ttclab.config import PipelineConfig, plain
from ttclab.pipeline import main

__all__ = [
    "EVAL_PRESETS",
    "EVAL_QUICK",
    "SCENE_SETS",
    "add_cli_demo_args",
    "BatchFailed",
    "RunOutcome",
    "add_cli_run_args",
    "cli_demo",
    "cli_run",
    "demo",
    "run_batch",
    "run_many",
    "scene_specs",
    "sweep",
    "synthesize_scenes",
]

# every evaluation preset: the first four, then the scenes of issue 9 part 7 (near range, moving obstacles,
# a bright background, fast yaw)
EVAL_PRESETS = (
    "forest",
    "wall-approach",
    "crossing-pedestrian",
    "stand-still",
    "near-miss",
    "filling-view",
    "approaching-pedestrian",
    "bright-background",
    "fast-yaw",
)

# "eval-quick": a CI-sized version of each evaluation preset (<= 4 s at 256x160, its main event moved
# early with ``event_s``); forest is left out (its first approach ends at ~4.8 s; near-miss has trunks).
# The stand-still scene is cut before the pedestrian gets within 3 s: nothing closes, no frame may alarm.
EVAL_QUICK: dict[str, dict] = {
    "wall-approach": {"event_s": 3.4},
    "crossing-pedestrian": {"event_s": 2.8},
    "stand-still": {},
    "near-miss": {"event_s": 2.2},
    "filling-view": {"event_s": 3.2},
    "approaching-pedestrian": {"event_s": 3.2},
    "bright-background": {"event_s": 3.3},
    "fast-yaw": {"event_s": 2.6},
}
EVAL_QUICK_SCENE = {"duration_s": 4.0, "resolution_scale": 0.2}

# name -> [(synthetic preset, seed, {overrides})]; "eval" / "eval-quick" take their seeds from
# scene_specs(seeds=...)
SCENE_SETS: dict[str, list[tuple]] = {
    # the main job on embedded data: a short wall approach, forest and crossing pedestrian at 320x200
    "demo": [
        ("wall-approach", 1, {"speed_mps": 2.0, "duration_s": 5.5}),
        ("forest", 1, {"duration_s": 7.0}),
        ("crossing-pedestrian", 1, {"duration_s": 6.0}),
    ],
    # the tuning scene (never evaluated)
    "tuning": [("forest", 0, {})],
    "tuning-short": [("forest", 0, {"duration_s": 2.0})],
    # short evaluation scenes that fit a CI notebook (< 3 min on 2 cores)
    "ci": [
        ("wall-approach", 1, {"speed_mps": 2.0, "duration_s": 5.5}),
        ("crossing-pedestrian", 1, {"duration_s": 5.0}),
    ],
    "ci-wall": [("wall-approach", 1, {"speed_mps": 2.0, "duration_s": 5.5})],
}


def scene_specs(name: str, seeds=(1, 2)) -> list[tuple]:
    """The scene specs ``[(preset, seed, {overrides})]`` of a named set.

    ``"eval"`` = every evaluation preset (``EVAL_PRESETS``) with each of ``seeds``; ``"eval-quick"`` = the
    CI-sized version of each (``EVAL_QUICK``: <= 4 s at 256x160) with each of ``seeds``; the other names
    are the fixed sets of ``SCENE_SETS`` (``seeds`` is ignored). The tuning scene (forest seed 0) is in
    neither evaluation set unless ``seeds`` holds 0.
    """
    if name == "eval":
        return [(p, int(s), {}) for p in EVAL_PRESETS for s in seeds]
    if name == "eval-quick":
        return [(p, int(s), {**EVAL_QUICK_SCENE, **over}) for p, over in EVAL_QUICK.items() for s in seeds]
    if name not in SCENE_SETS:
        raise ValueError(
            f"unknown scene set {name!r}; expected 'eval', 'eval-quick' or one of {sorted(SCENE_SETS)}"
        )
    return [tuple(s) for s in SCENE_SETS[name]]


# --------------------------------------------------------------------------------------------------------
# sweeps (ablations)


def _value_label(v) -> str:
    s = json.dumps(plain(v)) if not isinstance(v, str) else v
    return "".join(c if c.isalnum() or c in "-._" else "_" for c in s)[:40]


def sweep(
    base_conf: PipelineConfig,
    param: str,
    values,
    seq_paths,
    out_root: str | Path,
    eval_conf=None,
    *,
    jobs: int = 1,
    executor: str = "process",
    frames: int | None = None,
    extra: dict | None = None,
    overwrite: bool = True,
) -> pd.DataFrame:
    """Run an ablation: one pipeline run per value of one (dotted) parameter, evaluated on all sequences.

    Args:
        base_conf: the configuration the sweep starts from.
        param: a dotted PipelineConfig field (``"tracking.window"``, ``"decision.geometry.cpa_max_m"``,
            ``"depth"``, ``"depth_conf.simulated.level"``, ...), or several joined by ``+`` set together
            (e.g. ``"tracking.window+sba.min_tracks"``: each value is then a tuple).
        values: the values to try.
        seq_paths: sequences to run (evaluation sequences).
        out_root: runs go to ``out_root/_runs/<configuration digest>/<sequence>``, one folder per distinct
            configuration: a value that reproduces the base configuration, or one that another sweep into
            the same ``out_root`` ran already, reuses that finished run; each value's evaluation goes to
            ``out_root/<param>=<value>/_eval``.
        eval_conf: ``ttclab.evaluate.EvalConfig`` (default ``EvalConfig()``).
        jobs, executor, frames: as in :func:`run_many`.
        overwrite: replace earlier runs of another base configuration in ``out_root`` (finished runs of
            the same configuration are always reused).
        extra: fixed dotted overrides applied to every run of the sweep.

    Returns:
        DataFrame, one row per value: param, value, precision, recall, action_success, tp, fp, tn, fn,
        obstacles, obstacles_detected, fn_no_estimate, fn_wrong_estimate, ms_per_frame.
    """
    from ttclab import evaluate

    eval_conf = eval_conf or evaluate.EvalConfig()
    keys = param.split("+")
    rows = []
    for v in values:
        vals = v if len(keys) > 1 else (v,)
        if len(vals) != len(keys):
            raise ValueError(f"sweep: parameter {param!r} needs {len(keys)} values per entry, got {v!r}")
        conf = base_conf.replace(**(extra or {}), **dict(zip(keys, vals)))
        run_root = Path(out_root) / f"{param.replace('+', '_')}={_value_label(v)}"
        # one run per distinct configuration (and frame count): sweeps share the base configuration's runs
        config_root = Path(out_root) / "_runs" / (conf.digest() + (f"_f{frames}" if frames else ""))
        runs = run_many(
            conf, seq_paths, config_root, jobs=jobs, executor=executor, frames=frames, overwrite=overwrite
        )
        ev_conf = dataclasses.replace(
            eval_conf, label_cache_dir=eval_conf.label_cache_dir or str(Path(out_root) / "_labels")
        )
        res = evaluate.main(ev_conf, runs, run_root / "_eval")
        ms = pd.concat([pd.read_csv(r / "frames.csv", usecols=["ms_total"]) for r in runs])["ms_total"]
        rows.append(
            {
                "param": param,
                "value": v if not isinstance(v, (list, tuple)) else str(v),
                **res.headline(),
                "ms_per_frame": float(ms.median()),
            }
        )
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------------------
# synthetic scene sets (notebooks, demo, benchmarks)


def _synth_one(args) -> str:
    from ttclab import synthetic

    preset, seed, overrides, folder = args
    conf = synthetic.preset_config(preset, seed=seed, **{"progress": False, **overrides})
    return str(synthetic.main(conf, folder))


def synthesize_scenes(
    specs, root: str | Path, *, jobs: int = 1, progress: bool = True, **overrides
) -> list[Path]:
    """Generate (or reuse) synthetic scenes with ``ttclab.synthetic``, in parallel processes.

    Args:
        specs: ``[(preset, seed), ...]`` or ``(preset, seed, {overrides of this scene})``.
        root: scenes go to ``root/<preset>_s<seed>_<hash of overrides>``; a folder that already holds a
            finished scene (its ``*_truth.h5``) is reused.
        jobs: parallel processes.
        progress: a progress bar over the scenes to generate.
        **overrides: SyntheticConfig fields for every scene (duration_s, resolution_scale, speed_mps, ...).

    Returns:
        the scene folders, in the order of ``specs``.
    """
    from tqdm.auto import tqdm

    tasks, out = [], []
    for spec in specs:
        preset, seed = spec[0], int(spec[1])
        over = {**overrides, **(spec[2] if len(spec) > 2 else {})}
        tag = hashlib.sha1(json.dumps(over, sort_keys=True, default=str).encode()).hexdigest()[:6]
        folder = Path(root) / f"{preset}_s{seed}_{tag}"
        out.append(folder)
        if not (folder.is_dir() and any(folder.glob("*_truth.h5"))):
            tasks.append((preset, seed, over, str(folder)))
    if tasks:
        with tqdm(total=len(tasks), desc="synthesize scenes", unit="scene", disable=not progress) as bar:
            if jobs <= 1 or len(tasks) == 1:
                for t in tasks:
                    _synth_one(t)
                    bar.update(1)
            else:
                import multiprocessing as mp
                from concurrent.futures import ProcessPoolExecutor, as_completed

                with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
                    for f in as_completed([ex.submit(_synth_one, t) for t in tasks]):
                        f.result()
                        bar.update(1)
    return out



# --------------------------------------------------------------------------------------------------------
# demo: the main job on embedded data


DEMO_SCENES = tuple(SCENE_SETS["demo"])


def demo(
    out_dir: str | Path,
    *,
    scenes=DEMO_SCENES,
    duration_s: float | None = None,
    jobs: int = 2,
    frontend: str | None = None,
    depth: str | None = None,
) -> dict:
    """Synthesize a small set of scenes, run the ``default`` and ``paper`` configurations, evaluate, report.

    Args:
        out_dir: everything goes here: ``scenes/``, ``runs/<config>/<scene>/``, ``eval/<config>/``,
            ``figures/``, ``cache/``, and ``summary.csv`` (headline numbers of both configurations).
        scenes: synthetic scenes ``(preset, seed, overrides)`` (default: a short wall approach, forest and
            crossing pedestrian at 320×200).
        duration_s: optional duration override of every scene (shorter = faster).
        jobs: parallel processes over scenes.
        frontend, depth: override the front-end / depth back-end of both configurations.

    Returns:
        dict config name -> EvalResult headline.
    """
    from ttclab import evaluate, report

    out = Path(out_dir)
    over = {"duration_s": duration_s} if duration_s else {}
    print(f"demo: {len(scenes)} synthetic scenes -> {out / 'scenes'}", file=sys.stderr, flush=True)
    scenes = synthesize_scenes(scenes, out / "scenes", jobs=jobs, **over)
    summary = {}
    for name in ("default", "paper"):
        print(f"demo: the {name} configuration: run, evaluate, report", file=sys.stderr, flush=True)
        over = {"cache_dir": str(out / "cache")}
        if frontend:
            over["frontend"] = frontend
        if depth:
            over["depth"] = depth
        conf = PipelineConfig.preset(name, **over)
        runs = run_many(
            conf, scenes, out / "runs" / name, jobs=jobs, names=[Path(s).name for s in scenes], overwrite=True
        )
        ev_conf = evaluate.EvalConfig(label_cache_dir=str(out / "labels"))
        res = evaluate.main(ev_conf, runs, out / "eval" / name)
        report.main(runs, out / "eval" / name, out / "figures" / name)
        summary[name] = res.headline()
    pd.DataFrame(summary).T.to_csv(out / "summary.csv", index_label="config")
    return summary



def int_at_least(minimum: int):
    """argparse ``type=``: an integer >= ``minimum`` (argparse names the flag in its error)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def _conf_from_args(args) -> PipelineConfig:
    conf = PipelineConfig.load(args.config) if args.config else PipelineConfig.preset(args.preset)
    over = {}
    if args.depth is not None:
        from ttclab.depth import BACKENDS

        if args.depth not in BACKENDS:
            raise ValueError(
                f"--depth {args.depth!r}: unknown depth back-end; choose one of {sorted(BACKENDS)}"
            )
        over["depth"] = args.depth
    if args.features is not None:
        from ttclab.features import FRONTENDS

        if args.features not in FRONTENDS:
            raise ValueError(
                f"--features {args.features!r}: unknown keypoint front-end; choose one of {sorted(FRONTENDS)}"
            )
        over["frontend"] = args.features
    if args.window is not None:
        over["tracking.window"] = args.window
    if args.cache:
        over["cache_dir"] = args.cache
    if args.no_progress:
        over["progress"] = False
    return conf.replace(**over) if over else conf


def add_cli_run_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "seq", nargs="+", help="sequence(s): M3ED prefix/folder, synthetic scene folder, TUM folder"
    )
    parser.add_argument("--out", required=True, help="output folder (one sequence) or root (several)")
    parser.add_argument(
        "--config",
        help="PipelineConfig YAML/JSON: an edited copy of ttclab/configs/<preset>.yaml, or a file with a "
        "top-level `preset: paper|default` key and the fields to change",
    )
    parser.add_argument(
        "--preset",
        default="default",
        choices=["default", "paper"],
        help="named configuration when --config is not given",
    )
    parser.add_argument(
        "--depth", help="depth back-end (sensor, simulated-monocular, stereo-sgbm, cache, ...)"
    )
    parser.add_argument(
        "--features", help="keypoint front-end (orb, sift, xfeat-lighterglue, aliked-lightglue)"
    )
    parser.add_argument("--window", type=int_at_least(2), help="sliding-window length in frames (>= 2)")
    parser.add_argument("--frames", type=int_at_least(1), help="only the first N frames (N >= 1)")
    parser.add_argument("--cache", help="depth + feature cache folder")
    parser.add_argument(
        "--jobs", type=int_at_least(1), default=1, help="parallel processes over sequences"
    )
    parser.add_argument("--executor", default="process", choices=["process", "dask"])
    parser.add_argument("--scheduler", help="dask scheduler address (with --executor dask)")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a run of another configuration / changed input / corrupt checkpoint (every sequence)",
    )
    parser.add_argument(
        "--no-gt",
        action="store_true",
        help="run sequences without ground truth (only _data.h5), e.g. with --depth stereo-sgbm",
    )
    parser.add_argument("--no-progress", action="store_true")


def cli_run(args: argparse.Namespace) -> int:
    """Run every sequence (a failing one does not stop the others); print one line per run and, with
    several sequences or a failure, the summary table; exit code 2 when any sequence failed."""
    conf = _conf_from_args(args)
    one = len(args.seq) == 1
    if one and args.executor == "process":  # errors propagate to the CLI's handler (--debug: traceback)
        out = main(conf, args.seq[0], args.out, frames=args.frames, overwrite=args.overwrite,
                   require_ground_truth=not args.no_gt)  # fmt: skip
        status = json.loads((Path(out) / "run.json").read_text()).get("status", "complete")
        outcomes = [RunOutcome(args.seq[0], Path(out), status)]
    else:
        outs = [Path(args.out)] if one else [Path(args.out) / n for n in output_names(args.seq)]
        outcomes = run_batch(
            conf, args.seq, outs, jobs=args.jobs, executor=args.executor, scheduler=args.scheduler,
            frames=args.frames, overwrite=args.overwrite, require_ground_truth=not args.no_gt,
        )  # fmt: skip
    for o in outcomes:
        if o.status == "failed":
            continue
        df = pd.read_csv(o.out / "frames.csv") if (o.out / "frames.csv").is_file() else None
        if df is None:
            print(f"{o.out}: {o.status}")
            continue
        print(
            f"{o.out}: {len(df)} frames, {int(df['alarm'].sum())} alarms, "
            f"{int(df['min_ttc_s'].notna().sum())} with an estimate, "
            f"median {df['ms_total'].median():.1f} ms/frame"
        )
    failed = [o for o in outcomes if o.status == "failed"]
    if one and failed:
        raise ValueError(failed[0].error.split(": ", 1)[-1])  # one sequence: its error, as any command's
    if not one:
        print(summary_table(outcomes))
    if failed:
        print(f"error: {len(failed)} of {len(outcomes)} sequences failed (see the table)", file=sys.stderr)
        return 2
    return 0


def add_cli_demo_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--jobs", type=int_at_least(1), default=2)
    parser.add_argument("--duration", type=float, default=None, help="scene duration override (s)")
    parser.add_argument("--features", default=None)
    parser.add_argument("--depth", default=None)


def cli_demo(args: argparse.Namespace) -> int:
    summary = demo(
        args.out, duration_s=args.duration, jobs=args.jobs, frontend=args.features, depth=args.depth
    )
    for name, h in summary.items():
        print(
            f"{name:8s} precision {h['precision']:.2f} recall {h['recall']:.2f} action success "
            f"{h['action_success']:.2f} obstacles {h['obstacles_detected']}/{h['obstacles']} "
            f"(TP {h['tp']} FP {h['fp']} TN {h['tn']} FN {h['fn']})"
        )
    print(f"tables in {Path(args.out) / 'eval'}, figures in {Path(args.out) / 'figures'}")
    return 0
