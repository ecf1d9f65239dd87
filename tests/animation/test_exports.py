"""The exports: the sampled poses (.npz, .json) and the animated GLB, read back and compared
with the model's forward kinematics; the GLB passes the Khronos validator."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pygltflib as gl
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from handviz.animation import Animation
from handviz.animation.gltf import animation_glb, node_transforms, sample_times, save_glb
from handviz.animation.samples import save_samples
from handviz.model import HandModel
from handviz.model.geometry import SEGMENT_NAMES
from handviz.model.mesh import posed_parts
from handviz.model.parameters import PARAMETER_NAMES
from tests.conftest import REPO

KEYS = [
    (0.0, "open hand"),
    (0.37, {"x": 40, "z": -120, "pitch": 60, "roll": 30, "pip_I": 120, "mcp_z_L": 30}),
    (1.0, "fist"),
    (1.62, {"yaw": -40, "pitch": 10, "roll": 150, "mcp_x_I": 30, "y": 25}),
    (2.5, "pinch"),
]


def animation(side: str = "right", fps: float = 30.0, keys=KEYS) -> Animation:
    return Animation([t for t, _ in keys], [p for _, p in keys], fps, side)


def ten_seconds(side: str = "right") -> Animation:
    poses = ["open hand", "fist", {"pitch": 90, "roll": 45, "x": 80}, "pointing", "pinch", "OK"]
    return Animation([0, 2, 4, 6, 8, 10], poses, 30.0, side)


class Glb:
    """A GLB read back with pygltflib; accessors as numpy arrays."""

    def __init__(self, data: bytes):
        self.gltf = gl.GLTF2.load_from_bytes(data)
        self.blob = self.gltf.binary_blob()

    def array(self, index: int) -> np.ndarray:
        acc = self.gltf.accessors[index]
        view = self.gltf.bufferViews[acc.bufferView]
        dtype = {gl.FLOAT: np.float32, gl.UNSIGNED_SHORT: np.uint16}[acc.componentType]
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc.type]
        start = view.byteOffset + (acc.byteOffset or 0)
        flat = np.frombuffer(self.blob, dtype, acc.count * width, start)
        return flat.reshape(acc.count, width) if width > 1 else flat

    def tracks(self) -> tuple[np.ndarray, dict[int, dict[str, np.ndarray]]]:
        """The (shared) sample times and each node's translation and rotation samples."""
        (anim,) = self.gltf.animations
        inputs = {anim.samplers[c.sampler].input for c in anim.channels}
        assert len(inputs) == 1
        out: dict[int, dict[str, np.ndarray]] = {}
        for c in anim.channels:
            sampler = anim.samplers[c.sampler]
            assert sampler.interpolation == "LINEAR"
            out.setdefault(c.target.node, {})[c.target.path] = self.array(sampler.output)
        return self.array(inputs.pop()), out


