"""Tests of ttclab.data: hand-written M3ED-layout files, the real TUM clip, synthetic truth, bad input."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import tracemalloc
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from ttclab.__main__ import main as cli_main
from ttclab.data import (
    CameraCalib,
    DataConfig,
    DataError,
    FrameIndexError,
    open_sequence,
)

# ----------------------------------------------------------------------------------------------------------
# hand-built M3ED file set (written with h5py directly, never through the generator)

T0_US = 1_000_000
RGB_K = (50.0, 52.0, 32.0, 24.0)  # fx, fy, cx, cy
RGB_WH = (64, 48)
EV_K = (40.0, 41.0, 20.0, 15.0)
EV_DIST = (-0.1, 0.01, 0.001, -0.002)
EV_WH = (40, 30)
PLANE_Z_M = 2.0


def rot(axis: str, deg: float) -> np.ndarray:
    """Elementary rotation matrix, written out by hand."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rigid(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


# RGB camera -> left event camera: non-identity on purpose
T_RGB_TO_PL = rigid(rot("y", 10.0), [0.10, -0.05, 0.02])
# world (= C0) _T_ event camera at the pose samples (10 Hz): identity, then rotations about z and x
WORLD_T_PL = np.stack(
    [
        np.eye(4),
        rigid(rot("z", 20.0), [0.0, 0.0, 0.5]),
        rigid(rot("z", 20.0) @ rot("x", 30.0), [0.1, 0.0, 1.0]),
    ]
)
POSE_TS_US = np.array([T0_US, T0_US + 100_000, T0_US + 200_000])


def _calib(g: h5py.Group, K, dist, wh, T):
    g["intrinsics"] = np.asarray(K, dtype=np.float64)
    g["distortion_coeffs"] = np.asarray(dist, dtype=np.float64)
    g["distortion_model"] = "radtan"
    g["camera_model"] = "pinhole"
    g["resolution"] = np.asarray(wh, dtype=np.int64)
    g["T_to_prophesee_left"] = np.asarray(T, dtype=np.float64)


def write_m3ed(
    folder: Path,
    name: str = "seq",
    *,
    n_frames: int = 6,
    pose_ts_dtype=np.float64,
    pose_gt: bool = True,
    depth_gt: bool = True,
    stereo: bool = True,
    rgb_wh: tuple[int, int] = RGB_WH,
    chunk_frames: bool = True,
    mutate=None,
) -> Path:
    """Write ``<folder>/<name>_{data,depth_gt,pose_gt}.h5`` in the M3ED layout; returns the prefix.

    RGB frame i is constant BGR (10 + i, 100, 200) so the colour order is checkable. ``mutate(files)``
    may edit the open h5 files before they are closed (to build malformed inputs).
    """
    folder.mkdir(parents=True, exist_ok=True)
    prefix = folder / name
    W, H = rgb_wh
    files = {k: h5py.File(f"{prefix}_{k}.h5", "w") for k in ("data", "depth_gt", "pose_gt")}
    f = files["data"]
    bgr = np.empty((n_frames, H, W, 3), dtype=np.uint8)
    bgr[..., 0] = (10 + np.arange(n_frames, dtype=np.uint8))[:, None, None]
    bgr[..., 1] = 100
    bgr[..., 2] = 200
    f.create_dataset("/ovc/rgb/data", data=bgr, chunks=(1, H, W, 3) if chunk_frames else None)
    f["/ovc/ts"] = (T0_US + 40_000 * np.arange(n_frames)).astype(np.int64)
    _calib(f.create_group("/ovc/rgb/calib"), RGB_K, (0.0, 0.0, 0.0, 0.0), rgb_wh, T_RGB_TO_PL)
    if stereo:
        for k, side in enumerate(("left", "right")):
            gray = np.full((n_frames, H, W, 1), 50 + k, dtype=np.uint8)
            f.create_dataset(f"/ovc/{side}/data", data=gray, chunks=(1, H, W, 1))
            _calib(f.create_group(f"/ovc/{side}/calib"), RGB_K, (0, 0, 0, 0), rgb_wh, T_RGB_TO_PL)
    _calib(f.create_group("/prophesee/left/calib"), EV_K, EV_DIST, EV_WH, np.eye(4))
    Cn_T_C0 = np.linalg.inv(WORLD_T_PL)
    for key in ("pose_gt", "depth_gt"):
        g = files[key]
        g["/Cn_T_C0"] = Cn_T_C0
        g["/Ln_T_L0"] = Cn_T_C0
        g["/ts"] = POSE_TS_US.astype(pose_ts_dtype)
    depth = np.full((len(POSE_TS_US), EV_WH[1], EV_WH[0]), PLANE_Z_M, dtype=np.float32)
    depth[:, :5, :] = np.inf  # no LiDAR return in the top rows
    files["depth_gt"].create_dataset("/depth/prophesee/left", data=depth, chunks=(1, EV_WH[1], EV_WH[0]))
    if mutate is not None:
        mutate(files)
    for f in files.values():
        f.close()
    if not pose_gt:
        os.remove(f"{prefix}_pose_gt.h5")
    if not depth_gt:
        os.remove(f"{prefix}_depth_gt.h5")
    return prefix


