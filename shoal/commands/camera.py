"""The real pool's camera end: `shoal camera` (pixels to detections) and its calibration (tracker.pixels)."""

from __future__ import annotations


def add_parsers(sub) -> None:
    """The camera subcommands (none yet)."""
