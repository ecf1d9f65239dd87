"""The posed observation model as trimesh meshes, and export to GLB, OBJ and PLY."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from handviz.files import write_atomic
from handviz.model.geometry import SEGMENT_NAMES, Primitive

# media types: GLB and OBJ are registered with IANA; PLY has none, so it travels as bytes
MESH_FORMATS = {"glb": "model/gltf-binary", "obj": "model/obj", "ply": "application/octet-stream"}

# Part colours (RGBA): palm, thumb, index, middle, ring, little.
_COLOURS = {
    "palm": (214, 170, 140, 255),
    "T": (232, 120, 90, 255),
    "I": (240, 180, 80, 255),
    "M": (120, 190, 110, 255),
    "R": (90, 160, 220, 255),
    "L": (170, 120, 210, 255),
}


def part_colour(segment: str) -> tuple[int, int, int, int]:
    return _COLOURS["palm" if segment == "palm" else segment[0]]


def primitive_mesh(primitive: Primitive, sections: int = 24) -> trimesh.Trimesh:
    """One primitive in its own frame (watertight, coloured): a cylinder centred on the origin
    along z, a box centred on the origin; ``rest_transform`` puts it in the rest pose."""
    if primitive.kind == "cylinder":
        radius, height = primitive.dimensions
        part = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    else:
        part = trimesh.creation.box(extents=primitive.dimensions)
    part.visual.face_colors = part_colour(primitive.segment)
    return part


def rest_part_mesh(primitive: Primitive, sections: int = 24) -> trimesh.Trimesh:
    """One primitive in rest pose (watertight)."""
    return primitive_mesh(primitive, sections).apply_transform(primitive.rest_transform)


def posed_parts(
    primitives: list[Primitive], frames: np.ndarray, sections: int = 24
) -> list[trimesh.Trimesh]:
    """Every primitive posed by the segment frames (15, 4, 4): one watertight mesh each."""
    parts = []
    for prim in primitives:
        part = rest_part_mesh(prim, sections)
        part.apply_transform(frames[SEGMENT_NAMES.index(prim.segment)])
        parts.append(part)
    return parts


def export_mesh(mesh: trimesh.Trimesh, file_type: str) -> bytes:
    """The mesh as GLB, OBJ or PLY bytes."""
    file_type = file_type.lower()
    if file_type not in MESH_FORMATS:
        raise ValueError(f"unknown mesh format {file_type!r}; choose one of {sorted(MESH_FORMATS)}")
    data = mesh.export(file_type=file_type)
    return data.encode() if isinstance(data, str) else data


def save_mesh(mesh: trimesh.Trimesh, path: str | Path) -> Path:
    """Write the mesh to ``path`` (format from the suffix) atomically."""
    path = Path(path)
    return write_atomic(path, export_mesh(mesh, path.suffix.lstrip(".")))
