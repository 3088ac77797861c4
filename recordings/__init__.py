"""MCAP recordings of monitoring sessions, and robot bags, read into one `Recording`.

    from recordings import read_recording, RecordingWriter, RecordingError
    rec = read_recording("sessions/jointguard-20260101T120000Z.mcap")   # finished or cut
    rec.t, rec.q, rec.flags, rec.settings, rec.hits, rec.complete

Topics, schemas and metadata: `recordings.schemas` and docs/spec/interfaces.md.
"""

from .errors import NotJointguard, RecordingError
from .reader import is_jointguard, read_recording
from .recording import RecordedJoint, Recording
from .recover import recover
from .writer import RecordingWriter, SessionInfo, WriterConfig

__all__ = [
    "NotJointguard",
    "RecordedJoint",
    "Recording",
    "RecordingError",
    "RecordingWriter",
    "SessionInfo",
    "WriterConfig",
    "is_jointguard",
    "read_recording",
    "recover",
]
