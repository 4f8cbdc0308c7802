"""Run-folder output: every file is written to a temporary name and renamed into place,
so a crash never leaves a half-written file behind."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any



def _atomic(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o644)  # mkstemp makes 0600; reports are meant to be shared
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_parquet(df: pd.DataFrame, path: Path) -> Path:
    return _atomic(path, lambda tmp: df.to_parquet(tmp, engine="pyarrow"))


def write_json(obj: Any, path: Path) -> Path:
    def w(tmp):
        with open(tmp, "w") as fh:
            json.dump(obj, fh, indent=2, sort_keys=False, default=_jsonable)
            fh.write("\n")
    return _atomic(path, w)


def write_toml(obj: dict, path: Path) -> Path:
    import tomli_w

    def w(tmp):
        with open(tmp, "wb") as fh:
            tomli_w.dump(_tomlable(obj), fh)
    return _atomic(path, w)


def write_text(text: str, path: Path) -> Path:
    return _atomic(path, lambda tmp: Path(tmp).write_text(text))


def write_figure(fig, path: Path, dpi: int = 110) -> Path:
    return _atomic(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=Path(path).suffix[1:]))


def _jsonable(x):
    import numpy as np

    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _tomlable(x):
    """TOML has no null: drop None values, turn tuples into lists."""
    if isinstance(x, dict):
        return {str(k): _tomlable(v) for k, v in x.items() if v is not None}
    if isinstance(x, (list, tuple)):
        return [_tomlable(v) for v in x if v is not None]
    if hasattr(x, "item"):
        return x.item()
    return x


# ------------------------------------------------------------------------------ run folders
_RENAME_EXCHANGE = 2  # linux/fs.h: swap two paths atomically (renameat2, Linux >= 3.15)


def _exchange(a: Path, b: Path) -> bool:
    """Swap the directory entries ``a`` and ``b`` in one atomic step; False where the
    platform or file system cannot (the caller then falls back to two renames)."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    rc = fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE)
    return rc == 0


class RunFolder:
    """A run folder built beside its target and swapped into place at the end.

    ``path`` is a fresh hidden folder next to ``target`` (same file system, so the final
    rename is atomic); every file of the run goes there. :meth:`commit` replaces the target
    with it (the old content is removed only after the swap); :meth:`discard` throws it away
    and leaves the target as it was. A non-empty target is refused unless ``force``, so one
    run's files are never mixed with another's.
    """

    def __init__(self, target: str | Path, force: bool = False, flag: str = "--out"):
        self.target = Path(target)
        for up in self.target.parents:
            if up.exists() and not up.is_dir():
                raise ValueError(f"{flag} {self.target}: {up} is a file, not a folder")
        if self.target.exists() and not self.target.is_dir():
            raise ValueError(f"{flag} {self.target}: is a file, not a folder; give a folder")
        if self.target.is_dir() and any(self.target.iterdir()) and not force:
            raise ValueError(f"{flag} {self.target}: the folder is not empty (an earlier run?); "
                             "choose another folder or add --force to replace it")
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.path = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.", suffix=".tmp",
                                          dir=self.target.parent))
        os.chmod(self.path, 0o755)  # mkdtemp makes 0700; run folders are meant to be shared

    def commit(self) -> Path:
        import shutil

        if not self.target.exists():
            os.rename(self.path, self.target)
            return self.target
        if not _exchange(self.path, self.target):
            old = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.", suffix=".old",
                                        dir=self.target.parent))
            os.rename(self.target, old / "run")
            os.rename(self.path, self.target)
            self.path = old
        shutil.rmtree(self.path, ignore_errors=True)  # now the previous run
        return self.target

    def discard(self) -> None:
        import shutil

        shutil.rmtree(self.path, ignore_errors=True)
