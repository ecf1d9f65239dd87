import json
import zipfile

import numpy as np
import pytest
import trimesh
from PIL import Image

from handviz.depth.camera import KINECT_V1, SR305, Intrinsics, backproject, camera_to_world
from handviz.depth.recordings import (
    Recording,
    RecordingError,
    cloud_to_depth,
    open_recording,
    save_recording,
)
from tests.conftest import random_poses

SMALL = Intrinsics(60.0, 61.0, 15.5, 11.5, 32, 24)


def _arrays(n=4, seed=0):
    rng = np.random.default_rng(seed)
    depth = rng.integers(0, 3000, (n, *SMALL.shape)).astype(np.uint16)
    theta = random_poses(n, seed)
    return depth, np.arange(n) / 30.0, theta


def test_native_round_trip(tmp_path):
    depth, stamps, theta = _arrays()
    path = save_recording(tmp_path / "a.npz", depth, SMALL, stamps, theta, meta={"motion": "x"})
    rec = open_recording(path)
    assert len(rec) == 4 and rec.intrinsics == SMALL and rec.name == "a" and rec.path == path
    np.testing.assert_array_equal(rec.depth_array(), depth)
    np.testing.assert_allclose(rec.timestamps, stamps)
    np.testing.assert_allclose(rec.theta, theta)
    assert rec.fps == pytest.approx(30.0) and rec.meta == {"motion": "x"}
    frame = rec[-1]
    assert frame.index == 3 and frame.depth.dtype == np.float32
    np.testing.assert_allclose(frame.theta, theta[3])
    assert [f.index for f in rec] == [0, 1, 2, 3] and [f.index for f in rec[1:3]] == [1, 2]
    with pytest.raises(IndexError, match="has 4 frames"):
        rec[4]
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_native_without_theta_and_time_lookup(tmp_path):
    depth, stamps, _ = _arrays(10)
    rec = open_recording(save_recording(tmp_path / "b.npz", depth, SMALL.as_array(), stamps))
    assert rec.theta is None and rec[0].theta is None
    assert rec.index_at(0.0) == 0 and rec.index_at(0.1) == 3 and rec.index_at(99) == 9
    assert rec.duration == pytest.approx(10 / 30)


def test_save_rejects_bad_input_and_keeps_the_old_file(tmp_path):
    depth, stamps, theta = _arrays()
    path = save_recording(tmp_path / "keep.npz", depth, SMALL, stamps)
    before = path.read_bytes()
    bad_theta = theta.copy()
    bad_theta[2, 11] = 500.0  # pip_I beyond 120
    with pytest.raises(RecordingError, match="pip_I"):
        save_recording(path, depth, SMALL, stamps, bad_theta)
    with pytest.raises(RecordingError, match="timestamps"):
        save_recording(path, depth, SMALL, stamps[:3])
    with pytest.raises(RecordingError, match="intrinsics"):
        save_recording(path, depth, KINECT_V1, stamps)
    with pytest.raises(RecordingError, match="finite mm"):
        save_recording(path, -depth.astype(float) - 1, SMALL, stamps)
    with pytest.raises(RecordingError, match=".npz"):
        save_recording(tmp_path / "x.bin", depth, SMALL, stamps)
    assert path.read_bytes() == before
    # floats are rounded into uint16 mm
    rec = open_recording(save_recording(tmp_path / "f.npz", depth + 0.4, SMALL, stamps))
    np.testing.assert_array_equal(rec.depth_array(), depth)


def _write_npz(path, **arrays):
    np.savez_compressed(path, **arrays)
    return path


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"depth": None}, "missing key\\(s\\) 'depth'"),
        ({"depth": "float"}, "'depth' must be uint16"),
        ({"depth": "2d"}, "'depth' must have shape \\(N, H, W\\)"),
        ({"intrinsics": np.zeros(3)}, "'intrinsics' must be 4 numbers"),
        ({"intrinsics": np.array([-1.0, 1, 1, 1])}, "bad 'intrinsics'"),
        ({"timestamps": np.zeros(3)}, "'timestamps' must be 4 numbers"),
        ({"timestamps": np.array([0, 1, 0.5, 2.0])}, "go backwards at frame 2"),
        ({"theta": np.zeros((4, 20))}, "'theta' must have shape \\(4, 21\\)"),
    ],
)
def test_native_reader_names_file_and_problem(tmp_path, change, message):
    depth, stamps, theta = _arrays()
    arrays = {"depth": depth, "intrinsics": SMALL.as_array(), "timestamps": stamps, "theta": theta}
    for key, value in change.items():
        if value is None:
            del arrays[key]
        elif isinstance(value, str):
            arrays[key] = depth.astype(float) if value == "float" else depth[0]
        else:
            arrays[key] = value
    path = _write_npz(tmp_path / "bad.npz", **arrays)
    with pytest.raises(RecordingError, match=message) as info:
        open_recording(path)
    assert str(path) in str(info.value)


