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


def _numpy_without_hugepage_advice() -> None:
    """numpy advises the kernel to back every large array with transparent huge pages
    (madvise MADV_HUGEPAGE). Where THP defragmentation is "madvise" (the usual default),
    the first touch of such an array can stall in synchronous memory compaction; on this
    project's 2-core VM it cost most of a run: loose + RTS over the hour took 2-7 s with
    1-2 s of system time per run, and 1.1-1.4 s without the advice (README "Speed").
    The harness's large arrays are streamed through a few times, so the TLB gain of
    huge pages is small. An explicit NUMPY_MADVISE_HUGEPAGE from the user is kept. Set
    in the environment (read when numpy is imported, and inherited by worker
    processes), and switched off in place when numpy is already loaded."""
    import os
    import sys

    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        return
    os.environ["NUMPY_MADVISE_HUGEPAGE"] = "0"
    numpy = sys.modules.get("numpy")
    if numpy is not None:  # imported before the harness
        setter = getattr(getattr(getattr(numpy, "_core", None), "multiarray", None),
                         "_set_madvise_hugepage", None)
        if setter is not None:
            setter(False)


_numba_cache_outside_package()
_numpy_without_hugepage_advice()
