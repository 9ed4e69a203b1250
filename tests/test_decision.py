"""TTC decision: hand-worked cases, ablation switches, and properties (hypothesis)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ttclab.config import PipelineConfig
from ttclab.decision import DecisionConfig, keypoint_status, ttc_for_window
from ttclab.tracking import Status, TrackFrame, TrackWindow

DT_US = 40000
W = 5


def background(n=30, seed=0):
    """Static points far to the sides (CPA > 3 m): they constrain the BA but never collide."""
    rng = np.random.default_rng(seed)
    side = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    return np.stack([side * rng.uniform(6, 10, n), rng.uniform(-2, 2, n), rng.uniform(5, 15, n)], axis=1)


def make_window(points_w, cam_c, cam_R, ts_us=None, bg=True):
    """TrackWindow from world points ((P,3) static or (P,W,3) moving) and camera poses (W,3), (W,3,3)."""
    x = np.asarray(points_w, float)
    if x.ndim == 2:
        x = np.repeat(x[:, None, :], len(cam_c), axis=1)
    if bg:
        b = background()
        x = np.concatenate([x, np.repeat(b[:, None, :], len(cam_c), axis=1)])
    q = np.einsum("kba,pkb->pka", cam_R, x - cam_c[None])
    P = len(q)
    ts = np.arange(len(cam_c)) * DT_US if ts_us is None else np.asarray(ts_us)
    return TrackWindow(
        ts_us=ts.astype(np.int64), track_ids=np.arange(P, dtype=np.int64),
        uv=np.full((P, len(ts), 2), np.nan), depth_m=q[..., 2].copy(), points_cam=q,
        mask=np.ones((P, len(ts)), bool),
    )  # fmt: skip


def forward(speed=1.0, n=W):
    t = np.arange(n) * DT_US * 1e-6
    return np.stack([np.zeros(n), np.zeros(n), speed * t], 1), np.tile(np.eye(3), (n, 1, 1))


CONFIGS = {
    "default": DecisionConfig(),
    "no-sba": DecisionConfig(use_sba=False),
    "static-landmark": DecisionConfig(lifting="static-landmark"),
    "paper": PipelineConfig.preset("paper").decision,
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_head_on_1mps_from_2m_is_2s(name):
    c, R = forward(1.0)
    obstacle = np.array([[0.3, 0.0, c[-1, 2] + 2.0]])  # 2 m ahead of the current camera, 0.3 m right
    d = ttc_for_window(make_window(obstacle, c, R), CONFIGS[name])
    assert d.reason is None
    assert d.min_ttc_s == pytest.approx(2.0, abs=1e-6)
    assert d.chosen_track_id == 0 and d.status[0] == Status.MIN_TTC
    np.testing.assert_allclose(d.cpa[0], [0.3, 0, 0], atol=1e-6)
    np.testing.assert_allclose(d.primitive, [-1.0, 0.0], atol=1e-6)  # CPA to the right → move left
    assert not d.alarm
    assert (d.status[1:] == Status.NO_RISK).all()


def test_alarm_below_one_second():
    c, R = forward(1.0)
    d = ttc_for_window(make_window(np.array([[0.0, 0.2, c[-1, 2] + 0.8]]), c, R))
    assert d.min_ttc_s == pytest.approx(0.8, abs=1e-6) and d.alarm
    np.testing.assert_allclose(d.primitive, [1.0, 0.0])  # on the axis: tie rule, sidestep right


def test_passing_4m_to_the_side_is_no_risk():
    c, R = forward(1.0)
    d = ttc_for_window(make_window(np.array([[4.0, 0.0, 6.0]]), c, R))
    assert d.reason is None and d.status[0] == Status.NO_RISK
    assert d.ttc_s[0] == pytest.approx(6.0 - c[-1, 2], abs=1e-6)  # approaching, but it passes by
    assert d.min_ttc_s == np.inf and d.chosen_track_id == -1 and np.isnan(d.primitive).all()


def test_pure_rotation_gives_no_finite_ttc():
    n = W
    c = np.zeros((n, 3))
    R = Rotation.from_rotvec(np.outer(np.arange(n) * 0.04, [0, 1.0, 0])).as_matrix()  # 1 rad/s yaw
    pts = np.array([[-1.0, 0.0, 2.0], [1.0, 0.2, 2.5], [0.0, -0.3, 1.5]])
    d = ttc_for_window(make_window(pts, c, R), DecisionConfig())
    assert d.reason is None and d.min_ttc_s == np.inf
    assert np.all(~np.isfinite(d.ttc_s) | (d.status == Status.NO_RISK))
    np.testing.assert_allclose(d.velocity[:3], 0, atol=1e-6)
    # without rotation compensation the same camera rotation makes a (false) approaching point
    raw = ttc_for_window(make_window(pts, c, R), DecisionConfig(use_sba=False))
    assert np.isfinite(raw.min_ttc_s)


def test_point_from_the_left_primitive_points_right():
    # camera still; an obstacle 2 m ahead, 1 m left, moving right and towards the camera
    c, R = forward(0.0)
    t = np.arange(W) * DT_US * 1e-6
    v = np.array([0.25, 0.0, -1.0])
    x_now = np.array([-1.0, 0.0, 2.0])
    x = (x_now[None] + v[None] * (t - t[-1])[:, None])[None]
    d = ttc_for_window(make_window(x, c, R), DecisionConfig())
    assert d.min_ttc_s == pytest.approx(2.0, abs=1e-6)
    tau = -(x_now @ v) / (v @ v)
    cpa = x_now + v * tau  # (−0.4706, 0, −0.1176)
    np.testing.assert_allclose(d.cpa[0], cpa, atol=1e-6)
    assert d.primitive[0] > 0.9  # points right
    np.testing.assert_allclose(d.primitive, -cpa[[0, 2]] / np.linalg.norm(cpa[[0, 2]]), atol=1e-6)


def test_moving_obstacle_static_landmark_loses_its_motion():
    """A pedestrian walking at the still camera: per-observation lifting sees it, static-landmark can't."""
    c, R = forward(0.0)
    t = np.arange(W) * DT_US * 1e-6
    rng = np.random.default_rng(0)
    ped = np.array([0.2, 0.0, 3.0]) + np.array([0, 0, -1.5]) * (t - t[-1])[:, None]
    ped = ped[None] + rng.normal(0, 0.2, (8, 1, 3))
    ground = np.stack([rng.uniform(-3, 3, 40), np.full(40, 1.2), rng.uniform(1.5, 8, 40)], 1)
    win = make_window(np.concatenate([ped, np.repeat(ground[:, None], W, 1)]), c, R)
    d = ttc_for_window(win, DecisionConfig())
    assert d.sba.ok and d.ba_outlier[:8].all() and not d.ba_outlier[8:].any()
    assert d.min_ttc_s == pytest.approx(float(np.min(ped[:, -1, 2])) / 1.5, rel=1e-6)
    s = ttc_for_window(win, DecisionConfig(lifting="static-landmark"))
    assert (s.status[:8] == Status.BA_OUTLIER).all() and s.min_ttc_s == np.inf


