"""The hand's fingers as one table: segments, joints and the parameters that move them.

Everything else that needs a finger fact derives it from :data:`FINGER_TABLE`: the segment and
joint names (and their order), which segment carries which joint, which parameter flexes the
second joint. Rest pose and names follow the spec (section 2): the thumb has two phalanges and
its IP joint is named ``dip``; the other four have three, and their DIP follows 2/3 of the PIP.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Finger:
    """One finger: its letter (the seed's subscript), title, segments and joints."""

    letter: str
    title: str
    #: phalanges, proximal to distal
    segments: tuple[str, ...]
    #: joints, proximal to distal, ending with the tip
    joints: tuple[str, ...]
    #: whether the DIP follows the PIP (dip = 2/3 pip) rather than being a parameter
    coupled: bool

    @property
    def mcp_x(self) -> str:
        """The MCP flexion parameter."""
        return f"mcp_x_{self.letter}"

    @property
    def mcp_z(self) -> str:
        """The MCP abduction parameter."""
        return f"mcp_z_{self.letter}"

    @property
    def flexion(self) -> str:
        """The parameter of the second joint: ``pip_F``, or the thumb's ``dip_T`` (its IP)."""
        return f"{self.joints[1]}_{self.letter}"

    @property
    def parameters(self) -> tuple[str, str, str]:
        """The finger's three parameters in the seed's order."""
        return (self.mcp_x, self.mcp_z, self.flexion)

    @property
    def segment_names(self) -> tuple[str, ...]:
        return tuple(f"{self.letter}_{s}" for s in self.segments)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(f"{self.letter}_{j}" for j in self.joints)

    @property
    def tip(self) -> str:
        return f"{self.letter}_tip"


_THREE = ("proximal", "middle", "distal")
#: The five fingers in the seed's order (T, I, M, R, L).
FINGER_TABLE: tuple[Finger, ...] = (
    Finger("T", "thumb", ("proximal", "distal"), ("mcp", "dip", "tip"), coupled=False),
    Finger("I", "index", _THREE, ("mcp", "pip", "dip", "tip"), coupled=True),
    Finger("M", "middle", _THREE, ("mcp", "pip", "dip", "tip"), coupled=True),
    Finger("R", "ring", _THREE, ("mcp", "pip", "dip", "tip"), coupled=True),
    Finger("L", "little", _THREE, ("mcp", "pip", "dip", "tip"), coupled=True),
)
FINGER: dict[str, Finger] = {f.letter: f for f in FINGER_TABLE}
#: The finger letters in the seed's order.
FINGERS: tuple[str, ...] = tuple(f.letter for f in FINGER_TABLE)
#: Fingers whose DIP follows the PIP (the thumb's IP is a parameter of its own).
COUPLED_FINGERS: tuple[str, ...] = tuple(f.letter for f in FINGER_TABLE if f.coupled)

#: Segment names of each finger, proximal to distal.
FINGER_SEGMENTS: dict[str, tuple[str, ...]] = {f.letter: f.segments for f in FINGER_TABLE}
#: Joint names of each finger, proximal to distal (the thumb's IP joint is named "dip").
FINGER_JOINTS: dict[str, tuple[str, ...]] = {f.letter: f.joints for f in FINGER_TABLE}
#: The 15 segments: the palm, then each finger's phalanges.
SEGMENT_NAMES: tuple[str, ...] = ("palm",) + tuple(s for f in FINGER_TABLE for s in f.segment_names)
#: The 20 joints: the wrist, then each finger's joints and tip.
JOINT_NAMES: tuple[str, ...] = ("wrist",) + tuple(j for f in FINGER_TABLE for j in f.joint_names)
FINGERTIPS: tuple[str, ...] = tuple(f.tip for f in FINGER_TABLE)


def _joint_segments() -> dict[str, str]:
    # a joint turns with the segment it is the proximal end of; the tip with the last one
    out = {"wrist": "palm"}
    for f in FINGER_TABLE:
        for k, joint in enumerate(f.joint_names):
            out[joint] = f.segment_names[min(k, len(f.segments) - 1)]
    return out


#: The segment whose frame each joint turns with (its local joint frame): the MCP turns with
#: the proximal phalanx, the PIP with the middle one, the DIP and the tip with the distal one.
JOINT_SEGMENT: dict[str, str] = _joint_segments()


def finger_of(name: str) -> Finger | None:
    """The finger a segment, joint or parameter name belongs to (None for palm, wrist, x...)."""
    letter = name[-1] if name.startswith(("mcp_", "pip_", "dip_")) else name.split("_")[0]
    return FINGER.get(letter) if "_" in name else None
