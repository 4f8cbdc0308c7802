"""The coupling schemes' names, importable without the navigation code.

``harness.nav.coupling.COUPLINGS`` is the one name -> class table; importing it loads the
filter and its numba kernels. The live stream's sender process checks and shows a scheme
name before its first position without them (harness.telemetry), so the names are also
here, in registration order; tests/nav/test_scheme_names.py checks that they equal
``tuple(COUPLINGS)``.
"""
from __future__ import annotations

SCHEME_NAMES = ("free", "loose", "tight", "deep")
#: the schemes without a filter (their coupling's ``filtered`` is False)
UNFILTERED_SCHEMES = ("free",)


def check_scheme_name(name: str) -> str:
    """``name`` if it is a registered scheme, else the ValueError that
    :func:`harness.nav.coupling.coupling_class` raises."""
    if not isinstance(name, str) or name not in SCHEME_NAMES:
        raise ValueError(f"scheme {name!r} unknown; choose one of {', '.join(SCHEME_NAMES)}")
    return name