def test_no_estimate_reasons_and_exclusion():
    c, R = forward(1.0)
    win = make_window(np.array([[0.0, 0.0, 3.0]]), c, R)
    empty = dataclasses.replace(
        win, track_ids=win.track_ids[:0], uv=win.uv[:0], depth_m=win.depth_m[:0],
        points_cam=win.points_cam[:0], mask=win.mask[:0],
    )  # fmt: skip
    d = ttc_for_window(empty)
    assert d.reason and np.isnan(d.min_ttc_s) and not d.alarm
    few = make_window(np.array([[0.0, 0.0, 3.0]]), c, R, bg=False)
    d = ttc_for_window(few)
    assert d.reason.startswith("sba:") and np.isnan(d.min_ttc_s)
    d = ttc_for_window(few, DecisionConfig(use_sba=False))
    assert d.reason is None and d.min_ttc_s == pytest.approx(3.0 - c[-1, 2])
    ex = np.zeros(win.n_tracks, bool)
    ex[0] = True
    d = ttc_for_window(win, exclude=ex)
    assert d.status[0] == Status.GROUND and d.min_ttc_s == np.inf


def test_keypoint_status_maps_track_ids():
    frame = TrackFrame(
        ts_us=0, frame_index=0, track_ids=np.array([7, 3, 9]),
        status=np.array([Status.IN_BA, Status.NEW, Status.IN_BA], np.int8),
        in_ba=np.array([True, False, True]),
    )  # fmt: skip
    c, R = forward(1.0)
    win = make_window(np.array([[0.0, 0.0, 3.0]]), c, R, bg=False)
    d = ttc_for_window(win, DecisionConfig(use_sba=False))
    d.track_ids = np.array([9])
    np.testing.assert_array_equal(keypoint_status(frame, d), [Status.IN_BA, Status.NEW, Status.MIN_TTC])