def _matrix(translation: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(quaternion).as_matrix()  # glTF and SciPy: x, y, z, w
    m[:3, 3] = translation
    return m


def _fk(model: HandModel, theta: np.ndarray) -> np.ndarray:
    frames = model.frames_batch(theta[None])[0]
    return np.stack(
        [frames[SEGMENT_NAMES.index(p.segment)] @ p.rest_transform for p in model.primitives()]
    )


def _posed_vertices(glb: Glb, node: int, transform: np.ndarray) -> np.ndarray:
    mesh = glb.gltf.meshes[glb.gltf.nodes[node].mesh]
    local = glb.array(mesh.primitives[0].attributes.POSITION).astype(float)
    return local @ transform[:3, :3].T + transform[:3, 3]


def _same_points(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    """The same set of points (each of a is near one of b and back)."""
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    return d.min(axis=1).max() < atol and d.min(axis=0).max() < atol


@pytest.mark.parametrize("side", ["right", "left"])
def test_the_glb_nodes_follow_forward_kinematics_at_every_key(side):
    anim = animation(side)
    model = HandModel(side=side)
    glb = Glb(animation_glb(anim))
    nodes = glb.gltf.nodes
    root = nodes[glb.gltf.scenes[glb.gltf.scene].nodes[0]]
    assert root.scale == [1e-3] * 3 and len(root.children) == 16
    assert [nodes[k].name for k in root.children] == [p.name for p in model.primitives()]
    assert sorted(nodes[k].mesh for k in root.children) == list(range(16))  # one mesh each
    times, tracks = glb.tracks()
    assert sorted(tracks) == root.children
    assert all(set(t) == {"translation", "rotation"} for t in tracks.values())
    for t, theta in zip(anim.times, anim.thetas, strict=True):
        (k,) = np.flatnonzero(np.abs(times - t) < 1e-6)  # every key is a sample, 0.37 s too
        expected = _fk(model, theta)
        for i, node in enumerate(root.children):
            got = _matrix(tracks[node]["translation"][k], tracks[node]["rotation"][k])
            np.testing.assert_allclose(got[:3, 3], expected[i, :3, 3], atol=2e-3)  # mm, float32
            np.testing.assert_allclose(got[:3, :3], expected[i, :3, :3], atol=1e-6)
            assert np.linalg.det(expected[i, :3, :3]) == pytest.approx(1.0)  # a proper motion
    # the samples between the keys are the animation's poses at the frames
    mid = np.flatnonzero(np.abs(times - 1.3) < 1e-4)[0]
    expected = _fk(model, anim.sample(times[mid]))
    node = root.children[5]
    got = _matrix(tracks[node]["translation"][mid], tracks[node]["rotation"][mid])
    np.testing.assert_allclose(got, expected[5], atol=2e-3)


def test_the_glb_times_are_the_frames_and_the_keys():
    anim = animation(fps=10)
    times = sample_times(anim)
    assert np.all(np.diff(times) > 0) and times[0] == 0.0 and times[-1] == 2.5
    assert set(anim.times) <= set(times)
    frames = anim.frame_times()
    assert np.abs(times[:, None] - frames[None]).min(axis=0).max() < 1e-4  # every frame is there
    glb = Glb(animation_glb(anim))
    acc = glb.gltf.accessors[glb.gltf.animations[0].samplers[0].input]
    assert acc.min == [0.0] and acc.max == [2.5]  # the input's bounds, required by the spec
    # the rotation tracks never flip hemisphere between samples: viewers turn the short way
    _, tracks = glb.tracks()
    for track in tracks.values():
        q = track["rotation"]
        assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)


@pytest.mark.parametrize("side", ["right", "left"])
def test_the_glb_meshes_posed_are_the_models_meshes(side):
    anim = animation(side)
    model = HandModel(side=side)
    glb = Glb(animation_glb(anim))
    root = glb.gltf.nodes[0]
    transforms = node_transforms(anim, anim.times[1:2])[0]
    parts = posed_parts(model.primitives(), model.frames_batch(anim.thetas[1:2])[0])
    for i, node in enumerate(root.children):
        posed = _posed_vertices(glb, node, transforms[i])
        assert _same_points(posed, parts[i].vertices, atol=2e-3)
        faces = glb.array(glb.gltf.meshes[i].primitives[0].indices).reshape(-1, 3)
        solid = trimesh.Trimesh(posed, faces, process=True)
        assert solid.is_watertight and solid.volume > 0  # outward faces, for the left hand too
    if side == "left":  # the mirror image of the right hand in the same pose
        right = posed_parts(HandModel().primitives(), HandModel().frames_batch(anim.thetas[1:2])[0])
        for part_l, part_r in zip(parts, right, strict=True):
            mirrored = part_r.vertices * [-1, 1, 1] + [2 * anim.thetas[1, 0], 0, 0]
            assert _same_points(part_l.vertices, mirrored, atol=1e-6)


def test_a_glb_loads_in_trimesh_at_the_first_pose_in_metres():
    anim = animation()
    scene = trimesh.load(trimesh.util.wrap_as_stream(animation_glb(anim)), file_type="glb")
    assert len(scene.geometry) == 16
    np.testing.assert_allclose(
        scene.to_mesh().bounds, HandModel().mesh(anim.thetas[0]).bounds * 1e-3, atol=1e-6
    )


def test_a_ten_second_glb_is_small(tmp_path):
    path = save_glb(ten_seconds(), tmp_path / "ten.glb")
    assert path.stat().st_size < 2_000_000
    times, tracks = Glb(path.read_bytes()).tracks()
    assert len(times) == 301 and len(tracks) == 16


@pytest.mark.parametrize("side", ["right", "left"])
def test_the_khronos_validator_finds_no_error(tmp_path, side):
    if shutil.which("node") is None:
        pytest.skip("the glTF validator needs node (scripts/ensure-gltf-validator.sh)")
    if not (REPO / ".tools" / "gltf-validator" / "node_modules" / "gltf-validator").is_dir():
        pytest.skip("glTF validator not installed: run scripts/ensure-gltf-validator.sh")
    path = save_glb(ten_seconds(side), tmp_path / "ten.glb")
    run = subprocess.run(
        ["node", str(REPO / "scripts" / "validate-gltf.cjs"), str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    report = json.loads(run.stdout)
    assert run.returncode == 0, run.stdout + run.stderr
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]
    assert report["animations"] == 1 and report["drawCalls"] == 16


def test_a_broken_glb_fails_the_validator(tmp_path):
    if shutil.which("node") is None or not (REPO / ".tools" / "gltf-validator").is_dir():
        pytest.skip("glTF validator not installed: run scripts/ensure-gltf-validator.sh")
    data = bytearray(animation_glb(animation()))
    data[-400:] = b"\xff" * 400  # garbage in the binary chunk: NaNs in the last accessors
    path = tmp_path / "broken.glb"
    path.write_bytes(bytes(data))
    run = subprocess.run(
        ["node", str(REPO / "scripts" / "validate-gltf.cjs"), str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 1 and json.loads(run.stdout)["errors"] > 0


def test_the_sampled_poses_as_npz_and_json(tmp_path):
    anim = animation("left", fps=12)
    npz = save_samples(anim, tmp_path / "poses.npz")
    with np.load(npz, allow_pickle=False) as data:
        np.testing.assert_array_equal(data["times"], anim.frame_times())
        np.testing.assert_array_equal(data["theta"], anim.frames())
        assert data["theta"].shape == (31, 21) and data["times"].shape == (31,)
        assert float(data["fps"]) == 12.0 and str(data["side"]) == "left"
        assert tuple(data["parameter_names"]) == PARAMETER_NAMES
    doc = json.loads(save_samples(anim, tmp_path / "poses.json").read_text())
    assert (
        doc["fps"] == 12.0 and doc["side"] == "left" and doc["times"] == anim.frame_times().tolist()
    )
    table = np.array([[pose[n] for n in PARAMETER_NAMES] for pose in doc["theta"]])
    np.testing.assert_array_equal(table, anim.frames())
    with pytest.raises(ValueError, match=r"\.npz or \.json, not '\.csv'"):
        save_samples(anim, tmp_path / "poses.csv")
    assert not (tmp_path / "poses.csv").exists()
