"""``ttclab.egomotion.check_rotation``: analytic scenes, a ttclab synthetic scene (its poses are the truth)
and the rotation-only TUM fr1/rpy clip (mocap truth)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ttclab.egomotion import EgomotionCheckConfig, check_rotation, relative_rotation, rotation_angle_deg
from ttclab.geometry import project_points

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def _two_views(R_prev_cur, t_prev_cur, depth_range, n=300, noise_px=0.5, seed=0):
    """Points in the current camera, seen by the previous camera at X_prev = R X_cur + t."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform([20, 20], [620, 460], (n, 2))
    z = rng.uniform(*depth_range, n)
    X_cur = np.c_[(uv - K[:2, 2]) / 500.0, np.ones(n)] * z[:, None]
    X_prev = X_cur @ R_prev_cur.T + t_prev_cur
    uv_prev = project_points(X_prev, K)[0] + rng.normal(0, noise_px, (n, 2))
    return uv_prev, uv + rng.normal(0, noise_px, (n, 2)), z


def test_pure_rotation_agrees_and_a_wrong_rotation_is_flagged():
    R = Rotation.from_rotvec(np.radians(3.0) * np.array([0.2, 0.9, 0.3]) / np.linalg.norm([0.2, 0.9, 0.3]))
    R = R.as_matrix()
    uv_prev, uv_cur, z = _two_views(R, np.zeros(3), (1.0, 5.0))
    ok, d = check_rotation(uv_prev, uv_cur, K, None, R)
    assert ok and d["checked"] and d["disagreement_deg"] < 0.2
    assert d["image_rotation_deg"] == pytest.approx(3.0, abs=0.2)
    wrong = R @ Rotation.from_rotvec([0, 0, np.radians(5.0)]).as_matrix()
    ok, d = check_rotation(uv_prev, uv_cur, K, None, wrong)
    assert not ok and d["reason"] == "disagree"
    assert d["disagreement_deg"] == pytest.approx(5.0, abs=0.3)


def test_translation_with_far_points_and_the_essential_method():
    R = Rotation.from_rotvec([0.0, np.radians(2.0), 0.0]).as_matrix()
    t = np.array([0.02, 0.0, -0.03])  # 3.6 cm per frame (about 1 m/s at 30 Hz)
    uv_prev, uv_cur, z = _two_views(R, t, (0.5, 30.0), n=400)
    far = EgomotionCheckConfig(far_quantile=0.5)
    ok, d = check_rotation(uv_prev, uv_cur, K, None, R, far, depth_m=z)
    assert ok and d["disagreement_deg"] < 0.5
    ok, d = check_rotation(uv_prev, uv_cur, K, None, R, EgomotionCheckConfig(method="essential"))
    assert ok and d["disagreement_deg"] < 0.5


def test_not_checked_cases_and_bad_input():
    uv = np.zeros((5, 2))
    ok, d = check_rotation(uv, uv, K, None, np.eye(3))
    assert ok and not d["checked"] and "min_matches" in d["reason"]
    ok, d = check_rotation(np.zeros((30, 2)), np.zeros((30, 2)), K, None, np.full((3, 3), np.nan))
    assert ok and not d["checked"]
    with pytest.raises(ValueError, match="differ"):
        check_rotation(np.zeros((5, 2)), np.zeros((6, 2)), K, None, np.eye(3))
    with pytest.raises(ValueError, match="R_sba_rel"):
        check_rotation(uv, uv, K, None, np.eye(4))
    with pytest.raises(ValueError, match="method"):
        EgomotionCheckConfig(method="affine")
    with pytest.raises(ValueError, match="relative_rotation"):
        relative_rotation(np.eye(3)[None])
    assert rotation_angle_deg(Rotation.from_rotvec([0, 0, 0.1]).as_matrix()) == pytest.approx(np.degrees(0.1))


