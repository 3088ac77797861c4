"""Output files of the command-line tools, checked before any work is done."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["check_output_file", "write_text_atomic"]


def check_output_file(path: Path, *, make_parent: bool = False) -> Path:
    """`path` as a file to write: not a directory, in a writable directory that exists
    (`make_parent`: the directory itself may be created, not its parents). A ValueError
    naming the problem otherwise, so that a tool fails at once rather than after its work."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory (give a file name)")
    parent = path.parent
    if not parent.exists() and make_parent and parent.parent.is_dir():
        try:
            parent.mkdir()
        except OSError as e:
            raise ValueError(f"{path}: cannot create {parent}: {e.strerror or e}") from None
    if not parent.exists():
        raise ValueError(f"{path}: no such directory {parent}")
    if not parent.is_dir():
        raise ValueError(f"{path}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{path}: cannot write in {parent} (permission denied)")
    return path


def write_text_atomic(path: Path, text: str) -> None:
    """Write `text` to `path` through a temporary file beside it (no half-written file);
    an OSError leaves no temporary file behind."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text)
        tmp.replace(path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
