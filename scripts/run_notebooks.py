"""Execute every notebook in notebooks/ with papermill (default parameters = embedded data).

Executed copies go to notebooks/executed/ (git-ignored); figures land in figures/. Exits non-zero when a
notebook fails or exceeds its time budget.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import papermill as pm

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="notebook name fragments to run (default: all)")
    parser.add_argument("--budget-s", type=float, default=180.0, help="per-notebook wall-clock budget")
    args = parser.parse_args()
    notebooks = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
    if args.names:
        notebooks = [nb for nb in notebooks if any(n in nb.name for n in args.names)]
    if not notebooks:
        print("no notebooks found", file=sys.stderr)
        return 1
    out_dir = ROOT / "notebooks" / "executed"
    out_dir.mkdir(parents=True, exist_ok=True)
    failures, rows = [], []
    for nb in notebooks:
        t0 = time.perf_counter()
        try:
            pm.execute_notebook(
                str(nb), str(out_dir / nb.name), kernel_name="python3", cwd=str(nb.parent),
                progress_bar=False, execution_timeout=int(args.budget_s * 2),
            )
            status = "ok"
        except Exception as exc:  # papermill raises PapermillExecutionError with the failing cell
            status = f"FAILED: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            failures.append(nb.name)
        dt = time.perf_counter() - t0
        if status == "ok" and dt > args.budget_s:
            status = f"FAILED: over budget ({dt:.0f} s > {args.budget_s:.0f} s)"
            failures.append(nb.name)
        rows.append((nb.name, dt, status))
        print(f"{nb.name:40s} {dt:7.1f} s  {status}", flush=True)
    print(f"notebooks: {len(rows) - len(failures)} passed, {len(failures)} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
