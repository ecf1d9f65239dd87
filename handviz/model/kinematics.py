"""Forward kinematics as the seed's matrix products (spec section 2).

A point P given in rest-pose coordinates on a segment moves to ``T(theta) @ P``, where T is the
product of the seed's factors for that segment, read left to right:

    palm                    T8 T5 T6 T7
    F proximal              T8 T5 T6 T7 T4 T2 T3 T1
    F middle                T8 T5 T6 T7 T4 T2 T3 P3 P2 P1
    F distal (I, M, R, L)   T8 T5 T6 T7 T4 T2 T3 P3 P2 N3 N2 N1
    thumb distal            T8 T5 T6 T7 T4 T2 T3 P3 P2 P1     (P2 = Rx(dip_T), P1 = Tr(-m_T))

with T8 = Tr(x, y, z), T5 = Ry(pitch), T6 = Rx(yaw), T7 = Rz(roll), T4 = Tr(j), T2 = Rx(mcp_x),
T3 = Rz(mcp_z), T1 = Tr(-j), P3 = Tr(0, Ln, 0), P2 = Rx(pip), P1 = Tr(-m), N3 = Tr(0, Lm, 0),
N2 = Rx(dip), N1 = Tr(-q); j, m, q the rest positions of the finger's MCP, PIP and DIP joints.

Three paths compute it:
- :func:`factor_chain` lists one segment's factors with their numbers (for teaching views);
- :func:`segment_frames` multiplies the same factors regrouped as rotations about the joints'
  rest positions, for any number of poses;
- :func:`joint_positions` is the batch path for joint positions: the same products with the
  translations and the x/z rotations multiplied out by hand.
The last two are compiled loops (:mod:`handviz.model.fk_kernels`), so a million poses take
about a second or less. The tests hold all three equal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from handviz.model.fingers import FINGER, FINGER_TABLE, JOINT_NAMES, JOINT_SEGMENT, SEGMENT_NAMES
from handviz.model.geometry import HandGeometry
from handviz.model.parameters import DIP_PER_PIP, FINGERS, INDEX

# -- the seed's elementary matrices, batched over any leading shape ----------------------------


def rot_x(angle_rad: np.ndarray | float) -> np.ndarray:
    """The seed's Rx: turns +y towards +z for a positive angle. Shape (..., 4, 4)."""
    a = np.asarray(angle_rad, dtype=float)
    m = np.zeros(a.shape + (4, 4))
    c, s = np.cos(a), np.sin(a)
    m[..., 0, 0] = 1.0
    m[..., 1, 1] = c
    m[..., 1, 2] = -s
    m[..., 2, 1] = s
    m[..., 2, 2] = c
    m[..., 3, 3] = 1.0
    return m


def rot_y(angle_rad: np.ndarray | float) -> np.ndarray:
    """The seed's Ry: turns +z towards +x for a positive angle. Shape (..., 4, 4)."""
    a = np.asarray(angle_rad, dtype=float)
    m = np.zeros(a.shape + (4, 4))
    c, s = np.cos(a), np.sin(a)
    m[..., 0, 0] = c
    m[..., 0, 2] = s
    m[..., 1, 1] = 1.0
    m[..., 2, 0] = -s
    m[..., 2, 2] = c
    m[..., 3, 3] = 1.0
    return m


def rot_z(angle_rad: np.ndarray | float) -> np.ndarray:
    """The seed's Rz: turns +x towards +y for a positive angle. Shape (..., 4, 4)."""
    a = np.asarray(angle_rad, dtype=float)
    m = np.zeros(a.shape + (4, 4))
    c, s = np.cos(a), np.sin(a)
    m[..., 0, 0] = c
    m[..., 0, 1] = -s
    m[..., 1, 0] = s
    m[..., 1, 1] = c
    m[..., 2, 2] = 1.0
    m[..., 3, 3] = 1.0
    return m


