"""Run-folder output: every file is written to a temporary name and renamed into place,
so a crash never leaves a half-written file behind."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import pandas as pd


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
