"""Kinematics with derivatives, batched: segment frames, posed primitives, analytic Jacobians.

Every pose parameter moves a segment rigidly: a translation (x, y, z) or a rotation about a world
axis ``a`` through a world pivot ``o`` (the wrist, or a finger's MCP, PIP or DIP joint). A point
``p`` carried by the segment then moves with velocity ``a x p + c``, where ``c = o x a`` (for a
translation ``a = 0`` and ``c`` is the unit vector). The six numbers ``(a, c)`` of each parameter
(a Pluecker line) are the segment's Jacobian table, (6, 21); the derivative of any quantity whose
derivative with respect to the point is the direction ``n`` is then ``[p x n, n] @ table``, one
small product per point, whatever the depth of the chain. Fitting (its energies) and inverse
kinematics (:mod:`handviz.model.ik`) both use these tables.

The DIP coupling (dip = 2/3 pip) makes ``pip_F`` turn the distal phalanx about two pivots, so
its column on a distal segment is the sum of both rotations.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from handviz.model.fingers import FINGER_TABLE, SEGMENT_NAMES
from handviz.model.hand import HandModel
from handviz.model.kinematics import chain_constants, joints_from_frames, segment_frames
from handviz.model.parameters import DIP_PER_PIP, INDEX, N_PARAMETERS
from handviz.model.sdf import PrimitiveSet

DEG = np.pi / 180.0
_SEG = {name: i for i, name in enumerate(SEGMENT_NAMES)}
_YAW, _PITCH, _ROLL = INDEX["yaw"], INDEX["pitch"], INDEX["roll"]
#: (finger index, segment indices proximal..distal) for T, I, M, R, L
_FINGER_SEGMENTS = [[_SEG[name] for name in f.segment_names] for f in FINGER_TABLE]


class ModelData:
    """What the tables need to know about one hand model, computed once per model: use
    :func:`model_data`."""

    def __init__(self, model: HandModel):
        if model.is_left:
            # the tables are the right hand's chain; a left hand is fitted (and solved) as the
            # right hand's mirror image: mirror the data, not the tables
            raise ValueError("ModelData describes a right hand; use model.with_side('right')")
        self.model = model
        self.scale = float(model.geometry.scale)
        self.k = chain_constants(model.geometry)
        self.primitives = PrimitiveSet.from_primitives(model.primitives())
        self.mcp, self.second, self.dip = self.k.j, self.k.m, self.k.q  # (5, 3), (5, 3), (4, 3)
        #: what users of the tables derive from the model once (fitting's surface samples and
        #: collision pairs)
        self.cache: dict = {}


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def model_data(model: HandModel) -> ModelData:
    """The tables' view of a model, computed once per model object."""
    data = _CACHE.get(model)
    if data is None:
        data = ModelData(model)
        _CACHE[model] = data
    return data


@dataclass
class PoseBatch:
    """Kinematics of M poses: frames, posed primitives and (on demand) the Jacobian tables."""

    data: ModelData
    thetas: np.ndarray  # (M, N_PARAMETERS)
    frames: np.ndarray  # (M, 15, 4, 4)
    transforms: np.ndarray  # (M, K, 4, 4) posed primitive frames
    _tables: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def compute(cls, data: ModelData, thetas: np.ndarray) -> PoseBatch:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        frames = segment_frames(thetas, data.k)
        return cls(data, thetas, frames, data.primitives.world_transforms(frames))

    @property
    def size(self) -> int:
        return self.thetas.shape[0]

    @property
    def tables(self) -> np.ndarray:
        """(M, 15, 6, 21) Jacobian tables: rows a (3) then c (3), per degree or mm."""
        if self._tables is None:
            self._tables = jacobian_tables(self.thetas, self.frames, self.data)
        return self._tables

    def joints(self) -> np.ndarray:
        """(M, 20, 3) joint positions."""
        return joints_from_frames(self.frames, self.data.k)


# Which segment each finger's parameters move, as index arrays for one scatter per kind.
_PROX = np.array([segs[0] for segs in _FINGER_SEGMENTS])  # (5,)
_SECOND = np.array([segs[1] for segs in _FINGER_SEGMENTS])  # (5,) middle, or the thumb's distal
_DISTAL = np.array([segs[2] for segs in _FINGER_SEGMENTS[1:]])  # (4,) of I, M, R, L
_MCP_SEG = np.array([s for segs in _FINGER_SEGMENTS for s in segs])
_MCP_FINGER = np.array([fi for fi, segs in enumerate(_FINGER_SEGMENTS) for _ in segs])
_MCP_X_COL = np.array([INDEX[FINGER_TABLE[fi].mcp_x] for fi in _MCP_FINGER])
_MCP_Z_COL = np.array([INDEX[FINGER_TABLE[fi].mcp_z] for fi in _MCP_FINGER])
_THIRD_COL = np.array([INDEX[f.flexion] for f in FINGER_TABLE])


