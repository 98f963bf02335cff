"""MCAP recordings of the bus: `boxfish record | replay | export` and the dashboard's Record tab.

One job per module, each importing only those above it:

- `codec`: how a bus sample is stored (named JSON with a JSON Schema, exact round trip, else verbatim)
  and how it comes back; pure, no bus and no file.
- `session`: the bus a recorder or replayer works on (a Bus, or a raw zenoh session wrapped in one).
- `foxglove_schemas`: the JSON Schemas of Foxglove's well-known messages used (FrameTransform, ...).
- `foxglove`: the frames, poses and scenes derived from each recorded State (Foxglove's 3D panel shows
  the fish with no converter); channels under "/foxglove/", never exported nor replayed.
- `writer`: `RecordingFile` (samples into an MCAP file, no bus) and `Recorder` (the bus into one).
- `reader`: `read_messages`, `recording_span`, `check_mcap`; one `RecordingError` (a ValueError) per
  unreadable file; an unfinished file (a killed recorder) read as far as it goes, with an `Unfinished`
  for the warning. The bus traffic only, unless the derived channels are asked for.
- `export`: `export_csv`, one CSV per stream.
- `replay`: `Replayer`, a recording back on the bus as a vehicle of source "replay".
"""

from __future__ import annotations

from groundstation.offline.recording.codec import (
    DERIVED_PREFIX,
    Stored,
    encode_for_storage,
    is_derived,
    json_schema,
    message_type,
    stored_to_message,
    stored_to_obj,
    stored_to_payload,
)
from groundstation.offline.recording.export import export_csv, stream_filename
from groundstation.offline.recording.reader import (
    MCAP_MAGIC,
    RecordedMessage,
    RecordingError,
    Unfinished,
    check_mcap,
    read_messages,
    recording_span,
)
from groundstation.offline.recording.replay import Replayer
from groundstation.offline.recording.session import as_bus
from groundstation.offline.recording.writer import DEFAULT_SELECTOR, Recorder, RecorderStats, RecordingFile

__all__ = [
    "DEFAULT_SELECTOR", "DERIVED_PREFIX", "MCAP_MAGIC", "RecordedMessage", "Recorder", "RecorderStats",
    "RecordingError", "RecordingFile", "Replayer", "Stored", "Unfinished", "as_bus", "check_mcap",
    "encode_for_storage", "export_csv", "is_derived", "json_schema", "message_type",
    "read_messages", "recording_span", "stored_to_message", "stored_to_obj", "stored_to_payload",
    "stream_filename",
]
