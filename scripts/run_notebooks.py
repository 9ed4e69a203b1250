"""Execute every notebook in notebooks/ with papermill (default parameters = embedded data).

A CI run leaves the work tree as it was: the executed copies, the figures (``TTCLAB_FIGURES_DIR``) and the
kernels' temporary files (``TMPDIR``) all go to one temporary folder that is removed at the end, whether the
notebooks pass or fail. Exits non-zero when a notebook fails or exceeds its time budget.

    python scripts/run_notebooks.py                    # CI: run all, keep nothing
    python scripts/run_notebooks.py 05 06              # only notebooks whose name contains 05 or 06
    python scripts/run_notebooks.py --keep-executed D  # keep the executed copies in D
    python scripts/run_notebooks.py --write-figures    # rebuild the committed figures/ (+ TUM variants)

Run it with the environment's Python (``source .venv/bin/activate``): papermill's ``python3`` kernel is the
interpreter that runs this script.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import papermill as pm

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "figures"

#: Extra executions of --write-figures: (notebook, run label, parameters, real clip given as sequence_path).
#: The committed figures 01_tum_* and 03_*_tum.png come from these.
FIGURE_VARIANTS: list[tuple[str, str, dict, str]] = [
    ("01_dataset.ipynb", "01_dataset_tum", {"out_prefix": "01_tum"}, "tum_fr1_xyz_first37"),
    ("03_keypoints.ipynb", "03_keypoints_tum", {}, "tum_fr1_xyz_first37"),
]


def _jobs(notebooks: list[Path], write_figures: bool) -> list[tuple[Path, str, dict]]:
    jobs = [(nb, nb.stem, {}) for nb in notebooks]
    if write_figures:
        from ttclab.data.fetch import clip_path

        chosen = {nb.name for nb in notebooks}
        for name, label, params, clip in FIGURE_VARIANTS:
            if name in chosen:
                params = {**params, "sequence_path": str(clip_path(clip))}
                jobs.append((ROOT / "notebooks" / name, label, params))
    return jobs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="notebook name fragments to run (default: all)")
    # 300 s: the slowest CI-sized notebooks (05 evaluation, 06 ablations) take 130 s on a fast 2-core machine
    # and 210–290 s on a slow one (2.5x slower per core); all seven together take 6–13 minutes
    parser.add_argument("--budget-s", type=float, default=300.0, help="per-notebook wall-clock budget")
    parser.add_argument("--keep-executed", metavar="DIR", default=None,
                        help="write the executed notebooks to DIR (default: a temporary folder, removed)")
    parser.add_argument("--write-figures", action="store_true",
                        help="write the figures into figures/ (the committed ones) instead of a temporary "
                             "folder, including the real-data variants")
    args = parser.parse_args(argv)
    notebooks = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
    if args.names:
        notebooks = [nb for nb in notebooks if any(n in nb.name for n in args.names)]
    if not notebooks:
        print("no notebooks found", file=sys.stderr)
        return 1
    scratch = Path(tempfile.mkdtemp(prefix="ttclab_notebooks_"))
    saved_env = {k: os.environ.get(k) for k in ("TTCLAB_FIGURES_DIR", "TMPDIR")}
    try:
        out_dir = Path(args.keep_executed) if args.keep_executed else scratch / "executed"
        fig_dir = FIGURES if args.write_figures else scratch / "figures"
        kernel_tmp = scratch / "tmp"
        for d in (out_dir, fig_dir, kernel_tmp):
            d.mkdir(parents=True, exist_ok=True)
        # the kernels inherit this environment: figures and temporary files of the run stay in `scratch`
        os.environ["TTCLAB_FIGURES_DIR"] = str(fig_dir)
        os.environ["TMPDIR"] = str(kernel_tmp)
        failures, rows = [], []
        for nb, label, params in _jobs(notebooks, args.write_figures):
            t0 = time.perf_counter()
            try:
                pm.execute_notebook(
                    str(nb), str(out_dir / f"{label}.ipynb"), parameters=params, kernel_name="python3",
                    cwd=str(nb.parent), progress_bar=False, execution_timeout=int(args.budget_s * 2),
                )
                status = "ok"
            except pm.PapermillExecutionError as exc:  # the failing cell's exception, not papermill's banner
                status = f"FAILED in cell [{exc.exec_count}]: {exc.ename}: {exc.evalue}"
                failures.append(label)
            except Exception as exc:
                lines = [ln for ln in str(exc).splitlines() if ln.strip()]
                status = f"FAILED: {type(exc).__name__}: {lines[0] if lines else ''}"
                failures.append(label)
            dt = time.perf_counter() - t0
            if status == "ok" and dt > args.budget_s:
                status = f"FAILED: over budget ({dt:.0f} s > {args.budget_s:.0f} s)"
                failures.append(label)
            rows.append((label, dt, status))
            print(f"{label:40s} {dt:7.1f} s  {status}", flush=True)
        print(f"notebooks: {len(rows) - len(failures)} passed, {len(failures)} failed")
        if args.write_figures:
            print(f"figures written to {fig_dir}")
        return 1 if failures else 0
    finally:
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