@pytest.fixture
def m3ed(tmp_path) -> Path:
    return write_m3ed(tmp_path / "m3ed")


def slerp_by_hand(Ta: np.ndarray, Tb: np.ndarray, alpha: float) -> np.ndarray:
    """Interpolated rigid pose: R = R_a exp(alpha log(R_aᵀ R_b)) (Rodrigues), t linear."""
    rvec, _ = cv2.Rodrigues(Ta[:3, :3].T @ Tb[:3, :3])
    R, _ = cv2.Rodrigues(alpha * rvec)
    return rigid(Ta[:3, :3] @ R, (1 - alpha) * Ta[:3, 3] + alpha * Tb[:3, 3])


def distort_by_hand(x: np.ndarray, y: np.ndarray, k1, k2, p1, p2, k3=0.0):
    """Forward radtan model (Brown–Conrady, OpenCV's order) on normalised coordinates."""
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


# ----------------------------------------------------------------------------------------------------------
# M3ED acceptance (issue 2)


@pytest.mark.parametrize("pose_ts_dtype", [np.float64, np.int64])
def test_m3ed_hand_written_acceptance(tmp_path, pose_ts_dtype):
    prefix = write_m3ed(tmp_path, pose_ts_dtype=pose_ts_dtype)
    with open_sequence(prefix) as seq:
        assert seq.kind == "m3ed" and seq.name == "seq" and len(seq) == 6
        np.testing.assert_array_equal(seq.ts_us, T0_US + 40_000 * np.arange(6))
        assert seq.ts_us.dtype == np.int64
        # BGR on disk -> RGB out
        img = seq.rgb(3)
        assert img.shape == (48, 64, 3) and img.dtype == np.uint8
        np.testing.assert_array_equal(img[0, 0], [200, 100, 13])
        # calibration
        fx, fy, cx, cy = RGB_K
        np.testing.assert_allclose(seq.K, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
        assert seq.image_size == (64, 48) and seq.dist.shape == (4,)
        np.testing.assert_allclose(seq.depth_calib.dist, EV_DIST)
        np.testing.assert_allclose(seq.rgb_T_depth, np.linalg.inv(T_RGB_TO_PL))
        # poses: halfway between samples 0 and 1 is a 10 deg rotation about z and half the translation
        mid = seq.world_T_cam_at(T0_US + 50_000)[0]
        expected_pl = rigid(rot("z", 10.0), [0.0, 0.0, 0.25])
        np.testing.assert_allclose(mid, expected_pl @ T_RGB_TO_PL, atol=1e-12)
        # RGB frames: frame 2 at +80 ms (alpha 0.8 of segment 0), frame 4 at +160 ms (alpha 0.6 of segment 1)
        expect2 = rigid(rot("z", 16.0), [0, 0, 0.4]) @ T_RGB_TO_PL
        np.testing.assert_allclose(seq.world_T_cam(2), expect2, atol=1e-12)
        expect4 = slerp_by_hand(WORLD_T_PL[1], WORLD_T_PL[2], 0.6) @ T_RGB_TO_PL
        np.testing.assert_allclose(seq.world_T_cam(4), expect4, atol=1e-12)
        # the sample times themselves reproduce inv(Cn_T_C0)
        np.testing.assert_allclose(seq.world_T_cam_at(POSE_TS_US), WORLD_T_PL @ T_RGB_TO_PL, atol=1e-12)
        with pytest.raises(DataError, match="outside the ground-truth pose range"):
            seq.world_T_cam_at(T0_US + 250_000)
        assert seq.pose_valid.all()

        # depth gt: plane z = 2 m in the event camera, inf -> NaN
        frame = seq.depth_gt(1)
        assert frame.ts_us == POSE_TS_US[1] and frame.depth_m.dtype == np.float32
        assert frame.depth_m.shape == (30, 40)
        assert np.isnan(frame.depth_m[:5]).all() and (frame.depth_m[5:] == PLANE_Z_M).all()
        pts, uv = seq.depth_points_in_rgb(1, return_pixels=True)
        assert len(pts) == 25 * 40
        # back into the event camera: z = 2 and, distorted by hand, the points land on their pixels
        p_pl = pts @ T_RGB_TO_PL[:3, :3].T + T_RGB_TO_PL[:3, 3]
        np.testing.assert_allclose(p_pl[:, 2], PLANE_Z_M, atol=1e-9)
        xd, yd = distort_by_hand(p_pl[:, 0] / p_pl[:, 2], p_pl[:, 1] / p_pl[:, 2], *EV_DIST)
        u_exp, v_exp = np.meshgrid(np.arange(40.0), np.arange(5.0, 30.0))
        np.testing.assert_allclose(EV_K[0] * xd + EV_K[2], u_exp.ravel(), atol=1e-4)
        np.testing.assert_allclose(EV_K[1] * yd + EV_K[3], v_exp.ravel(), atol=1e-4)
        np.testing.assert_array_equal(uv, np.stack([u_exp.ravel(), v_exp.ravel()], 1))
        # stride subsamples the grid
        pts2, uv2 = seq.depth_points_in_rgb(1, stride=2, return_pixels=True)
        assert len(pts2) == 12 * 20 and set(uv2[:, 0]) == set(range(0, 40, 2))
        np.testing.assert_allclose(pts2, pts[np.isin(uv[:, 0], range(0, 40, 2)) & (uv[:, 1] % 2 == 0)])

        # time alignment: RGB frame 2 (+80 ms) takes depth frame 1 (+100 ms), moved by the poses
        at = seq.depth_points_at(2)
        W_T_i = rigid(rot("z", 16.0), [0, 0, 0.4]) @ T_RGB_TO_PL
        W_T_j = WORLD_T_PL[1] @ T_RGB_TO_PL
        M = np.linalg.inv(W_T_i) @ W_T_j
        np.testing.assert_allclose(at, pts @ M[:3, :3].T + M[:3, 3], atol=1e-9)
        assert seq.depth_points_at(2, max_offset_us=19_999) is None
        # a frame at a depth time needs no motion: RGB frame 0 coincides with depth frame 0
        np.testing.assert_allclose(seq.depth_points_at(0), seq.depth_points_in_rgb(0))
        # stereo
        left, right = seq.stereo(1)
        assert left.shape == (48, 64) and (left == 50).all() and (right == 51).all()
        assert seq.truth is None


def test_m3ed_open_by_file_and_by_folder(m3ed):
    for p in (m3ed, f"{m3ed}_data.h5", m3ed.parent):
        with open_sequence(p) as seq:
            assert seq.name == "seq" and len(seq) == 6


def test_folder_with_two_sequences_is_ambiguous(tmp_path):
    write_m3ed(tmp_path, "a")
    write_m3ed(tmp_path, "b")
    with pytest.raises(DataError, match="holds 2 M3ED sequences"):
        open_sequence(tmp_path)


def test_m3ed_without_ground_truth(tmp_path):
    prefix = write_m3ed(tmp_path, pose_gt=False, depth_gt=False, stereo=False)
    with pytest.raises(DataError, match="seq_pose_gt.h5: file not found"):
        open_sequence(prefix)
    seq = open_sequence(prefix, require_ground_truth=False)
    assert not seq.has_poses and not seq.has_depth_gt and not seq.has_stereo
    assert seq.depth_points_at(0) is None
    with pytest.raises(DataError, match="no ground-truth poses"):
        seq.world_T_cam(0)
    with pytest.raises(DataError, match="no stereo"):
        seq.stereo(0)
    seq.close()


def test_poses_from_depth_gt_when_pose_gt_is_absent(tmp_path):
    prefix = write_m3ed(tmp_path, pose_gt=False)
    with open_sequence(prefix) as seq:
        assert seq.has_poses and seq.has_depth_gt
        got = seq.world_T_cam_at(POSE_TS_US[1])[0]
        np.testing.assert_allclose(got, WORLD_T_PL[1] @ T_RGB_TO_PL, atol=1e-12)


def test_index_out_of_range(m3ed):
    with open_sequence(m3ed) as seq:
        with pytest.raises(FrameIndexError, match=r"frame index 6 out of range \(valid 0\.\.5"):
            seq.rgb(6)
        with pytest.raises(IndexError, match="valid 0..5"):
            seq.world_T_cam(-1)  # negative indices are refused: i - 1 at i = 0 must not wrap silently
        with pytest.raises(IndexError, match="valid 0..2"):
            seq.depth_gt(3)


def test_pickle_reopens_files(m3ed):
    seq = open_sequence(m3ed)
    expected = seq.rgb(4)
    clone = pickle.loads(pickle.dumps(seq))
    seq.close()
    np.testing.assert_array_equal(clone.rgb(4), expected)
    expect4 = slerp_by_hand(WORLD_T_PL[1], WORLD_T_PL[2], 0.6) @ T_RGB_TO_PL
    np.testing.assert_allclose(clone.world_T_cam(4), expect4)
    clone.close()
    np.testing.assert_array_equal(clone.rgb(4), expected)  # a read after close() reopens


def _mean_of_frame(seq, i):
    return float(seq.rgb(i).mean())


def test_sequence_in_worker_process(m3ed):
    with open_sequence(m3ed) as seq, ProcessPoolExecutor(1, mp_context=get_context("fork")) as pool:
        got = list(pool.map(_mean_of_frame, [seq, seq], [0, 5]))
    assert got == pytest.approx([(200 + 100 + 10) / 3, (200 + 100 + 15) / 3])


def _rchar() -> int:
    with open("/proc/self/io") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("rchar"))


