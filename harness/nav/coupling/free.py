"""free (separate / uncoupled): the strapdown alone from the initial state, no filter
(harness.nav.free runs it); the INS core layout only."""
from __future__ import annotations

from typing import ClassVar

from harness.nav.coupling.base import CouplingBase


class FreeCoupling(CouplingBase):
    name: ClassVar[str] = "free"
    filtered: ClassVar[bool] = False
    needs: ClassVar[frozenset[str]] = frozenset({"imu"})
