"""The base of every part's settings: a frozen dataclass whose numbers are checked when made.

Each energy term, solver and stage of fitting owns one (``SwarmSettings`` in ``swarm.py``, ...),
with its defaults; :class:`handviz.fitting.settings.FitSettings` composes them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class Knobs:
    """Settings of one part. Numbers (and numbers in tuples) must not be negative unless named in
    ``SIGNED``; lists become tuples (settings read back from JSON); :meth:`check` adds ranges."""

    SIGNED: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, list):
                value = tuple(value)
                object.__setattr__(self, f.name, value)
            values = value if isinstance(value, tuple) else (value,)
            if f.name not in self.SIGNED and any(_is_number(v) and v < 0 for v in values):
                self.fail(f.name, f"must not be negative, got {value}")
        self.check()

    def check(self) -> None:
        """Checks beyond the signs (ranges, orders); :meth:`fail` names the setting."""

    def fail(self, name: str, problem: str) -> None:
        raise ValueError(f"fit setting {type(self).__name__}.{name} {problem}")
