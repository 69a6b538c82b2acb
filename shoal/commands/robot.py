"""The real pool's robot end: `shoal bridge` (actions to a robot's serial radio) and `shoal firmware` (its emulator)."""

from __future__ import annotations


def add_parsers(sub) -> None:
    """The robot subcommands (none yet)."""