def translation(v: np.ndarray) -> np.ndarray:
    """The seed's L(dx, dy, dz). ``v`` has shape (..., 3); result (..., 4, 4)."""
    v = np.asarray(v, dtype=float)
    m = np.zeros(v.shape[:-1] + (4, 4))
    m[..., 0, 0] = m[..., 1, 1] = m[..., 2, 2] = m[..., 3, 3] = 1.0
    m[..., :3, 3] = v + 0.0  # + 0.0 turns -0.0 (from -j with j_z = 0) into 0.0 for display
    return m


# -- the factors of one segment, named -----------------------------------------------------------


@dataclass(frozen=True)
class Factor:
    """One factor of a segment's transform, as the seed names and writes it."""

    name: str  # "T8", "P2", ...
    matrix: np.ndarray  # 4x4
    kind: Literal["translation", "rotation", "mirror"]
    formula: str  # "Tr(x, y, z)", "Rx(mcp_x_I)", "Tr(-j)", ...
    parameter: str | None  # the pose parameter it depends on (None for fixed translations)
    axis: Literal["x", "y", "z"] | None  # rotation axis
    angle_deg: float | None
    #: The joint whose local frame this factor acts in ("wrist", "I_mcp", "I_pip", ...).
    joint: str

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "kind": self.kind,
            "formula": self.formula,
            "parameter": self.parameter,
            "axis": self.axis,
            "angle_deg": self.angle_deg,
            "joint": self.joint,
            "matrix": self.matrix.tolist(),
        }


def factor_chain(segment: str, theta: np.ndarray, geometry: HandGeometry) -> list[Factor]:
    """The seed's factors of ``segment`` in product order (left to right), with their numbers.

    ``theta`` is a checked 21-array (degrees, mm). The product of the matrices is the segment's
    world frame, ``segment_frames(...)[segment]``.
    """
    if segment not in SEGMENT_NAMES:
        raise ValueError(f"unknown segment {segment!r}; segments are {', '.join(SEGMENT_NAMES)}")
    t = np.asarray(theta, dtype=float)
    deg = {name: float(t[i]) for name, i in INDEX.items()}

    def rot(name, axis, param, angle_deg, joint):
        fn = {"x": rot_x, "y": rot_y, "z": rot_z}[axis]
        return Factor(
            name,
            fn(np.deg2rad(angle_deg)),
            "rotation",
            f"R{axis}({param})",
            param,
            axis,
            angle_deg,
            joint,
        )

    def tr(name, v, formula, param, joint):
        return Factor(
            name, translation(np.asarray(v)), "translation", formula, param, None, None, joint
        )

    chain = [
        tr("T8", t[:3], "Tr(x, y, z)", "x, y, z", "wrist"),
        rot("T5", "y", "pitch", deg["pitch"], "wrist"),
        rot("T6", "x", "yaw", deg["yaw"], "wrist"),
        rot("T7", "z", "roll", deg["roll"], "wrist"),
    ]
    if segment == "palm":
        return chain
    f, part = segment.split("_")
    rest = geometry.joint_rest()
    finger = FINGER[f]
    mcp, second = finger.joint_names[:2]
    j, m = rest[mcp], rest[second]
    chain += [
        tr("T4", j, "Tr(j)", None, mcp),
        rot("T2", "x", f"mcp_x_{f}", deg[f"mcp_x_{f}"], mcp),
        rot("T3", "z", f"mcp_z_{f}", deg[f"mcp_z_{f}"], mcp),
    ]
    if part == "proximal":
        return chain + [tr("T1", -j, "Tr(-j)", None, mcp)]
    third = finger.flexion
    chain += [
        tr("P3", [0.0, m[1] - j[1], 0.0], "Tr(0, Ln, 0)", None, second),
        rot("P2", "x", third, deg[third], second),
    ]
    if part == "middle" or not finger.coupled:
        return chain + [tr("P1", -m, "Tr(-m)", None, second)]
    q = rest[f"{f}_dip"]
    dip_deg = DIP_PER_PIP * deg[third]
    n2 = rot("N2", "x", f"pip_{f}", dip_deg, f"{f}_dip")
    n2 = Factor(
        "N2", n2.matrix, "rotation", f"Rx(dip_{f} = 2/3 pip_{f})", third, "x", dip_deg, f"{f}_dip"
    )
    return chain + [
        tr("N3", [0.0, q[1] - m[1], 0.0], "Tr(0, Lm, 0)", None, f"{f}_dip"),
        n2,
        tr("N1", -q, "Tr(-q)", None, f"{f}_dip"),
    ]


