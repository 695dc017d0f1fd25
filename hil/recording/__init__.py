"""Demonstration and run recordings (MCAP, JSON-schema channels) and raw bus logs.

- ``mcap_writer.RunWriter``: the writer the runtime's recorder process calls.
- ``reader.read_recording`` -> ``Recording``; ``demo.to_demonstration``, ``demo.check_pair``.
- ``buslog.BusLogger``: raw CAN frames to python-can's ASC/BLF formats.

Format and guarantees: docs/recordings.md.
"""

from hil.recording.mcap_writer import FORMAT, KINDS, RunWriter
from hil.recording.reader import Recording, TruncatedRecordingWarning, read_recording
from hil.recording.units import infer_units, unit_for

__all__ = [
    "FORMAT",
    "KINDS",
    "Recording",
    "RunWriter",
    "TruncatedRecordingWarning",
    "infer_units",
    "read_recording",
    "unit_for",
]
