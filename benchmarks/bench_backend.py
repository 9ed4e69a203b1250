"""The whole geometry back-end per frame: track manager → window → certified SBA → TTC decision.

A synthetic stream (camera walking forward at 1 m/s with a gait-like yaw/pitch sway, static points in
front, 1 % depth noise, 5 % of the tracks replaced every frame) feeds ``TrackManager.update`` with
identity matches; every frame then runs ``window()``, ``solve_window``, the preset's pose refinement
(``ttclab.reprojection``), its optical expansion, ``decide_frame`` and the obstacle memory exactly as the
pipeline does, each timed as its own stage. Prints the median (and 90th percentile) ms per stage and in
total, single thread, for each preset: the presets run in the same process on the same stream,
interleaved frame by frame, so their ratio does not depend on the machine's speed of the day (nor on its
drift during the run). Target (issue 9): `default` ≤ 3 ms per frame median at 500 tracks, window 5, one
core (when the issue was filed the back-end took 2.3 ms). The SBA and `default`'s own stages run numba
kernels, compiled on first use (cached); the first frames, which include that, are not measured.

    python benchmarks/bench_backend.py [--tracks 500] [--window 5] [--frames 80]
        [--presets default paper] [--out DIR]

Writes benchmarks/results/bench_backend.json (one row per preset; per stage: ms over the steady-state
frames, which are the repeats; the stream is seeded).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from _results import add_out_argument, write_results  # noqa: E402


def stream(n_tracks: int, n_frames: int, seed: int = 0, churn: float = 0.05, noise: float = 0.01):
    """Yield (ts_us, uv, depth_m, matches, K) of a forward-walking camera among static points."""
    from scipy.spatial.transform import Rotation

    from ttclab.geometry import project_points

    rng = np.random.default_rng(seed)
    K = np.array([[320.0, 0, 320], [0, 320.0, 200], [0, 0, 1]])

    def new_points(k, z0):
        return np.stack([rng.uniform(-8, 8, k), rng.uniform(-2, 1.5, k), z0 + rng.uniform(2, 18, k)], 1)

    P = new_points(n_tracks, 0.0)
    for n in range(n_frames):
        t = n * 0.04
        c = np.array([0.0, 0.0, 1.0 * t])
        R = Rotation.from_rotvec([0.03 * np.sin(2 * np.pi * 2 * t), 0.1 * np.sin(0.5 * t), 0.0]).as_matrix()
        replace = rng.random(n_tracks) < (churn if n else 1.0)
        pc = (P - c) @ R
        replace |= (pc[:, 2] < 1.0) | (np.abs(pc[:, 0]) > pc[:, 2])  # behind / out of view
        P[replace] = new_points(int(replace.sum()), c[2])
        pc = (P - c) @ R
        uv, z = project_points(pc, K)
        depth = z * (1 + noise * rng.standard_normal(n_tracks))
        keep = np.flatnonzero(~replace)
        matches = {1: np.stack([keep, keep], 1)} if n else {}
        yield n * 40000, uv, depth, matches, K


class PresetBackend:
    """One preset's back-end state over the stream: ``step`` times its stages on one frame."""

    def __init__(self, preset: str, window: int):
        import dataclasses

        from ttclab.config import PipelineConfig
        from ttclab.depth import relative_error
        from ttclab.obstacle_memory import ObstacleMemory
        from ttclab.tracking import TrackManager

        self.preset = preset
        self.be = PipelineConfig.preset(preset).with_depth_error_model()
        self.depth_rel_error = relative_error(self.be.depth, self.be.depth_conf)  # as the pipeline: fused
        self.tm = TrackManager(dataclasses.replace(self.be.tracking, window=window, min_observations=None))
        self.memory = ObstacleMemory(self.be.decision.memory) if self.be.decision.memory.enabled else None
        self.rows: list[tuple] = []

    def step(self, ts, uv, depth, matches, K, record: bool) -> None:
        """Run every stage on one frame as the pipeline does; keep its stage times when ``record``."""
        from ttclab.decision import decide_frame
        from ttclab.expansion import optical_expansion
        from ttclab.movers import reject_movers
        from ttclab.reprojection import refine_poses
        from ttclab.sba import solve_window

        be, dre = self.be, self.depth_rel_error
        c0 = time.process_time()
        t0 = time.perf_counter()
        self.tm.update(ts, uv, depth, matches, K)
        t1 = time.perf_counter()
        win = self.tm.window()
        t2 = time.perf_counter()
        res = solve_window(win.points_cam, win.mask, be.sba) if win.n_tracks else None
        if res is not None and be.movers.applies(dre):  # as the pipeline (accurate depth only)
            res = reject_movers(win.points_cam, win.mask, res, be.sba, be.movers)
        t3 = time.perf_counter()
        if be.translation_refinement and res is not None and res.ok:
            res = refine_poses(res, win.uv, win.mask, K, None, be.reprojection, points_cam=win.points_cam,
                               depth_rel_error=dre)
        t4 = time.perf_counter()
        exp = None
        if be.decision.use_expansion and be.decision.alarm_rule == "obstacle" and win.n_tracks:
            R = res.R if res is not None and res.ok else None
            exp = optical_expansion(
                win.uv, win.t_s, win.depth_m[:, -1], K, None, 640, R, be.decision.expansion
            )
        t5 = time.perf_counter()
        no_ground = np.zeros(0, np.int64)
        dec = decide_frame(win, be.decision, res, no_ground, hybrid=be.hybrid_lifting, expansion=exp)
        if self.memory is not None and res is not None and res.ok:
            self.memory.step(dec, res.R[-2].T @ res.R[-1], K, (640, 400), be.decision.geometry,
                             be.decision.obstacles.alarm_probability)  # fmt: skip
        t6 = time.perf_counter()
        cpu = time.process_time() - c0
        if record:
            ok = res is not None and res.certified
            stage_s = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t6 - t0, cpu)
            self.rows.append((*stage_s, win.n_tracks, ok))

    def report(self, args) -> dict:
        """Print this preset's table; return its result row."""
        rows = self.rows
        a = np.array([r[:8] for r in rows]) * 1e3
        print(f"\npreset {self.preset}: tracks per frame {args.tracks}, window {args.window}, "
              f"frames measured {len(rows)}, median tracks in BA {int(np.median([r[8] for r in rows]))}, "
              f"certified {sum(r[9] for r in rows)}/{len(rows)}\n")  # fmt: skip
        print(f"{'stage':<18} {'median ms':>10} {'p90 ms':>8}")
        stages = ["track update", "window", "sba", "pose refinement", "optical expansion", "ttc decision",
                  "total", "total (CPU time)"]  # fmt: skip
        for i, name in enumerate(stages):
            print(f"{name:<18} {np.median(a[:, i]):>10.3f} {np.percentile(a[:, i], 90):>8.3f}")
        keys = ["track_update_ms", "window_ms", "sba_ms", "refine_ms", "expansion_ms", "decision_ms",
                "total_ms", "total_cpu_ms"]  # fmt: skip
        return {"tracks": args.tracks, "window": args.window, "preset": self.preset, "threads": 1,
                **{k: a[:, i].tolist() for i, k in enumerate(keys)},
                "tracks_in_ba": [float(r[8]) for r in rows],
                "certified": [float(r[9]) for r in rows]}  # fmt: skip