def test_reading_one_frame_reads_one_frame(tmp_path):
    """200 chunked frames (≈7 MB): one rgb() costs one frame's bytes and memory, not the dataset's."""
    n, (W, H) = 200, (128, 96)
    frame_bytes = W * H * 3

    def random_frames(files):
        rng = np.random.default_rng(0)
        ds = files["data"]["/ovc/rgb/data"]
        for i in range(n):  # incompressible content, so bytes read ~ bytes stored
            ds[i] = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)

    prefix = write_m3ed(tmp_path, n_frames=n, rgb_wh=(W, H), stereo=False, mutate=random_frames)
    have_proc = Path("/proc/self/io").is_file()
    r0 = _rchar() if have_proc else 0
    seq = open_sequence(prefix)
    if have_proc:  # opening reads metadata, timestamps, calibration and poses only
        opened = _rchar() - r0
        assert opened < 0.02 * Path(f"{prefix}_data.h5").stat().st_size, f"open read {opened} B"
    seq.rgb(0)  # warm the chunk index
    r0 = _rchar() if have_proc else 0
    tracemalloc.start()
    img = seq.rgb(137)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert img.shape == (H, W, 3)
    assert peak < 3 * frame_bytes, f"peak {peak} B for one {frame_bytes} B frame"
    if have_proc:
        read = _rchar() - r0
        assert frame_bytes <= read < 2 * frame_bytes, f"read {read} B for one {frame_bytes} B frame"
    seq.close()


