"""The one error every reader and tool of `recordings` raises for a file it cannot use."""

from __future__ import annotations

from pathlib import Path

__all__ = ["NotJointguard", "RecordingError"]


class RecordingError(ValueError):
    """A recording that cannot be read (not MCAP, empty, cut before any data, a message
    that does not decode). The message names the file and the problem; `path` is the file."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class NotJointguard(RecordingError):
    """An MCAP file that is readable but is not a jointguard recording (no `session`
    metadata, no /detector channel): a robot bag, for `recordings.bags`."""