def test_presets():
    p, dflt = PipelineConfig.preset("paper"), PipelineConfig.preset("default")
    assert p.decision.lifting == "static-landmark" and dflt.decision.lifting == "per-observation"
    assert p.tracking.window == dflt.tracking.window == 5 and p.tracking.depth_cap_m == 20.0
    with pytest.raises(ValueError, match="unknown preset"):
        PipelineConfig.preset("fast")
    with pytest.raises(ValueError, match="lifting"):
        DecisionConfig(lifting="landmark")


# ----------------------------------------------------------------------------- properties
scene = st.tuples(
    st.integers(0, 10_000),  # seed
    st.floats(0.3, 2.0),  # camera speed m/s
    st.floats(-0.5, 0.5),  # yaw rate rad/s
)


def random_window(seed, speed, yaw, dt_us=DT_US):
    rng = np.random.default_rng(seed)
    t = np.arange(W) * DT_US * 1e-6  # positions fixed; dt_us only relabels the timestamps
    c = np.stack([0.1 * speed * t, np.zeros(W), speed * t], 1)
    R = Rotation.from_rotvec(np.outer(yaw * t, [0, 1, 0])).as_matrix()
    pts = rng.uniform([-2, -1, 1.5], [2, 1, 6], (6, 3))
    return make_window(pts, c, R, ts_us=np.arange(W) * dt_us)