# -- left hands: the mirror image ----------------------------------------------------------------

#: The mirror of x (spec, "Left hands"): a left hand posed with theta is the right hand posed with
#: theta mirrored in the plane through the wrist perpendicular to world x, ``S = diag(-1, 1, 1)``
#: about ``x = theta.x``; its segment frames are ``S F S`` (mirrored in the world and in the rest
#: coordinates), so the left rest pose has the thumb at -x.
X_MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])


def mirror_frames(frames: np.ndarray, thetas: np.ndarray) -> np.ndarray:
    """The left hand's frames (N, S, 4, 4) of poses (N, 21) from the right hand's: S F S, the
    world mirror taken about each pose's wrist x. Every frame stays a proper rigid motion of a
    mirrored rest pose: applied to mirrored rest coordinates, it gives mirrored world points."""
    out = np.array(frames, dtype=float, copy=True)
    out[..., 0, :] *= -1.0  # S @ F
    out[..., :, 0] *= -1.0  # F @ S
    out[..., 0, 3] += 2.0 * np.asarray(thetas, dtype=float)[:, None, 0]
    return out


def mirrored_chain(chain: list[Factor], theta: np.ndarray) -> list[Factor]:
    """A left hand's factors: the right hand's between the two mirrors, ``Sw ... S`` (S mirrors
    the rest coordinates' x, Sw the world's about the wrist's x)."""
    x = float(np.asarray(theta, dtype=float)[0])
    world = X_MIRROR.copy()
    world[0, 3] = 2.0 * x
    return [
        Factor("Sw", world, "mirror", "Sx about x = x (the wrist)", "x", "x", None, "wrist"),
        *chain,
        Factor("S", X_MIRROR.copy(), "mirror", "Sx (rest coordinates)", None, "x", None, "wrist"),
    ]


def mirror_points(points: np.ndarray, thetas: np.ndarray) -> np.ndarray:
    """World points (N, K, 3) of the right hand in poses (N, 21), mirrored into the left hand's:
    x -> 2 theta.x - x."""
    out = np.array(points, dtype=float, copy=True)
    out[..., 0] = 2.0 * np.asarray(thetas, dtype=float)[:, None, 0] - out[..., 0]
    return out


# -- batched products ----------------------------------------------------------------------------

#: Parameter indices the compiled loops take: each finger's mcp_x, mcp_z and flexion (T, I, M,
#: R, L), and the palm's yaw, pitch, roll.
MCP_X = np.array([INDEX[f"mcp_x_{f}"] for f in FINGERS])
MCP_Z = np.array([INDEX[f"mcp_z_{f}"] for f in FINGERS])
FLEXION = np.array([INDEX[f.flexion] for f in FINGER_TABLE])
YAW_PITCH_ROLL = np.array([INDEX["yaw"], INDEX["pitch"], INDEX["roll"]])


@dataclass(frozen=True)
class _ChainConstants:
    """Rest positions the products need, stacked per finger (T, I, M, R, L)."""

    j: np.ndarray  # (5, 3) MCP
    m: np.ndarray  # (5, 3) second joint (PIP, or the thumb's IP)
    q: np.ndarray  # (4, 3) DIP of I, M, R, L
    lengths: np.ndarray  # (5, 3) phalanx lengths; the thumb's third is 0
    rest_joints: np.ndarray  # (20, 3) in JOINT_NAMES order
    joint_segment: np.ndarray  # (20,) index into SEGMENT_NAMES of the segment carrying the joint
    rest_joints_h: np.ndarray  # (20, 4, 1) homogeneous rest joints