# ----------------------------------------------------------------------------------------------------------
# bad input (issue 2 §9)


def test_missing_path(tmp_path):
    with pytest.raises(DataError, match="no such file, folder or M3ED prefix"):
        open_sequence(tmp_path / "nothing" / "here")
    with pytest.raises(DataError, match="no such file, folder or M3ED prefix .no spot_data.h5 beside it"):
        open_sequence(tmp_path / "spot")
    with pytest.raises(DataError, match="not a sequence ttclab can read"):
        open_sequence(tmp_path)


def test_missing_dataset(tmp_path):
    prefix = write_m3ed(tmp_path, mutate=lambda f: f["data"].__delitem__("/ovc/ts"))
    with pytest.raises(DataError, match=r"seq_data\.h5:/ovc/ts: missing"):
        open_sequence(prefix)


def test_missing_calib_group(tmp_path):
    prefix = write_m3ed(tmp_path, mutate=lambda f: f["data"].__delitem__("/prophesee/left/calib"))
    with pytest.raises(DataError, match=r"seq_data\.h5:/prophesee/left/calib: missing calibration group"):
        open_sequence(prefix)


def test_missing_depth_dataset(tmp_path):
    prefix = write_m3ed(tmp_path, mutate=lambda f: f["depth_gt"].__delitem__("/depth/prophesee/left"))
    with pytest.raises(DataError, match=r"seq_depth_gt\.h5:/depth/prophesee/left: missing"):
        open_sequence(prefix)


def _replace(key, path, value):
    def mutate(files):
        del files[key][path]
        files[key][path] = value

    return mutate


