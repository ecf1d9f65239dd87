"""An animation as an animated glTF 2.0 binary (GLB) that plays in any glTF viewer.

The scene is one root node ``hand`` that scales millimetres to metres (glTF's unit; the model's
world frame is already glTF's: y up, +z towards the viewer), with one child node per primitive
of the model (2 palm boxes, then 14 phalanx cylinders, named like them). Each child has its own
mesh, the primitive in its own frame (centred, a cylinder along z), and its transform is the
primitive's posed transform ``frames[segment] @ rest_transform`` (mm): animated by a
translation and a rotation channel, sampled at the animation's frames and at its keys' times
(so a key is shown exactly) with LINEAR interpolation (slerp for the rotations; consecutive
quaternions are kept in one hemisphere so every viewer turns the short way). The nodes' own
transforms are the pose at t = 0, for viewers that do not play animations.

A left hand needs no mirror in the file: its frames are proper rigid motions of mirrored rest
primitives (``S F S`` and ``S R S``, model/kinematics.py), so each node's transform is a proper
rotation and translation, and every primitive is symmetric in its own x, so its mesh is the
right hand's, with the same outward winding.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib as gl
from scipy.spatial.transform import Rotation

from handviz.animation.keyframes import Animation
from handviz.files import write_atomic
from handviz.model.geometry import SEGMENT_NAMES
from handviz.model.hand import HandModel
from handviz.model.mesh import part_colour, primitive_mesh

MM_TO_M = 1e-3
# key times this near a frame replace it (float32 keeps ~1e-5 s of a minute's times apart)
_SAME_TIME_S = 1e-4


def sample_times(animation: Animation) -> np.ndarray:
    """The times the GLB is sampled at: the frames at ``fps`` and every key's time."""
    frames = animation.frame_times()
    near_key = np.abs(frames[:, None] - animation.times[None, :]).min(axis=1) < _SAME_TIME_S
    return np.union1d(frames[~near_key], animation.times)


def node_transforms(
    animation: Animation, times: np.ndarray, model: HandModel | None = None
) -> np.ndarray:
    """Every primitive's posed transform (N, 16, 4, 4), mm, at ``times``: the nodes' transforms
    (``frames[segment] @ rest_transform``, in the order of ``model.primitives()``)."""
    model = (model or HandModel()).with_side(animation.side)
    frames = model.frames_batch(animation.sample(times))
    prims = model.primitives()
    segment = [SEGMENT_NAMES.index(p.segment) for p in prims]
    rest = np.stack([p.rest_transform for p in prims])
    return frames[:, segment] @ rest


class _Blob:
    """The binary chunk: arrays appended at 4-byte boundaries, one buffer view and accessor each."""

    def __init__(self, gltf: gl.GLTF2):
        self.gltf = gltf
        self.data = bytearray()

    def add(self, array: np.ndarray, kind: str, target: int | None = None, bounds=False) -> int:
        array = np.ascontiguousarray(array)
        component = {np.float32: gl.FLOAT, np.uint16: gl.UNSIGNED_SHORT}[array.dtype.type]
        self.data += b"\0" * (-len(self.data) % 4)
        view = gl.BufferView(
            buffer=0, byteOffset=len(self.data), byteLength=array.nbytes, target=target
        )
        self.data += array.tobytes()
        self.gltf.bufferViews.append(view)
        flat = array.reshape(len(array), -1)
        accessor = gl.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1,
            componentType=component,
            count=len(array),
            type=kind,
            min=flat.min(axis=0).tolist() if bounds else None,
            max=flat.max(axis=0).tolist() if bounds else None,
        )
        self.gltf.accessors.append(accessor)
        return len(self.gltf.accessors) - 1


def _continuous(quaternions: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) with signs flipped so that each is in the hemisphere of the one before
    (q and -q are one rotation; LINEAR slerps between the stored values)."""
    dots = np.einsum("ij,ij->i", quaternions[1:], quaternions[:-1])
    signs = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    return quaternions * signs[:, None]


def animation_glb(animation: Animation, model: HandModel | None = None) -> bytes:
    """The animation as GLB bytes (see the module's docstring for the scene)."""
    model = (model or HandModel()).with_side(animation.side)
    prims = model.primitives()
    times = sample_times(animation)
    transforms = node_transforms(animation, times, model)
    gltf = gl.GLTF2(asset=gl.Asset(generator="handviz", version="2.0"))
    blob = _Blob(gltf)

    colours = sorted({part_colour(p.segment) for p in prims})
    gltf.materials = [
        gl.Material(
            pbrMetallicRoughness=gl.PbrMetallicRoughness(
                baseColorFactor=[c / 255 for c in colour], metallicFactor=0.0, roughnessFactor=0.7
            )
        )
        for colour in colours
    ]
    gltf.nodes.append(gl.Node(name="hand", scale=[MM_TO_M] * 3, children=[]))
    for k, prim in enumerate(prims):
        part = primitive_mesh(prim, model.geometry.cylinder_sections).smooth_shaded
        attributes = gl.Attributes(
            POSITION=blob.add(part.vertices.astype(np.float32), "VEC3", gl.ARRAY_BUFFER, True),
            NORMAL=blob.add(part.vertex_normals.astype(np.float32), "VEC3", gl.ARRAY_BUFFER),
        )
        indices = blob.add(
            part.faces.reshape(-1).astype(np.uint16), "SCALAR", gl.ELEMENT_ARRAY_BUFFER
        )
        material = colours.index(part_colour(prim.segment))
        gltf.meshes.append(
            gl.Mesh(
                name=prim.name,
                primitives=[
                    gl.Primitive(attributes=attributes, indices=indices, material=material)
                ],
            )
        )
        first = transforms[0, k]
        gltf.nodes.append(
            gl.Node(
                name=prim.name,
                mesh=k,
                translation=first[:3, 3].tolist(),
                rotation=Rotation.from_matrix(first[:3, :3]).as_quat().tolist(),  # x, y, z, w
            )
        )
        gltf.nodes[0].children.append(k + 1)
    gltf.scenes = [gl.Scene(name="handviz", nodes=[0])]
    gltf.scene = 0

    time_input = blob.add(times.astype(np.float32), "SCALAR", bounds=True)  # min/max required
    samplers, channels = [], []
    for k in range(len(prims)):
        moves = transforms[:, k]
        quaternions = _continuous(Rotation.from_matrix(moves[:, :3, :3]).as_quat())
        for path, values, kind in (
            ("translation", moves[:, :3, 3], "VEC3"),
            ("rotation", quaternions, "VEC4"),
        ):
            samplers.append(
                gl.AnimationSampler(
                    input=time_input,
                    output=blob.add(values.astype(np.float32), kind),
                    interpolation="LINEAR",
                )
            )
            target = gl.AnimationChannelTarget(node=k + 1, path=path)
            channels.append(gl.AnimationChannel(sampler=len(samplers) - 1, target=target))
    gltf.animations = [gl.Animation(name="handviz", samplers=samplers, channels=channels)]

    blob.data += b"\0" * (-len(blob.data) % 4)
    gltf.buffers = [gl.Buffer(byteLength=len(blob.data))]
    gltf.set_binary_blob(bytes(blob.data))
    return b"".join(gltf.save_to_bytes())


def save_glb(animation: Animation, path: str | Path, model: HandModel | None = None) -> Path:
    """Write the animation's GLB to ``path`` atomically; returns the path."""
    return write_atomic(path, animation_glb(animation, model))