def jacobian_tables(thetas: np.ndarray, frames: np.ndarray, data: ModelData) -> np.ndarray:
    """(M, 15, 6, 21): the velocity of a point on each segment per unit of each parameter."""
    m = thetas.shape[0]
    rot, trans = frames[..., :3, :3], frames[..., :3, 3]  # (M, 15, 3, 3), (M, 15, 3)
    wrist = thetas[:, None, :3]
    g = rot[:, 0]
    pitch = np.deg2rad(thetas[:, _PITCH])
    # axes: yaw Ry(pitch) e_x, pitch e_y, roll G e_z; MCP flexion G e_x, abduction R_prox e_z;
    # every further flexion of a finger turns about R_prox e_x
    axes = np.empty((m, 22, 3))
    axes[:, 0] = np.stack([np.cos(pitch), np.zeros(m), -np.sin(pitch)], axis=-1)
    axes[:, 1] = [0.0, 1.0, 0.0]
    axes[:, 2] = g[:, :, 2]
    axes[:, 3:8] = g[:, None, :, 0]
    axes[:, 8:13] = rot[:, _PROX][..., 2]
    axes[:, 13:18] = rot[:, _PROX][..., 0]
    axes[:, 18:22] = rot[:, _PROX[1:]][..., 0]
    pivots = np.empty((m, 22, 3))
    pivots[:, 0:3] = wrist
    mcp = np.einsum("mij,fj->mfi", g, data.mcp) + wrist
    pivots[:, 3:8] = mcp
    pivots[:, 8:13] = mcp
    pivots[:, 13:18] = (rot[:, _PROX] @ data.second[..., None])[..., 0] + trans[:, _PROX]
    middle = _SECOND[1:]
    pivots[:, 18:22] = (rot[:, middle] @ data.dip[..., None])[..., 0] + trans[:, middle]
    lines = np.empty((m, 22, 6))
    lines[..., :3] = axes
    lines[..., 3:] = cross(pivots, axes)
    lines *= DEG
    # parameter-major while filling, one scatter per kind
    out = np.zeros((m, len(SEGMENT_NAMES), N_PARAMETERS, 6))
    out[:, :, :3, 3:] = np.eye(3)  # translations move every segment alike
    out[:, :, _YAW] = lines[:, None, 0]
    out[:, :, _PITCH] = lines[:, None, 1]
    out[:, :, _ROLL] = lines[:, None, 2]
    out[:, _MCP_SEG, _MCP_X_COL] = lines[:, 3 + _MCP_FINGER]
    out[:, _MCP_SEG, _MCP_Z_COL] = lines[:, 8 + _MCP_FINGER]
    pip = lines[:, 13:18]
    out[:, _SECOND, _THIRD_COL] = pip
    # the DIP coupling: pip_F also turns the distal phalanx about the DIP, by 2/3
    out[:, _DISTAL, _THIRD_COL[1:]] = pip[:, 1:] + DIP_PER_PIP * lines[:, 18:22]
    return np.ascontiguousarray(np.swapaxes(out, 2, 3))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (numpy's cross has a large overhead on small batches)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def moments(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(..., 6) the row ``[p x n, n]`` that meets a segment's Jacobian table."""
    out = np.empty(points.shape[:-1] + (6,))
    out[..., :3] = cross(points, directions)
    out[..., 3:] = directions
    return out


def jacobian_rows(
    tables: np.ndarray, segments: np.ndarray, points: np.ndarray, directions: np.ndarray
) -> np.ndarray:
    """(M, R, 21): the derivative of ``directions . p`` for points carried by ``segments``.

    ``tables`` (M, 15, 6, 21); ``segments`` (R,) or (M, R) segment indices; ``points`` and
    ``directions`` (M, R, 3) in world coordinates.
    """
    return rows_from_moments(tables, segments, moments(points, directions))


def rows_from_moments(tables: np.ndarray, segments: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(M, R, 21) Jacobian rows ``q @ tables[segment]`` of moment rows q (M, R, 6)."""
    m = tables.shape[0]
    if segments.ndim == 1:
        rows = tables[:, segments]
    else:
        rows = tables[np.arange(m)[:, None], segments]
    return (q[:, :, None, :] @ rows)[:, :, 0, :]