@pytest.mark.parametrize(
    "key, path, value, message",
    [
        ("data", "/ovc/rgb/calib/intrinsics", np.ones(3), r"/ovc/rgb/calib/intrinsics: expected shape \(4\)"),
        ("data", "/ovc/rgb/data", np.zeros((6, 48, 64, 3), np.float32), r"/ovc/rgb/data: expected unsigned"),
        ("data", "/ovc/rgb/data", np.zeros((6, 48, 64), np.uint8), r"/ovc/rgb/data: expected 4 dim"),
        ("data", "/ovc/ts", np.arange(5, dtype=np.int64), r"/ovc/ts: expected shape \(6\)"),
        ("data", "/ovc/ts", np.array([0, 40, 30, 50, 60, 70]), r"/ovc/ts: timestamps must be strictly incr"),
        ("pose_gt", "/ts", np.array([3.0, 2.0, 1.0]), r"seq_pose_gt\.h5:/ts: timestamps must be strictly"),
        ("pose_gt", "/Cn_T_C0", np.ones((3, 3, 4)), r"/Cn_T_C0: expected shape \(\*, 4, 4\)"),
        ("depth_gt", "/ts", np.arange(2.0), r"seq_depth_gt\.h5:/ts: expected shape \(3\)"),
        ("data", "/ovc/rgb/calib/resolution", np.array([10, 10]), r"does not match the frames' size 64x48"),
        ("data", "/ovc/rgb/calib/T_to_prophesee_left", 2 * np.eye(4), r"T_to_prophesee_left: expected a rig"),
        ("pose_gt", "/Cn_T_C0", np.tile(np.diag([1.0, 1, 1, 0]), (3, 1, 1)), r"entry 0 is not"),
        ("data", "/ovc/rgb/calib/camera_model", "omni", r"camera_model: 'omni' is not supported"),
    ],
)
def test_malformed_datasets(tmp_path, key, path, value, message):
    prefix = write_m3ed(tmp_path, mutate=_replace(key, path, value))
    with pytest.raises(DataError, match=message):
        open_sequence(prefix)


def test_truncated_h5(tmp_path):
    prefix = write_m3ed(tmp_path)
    data = Path(f"{prefix}_data.h5")
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    with pytest.raises(DataError, match=r"seq_data\.h5: cannot open as HDF5 \(truncated"):
        open_sequence(prefix)


def test_test_split_file(tmp_path):
    prefix = tmp_path / "spot_outdoor_night_test"
    with h5py.File(f"{prefix}_data.h5", "w") as f:
        f["/ovc/left/data"] = np.zeros((2, 4, 4, 1), np.uint8)
        f["/ovc/ts"] = np.array([0, 40_000])
    with pytest.raises(DataError, match="M3ED test-split file") as e:
        open_sequence(prefix)
    msg = str(e.value)
    assert "needs /ovc/rgb" in msg and "_depth_gt.h5" in msg and "_pose_gt.h5" in msg


# ----------------------------------------------------------------------------------------------------------
# synthetic truth (hand-written file in the ARCHITECTURE.md layout)


def test_synthetic_truth_reader(tmp_path):
    prefix = write_m3ed(tmp_path, "scene")
    n, (W, H) = 6, RGB_WH
    rng = np.random.default_rng(1)
    depth = rng.uniform(1, 10, (n, H, W)).astype(np.float32)
    depth[:, 0] = np.nan
    with h5py.File(f"{prefix}_truth.h5", "w") as f:
        f.attrs["preset"] = "forest"
        f.attrs["seed"] = 3
        f.create_dataset("/rgb/depth_m", data=depth, chunks=(1, H, W))
        f.create_dataset("/rgb/object_id", data=np.full((n, H, W), 2, np.int16), chunks=(1, H, W))
        f["/objects/name"] = np.array([b"tree0", b"walker"])
        f["/objects/kind"] = np.array([b"tree", b"pedestrian"])
        f["/objects/radius_m"] = np.array([0.3, 0.25])
        f["/objects/moving"] = np.array([False, True])
        f["/objects/position_w"] = np.zeros((n, 2, 3))
        f["/objects/velocity_w"] = np.ones((n, 2, 3))
        f["/camera/W_T_rgb"] = np.tile(np.eye(4), (n, 1, 1))
        f["/camera/velocity_w"] = np.zeros((n, 3))
        f["/camera/W_T_C0"] = np.eye(4)
        f["/ground/normal_w"] = np.array([0.0, 0.0, 1.0])
        f["/ground/offset_m"] = 0.0
        f["/ttc/true_s"] = np.full((n, 2), np.inf)
        f["/ttc/static_s"] = np.full((n, 2), 4.0)
        f["/ttc/cpa_true"] = np.zeros((n, 2, 3))
        f["/ttc/min_true_s"] = np.full(n, np.inf)
        f["/ttc/min_static_s"] = np.full(n, 4.0)
    with open_sequence(tmp_path) as seq:
        assert seq.kind == "synthetic"
        t = seq.truth
        np.testing.assert_array_equal(t.rgb_depth_m(2), depth[2])
        assert t.object_id(5).dtype == np.int16 and (t.object_id(5) == 2).all()
        assert list(t.objects["name"]) == ["tree0", "walker"]
        assert list(t.objects["kind"]) == ["tree", "pedestrian"]
        assert list(t.objects["moving"]) == [False, True]
        assert t.velocity_w.shape == (n, 2, 3) and t.ground_offset_m == 0.0
        np.testing.assert_array_equal(t.min_ttc_static_s, 4.0)
        assert t.attrs["preset"] == "forest" and t.attrs["seed"] == 3
        with pytest.raises(IndexError, match="valid 0..5"):
            t.rgb_depth_m(6)
        clone = pickle.loads(pickle.dumps(seq))
        np.testing.assert_array_equal(clone.truth.rgb_depth_m(1), depth[1])


