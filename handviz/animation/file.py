"""The animation file (JSON), version 1::

    {"version": 1, "fps": 30, "side": "right",
     "keys": [{"t": 0.0, "theta": {"pip_I": 10}}, {"t": 1.5, "theta": "fist"}, ...]}

``fps`` (default 30) and ``side`` ("right" or "left", default "right") are optional. A key's
``theta`` is a pose in any shape a pose is taken in: name-keyed with missing names 0 (as in
/fk), 21 numbers in the seed's order, or a preset's name. Keys may come in any order; their
times must be distinct. A file that cannot be used raises :class:`AnimationError` naming the
file, the key (its index in the file and its time) and the problem. Saving writes every key
with all 21 names, in time order, atomically.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError, field_validator

from handviz.animation.keyframes import (
    DEFAULT_FPS,
    Animation,
    AnimationError,
    check_fps,
    check_side,
    key_label,
)
from handviz.files import write_atomic
from handviz.model.parameters import theta_to_mapping

FILE_VERSION = 1


class _Key(BaseModel):
    model_config = ConfigDict(extra="forbid")
    t: Any  # checked by Animation, whose errors name the key and its time
    theta: Any


class _AnimationFile(BaseModel):
    """The file's shape; the values are checked by :class:`Animation`."""

    model_config = ConfigDict(extra="forbid")
    version: Any
    fps: Any = DEFAULT_FPS
    side: Any = "right"
    keys: list[_Key]

    @field_validator("version")
    @classmethod
    def _version(cls, v: Any) -> int:
        if v != FILE_VERSION or isinstance(v, bool):
            raise ValueError(
                f"version {v!r} is not one this handviz reads (version {FILE_VERSION})"
            )
        return FILE_VERSION

    @field_validator("fps")
    @classmethod
    def _fps(cls, v: Any) -> float:
        return check_fps(v)

    @field_validator("side")
    @classmethod
    def _side(cls, v: Any) -> str:
        return check_side(v)

    @field_validator("keys")
    @classmethod
    def _keys(cls, v: list[_Key]) -> list[_Key]:
        if not v:
            raise ValueError("there are no keys; an animation needs at least one")
        return v


def _describe(error: dict, data: Any) -> AnimationError:
    """One pydantic error as a sentence that names the key, if it is in one."""
    loc = list(error["loc"])
    in_key = len(loc) >= 2 and loc[0] == "keys" and isinstance(loc[1], int)
    field = loc[2:] if in_key else loc
    kind, got = error["type"], error.get("input")
    if kind == "value_error":
        msg = str(error["ctx"]["error"])
    elif kind == "missing":
        msg = f"'{field[-1]}' is missing"
    elif kind == "extra_forbidden":
        msg = f"unknown field '{field[-1]}'"
    elif not field:
        what = '{"t": seconds, "theta": pose}' if in_key else '{"version": 1, "keys": [...]}'
        msg = f"expected a JSON object {what}, got {type(got).__name__} {got!r:.60}"
    else:
        msg = f"'{'.'.join(map(str, field))}': {error['msg']}, got {got!r:.60}"
    if not in_key:
        return AnimationError(msg)
    raw = data["keys"][loc[1]]
    t = raw.get("t") if isinstance(raw, dict) else None
    return AnimationError(f"{key_label(loc[1], t)}: {msg}", loc[1])


def animation_from_dict(data: Any) -> Animation:
    """An animation from the file's JSON object (already parsed)."""
    try:
        parsed = _AnimationFile.model_validate(data)
    except ValidationError as exc:
        raise _describe(exc.errors()[0], data) from None
    return Animation(
        [k.t for k in parsed.keys], [k.theta for k in parsed.keys], parsed.fps, parsed.side
    )


def animation_to_dict(animation: Animation) -> dict:
    """The file's JSON object: every key with all 21 names, in time order."""
    return {
        "version": FILE_VERSION,
        "fps": animation.fps,
        "side": animation.side,
        "keys": [
            {"t": float(t), "theta": theta_to_mapping(theta)}
            for t, theta in zip(animation.times, animation.thetas, strict=True)
        ],
    }


def parse_animation(text: str | bytes, name: str | Path) -> Animation:
    """An animation from a file's content (e.g. an upload); :class:`AnimationError` names the
    file (``name``), the key and the problem."""
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise AnimationError(f"animation file {name} is not valid JSON: {exc}") from None
    try:
        return animation_from_dict(data)
    except AnimationError as exc:
        raise AnimationError(f"animation file {name}: {exc}", exc.key) from None


def load_animation(path: str | Path) -> Animation:
    """Read an animation file; :class:`AnimationError` names the file, the key and the problem."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise AnimationError(f"cannot read animation file {path}: {exc.strerror}") from None
    return parse_animation(text, path)


def animation_json(animation: Animation) -> str:
    """The file's text (what :func:`save_animation` writes; e.g. for a download)."""
    return json.dumps(animation_to_dict(animation), indent=1) + "\n"


def save_animation(animation: Animation, path: str | Path) -> Path:
    """Write ``animation`` to ``path`` as JSON, atomically; returns the path."""
    return write_atomic(path, animation_json(animation))
