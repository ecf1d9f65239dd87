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
from handviz.model.kinematics import (
    FLEXION,
    MCP_X,
    MCP_Z,
    YAW_PITCH_ROLL,
    _ChainConstants,
    chain_constants,
    joints_from_frames,
    segment_frames,
)
from handviz.model.parameters import DIP_PER_PIP, INDEX, N_PARAMETERS
from handviz.model.sdf import PrimitiveSet

_SEG = {name: i for i, name in enumerate(SEGMENT_NAMES)}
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

    def joint_jacobians(self) -> np.ndarray:
        """(M, 20, 3, 21): d joint / d theta, per degree or mm, in ``JOINT_NAMES`` order
        (``-skew(p) @ a + c`` of the table of the segment carrying each joint)."""
        from handviz.model.jacobian_kernels import point_jacobian_loop

        out = np.empty((self.size, self.data.k.joint_segment.shape[0], 3, N_PARAMETERS))
        point_jacobian_loop(self.tables, self.data.k.joint_segment, self.joints(), out)
        return out


#: Each finger's segments proximal to distal (-1 where the thumb has none), for the compiled
#: kernels (which find the frames of a finger's pivots through it).
_FINGER_SEGMENT_TABLE = np.array([segs + [-1] * (3 - len(segs)) for segs in _FINGER_SEGMENTS])


def _segment_chains() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per segment, the elementary rotations that turn it, proximal to distal, as indices into
    :func:`handviz.model.jacobian_kernels.pose_lines`' 22 lines, with their parameter and the
    degrees of the line per degree of the parameter: (line, parameter, multiplier, length).

    The palm turns by G = Ry(pitch) Rx(yaw) Rz(roll): pitch's axis is fixed, yaw's turns with
    pitch, roll's with both; then mcp_x, mcp_z, the flexion, and the DIP by 2/3 of pip."""
    palm = [(1, INDEX["pitch"], 1.0), (0, INDEX["yaw"], 1.0), (2, INDEX["roll"], 1.0)]
    chains = {0: palm}
    for f, finger in enumerate(FINGER_TABLE):
        for k, segment in enumerate(finger.segment_names):
            chain = palm + [(3 + f, INDEX[finger.mcp_x], 1.0), (8 + f, INDEX[finger.mcp_z], 1.0)]
            if k >= 1:
                chain.append((13 + f, INDEX[finger.flexion], 1.0))
            if k == 2:
                chain.append((17 + f, INDEX[finger.flexion], DIP_PER_PIP))
            chains[_SEG[segment]] = chain
    longest = max(len(c) for c in chains.values())
    line = np.zeros((len(SEGMENT_NAMES), longest), np.int64)
    param = np.zeros((len(SEGMENT_NAMES), longest), np.int64)
    mult = np.zeros((len(SEGMENT_NAMES), longest))
    length = np.zeros(len(SEGMENT_NAMES), np.int64)
    for s, chain in chains.items():
        length[s] = len(chain)
        for e, (li, pi, m) in enumerate(chain):
            line[s, e], param[s, e], mult[s, e] = li, pi, m
    return line, param, mult, length


_CHAINS = _segment_chains()
_PITCH = INDEX["pitch"]


def jacobian_tables(thetas: np.ndarray, frames: np.ndarray, data: ModelData) -> np.ndarray:
    """(M, 15, 6, 21): the velocity of a point on each segment per unit of each parameter.

    The 22 elementary rotations (:func:`handviz.model.jacobian_kernels.pose_lines`: the palm's
    three about the wrist, each finger's MCP flexion and abduction about its MCP, its flexion
    about the PIP or the thumb's IP, the DIP of I, M, R, L) summed per segment and parameter
    along the segment's chain (:func:`_segment_chains`). One compiled loop over the poses
    (:func:`handviz.model.jacobian_kernels.table_loop`).
    """
    from handviz.model.jacobian_kernels import table_loop  # numba: loaded on first use

    thetas = np.ascontiguousarray(thetas, dtype=np.float64)
    out = np.empty((thetas.shape[0], len(SEGMENT_NAMES), 6, N_PARAMETERS))
    table_loop(
        thetas, np.ascontiguousarray(frames, dtype=np.float64), _FINGER_SEGMENT_TABLE, _PITCH,
        data.mcp, data.second, data.dip, *_CHAINS, out,
    )  # fmt: skip
    return out


def kernel_constants(k: _ChainConstants) -> tuple:
    """The fixed arguments of the compiled kinematics of one hand, as one tuple: what
    :func:`handviz.model.fk_kernels.frame_loop`, :func:`~handviz.model.fk_kernels.joint_loop` and
    :func:`handviz.model.jacobian_kernels.pose_tables` take besides the pose, and each joint's
    segment (the order of :mod:`handviz.model.ik_kernels`' ``kin``)."""
    return (
        MCP_X, MCP_Z, FLEXION, YAW_PITCH_ROLL, k.j, k.m, k.q, k.lengths, DIP_PER_PIP,
        _FINGER_SEGMENT_TABLE, _PITCH, *_CHAINS, k.joint_segment,
    )  # fmt: skip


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
