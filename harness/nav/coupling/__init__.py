"""Coupling schemes behind one interface: to add a scheme, implement
:class:`harness.nav.coupling.base.Coupling` (its extra state layout, the sensor streams it
needs, its measurement epochs and rows H, dz, R, its per-epoch hooks before the prediction
and after the feedback, and its output columns) in a module here and add the class to
``COUPLINGS``.

The filter loop (harness.nav.filter) and ``navigate()`` know no scheme by name: they ask
this table. A deep (vector-tracking) scheme fits the same interface: per-channel
measurement sets from ``measurements`` (one Measurement per channel, its own kinds),
its tracking-loop state in the layout's extra states, and the NCO feedback from the
corrected INS in ``after_epoch``.
"""
from __future__ import annotations

from harness.nav.coupling.base import Coupling, CouplingBase, EpochState, FilterView
from harness.nav.coupling.deep import DeepCoupling
from harness.nav.coupling.free import FreeCoupling
from harness.nav.coupling.loose import LooseCoupling
from harness.nav.coupling.tight import TightCoupling

#: the one name -> class table of the coupling schemes
COUPLINGS: dict[str, type] = {cls.name: cls for cls in (FreeCoupling, LooseCoupling,
                                                         TightCoupling, DeepCoupling)}


def coupling_class(name: str) -> type:
    """The Coupling class registered as ``name`` (ValueError naming the choices)."""
    try:
        return COUPLINGS[name]
    except (KeyError, TypeError):
        raise ValueError(f"scheme {name!r} unknown; choose one of "
                         f"{', '.join(COUPLINGS)}") from None


def make(scheme) -> Coupling:
    """A fresh Coupling for one run from a name, a class or an instance (passed through)."""
    if isinstance(scheme, str):
        return coupling_class(scheme)()
    if isinstance(scheme, type):
        return scheme()
    return scheme


__all__ = ["COUPLINGS", "Coupling", "CouplingBase", "EpochState", "FilterView",
           "coupling_class", "make"]
