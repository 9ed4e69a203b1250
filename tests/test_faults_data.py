"""Fault injection on the data side (issue 10): every bad input ends in a DataError naming the file (and
dataset / camera / field / line), never in a silently wrong number or a raw traceback.

Inputs are small generated files: M3ED-layout sets written with h5py (``write_m3ed`` of test_data), tiny
TUM folders written here, and a tiny synthetic scene for the bit-rot cases.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from test_data import EV_WH, POSE_TS_US, T0_US, write_m3ed

from ttclab import synthetic
from ttclab.data import DataConfig, DataError, content_digest, open_sequence, sequence_fingerprint
from ttclab.data.checks import DEPTH_PIXEL_MAX_M, MAX_ABS_RADIAL_K

# the expected class of every case (scripts/fault_counts.py): a DataError naming the file, unless marked
pytestmark = pytest.mark.fault("error")


def _set(key: str, path: str, value):
    """``mutate`` for write_m3ed: replace dataset ``path`` of file ``key`` by ``value``."""

    def mutate(files):
        del files[key][path]
        files[key][path] = value

    return mutate


def _depth(value) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, np.float32), (len(POSE_TS_US), EV_WH[1], EV_WH[0])).copy()


# ---------------------------------------------------------------------------------------------- tiny TUM

TUM_T0_S = 1305031102.0
TUM_WH = (32, 24)


def write_tum(
    folder: Path,
    *,
    n: int = 5,
    rgb_scale: float = 1.0,
    depth_scale: float = 1.0,
    gt_scale: float = 1.0,
    depth_m: float = 1.5,
    gt_rows=None,
    intrinsics: str = "30 30 16 12\n",
) -> Path:
    """A TUM RGB-D folder of ``n`` 32x24 frames at 30 Hz; ``*_scale`` multiplies a file's timestamps (1000:
    the file is in ms); ``gt_rows`` replaces groundtruth rows ``{index: "tx ty tz qx qy qz qw"}``."""
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    W, H = TUM_WH
    rgb_lines, depth_lines = (
        ["# color images", "# timestamp filename"],
        ["# depth maps", "# timestamp filename"],
    )
    for i in range(n):
        t = TUM_T0_S + i / 30.0
        name = f"{t:.6f}.png"
        cv2.imwrite(str(folder / "rgb" / name), np.full((H, W, 3), 40 + 10 * i, np.uint8))
        cv2.imwrite(str(folder / "depth" / name), np.full((H, W), round(depth_m * 5000), np.uint16))
        rgb_lines.append(f"{t * rgb_scale:.6f} rgb/{name}")
        depth_lines.append(f"{(t + 0.004) * depth_scale:.6f} depth/{name}")
    gt = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
    for k in range(40):
        row = (gt_rows or {}).get(k, f"0.0 0.0 {0.01 * k:.4f} 0.0 0.0 0.0 1.0")
        gt.append(f"{(TUM_T0_S - 0.1 + 0.01 * k) * gt_scale:.4f} {row}")
    (folder / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (folder / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (folder / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    if intrinsics is not None:
        (folder / "intrinsics.txt").write_text(intrinsics)
    return folder


@pytest.mark.fault("control")
def test_tiny_tum_folder_is_valid(tmp_path):
    with open_sequence(write_tum(tmp_path / "tum")) as seq:
        assert len(seq) == 5 and seq.pose_valid.all()
        assert np.allclose(seq.depth_gt(0).depth_m, 1.5)


# ---------------------------------------------------------------------------------------------- 7: clocks


@pytest.mark.parametrize("scale, unit", [(1e-3, "ms"), (1e3, "ns")])
def test_m3ed_rgb_clock_in_wrong_unit(tmp_path, scale, unit):
    ts = np.rint((T0_US + 40_000 * np.arange(6)) * scale).astype(np.int64)
    prefix = write_m3ed(tmp_path, mutate=_set("data", "/ovc/ts", ts))
    rate = 1e6 / (40_000 * scale)
    with pytest.raises(
        DataError, match=rf"seq_data\.h5:/ovc/ts: RGB frame rate {rate:.6g} Hz .* outside 1-1000 Hz"
    ):
        open_sequence(prefix)
    with pytest.raises(DataError, match=r"must be integer microseconds; a wrong unit \(ms, ns, s\)"):
        open_sequence(prefix)


def test_m3ed_all_three_clocks_in_ms(tmp_path):
    def mutate(files):
        ts = files["data"]["/ovc/ts"][()] // 1000
        for key in ("pose_gt", "depth_gt"):
            pts = files[key]["/ts"][()] / 1000
            del files[key]["/ts"]
            files[key]["/ts"] = pts
        del files["data"]["/ovc/ts"]
        files["data"]["/ovc/ts"] = ts

    with pytest.raises(DataError, match=r"seq_data\.h5:/ovc/ts: RGB frame rate 25000 Hz"):
        open_sequence(write_m3ed(tmp_path, mutate=mutate))


@pytest.mark.parametrize("key", ["depth_gt", "pose_gt"])
def test_m3ed_ground_truth_clock_not_overlapping_rgb(tmp_path, key):
    prefix = write_m3ed(tmp_path, mutate=_set(key, "/ts", POSE_TS_US.astype(np.float64) * 1000))  # ns
    with pytest.raises(DataError, match=rf"seq_{key}\.h5:/ts: its clock .* does not overlap the RGB clock"):
        open_sequence(prefix)


def test_tum_rgb_txt_in_ms(tmp_path):
    with pytest.raises(DataError, match=r"rgb\.txt: RGB frame rate 0\.03 Hz .* must be seconds"):
        open_sequence(write_tum(tmp_path / "tum", rgb_scale=1000.0))


@pytest.mark.parametrize(
    "which, kw", [("depth.txt", {"depth_scale": 1000.0}), ("groundtruth.txt", {"gt_scale": 1e3})]
)
def test_tum_depth_or_pose_clock_in_ms(tmp_path, which, kw):
    folder = write_tum(tmp_path / "tum", **kw)
    with pytest.raises(DataError, match=rf"{which}: its clock .* does not overlap the RGB clock .*/rgb\.txt"):
        open_sequence(folder)


# ------------------------------------------------------------------------------------------ 8: depth truth


@pytest.mark.parametrize(
    "value, message",
    [
        (
            np.nan,
            r"no valid depth in the sampled frames 0, 1, 2: every value is NaN, infinite, zero or negative",
        ),
        (-2.0, r"no valid depth in the sampled frames"),
        (np.inf, r"no valid depth in the sampled frames"),
        (2000.0, r"median valid depth 2000 m .* outside 0\.05-1000 m .* millimetres"),  # mm
        (1e-6, r"median valid depth 1e-06 m .* outside 0\.05-1000 m"),
        (1e30, r"median valid depth 1e\+30 m"),
    ],
)
def test_implausible_depth_gt_file(tmp_path, value, message):
    prefix = write_m3ed(tmp_path, mutate=_set("depth_gt", "/depth/prophesee/left", _depth(value)))
    with pytest.raises(DataError, match=r"seq_depth_gt\.h5:/depth/prophesee/left: " + message):
        open_sequence(prefix)


@pytest.mark.fault("no-estimate")
def test_invalid_depth_pixels_become_nan(tmp_path):
    depth = _depth(2.0)
    depth[0, 10, :6] = [-1.0, -np.inf, np.inf, 0.0, 1e-6, 1e30]
    depth[0, 11, 0] = DEPTH_PIXEL_MAX_M  # the largest valid depth stays
    prefix = write_m3ed(tmp_path, mutate=_set("depth_gt", "/depth/prophesee/left", depth))
    with open_sequence(prefix) as seq:
        d = seq.depth_gt(0).depth_m
    assert np.isnan(d[10, :6]).all()
    assert d[11, 0] == DEPTH_PIXEL_MAX_M
    rest = np.ones(d.shape, bool)
    rest[10, :6] = False
    rest[11, 0] = False
    assert np.all(d[rest] == 2.0)


def test_tum_depth_scale_wrong(tmp_path):
    folder = write_tum(tmp_path / "tum")
    with pytest.raises(
        DataError, match=r"depth\.txt \(depth PNGs / tum_depth_scale 5\): median valid depth 1500 m"
    ):
        open_sequence(folder, conf=DataConfig(tum_depth_scale=5.0))


def test_tum_depth_all_zero(tmp_path):
    folder = write_tum(tmp_path / "tum", depth_m=0.0)
    with pytest.raises(DataError, match=r"depth\.txt .*: no valid depth in the sampled frames 0, 2, 4"):
        open_sequence(folder)


# ------------------------------------------------------------------------------------------ 9: calibration


@pytest.mark.parametrize("group", ["/ovc/rgb/calib", "/prophesee/left/calib"])
@pytest.mark.parametrize(
    "field, value, message",
    [
        ("distortion_coeffs", [np.nan, 0.0, 0.0, 0.0], r"distortion_coeffs: k1 = nan is not a finite number"),
        ("distortion_coeffs", [0.0, np.inf, 0.0, 0.0], r"distortion_coeffs: k2 = inf is not a finite number"),
        (
            "distortion_coeffs",
            [50.0, 0.0, 0.0, 0.0],
            rf"distortion_coeffs: k1 = 50.0 exceeds \|k1\| <= {10:g}",
        ),
        ("distortion_coeffs", [0.0, -11.0, 0.0, 0.0], r"distortion_coeffs: k2 = -11.0 exceeds"),
        ("intrinsics", "cx=-5000", r"intrinsics: principal point cx = -5000.0 lies outside the"),
        ("intrinsics", "cy=1e6", r"intrinsics: principal point cy = 1000000.0 lies outside the"),
        ("intrinsics", "fx=0", r"intrinsics: expected finite \(fx, fy, cx, cy\) with fx, fy > 0"),
        ("intrinsics", "fy=nan", r"intrinsics: expected finite"),
        ("distortion_model", "equidistant", r"distortion_model: 'equidistant' is not supported"),
    ],
)
def test_bad_calibration(tmp_path, group, field, value, message):
    def mutate(files):
        f = files["data"]
        key = f"{group}/{field}"
        if field == "intrinsics":
            intr = f[key][()].copy()
            name, v = value.split("=")
            intr[["fx", "fy", "cx", "cy"].index(name)] = float(v)
            value_ = intr
        else:
            value_ = np.asarray(value) if field == "distortion_coeffs" else value
        del f[key]
        f[key] = value_

    assert MAX_ABS_RADIAL_K == 10
    with pytest.raises(DataError, match=rf"seq_data\.h5:{group}/" + message):
        open_sequence(write_m3ed(tmp_path, mutate=mutate))


@pytest.mark.parametrize(
    "intr, message",
    [
        ((0.0, 30.0, 16.0, 12.0), r"intrinsics: fx = 0.0 must be > 0"),
        ((30.0, -1.0, 16.0, 12.0), r"intrinsics: fy = -1.0 must be > 0"),
        ((30.0, 30.0, 320.0, 12.0), r"intrinsics: principal point cx = 320.0 lies outside the 32x24 image"),
    ],
)
def test_tum_intrinsics_override(tmp_path, intr, message):
    folder = write_tum(tmp_path / "tum")
    with pytest.raises(DataError, match=r"tum \(camera from DataConfig\.tum_intrinsics\)/" + message):
        open_sequence(folder, conf=DataConfig(tum_intrinsics=intr))


def test_tum_intrinsics_file_with_nan_distortion(tmp_path):
    folder = write_tum(tmp_path / "tum", intrinsics="30 30 16 12 nan 0 0 0\n")
    with pytest.raises(DataError, match=r"intrinsics\.txt\)/distortion_coeffs: k1 = nan is not a finite"):
        open_sequence(folder)


def test_tum_default_camera_on_small_images_is_rejected(tmp_path):
    # fr1's principal point (318.6, 255.3) cannot belong to 32x24 images: the wrong camera, not a silent K
    folder = write_tum(tmp_path / "tum", intrinsics=None)
    with pytest.raises(
        DataError, match=r"camera from TUM fr1 default\)/intrinsics: principal point cx = 318.6"
    ):
        open_sequence(folder)


# ---------------------------------------------------------------------------------------------- 10: TUM poses


@pytest.mark.parametrize(
    "row, message",
    [
        ("0.0 nan 0.1 0.0 0.0 0.0 1.0", r"groundtruth\.txt:10: non-finite pose .* = 0\.0 nan 0\.1"),
        ("0.0 0.0 0.1 nan 0.0 0.0 1.0", r"groundtruth\.txt:10: non-finite pose"),
        (
            "0.0 0.0 0.1 0.0 0.0 0.0 0.0",
            r"groundtruth\.txt:10: zero quaternion \(qx qy qz qw = 0\.0 0\.0 0\.0 0\.0\)",
        ),
    ],
)
def test_tum_groundtruth_bad_rows(tmp_path, row, message):
    folder = write_tum(tmp_path / "tum", gt_rows={7: row})  # row 7 is line 10 (two comment lines before)
    with pytest.raises(DataError, match=message):
        open_sequence(folder)


# ---------------------------------------------------------------------------------------------- 11: bit rot


@pytest.fixture(scope="module")
def tiny_scene(tmp_path_factory) -> Path:
    conf = synthetic.preset_config(
        "wall-approach", resolution_scale=0.1, duration_s=0.4, progress=False, workers=1
    )
    return synthetic.main(conf, tmp_path_factory.mktemp("tiny_scene"))


def _copy_scene(scene: Path, dst: Path) -> Path:
    shutil.copytree(scene, dst)
    return dst


def _read_everything(folder: Path) -> None:
    with open_sequence(folder) as seq:
        for i in range(len(seq)):
            seq.rgb(i)
            seq.stereo(i)
            seq.truth.rgb_depth_m(i)
            seq.truth.object_id(i)
        for j in range(len(seq.depth_ts_us)):
            seq.depth_gt(j)
        for name in seq.truth._ARRAYS:
            getattr(seq.truth, name)
        assert len(seq.truth.objects) > 0


@pytest.mark.fault("control")
def test_writer_checksums_every_numeric_array(tiny_scene):
    unchecked = []
    for path in sorted(tiny_scene.glob("*.h5")):
        with h5py.File(path) as f:

            def visit(name, obj, path=path):
                if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "biuf" and obj.size and obj.ndim:
                    if not obj.fletcher32:
                        unchecked.append(f"{path.name}:{name}")

            f.visititems(visit)
    assert unchecked == []
    _read_everything(tiny_scene)  # an intact scene reads without complaint


@pytest.mark.parametrize("kind", ["data", "truth", "depth_gt"])
def test_overwritten_bytes_are_detected(tiny_scene, tmp_path, kind):
    scene = _copy_scene(tiny_scene, tmp_path / "scene")
    path = next(scene.glob(f"*_{kind}.h5"))
    size = path.stat().st_size
    junk = np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    with open(path, "r+b") as f:
        f.seek(size // 2)
        f.write(junk)
    with pytest.raises(DataError, match=rf"{path.name}"):
        _read_everything(scene)


def test_truth_values_out_of_range(tiny_scene, tmp_path):
    scene = _copy_scene(tiny_scene, tmp_path / "scene")
    truth = next(scene.glob("*_truth.h5"))
    with h5py.File(truth, "r+") as f:  # a rewrite through HDF5 keeps the checksums valid
        f["/rgb/depth_m"][1, 2, 3] = np.float32(3.3e38)
        f["/objects/position_w"][0, 0, 0] = np.nan
        f["/rgb/object_id"][2, 0, 0] = 999
    with open_sequence(scene) as seq:
        seq.truth.rgb_depth_m(0)  # intact frame
        with pytest.raises(DataError, match=r"_truth\.h5:/rgb/depth_m frame 1: value 3\.3e\+38 beyond"):
            seq.truth.rgb_depth_m(1)
        with pytest.raises(DataError, match=r"_truth\.h5:/objects/position_w: NaN at flat index 0"):
            _ = seq.truth.position_w
        with pytest.raises(DataError, match=r"_truth\.h5:/rgb/object_id frame 2: label 999 outside -1\.\."):
            seq.truth.object_id(2)


@pytest.mark.fault("identical")
def test_fletcher32_keeps_values(tiny_scene, tmp_path):
    """The checksum changes the file bytes, never a stored value: rewrite every array without it, compare."""
    for path in sorted(tiny_scene.glob("*.h5")):
        plain = tmp_path / path.name
        with h5py.File(path) as src, h5py.File(plain, "w") as dst:

            def copy(name, obj, src=src, dst=dst):
                if isinstance(obj, h5py.Dataset):
                    dst.create_dataset(name, data=obj[()])

            src.visititems(copy)
        with h5py.File(path) as a, h5py.File(plain) as b:
            names = []
            a.visit(names.append)
            for name in names:
                if isinstance(a[name], h5py.Dataset):
                    x, y = np.asarray(a[name][()]), np.asarray(b[name][()])
                    assert x.dtype == y.dtype and x.shape == y.shape
                    assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name


# ---------------------------------------------------------------------------------------------- 12: identity


@pytest.mark.fault("control")
def test_fingerprint_fields(tmp_path):
    import hashlib

    prefix = write_m3ed(tmp_path / "a")
    with open_sequence(prefix) as seq:
        fp = sequence_fingerprint(seq)
        ts = seq.ts_us.copy()
    assert fp["n_frames"] == 6 and fp["first_ts_us"] == int(ts[0]) and fp["last_ts_us"] == int(ts[-1])
    assert [f["role"] for f in fp["files"]] == ["data", "depth_gt", "pose_gt"]
    for f in fp["files"]:
        p = tmp_path / "a" / f["name"]
        raw = p.read_bytes()
        assert f["size"] == len(raw) and f["mtime_ns"] == p.stat().st_mtime_ns
        assert f["sha256_head"] == hashlib.sha256(raw[: 1 << 20]).hexdigest()
        assert f["sha256_tail"] == hashlib.sha256(raw[-(1 << 20) :]).hexdigest()
    json.dumps(fp)  # JSON-ready


@pytest.mark.fault("identical")
def test_content_digest_ignores_folder_and_names_but_not_content(tiny_scene, tmp_path):
    with open_sequence(tiny_scene) as seq:
        digest, fp = content_digest(seq), sequence_fingerprint(seq)
    # the same files under another folder name and another M3ED prefix
    other = tmp_path / "renamed_copy"
    other.mkdir()
    for p in tiny_scene.glob("*.h5"):
        shutil.copy(p, other / p.name.replace(fp["name"], "another_name"))
    with open_sequence(other) as seq:
        assert seq.name == "another_name"
        assert content_digest(seq) == digest
        assert sequence_fingerprint(seq)["files"] != fp["files"]  # names and times differ
    # one pixel of the last RGB frame changed (the frame is decoded and hashed)
    data = other / "another_name_data.h5"
    with h5py.File(data, "r+") as f:
        img = f["ovc/rgb/data"]
        img[-1, 0, 0, 0] = (int(img[-1, 0, 0, 0]) + 1) % 256
    with open_sequence(other) as seq:
        assert content_digest(seq) != digest


@pytest.mark.fault("identical")
def test_content_digest_is_of_decoded_pixels_not_file_bytes(tiny_scene, tmp_path):
    """The same images stored with another compression give other bytes but the same digest.

    Why: LZF leaves part of its hash table uninitialised, so a regenerated scene can differ in bytes with
    equal pixels, and the simulated-depth noise (seeded by this digest) must not change with it.
    """
    with open_sequence(tiny_scene) as seq:
        digest = content_digest(seq)
    other = _copy_scene(tiny_scene, tmp_path / "recompressed")
    data = next(other.glob("*_data.h5"))
    before = data.read_bytes()
    with h5py.File(data, "r+") as f:
        rgb = f["ovc/rgb/data"][()]
        del f["ovc/rgb/data"]
        f.create_dataset(
            "ovc/rgb/data", data=rgb, chunks=(1, *rgb.shape[1:]), compression="gzip", fletcher32=True
        )
    assert data.read_bytes() != before
    with open_sequence(other) as seq:
        assert content_digest(seq) == digest


@pytest.mark.fault("identical")
def test_content_digest_of_tum_copy(tmp_path):
    a = write_tum(tmp_path / "clip_a")
    b = tmp_path / "rgbd_dataset_freiburg1_copy"
    shutil.copytree(a, b)
    with open_sequence(a) as sa, open_sequence(b) as sb:
        assert content_digest(sa) == content_digest(sb)
        assert len(sequence_fingerprint(sa)["files"]) == 4 + 5 + 5  # lists + intrinsics + rgb + depth
    (b / "groundtruth.txt").write_text((b / "groundtruth.txt").read_text().replace("0.0100", "0.0101"))
    with open_sequence(b) as sb:
        assert content_digest(sb) != content_digest(open_sequence(a))