# ----------------------------------------------------------------------------------------------------------
# TUM RGB-D (the real fr1/xyz clip)


def test_tum_clip(tum_dir):
    seq = open_sequence(tum_dir)
    assert seq.kind == "tum" and len(seq) == 37 and seq.image_size == (640, 480)
    np.testing.assert_allclose(seq.K, [[517.3, 0, 318.6], [0, 516.5, 255.3], [0, 0, 1]])
    np.testing.assert_allclose(seq.dist, [0.2624, -0.9531, -0.0054, 0.0026, 1.1633])
    assert seq.ts_us[0] == 1305031102175304 and seq.ts_us[-1] == 1305031103375327
    img = seq.rgb(0)
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    bgr = cv2.imread(str(tum_dir / "rgb" / "1305031102.175304.png"))
    np.testing.assert_array_equal(img, bgr[..., ::-1])
    # depth: registered to RGB, /5000 = m, 0 -> NaN; medians from the clip's README
    raw = cv2.imread(str(tum_dir / "depth" / "1305031102.160407.png"), cv2.IMREAD_UNCHANGED)
    d0 = seq.depth_gt(0).depth_m
    np.testing.assert_array_equal(np.isnan(d0), raw == 0)
    np.testing.assert_allclose(d0[raw > 0], raw[raw > 0] / 5000.0, rtol=1e-6)
    assert np.nanmedian(d0) == pytest.approx(1.17, abs=0.02)
    # README: "falls from about 1.17 m to 0.75 m"; the last frame's median measured here is 0.70 m
    medians = [np.nanmedian(seq.depth_gt(j).depth_m) for j in range(0, 37, 4)]
    assert np.all(np.diff(medians) < 0) and 0.68 < np.nanmedian(seq.depth_gt(36).depth_m) < 0.76
    np.testing.assert_array_equal(seq.rgb_T_depth, np.eye(4))
    # nearest-depth association within 20 ms: every RGB frame of this clip has one
    assert (seq.rgb_depth_index >= 0).all()


