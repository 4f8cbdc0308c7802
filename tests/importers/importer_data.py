from __future__ import annotations

from pathlib import Path

import pytest

#: shared/ lies beside the clone (CI keeps a copy of it there); a git worktree one level
#: further down (wt/NAME) finds it one more level up
_CANDIDATES = [Path(__file__).resolve().parents[2] / ".." / "shared" / "data",
               Path(__file__).resolve().parents[2] / ".." / ".." / "shared" / "data"]
SHARED_DATA = next((p.resolve() for p in _CANDIDATES if p.is_dir()), _CANDIDATES[0].resolve())
WALK = SHARED_DATA / "walk_0827"
ULOG = SHARED_DATA / "px4_ulog" / "sample_log_small.ulg"
REPO = Path(__file__).resolve().parents[2]


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"shared data {path} not found (expected shared/ beside the clone)")
    return path
