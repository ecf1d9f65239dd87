"""Files written whole or not at all, the one way every part of handviz writes its files.

A new temporary file beside the target (the same file system, so the rename is atomic), its
bytes flushed to disk, then renamed over the target: a reader sees the old file or the new one,
never half of either, even if the writer is killed. The file gets the mode the umask gives
(0644 under 022), like any file the user's programs create. This module uses nothing else of
handviz: every layer may use it.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def write_atomic(path: str | Path, data: bytes | str | Callable[[BinaryIO], None]) -> Path:
    """Write ``data`` (bytes, text as UTF-8, or a function that writes to the open file) to
    ``path`` atomically; creates the parent folder. Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "xb") as fh:  # open(), not mkstemp(): mkstemp's files are 0600
            if callable(data):
                data(fh)
            else:
                fh.write(data.encode() if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
