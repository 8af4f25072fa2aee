"""Atomic file writes: a file is either its old self or completely new, never half-written.

Every file swarmguard writes (dataset shards and manifests, models, checkpoints, logs, figures,
reports) goes through :func:`write_atomic`.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

__all__ = ["write_atomic"]


def write_atomic(path: str | os.PathLike[str], write: Callable[[BinaryIO], object]) -> Path:
    """Write ``path`` through a temporary file in its folder, fsync it and rename it in place.

    The temporary file is ``.<name>.<32 hex digits>.tmp`` beside the target and is removed if
    ``write`` fails; the folder is created if missing.

    Args:
        path: the file to write.
        write: called with the open binary file.

    Returns:
        The path written.

    Example:
        >>> import tempfile
        >>> target = Path(tempfile.mkdtemp()) / "note.txt"
        >>> write_atomic(target, lambda handle: handle.write(b"done")).read_text()
        'done'
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp")
    try:
        with open(temporary, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, target)
    finally:
        temporary.unlink(missing_ok=True)
    if os.name == "posix":  # folders cannot be opened for fsync on Windows
        descriptor = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(descriptor)
        finally:
            os.close(descriptor)
    return target