def test_synthetic_scene_ba_rotation_passes_and_a_corrupted_one_fails(make_scene):
    from ttclab.config import PipelineConfig
    from ttclab.data import open_sequence
    from ttclab.pipeline import trace

    seq = open_sequence(make_scene("forest", seed=0, duration_s=1.5, resolution_scale=0.25, progress=False))
    conf = PipelineConfig.preset("default", depth="sensor", progress=False)
    checked = 0
    bump = Rotation.from_rotvec([np.radians(5.0), 0, 0]).as_matrix()
    for r in trace(conf, seq):
        win, sba = r["window"], r["sba"]
        if sba is None or not sba.ok or win.n_frames < 2:
            continue
        T = seq.world_T_cam_at(win.ts_us[-2:])
        R_true = T[0, :3, :3].T @ T[1, :3, :3]
        args = (win.uv[:, -2], win.uv[:, -1], seq.K, seq.dist)
        ok, d = check_rotation(*args, relative_rotation(sba.R))
        if not d["checked"]:
            continue
        checked += 1
        assert ok, (r["i"], d["disagreement_deg"])
        assert rotation_angle_deg(d["R_image"].T @ R_true) < 2.0  # the homography itself vs the scene's truth
        assert not check_rotation(*args, R_true @ bump)[0]
    assert checked >= 20


@pytest.fixture(scope="module")
def rpy_seq(tum_rpy_dir):
    from ttclab.data import open_sequence

    return open_sequence(tum_rpy_dir)


def test_tum_rpy_image_rotation_matches_mocap(rpy_seq):
    """ORB matches of consecutive fr1/rpy frames (~3 deg per frame, blur): the homography rotation is within
    the check's threshold of the mocap rotation on (nearly) every frame; a 5 deg corruption is caught."""
    import cv2

    seq = rpy_seq
    orb = cv2.ORB_create(1000)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    errs, caught, prev = [], [], None
    bump = Rotation.from_rotvec([0, np.radians(5.0), 0]).as_matrix()
    for i in range(0, 30):
        kp, des = orb.detectAndCompute(cv2.cvtColor(seq.rgb(i), cv2.COLOR_RGB2GRAY), None)
        uv = np.array([k.pt for k in kp])
        if prev is not None:
            m = bf.match(prev[1], des)
            a = np.array([prev[0][x.queryIdx] for x in m])
            b = np.array([uv[x.trainIdx] for x in m])
            T = seq.world_T_cam_at(seq.ts_us[i - 1 : i + 1])
            R_true = T[0, :3, :3].T @ T[1, :3, :3]
            ok, d = check_rotation(a, b, seq.K, seq.dist, R_true)
            if d["checked"]:
                errs.append(d["disagreement_deg"])
                caught.append(not check_rotation(a, b, seq.K, seq.dist, R_true @ bump)[0])
        prev = (uv, des)
    errs = np.array(errs)
    assert len(errs) >= 25
    assert np.median(errs) < 1.0
    assert np.mean(errs <= EgomotionCheckConfig().max_disagreement_deg) >= 0.9
    assert np.mean(caught) >= 0.9


def test_translation_parallax_of_a_near_wall_is_not_checked():
    """A frontal wall 0.5 m away, camera moving 12 cm sideways without rotating: the homography
    H = I + t nᵀ/d holds a large 'rotation', so the check would flag the correct (identity) BA rotation;
    with the translation given, the parallax (14°) exceeds half the 6° limit and the frame is not checked."""
    t = np.array([0.12, 0.0, 0.0])
    rng = np.random.default_rng(1)
    uv = rng.uniform([20, 20], [620, 460], (300, 2))
    X_cur = np.c_[(uv - K[:2, 2]) / 500.0, np.ones(300)] * 0.5  # a plane at z = 0.5 m
    uv_prev = project_points(X_cur + t, K)[0]
    z = np.full(300, 0.5)
    conf = EgomotionCheckConfig(max_disagreement_deg=6.0)
    ok, d = check_rotation(uv_prev, uv, K, None, np.eye(3), conf, depth_m=z)
    assert not ok and d["disagreement_deg"] > 6.0  # the false flag this guards against
    ok, d = check_rotation(uv_prev, uv, K, None, np.eye(3), conf, depth_m=z, translation_m=0.12)
    assert ok and not d["checked"] and "parallax" in d["reason"]
    # a rotating camera with little translation is still checked (and a wrong BA rotation still flagged)
    R = Rotation.from_rotvec([0.0, np.radians(8.0), 0.0]).as_matrix()
    uv_prev, uv_cur, z = _two_views(R, np.array([0.002, 0, 0]), (1.0, 5.0))
    ok, d = check_rotation(uv_prev, uv_cur, K, None, np.eye(3), conf, depth_m=z, translation_m=0.002)
    assert not ok and d["checked"] and d["reason"] == "disagree"