def chain_constants(geometry: HandGeometry) -> _ChainConstants:
    rest = geometry.joint_rest()
    lengths = np.zeros((5, 3))
    for k, f in enumerate(FINGERS):
        g = geometry.lengths(f)
        lengths[k, : len(g)] = g
    j = np.array([rest[f"{f}_mcp"] for f in FINGERS])
    m = np.array([rest[f.joint_names[1]] for f in FINGER_TABLE])
    q = np.array([rest[f"{f}_dip"] for f in FINGERS[1:]])
    rest_joints = np.array([rest[name] for name in JOINT_NAMES])
    return _ChainConstants(
        j=j,
        m=m,
        q=q,
        lengths=lengths,
        rest_joints=rest_joints,
        joint_segment=np.array([SEGMENT_NAMES.index(JOINT_SEGMENT[name]) for name in JOINT_NAMES]),
        rest_joints_h=np.concatenate([rest_joints, np.ones((len(JOINT_NAMES), 1))], 1)[..., None],
    )


def segment_frames(thetas: np.ndarray, k: _ChainConstants) -> np.ndarray:
    """World frame of every segment, (N, 15, 4, 4) in ``SEGMENT_NAMES`` order.

    Because each finger's joints lie on one line parallel to y, the seed's products regroup into
    one rotation about each joint's rest position c, Tr(c) R Tr(-c) = [R | c - R c]:
    T4 T2 T3 T1 = Tr(j) R1 Tr(-j) for the proximal phalanx (R1 = Rx(mcp_x) Rz(mcp_z)),
    T1^-1 P3 P2 P1 = Tr(m) Rx(pip) Tr(-m) for the middle one, P1^-1 N3 N2 N1 = Tr(q) Rx(dip) Tr(-q)
    for the distal one. The tree is then three levels of 4x4 products onto the palm frame
    G = T8 T5 T6 T7, computed pose by pose in one compiled loop
    (:func:`handviz.model.fk_kernels.frame_loop`).
    """
    from handviz.model.fk_kernels import frame_loop  # numba: loaded on first use

    thetas = np.ascontiguousarray(thetas, dtype=np.float64)
    out = np.empty((thetas.shape[0], 15, 4, 4))
    frame_loop(thetas, MCP_X, MCP_Z, FLEXION, YAW_PITCH_ROLL, k.j, k.m, k.q, DIP_PER_PIP, out)
    return out


def joints_from_frames(frames: np.ndarray, k: _ChainConstants) -> np.ndarray:
    """Joint positions (N, 20, 3) from segment frames (N, 15, 4, 4)."""
    return (frames[:, k.joint_segment, :3] @ k.rest_joints_h)[..., 0]


def joint_positions(thetas: np.ndarray, k: _ChainConstants) -> np.ndarray:
    """The batch path: joint positions (N, 20, 3) of (N, 21) poses, in ``JOINT_NAMES`` order.

    The seed's products multiplied out. Because a finger's joints lie on one line parallel to y,
    in the MCP's rotated frame R1 = Rx(mcp_x) Rz(mcp_z) they sit at (0, vy, vz), with vy, vz
    sums of the phalanx lengths times cosines and sines of the accumulated PIP and DIP flexion;
    the world position is then G (j + vy R1[:, 1] + vz R1[:, 2]) + (x, y, z). One compiled loop
    over the poses (:mod:`handviz.model.fk_kernels`).
    """
    from handviz.model.fk_kernels import joint_loop  # numba: loaded on first use

    thetas = np.ascontiguousarray(thetas, dtype=np.float64)
    out = np.empty((thetas.shape[0], 20, 3))
    joint_loop(
        thetas, MCP_X, MCP_Z, FLEXION, YAW_PITCH_ROLL, k.j, k.lengths, 1.0 + DIP_PER_PIP, out
    )
    return out