def test_tum_depth_lifting_inverts_the_lens(tum_dir):
    """Lifted TUM depth points (strong fr1 distortion) re-distorted by hand land back on their pixels."""
    seq = open_sequence(tum_dir)
    pts, uv = seq.depth_points_in_rgb(5, stride=8, return_pixels=True)
    raw = cv2.imread(str(seq._depth_files[5]), cv2.IMREAD_UNCHANGED)[::8, ::8]
    assert len(pts) == np.count_nonzero(raw)
    np.testing.assert_allclose(pts[:, 2], raw[uv[:, 1].astype(int) // 8, uv[:, 0].astype(int) // 8] / 5000.0)
    xd, yd = distort_by_hand(pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2], *seq.dist)
    np.testing.assert_allclose(517.3 * xd + 318.6, uv[:, 0], atol=1e-6)
    np.testing.assert_allclose(516.5 * yd + 255.3, uv[:, 1], atol=1e-6)


def test_depth_index_nearest_and_ties(m3ed):
    with open_sequence(m3ed) as seq:
        # RGB at +0, 40, 80, 120, 160, 200 ms; depth at +0, 100, 200 ms
        np.testing.assert_array_equal(seq.depth_index(), [0, 0, 1, 1, 2, 2])
        np.testing.assert_array_equal(seq.depth_index(max_offset_us=20_000), [0, -1, 1, 1, -1, 2])
        assert seq.nearest_depth(3) == (1, -20_000) and seq.nearest_depth(4) == (2, 40_000)


def _tum_pose_by_hand(tum_dir: Path, t_s: float) -> np.ndarray:
    rows = [line.split() for line in (tum_dir / "groundtruth.txt").read_text().splitlines() if line[0] != "#"]
    ts = np.array([float(r[0]) for r in rows])
    k = int(np.searchsorted(ts, t_s)) - 1
    a = (t_s - ts[k]) / (ts[k + 1] - ts[k])

    def pose(r):
        x, y, z, *q = map(float, r[1:])
        qx, qy, qz, qw = np.asarray(q) / np.linalg.norm(q)  # the file rounds quaternions to 4 digits
        # quaternion -> rotation matrix, written out (Hamilton, unit quaternion)
        R = np.array(
            [
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
            ]
        )
        return rigid(R, [x, y, z])

    return slerp_by_hand(pose(rows[k]), pose(rows[k + 1]), a)


def test_tum_poses_and_motion(tum_dir):
    seq = open_sequence(tum_dir)
    for i in (0, 17, 36):
        expected = _tum_pose_by_hand(tum_dir, seq.ts_us[i] * 1e-6)
        np.testing.assert_allclose(seq.world_T_cam(i), expected, atol=1e-6)
    # the camera moves forward (its own +z) toward the desk at 0.28-0.40 m/s (README)
    T0, T1 = seq.world_T_cam(0), seq.world_T_cam(36)
    forward = T0[:3, :3].T @ (T1[:3, 3] - T0[:3, 3])
    speed = np.linalg.norm(T1[:3, 3] - T0[:3, 3]) / seq.duration_s
    assert forward[2] > 0.8 * np.linalg.norm(forward) and 0.2 < speed < 0.45
    # the lifted, time-aligned depth of the last frame is nearer than the first one's
    z_first = np.median(seq.depth_points_at(0, stride=4)[:, 2])
    z_last = np.median(seq.depth_points_at(36, stride=4)[:, 2])
    assert z_first == pytest.approx(1.17, abs=0.05) and 0.65 < z_last < 0.8


def _tum_copy(tum_dir: Path, dst: Path, files=("rgb.txt", "depth.txt", "groundtruth.txt")) -> Path:
    dst.mkdir(parents=True)
    for name in files:
        shutil.copy(tum_dir / name, dst / name)
    for sub in ("rgb", "depth"):
        (dst / sub).symlink_to(tum_dir / sub)
    return dst


def test_tum_missing_groundtruth(tum_dir, tmp_path):
    folder = _tum_copy(tum_dir, tmp_path / "clip", files=("rgb.txt", "depth.txt"))
    with pytest.raises(DataError, match=r"groundtruth\.txt: file not found"):
        open_sequence(folder)
    seq = open_sequence(folder, require_ground_truth=False)
    assert not seq.has_poses and seq.has_depth_gt and len(seq) == 37
    assert seq.depth_points_at(0) is None  # depth 15 ms away and no poses to move it: no estimate


def test_tum_mocap_gap_is_not_bridged(tum_dir, tmp_path):
    folder = _tum_copy(tum_dir, tmp_path / "clip")
    seq = open_sequence(folder)
    t_mid = seq.ts_us[18] * 1e-6
    lines = (folder / "groundtruth.txt").read_text().splitlines()
    kept = [ln for ln in lines if ln.startswith("#") or abs(float(ln.split()[0]) - t_mid) > 0.08]
    (folder / "groundtruth.txt").write_text("\n".join(kept))
    seq = open_sequence(folder)
    valid = seq.pose_valid
    assert not valid[18] and valid[0] and valid[36]
    with pytest.raises(DataError, match="inside a gap of the ground-truth poses"):
        seq.world_T_cam(18)
    assert seq.depth_points_at(18) is None
    wide = open_sequence(folder, conf=DataConfig(tum_max_pose_gap_us=200_000))
    assert wide.pose_valid.all()


def test_tum_non_monotonic_rgb_txt(tum_dir, tmp_path):
    folder = _tum_copy(tum_dir, tmp_path / "clip")
    lines = (folder / "rgb.txt").read_text().splitlines()
    lines[4], lines[5] = lines[5], lines[4]
    (folder / "rgb.txt").write_text("\n".join(lines))
    with pytest.raises(DataError, match=r"rgb\.txt: timestamps must be strictly increasing"):
        open_sequence(folder)


def test_tum_camera_detection_and_override(tum_dir, tmp_path):
    fr2 = _tum_copy(tum_dir, tmp_path / "rgbd_dataset_freiburg2_desk")
    assert open_sequence(fr2).K[0, 0] == pytest.approx(520.9)
    (fr2 / "intrinsics.txt").write_text("# fx fy cx cy\n500 501 320 240\n")
    seq = open_sequence(fr2)
    assert seq.rgb_calib.intrinsics == (500.0, 501.0, 320.0, 240.0) and not seq.dist.any()
    conf = DataConfig(tum_intrinsics=(400, 400, 300, 200))
    assert open_sequence(fr2, conf=conf).K[0, 0] == 400.0


def test_camera_calib_from_intrinsics():
    c = CameraCalib.from_intrinsics(10, 11, 5, 6, (20, 12))
    assert c.width == 20 and c.height == 12 and c.intrinsics == (10.0, 11.0, 5.0, 6.0)
    np.testing.assert_array_equal(c.T_to_prophesee_left, np.eye(4))


# ----------------------------------------------------------------------------------------------------------
# CLI


def test_cli_info_json(m3ed, capsys):
    assert cli_main(["info", str(m3ed), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 6 and info["kind"] == "m3ed" and info["resolution"] == [64, 48]
    assert info["duration_s"] == pytest.approx(0.2) and info["stereo"] is True
    assert info["poses"]["samples"] == 3 and info["poses"]["rate_hz"] == pytest.approx(10.0)
    assert info["depth_gt"] == {"frames": 3, "rate_hz": pytest.approx(10.0), "resolution": [40, 30]}
    assert info["K"][0] == [50.0, 0.0, 32.0]


def test_cli_info_text(tum_dir, tmp_path, capsys):
    assert cli_main(["info", str(tum_dir)]) == 0
    out = capsys.readouterr().out
    assert "37 over 1.200 s" in out and "640x480" in out and "fx=517.300" in out
    assert "stereo      no" in out
    assert cli_main(["info", str(tmp_path / "missing")]) == 2
    assert "no such file, folder or M3ED prefix" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------------------
# the generator's scenes through the same reader (analytic truth as the reference)

SCENE = dict(duration_s=2.0, resolution_scale=0.125, progress=False)


@pytest.fixture(scope="module")
def wall_scene(make_scene) -> Path:
    return make_scene("wall-approach", seed=0, **SCENE)


def test_synthetic_scene_poses_match_truth(wall_scene):
    with open_sequence(wall_scene) as seq:
        assert seq.kind == "synthetic" and seq.pose_valid.all() and seq.has_stereo
        truth = seq.truth
        assert len(truth) == len(seq) and {"height_m", "yaw_rad"} <= set(truth.objects.columns)
        # world = C0: the generator's W_T_rgb seen from C0; 10 Hz samples interpolated to 25 Hz frames
        expected = np.linalg.inv(truth.W_T_C0) @ truth.W_T_rgb
        got = np.stack([seq.world_T_cam(i) for i in range(len(seq))])
        np.testing.assert_allclose(got[:, :3, 3], expected[:, :3, 3], atol=0.01)
        np.testing.assert_allclose(got[:, :3, :3], expected[:, :3, :3], atol=0.01)
        # colour order: sky pixels are blue, not red
        i = len(seq) // 2
        sky = truth.object_id(i) == -1
        img = seq.rgb(i)
        assert sky.sum() > 50 and img[sky][:, 2].mean() > img[sky][:, 0].mean() + 20


def test_synthetic_depth_gt_moved_to_rgb_time_matches_rendered_depth(wall_scene):
    """LiDAR-like depth_gt (event camera, 10 Hz, clock offset 13 ms) lifted, moved to RGB time and projected
    into the RGB image agrees with the generator's exact RGB depth; without the time alignment it does not."""
    from ttclab.geometry import project_points

    def rel_errors(seq, i, pts):
        uv, z = project_points(pts, seq.K, seq.dist)
        W, H = seq.image_size
        ok = np.isfinite(uv).all(1) & (z > 0)
        px = np.rint(uv[ok]).astype(int)
        inside = (px[:, 0] >= 0) & (px[:, 0] < W) & (px[:, 1] >= 0) & (px[:, 1] < H)
        ref = seq.truth.rgb_depth_m(i)[px[inside, 1], px[inside, 0]]
        rel = np.abs(z[ok][inside] - ref) / ref
        return rel[np.isfinite(rel)]

    with open_sequence(wall_scene) as seq:
        speed = np.linalg.norm(seq.truth.camera_velocity_w, axis=1)
        checked = 0
        for i in range(len(seq)):
            j, dt = seq.nearest_depth(i)
            if speed[i] < 0.5 or abs(dt) < 20_000:  # standing start, or depth nearly simultaneous
                continue
            aligned = rel_errors(seq, i, seq.depth_points_at(i))
            raw = rel_errors(seq, i, seq.depth_points_in_rgb(j))
            assert len(aligned) > 1000
            assert np.median(aligned) < 1e-3 and np.mean(aligned < 0.03) > 0.9
            assert np.median(aligned) < 0.3 * np.median(raw), (i, dt)
            checked += 1
        assert checked >= 8
