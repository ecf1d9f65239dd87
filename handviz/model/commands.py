"""`handviz model` (print the model) and `handviz mesh` (write the posed model to a file)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from handviz.model.parameters import PARAMETERS, ParameterError, theta_to_mapping
from handviz.model.presets import PRESETS, preset_name


def configure_model(p: argparse.ArgumentParser) -> None:
    p.add_argument("--geometry", type=Path, help="a geometry JSON file (default: built-in hand)")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.add_argument("--save-geometry", type=Path, metavar="FILE", help="write the geometry JSON")
    p.set_defaults(func=run_model)


def configure_mesh(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--pose",
        help='a pose JSON file ({"theta": {...}} or 21 numbers) or a preset\'s name (case, _ '
        "and - do not matter): " + ", ".join(PRESETS),
    )
    p.add_argument("--geometry", type=Path, help="a geometry JSON file")
    p.add_argument("--clamp", action="store_true", help="clamp out-of-range values")
    p.add_argument("--out", type=Path, required=True, help="output file: .glb, .obj or .ply")
    p.set_defaults(func=run_mesh)


def _model(args):
    from handviz.model import HandGeometry, HandModel

    return HandModel(HandGeometry.load(args.geometry) if args.geometry else None)


def load_pose_file(path: Path):
    """A pose file: {"theta": {name: value}} or {"theta": [21]} or a bare mapping or list."""
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read pose file {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"pose file {path} is not valid JSON: {exc}") from None
    if isinstance(data, dict) and "theta" in data:
        data = data["theta"]
    if not isinstance(data, dict | list):
        raise ValueError(f"pose file {path}: expected a mapping or a list of 21 numbers")
    return data


def resolve_pose(value: str):
    """``--pose``: a file that exists is read as a pose file; otherwise a preset's name."""
    path = Path(value)
    if path.exists():
        return load_pose_file(path)
    try:
        return preset_name(value)
    except ParameterError:
        raise ValueError(
            f"--pose {value!r} is neither a pose file (there is no such file) nor a preset's "
            f"name; the presets are: {', '.join(PRESETS)}"
        ) from None


def run_model(args) -> int:
    model = _model(args)
    if args.save_geometry:
        model.geometry.save(args.save_geometry)
        print(f"wrote {args.save_geometry}")
        return 0
    if args.json:
        print(
            json.dumps(
                {
                    "parameters": [
                        {"name": p.name, "unit": p.unit, "min": p.min, "max": p.max}
                        for p in PARAMETERS
                    ],
                    "rest_joints": {k: v.tolist() for k, v in model.rest_joints().items()},
                    "primitives": [p.as_dict() for p in model.primitives()],
                },
                indent=2,
            )
        )
        return 0
    print("The cylinder-cuboid hand: 21 parameters (25 DOF, DIP = 2/3 PIP), mm and degrees\n")
    for i, p in enumerate(PARAMETERS):
        print(f"  {i:2d}  {p.name:8s} {p.range_text:22s} {p.meaning}")
    print("\nRest joints (mm; wrist at the origin, fingers along +y, palm facing +z):")
    for name, pos in model.rest_joints().items():
        print(f"  {name:7s} {pos[0]:8.1f} {pos[1]:8.1f} {pos[2]:8.1f}")
    print(f"\n{len(model.primitives())} primitives:")
    for prim in model.primitives():
        dims = ", ".join(f"{d:.1f}" for d in prim.dimensions)
        print(f"  {prim.name:11s} {prim.kind:8s} ({dims}) mm")
    return 0


def run_mesh(args) -> int:
    from handviz.model.mesh import save_mesh

    model = _model(args)
    theta = resolve_pose(args.pose) if args.pose else {}
    pose = model.forward(theta, clamp=args.clamp)
    if pose.clamped:
        print(f"clamped: {', '.join(pose.clamped)}")
    path = save_mesh(model.mesh(theta_to_mapping(pose.theta)), args.out)
    print(f"wrote {path}")
    return 0
