"""`harness campaign|nightly|history|bench`: registered into the main parser by harness.cli."""
from __future__ import annotations


def register(sub) -> None:
    """Add the campaign sub-commands to the harness argument parser."""