def test_corrupt_truncated_and_pickled_files(tmp_path):
    depth, stamps, _ = _arrays()
    good = save_recording(tmp_path / "good.npz", depth, SMALL, stamps)
    data = good.read_bytes()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(data[: len(data) // 2])
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all" * 10)
    pickled = tmp_path / "pickled.npz"
    with zipfile.ZipFile(good) as z, zipfile.ZipFile(pickled, "w") as out:
        for name in z.namelist():
            out.writestr(name, z.read(name))
    np.savez(pickled, depth=np.array([{"a": 1}], dtype=object), intrinsics=np.zeros(4),
             timestamps=np.zeros(1))  # fmt: skip
    # flip bytes inside the compressed depth member: CRC or zlib error when read
    corrupt = tmp_path / "corrupt.npz"
    raw = bytearray(data)
    raw[200:260] = bytes(60)
    corrupt.write_bytes(bytes(raw))
    for path in (truncated, garbage, pickled, corrupt):
        with pytest.raises(RecordingError, match="not a readable .npz") as info:
            open_recording(path)
        assert str(path) in str(info.value)
        # never an invitation to unpickle: a recording is not a pickle
        reason = str(info.value).replace(str(path), "")
        assert "not a valid recording" in reason and "pickle" not in reason
    with pytest.raises(RecordingError, match="no such file"):
        open_recording(tmp_path / "missing.npz")
    with pytest.raises(RecordingError, match="unknown kind"):
        open_recording(garbage.rename(tmp_path / "garbage.txt"))


def _png16(path, raw):
    Image.fromarray(np.asarray(raw, dtype=np.uint16)).save(path)


def test_png_folder_with_intrinsics_json(tmp_path):
    raw = np.random.default_rng(1).integers(0, 20000, (3, *SMALL.shape)).astype(np.uint16)
    for k, name in enumerate(["frame_2.png", "frame_10.png", "frame_30.png"]):  # natural order
        _png16(tmp_path / name, raw[k])
    (tmp_path / "intrinsics.json").write_text(
        json.dumps({**SMALL.to_dict(), "depth_unit_mm": 0.5, "fps": 10})
    )
    rec = open_recording(tmp_path)
    assert rec.intrinsics == SMALL and len(rec) == 3 and rec.fps == 10
    np.testing.assert_allclose(rec[1].depth, raw[1] * 0.5)
    np.testing.assert_allclose(rec.timestamps, [0.0, 0.8, 2.8])  # trailing numbers / fps
    # arguments override; a single file opens as a one-frame recording
    one = open_recording(tmp_path / "frame_10.png", depth_unit_mm=2.0)
    assert len(one) == 1
    np.testing.assert_allclose(one[0].depth, raw[1] * 2.0)


def test_png_folder_errors(tmp_path):
    _png16(tmp_path / "0.png", np.ones(SMALL.shape))
    with pytest.raises(RecordingError, match="no intrinsics.json.*--sensor"):
        open_recording(tmp_path)
    (tmp_path / "intrinsics.json").write_text(json.dumps(SMALL.to_dict()))
    with pytest.raises(RecordingError, match="depth unit is not known"):
        open_recording(tmp_path)
    with pytest.raises(RecordingError, match="is 32x24 but the intrinsics are 640x480"):
        open_recording(tmp_path, sensor="kinect_v1")
    with pytest.raises(RecordingError, match="unknown sensor 'kinect9'"):
        open_recording(tmp_path, sensor="kinect9")
    (tmp_path / "intrinsics.json").write_text("{not json")
    with pytest.raises(RecordingError, match="intrinsics.json: not valid JSON"):
        open_recording(tmp_path)
    (tmp_path / "intrinsics.json").write_text(json.dumps({**SMALL.to_dict(), "depth_unit_mm": 1}))
    _png16(tmp_path / "1.png", np.ones((5, 5)))
    rec = open_recording(tmp_path)
    with pytest.raises(RecordingError, match="1.png: shape"):
        rec[1]
    Image.fromarray(np.zeros(SMALL.shape, np.uint8)).save(tmp_path / "2.png")
    with pytest.raises(RecordingError, match="2.png: PNG mode 'L' is not a depth image"):
        rec = open_recording(tmp_path)
        rec[2]
    data = (tmp_path / "0.png").read_bytes()
    (tmp_path / "0.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="0.png: not a readable PNG"):
        open_recording(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(RecordingError, match="no PNG depth images and no .ply/.pcd"):
        open_recording(empty)


def test_sr305_folders_open_with_the_sensor_table(sr305_dir):
    folders = sorted(p for p in sr305_dir.iterdir() if p.is_dir())
    recs = [open_recording(f, sensor="sr305") for f in folders]
    assert sum(len(r) for r in recs) == 19
    rec = recs[0]
    assert rec.intrinsics == SR305
    # every 20th frame of a 30 fps stream: 30.png is t=0, 50.png t=20/30 s
    assert rec.meta["files"][:2] == ["30.png", "50.png"]
    np.testing.assert_allclose(rec.timestamps[:2], [0.0, 20 / 30])
    raw = np.asarray(Image.open(folders[0] / "30.png")).astype(np.float64)
    np.testing.assert_allclose(rec[0].depth, raw * 0.12498664727900177, rtol=1e-6)
    valid = rec[0].depth[rec[0].depth > 0]
    assert 300 < valid.min() and valid.max() <= 1501  # the data are cut at 150 cm


def test_nyu_rgb_frames(tmp_path):
    depth = np.random.default_rng(2).integers(400, 3000, KINECT_V1.shape).astype(np.uint16)
    rgb = np.zeros((*KINECT_V1.shape, 3), np.uint8)
    rgb[..., 1] = depth >> 8
    rgb[..., 2] = depth & 0xFF
    rgb[..., 0] = 77  # R carries no depth
    Image.fromarray(rgb).save(tmp_path / "depth_1_0000001.png")
    Image.fromarray(rgb[..., ::-1].copy()).save(tmp_path / "rgb_1_0000001.png")  # ignored
    rec = open_recording(tmp_path)
    assert len(rec) == 1 and rec.intrinsics == KINECT_V1
    np.testing.assert_array_equal(rec[0].depth, depth)


def _depth_scene():
    depth = np.zeros(KINECT_V1.shape, np.float32)
    depth[100:140, 200:260] = 700.0
    depth[300:320, 400:450] = np.linspace(900, 950, 50, dtype=np.float32)
    return depth


def test_point_cloud_files(tmp_path):
    depth = _depth_scene()
    world = backproject(depth, KINECT_V1)
    camera_m = camera_to_world(world) / 1000.0  # what PCL or Open3D would write
    trimesh.PointCloud(camera_m).export(tmp_path / "cloud.ply")
    rec = open_recording(tmp_path / "cloud.ply")  # metres guessed from the scale
    np.testing.assert_allclose(rec[0].depth, depth, atol=1e-3)
    # PCD, ascii and binary
    header = "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\n"
    header += "HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {kind}\n"
    n = len(camera_m)
    ascii_body = "\n".join(" ".join(f"{c:.7f}" for c in p) for p in camera_m)
    (tmp_path / "a.pcd").write_text(header.format(n=n, kind="ascii") + ascii_body + "\n")
    binary = header.format(n=n, kind="binary").encode() + camera_m.astype("<f4").tobytes()
    (tmp_path / "b.pcd").write_bytes(binary)
    for name in ("a.pcd", "b.pcd"):
        got = open_recording(tmp_path / name, cloud_unit_mm=1000.0)[0].depth
        np.testing.assert_allclose(got, depth, atol=1e-3)
    (tmp_path / "t.pcd").write_bytes(binary[:-100])
    with pytest.raises(RecordingError, match="t.pcd: PCD binary data truncated"):
        open_recording(tmp_path / "t.pcd")
    (tmp_path / "c.pcd").write_bytes(header.format(n=n, kind="binary_compressed").encode())
    with pytest.raises(RecordingError, match="binary_compressed"):
        open_recording(tmp_path / "c.pcd")
    (tmp_path / "broken.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 5\n")
    with pytest.raises(RecordingError, match="broken.ply"):
        open_recording(tmp_path / "broken.ply")
    with pytest.raises(RecordingError, match="none of its .* points falls inside"):
        open_recording(tmp_path / "a.pcd", cloud_unit_mm=1000.0, cloud_frame="world")


def test_cloud_to_depth_keeps_the_nearest_point():
    pts = np.array([[0.0, 0.0, -1000.0], [0.0, 0.0, -600.0], [0.0, 0.0, -800.0]])
    depth = cloud_to_depth(pts, KINECT_V1, frame="world")
    assert depth[240, 320] == 600.0 and (depth > 0).sum() == 1


def test_from_arrays_recording():
    depth, stamps, theta = _arrays()
    rec = Recording.from_arrays(depth, SMALL, stamps, theta, name="mem", depth_unit_mm=0.5)
    np.testing.assert_allclose(rec[2].depth, depth[2] * 0.5)
    assert "4 frames" in repr(rec)