@settings(max_examples=10, deadline=None)
@given(scene)
def test_property_doubling_speed_halves_ttc(params):
    w1 = random_window(*params, dt_us=DT_US)
    w2 = random_window(*params, dt_us=DT_US // 2)  # same positions in half the time = double speed
    d1, d2 = ttc_for_window(w1), ttc_for_window(w2)
    fin = np.isfinite(d1.ttc_s)
    assert fin.any()
    np.testing.assert_allclose(d2.ttc_s[fin], d1.ttc_s[fin] / 2, rtol=1e-6)
    assert np.all(~np.isfinite(d2.ttc_s[~fin]))


@settings(max_examples=10, deadline=None)
@given(scene)
def test_property_reversing_time_makes_approaching_points_recede(params):
    win = random_window(*params)
    d = ttc_for_window(win)
    rev = dataclasses.replace(
        win, points_cam=win.points_cam[:, ::-1].copy(), depth_m=win.depth_m[:, ::-1].copy()
    )
    dr = ttc_for_window(rev)
    approaching = np.isfinite(d.ttc_s)
    assert approaching.any()
    assert np.all(dr.ttc_s[approaching] == np.inf)


@settings(max_examples=10, deadline=None)
@given(scene, st.integers(0, 10_000), st.sampled_from(["per-observation", "static-landmark"]))
def test_property_invariant_to_rigid_change_of_world_frame(params, gseed, lifting):
    win = random_window(*params)
    conf = DecisionConfig(lifting=lifting)
    d = ttc_for_window(win, conf)
    sba = d.sba
    G = Rotation.random(random_state=gseed).as_matrix()
    g = np.random.default_rng(gseed).normal(0, 10, 3)
    moved = dataclasses.replace(sba, R=G[None] @ sba.R, t=sba.t @ G.T + g, landmarks=sba.landmarks @ G.T + g)
    d2 = ttc_for_window(win, conf, sba_result=moved)
    np.testing.assert_allclose(d2.ttc_s, d.ttc_s, rtol=1e-9)
    np.testing.assert_allclose(d2.cpa, d.cpa, atol=1e-9)
    np.testing.assert_array_equal(d2.status, d.status)


# ----------------------------------------------------------------------------- on a synthetic sequence
def test_trace_on_synthetic_wall_approach(make_scene):
    from ttclab.data import open_sequence
    from ttclab.decision import track_trajectories
    from ttclab.pipeline import trace
    from ttclab.sba import compare_to_poses

    scene = make_scene("wall-approach", seed=0, duration_s=2.0, resolution_scale=0.125, progress=False)
    seq = open_sequence(scene)
    # the one per-frame loop with exact depth (simulated-monocular at level 0 = the scene's depth), the
    # XM cost without the scale prior (near the wall only 6-15 tracks remain at this resolution)
    # (the SBA's own poses: the bearing refinement is tested in tests/test_reprojection.py)
    conf = PipelineConfig.preset("default", progress=False).replace(
        **{"depth_conf.simulated.level": 0.0, "sba.scale_prior_lambda": 0.0, "translation_refinement": False}
    )
    trace = trace(conf, seq, range(0, 30))
    assert [r["i"] for r in trace] == list(range(30))
    solved = [r for r in trace if r["sba"] is not None and r["sba"].ok]
    assert len(solved) >= 20
    for r in solved:
        assert r["sba"].certified
        poses = np.stack([seq.world_T_cam(k) for k in r["window_frames"]])
        err = compare_to_poses(r["sba"], poses)
        # exact depth, ORB at 160×100 px (1 px ≈ 0.6°): ~0.1° with enough tracks; near the wall only
        # 7–15 tracks survive at this resolution and the error grows to ~2°
        tol = 0.5 if r["sba"].inliers.sum() >= 30 else 3.0
        assert err["rot_err_deg"].max() < tol and np.abs(err["scale"] - 1).max() < 0.05
        assert len(r["status"]) == len(r["uv"])
    last = max(solved, key=lambda r: r["sba"].inliers.sum())
    tid = int(last["window"].track_ids[0])
    poses = np.stack([seq.world_T_cam(k) for k in last["window_frames"]])
    tr = track_trajectories(last, tid, poses)
    # the BA de-rotation matches the true one to a few % of the depth at this resolution
    np.testing.assert_allclose(tr["refined"], tr["truth"], atol=0.04 * np.abs(tr["truth"][:, 2]).max())
    with pytest.raises(ValueError, match="not in the window"):
        track_trajectories(last, -5)


def test_min_support_takes_the_kth_smallest_ttc():
    c, R = forward(1.0)
    z = c[-1, 2]
    # three obstacles ahead at 1 m/s closing: TTC 0.5, 1.5 and 2.5 s
    obstacles = np.array([[0.3, 0.0, z + 0.5], [0.2, 0.0, z + 1.5], [-0.4, 0.0, z + 2.5]])
    win = make_window(obstacles, c, R)
    for k, expected, track in ((1, 0.5, 0), (2, 1.5, 1), (3, 2.5, 2)):
        d = ttc_for_window(win, DecisionConfig(use_sba=False, min_support=k))
        assert d.min_ttc_s == pytest.approx(expected, abs=1e-6) and d.chosen_track_id == track
        assert d.alarm == (expected < 1.0)
        assert (d.status == Status.MIN_TTC).sum() == 1 and d.status[track] == Status.MIN_TTC
    none = ttc_for_window(win, DecisionConfig(use_sba=False, min_support=4))  # only 3 approaching tracks
    assert none.min_ttc_s == np.inf and not none.alarm and none.chosen_track_id == -1
    with pytest.raises(ValueError, match="min_support"):
        DecisionConfig(min_support=0)


def test_velocity_confidence_bound_matches_linregress():
    from scipy import stats

    c, R = forward(1.0)
    z = c[-1, 2]
    clean = np.array([[0.3, 0.0, z + 0.8]])
    win = make_window(clean, c, R, bg=False)
    # a noise-free approach has zero residuals: the bound changes nothing
    d0 = ttc_for_window(win, DecisionConfig(use_sba=False, velocity_confidence_k=2.0))
    assert d0.min_ttc_s == pytest.approx(0.8, abs=1e-9)
    # jitter the depth samples: TTC = z_now / (−slope − k·stderr), slope and stderr by scipy
    jitter = np.array([0.0, 0.03, -0.02, 0.025, 0.0])
    noisy = dataclasses.replace(win, points_cam=win.points_cam.copy())
    noisy.points_cam[0, :, 2] += jitter
    fit = stats.linregress(win.t_s, noisy.points_cam[0, :, 2])
    for k in (0.0, 1.0, 2.0):
        d = ttc_for_window(noisy, DecisionConfig(use_sba=False, velocity_confidence_k=k))
        expected = noisy.points_cam[0, -1, 2] / (-fit.slope - k * fit.stderr)
        assert d.ttc_s[0] == pytest.approx(expected, rel=1e-9)


def _merged_two_pass(win, conf, sba, exclude):
    """The hybrid lifting as two passes merged per track (how ``decide_frame`` used to compute it)."""
    from ttclab.decision import merge_decisions

    dec = ttc_for_window(win, conf, sba, exclude=exclude)
    if not dec.has_estimate:
        return dec
    static = ttc_for_window(win, dataclasses.replace(conf, lifting="static-landmark"), sba, exclude=exclude)
    if not static.has_estimate:
        return dec
    return merge_decisions(static, dec, sba.inliers, conf.geometry, conf.min_support)


def _hybrid_scene(seed, n_frames=W, holes=0.0):
    """A walking camera (yaw sway, 1 % depth noise) among static points and 8 fast pedestrian points."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) * DT_US * 1e-6
    c = np.stack([np.zeros(n_frames), np.zeros(n_frames), 1.0 * t], 1)
    R = Rotation.from_rotvec(np.stack([np.zeros(n_frames), 0.2 * np.sin(3 * t), np.zeros(n_frames)], 1))
    ped = np.array([0.3, 0.0, 3.0]) + np.array([2.0, 0.0, -4.0]) * (t - t[-1])[:, None]
    ped = ped[None] + rng.normal(0, 0.2, (8, 1, 3))
    static = np.stack([rng.uniform(-4, 4, 60), rng.uniform(-1, 1.2, 60), rng.uniform(2, 12, 60)], 1)
    win = make_window(np.concatenate([ped, np.repeat(static[:, None], n_frames, 1)]), c, R.as_matrix())
    q = win.points_cam * (1 + 0.01 * rng.standard_normal(win.points_cam.shape[:2]))[..., None]
    mask = win.mask & (rng.random(win.mask.shape) >= holes)
    return dataclasses.replace(win, points_cam=q, depth_m=q[..., 2].copy(), mask=mask)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    "change",
    [{}, {"frame": "camera"}, {"use_ba_outliers": False}, {"min_samples": 4}, {"velocity_confidence_k": 1.0},
     {"holes": 0.3}, {"ground": True}, {"no_outliers": True}, {"all_outliers": True}],
)  # fmt: skip
def test_hybrid_one_pass_equals_two_pass_merge(seed, change):
    """decide_frame's hybrid lifting (one pass over per-track trajectories) gives exactly the per-track
    results and frame decision of the static-landmark and per-observation passes merged per track."""
    from ttclab.decision import hybrid_ttc_for_window
    from ttclab.sba import solve_window

    change = dict(change)
    win = _hybrid_scene(seed, holes=change.pop("holes", 0.0))
    sba = solve_window(win.points_cam, win.mask, PipelineConfig.preset("default").sba)
    assert sba.ok
    if change.pop("no_outliers", False):
        sba = dataclasses.replace(sba, inliers=np.ones_like(sba.inliers))
    if change.pop("all_outliers", False):
        sba = dataclasses.replace(sba, inliers=np.zeros_like(sba.inliers))
    exclude = None
    if change.pop("ground", False):
        exclude = np.random.default_rng(seed).random(win.n_tracks) < 0.2
    conf = dataclasses.replace(PipelineConfig.preset("default").decision, alarm_rule="kth", **change)
    one, two = hybrid_ttc_for_window(win, conf, sba, exclude), _merged_two_pass(win, conf, sba, exclude)
    assert one.has_estimate and two.has_estimate
    for f in ("status", "ttc_s", "cpa", "velocity", "position", "velocity_se", "ba_outlier", "primitive"):
        np.testing.assert_array_equal(getattr(one, f), getattr(two, f), err_msg=f)
    assert (one.min_ttc_s, one.chosen_track_id, one.alarm) == (two.min_ttc_s, two.chosen_track_id, two.alarm)
    if 0 < sba.inliers.sum() < win.n_tracks:  # the scene really mixes the two liftings
        assert not np.array_equal(one.velocity, ttc_for_window(win, conf, sba, exclude=exclude).velocity)


def test_hybrid_one_pass_without_an_estimate_in_one_lifting():
    """Where one of the two passes has no estimate, the one-pass hybrid decides as decide_frame always did:
    no static-landmark estimate -> the per-observation pass alone; no per-observation estimate -> none."""
    from ttclab.decision import hybrid_ttc_for_window
    from ttclab.sba import solve_window

    win = _hybrid_scene(0)
    conf = dataclasses.replace(PipelineConfig.preset("default").decision, alarm_rule="kth")
    sba = solve_window(win.points_cam, win.mask, PipelineConfig.preset("default").sba)
    # the inliers' landmarks are lost: only the per-observation pass (outliers and inliers) has velocities
    lost = dataclasses.replace(sba, landmarks=np.where(sba.inliers[:, None], np.nan, sba.landmarks))
    one, own = hybrid_ttc_for_window(win, conf, lost), ttc_for_window(win, conf, lost)
    np.testing.assert_array_equal(one.velocity, own.velocity)
    np.testing.assert_array_equal(one.status, own.status)
    # every observation of the first two frames lost to the per-observation lifting, no usable outlier
    q = win.points_cam.copy()
    q[:, :3] = np.nan
    broken = dataclasses.replace(win, points_cam=q)
    all_in = dataclasses.replace(sba, inliers=np.ones_like(sba.inliers))
    none = hybrid_ttc_for_window(broken, dataclasses.replace(conf, min_samples=3), all_in)
    assert not none.has_estimate and none.reason == "no track with a velocity estimate"


def test_per_track_kernel_matches_the_geometry_functions():
    """The compiled per-track pass against the public numpy functions it stands for (line fit, CPA, TTC with
    the closing-speed bound) and the status rules: missing current samples, too few samples, no time
    spread, NaN samples, static, receding, far-CPA and beyond-cap tracks."""
    from ttclab.decision import _per_track_kernel
    from ttclab.geometry import (
        closest_point_of_approach,
        least_squares_velocity,
        time_to_collision,
        velocity_standard_error,
    )

    rng = np.random.default_rng(11)
    M, W = 400, 5
    t = np.array([-0.16, -0.12, -0.08, -0.04, 0.0])
    p0 = np.stack([rng.uniform(-6, 6, M), rng.uniform(-1, 1, M), rng.uniform(0.5, 25, M)], 1)
    vel = np.stack([rng.normal(0, 0.5, M), rng.normal(0, 0.1, M), rng.normal(-1.0, 1.0, M)], 1)
    vel[:40] = 0.0  # static
    r = p0[:, None] + vel[:, None] * t[None, :, None] + rng.normal(0, 0.01, (M, W, 3))
    mask = rng.random((M, W)) > 0.2
    mask[40:60, -1] = False  # not seen now: the line's value now
    mask[60:70, :3] = False  # 2 samples or fewer
    r[~mask & (rng.random((M, W)) < 0.5)] = np.nan
    r[70, 1] = np.nan  # a NaN sample that is used: no velocity
    mask[70, 1] = True
    usable = rng.random(M) > 0.1
    mask &= usable[:, None]
    for k, min_samples in ((0.0, 3), (2.0, 3), (1.0, 2)):
        status = np.full(M, 4, np.int8)
        out = _per_track_kernel(t, r, mask, status, usable, min_samples, k, 0.05, 3.0, 10.0)
        v, se, r_now, cpa, ttc, novel = out
        # the reference: the numpy functions and the rules as written out
        v_ref = least_squares_velocity(t, r, mask)
        v_ref[mask.sum(axis=1) < min_samples] = np.nan
        se_ref = velocity_standard_error(t, r, v_ref, mask)
        r_ref = np.where(mask[:, -1:], r[:, -1], np.nan)
        miss = ~mask[:, -1] & (mask.sum(axis=1) >= min_samples)
        for m in np.flatnonzero(miss):
            r_ref[m] = r[m, mask[m]].mean(axis=0) - v_ref[m] * t[mask[m]].mean()
        novel_ref = ~np.isfinite(v_ref).all(axis=1) | ~np.isfinite(r_ref).all(axis=1)
        cpa_ref, _ = closest_point_of_approach(r_ref, v_ref)
        v_conf = v_ref.copy()
        v_conf[:, 2] += k * np.nan_to_num(se_ref[:, 2], nan=0.0)
        ttc_ref = time_to_collision(r_ref, v_conf)
        ttc_ref[-v_ref[:, 2] < 0.05] = np.inf
        for got, want in ((v, v_ref), (se, se_ref), (r_now, r_ref), (cpa, cpa_ref), (ttc, ttc_ref)):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
        assert np.array_equal(novel, novel_ref)
        far = np.linalg.norm(cpa_ref, axis=1) > 3.0
        want = np.full(M, 4, np.int8)
        u = usable & ~novel_ref
        want[usable & novel_ref] = Status.TOO_SHORT
        want[u & (far | (r_ref[:, 2] > 10.0))] = Status.NO_RISK
        u &= ~(far | (r_ref[:, 2] > 10.0))
        want[u & ~np.isfinite(ttc_ref)] = Status.RECEDING
        want[u & np.isfinite(ttc_ref)] = Status.TTC_VALID
        assert np.array_equal(status, want)
        assert {Status.TOO_SHORT, Status.NO_RISK, Status.RECEDING, Status.TTC_VALID} <= set(status.tolist())
