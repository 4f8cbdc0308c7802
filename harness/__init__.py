"""Flight-test navigation harness: JSBSim truth, IMU/GNSS emulation, INS/GNSS scoring."""
__version__ = "0.1.0"


def _numba_cache_outside_package() -> None:
    """An installed harness must not write numba's compiled kernels into site-packages:
    unless NUMBA_CACHE_DIR is set (or this is a source checkout, where the cache stays in
    the tree's __pycache__), point it at the user's cache folder. It must be set before
    numba is imported, hence here."""
    import os
    from pathlib import Path

    if "NUMBA_CACHE_DIR" in os.environ:
        return
    if (Path(__file__).resolve().parents[1] / "pyproject.toml").is_file():
        return  # a source checkout (editable install)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    os.environ["NUMBA_CACHE_DIR"] = os.path.join(base, "flight-test-nav-harness", "numba")


_numba_cache_outside_package()
