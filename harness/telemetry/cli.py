"""`harness stream`: registered into the main parser by harness.cli."""
from __future__ import annotations


def register(sub) -> None:
    """Add the `stream` sub-command to the harness argument parser."""