def measure(presets: list[str], args) -> list[dict]:
    """Time every stage of each preset over the same stream, the presets interleaved frame by frame (a
    change of the machine's speed during the run hits them alike); print their tables, return their rows."""
    backends = [PresetBackend(p, args.window) for p in presets]
    for n, frame in enumerate(stream(args.tracks, args.frames)):
        for b in backends if n % 2 == 0 else backends[::-1]:  # neither always runs first
            b.step(*frame, record=n >= args.window + 2)  # steady state
    return [b.report(args) for b in backends]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracks", type=int, default=500)
    ap.add_argument("--window", type=int, default=5)
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--presets", nargs="+", default=["default", "paper"])
    add_out_argument(ap)
    args = ap.parse_args(argv)
    print(f"machine: {platform.platform()} | os.cpu_count={os.cpu_count()} | "
          f"python {platform.python_version()} | single thread")  # fmt: skip
    print("note: timings on a shared machine vary; compare presets of the same run.")
    rows = measure(args.presets, args)
    tot = {r["preset"]: float(np.median(r["total_ms"])) for r in rows}
    if len(rows) > 1:
        base = rows[-1]["preset"]
        print("\n" + ", ".join(f"{p} / {base}: {t / tot[base]:.2f}×" for p, t in tot.items() if p != base))
    if "default" in tot:
        verdict = "met" if tot["default"] <= 3.0 else "not met"
        print(f"target (issue 9): default <= 3 ms per frame median: {tot['default']:.2f} ms, {verdict} "
              "(on this machine, whose speed varies by up to 2x between runs)")  # fmt: skip
    write_results("bench_backend", rows, repeats=len(rows[0]["total_ms"]), out_dir=args.out,
                  meta={"frames": args.frames, "seed": 0, "steady_state_from_frame": args.window + 2})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
