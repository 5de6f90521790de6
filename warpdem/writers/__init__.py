"""Recorders of a run: MCAP (archive and replay) and rerun (viewer), behind one protocol.

Importing this package imports neither ``mcap`` nor ``rerun``: each recorder module imports its
library when a writer of that kind is built. See :mod:`warpdem.writers.base` for how the run loop
drives writers and ``docs/recording.md`` for the file layout.
"""

from __future__ import annotations

from .base import Schedule, ScheduledWriter, Writer, WriterSet, thin_frame
from .options import McapOptions, RerunOptions

__all__ = [
    "McapOptions",
    "RerunOptions",
    "Schedule",
    "ScheduledWriter",
    "Writer",
    "WriterSet",
    "make_writers",
    "thin_frame",
]


def make_writers(mcap: McapOptions | None = None, rerun: RerunOptions | None = None) -> WriterSet:
    """The writers a scene asks for (``None``: that recorder is off and nothing of it is imported)."""
    writers: list[Writer] = []
    if mcap is not None:
        from .mcap_writer import McapWriter

        writers.append(McapWriter(mcap))
    if rerun is not None:
        from .rerun_writer import RerunWriter

        writers.append(RerunWriter(rerun))
    return WriterSet(writers)
