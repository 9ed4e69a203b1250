"""Scaled bundle adjustment timings: certified XM-style solver vs the scipy local solver.

For every (tracks, window) pair a random static-world window with 2 % depth-proportional noise
(``ttclab.sba.synthetic_window``) is solved by ``solve_window`` (certified, robust loop on) and by
``solve_window_local`` (scipy least_squares TRF, sparse Jacobian, started at identity — what a local
solver without a prior has) on the certified solver's inlier tracks. Prints median wall time (and CPU
time) per window, the time ratio local / certified and the cost excess local / certified − 1 (≥ 0 means
the certified solver is at least as good). Single thread.

    python benchmarks/bench_sba.py [--repeats 7] [--local-repeats 3] [--tracks 50 200 500 2000]
                                   [--windows 3 5 10] [--init identity]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the target says
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402


def _time(fn, repeats: int) -> tuple[float, float, object]:
    fn()  # warm-up
    wall, cpu, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return statistics.median(wall), statistics.median(cpu), out


def main(argv: list[str] | None = None) -> int:
    from ttclab.sba import SBAConfig, solve_window, solve_window_local, synthetic_window

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--local-repeats", type=int, default=3)
    ap.add_argument("--tracks", type=int, nargs="+", default=[50, 200, 500, 2000])
    ap.add_argument("--windows", type=int, nargs="+", default=[3, 5, 10])
    ap.add_argument("--init", default="identity", help="local solver start: identity | umeyama | random")
    ap.add_argument("--noise", type=float, default=0.02)
    args = ap.parse_args(argv)

    print(f"machine: {platform.platform()} | {platform.processor() or platform.machine()} | "
          f"os.cpu_count={os.cpu_count()} | python {platform.python_version()} | single thread")  # fmt: skip
    print("note: timings on a shared machine vary; compare the ratios within one run.\n")
    hdr = (
        f"{'tracks':>6} {'window':>6} | {'cert ms':>8} {'cpu ms':>7} {'rank':>4} {'certified':>9} | "
        f"{'local ms':>9} | {'time ratio':>10} {'cost excess':>12}"
    )
    print(hdr)
    print("-" * len(hdr))
    conf = SBAConfig()
    for M in args.tracks:
        for N in args.windows:
            q, mask, _ = synthetic_window(M, N, noise_rel=args.noise, seed=M + N)
            t_c, c_c, res = _time(lambda q=q, mask=mask: solve_window(q, mask, conf), args.repeats)
            # the same inlier set for the local solver, so both minimise the same cost
            inl = res.inliers
            cost_c = res.cost
            t_l, _, loc = _time(
                lambda q=q, mask=mask, inl=inl: solve_window_local(q[inl], mask[inl], conf, init=args.init),
                args.local_repeats,
            )
            print(
                f"{M:>6} {N:>6} | {t_c:>8.2f} {c_c:>7.2f} {res.rank:>4} {str(res.certified):>9} | "
                f"{t_l:>9.1f} | {t_l / t_c:>10.1f} {loc.cost / cost_c - 1:>+12.2e}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
