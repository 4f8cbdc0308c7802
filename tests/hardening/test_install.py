"""Issue 15, an installable package: a wheel built from the source, installed (not editable)
into a fresh venv, flies from a directory that is not the checkout, finds the shipped and
the user's profiles, and keeps numba's cache out of the installed package.

The fresh venv gets only the wheel; its dependencies come from this test environment's
site-packages through a .pth line (no download, and the checkout is not on the path)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from hardening.helpers import LEVEL_SHORT, ROOT

SOURCES = ("harness", "analysis", "aircraft", "trajectories", "setup.py", "pyproject.toml",
           "MANIFEST.in", "README.md")


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=600, **kw)
    assert r.returncode == 0, f"{cmd}\n{r.stdout}\n{r.stderr}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"  # a copy, so the build leaves nothing in the checkout
    src.mkdir()
    for name in SOURCES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__",
                                                                         "shipped"))
        else:
            shutil.copy2(p, src / name)
    dist = tmp / "dist"
    # With `wheel` at hand build offline; else pip fetches the build backend itself.
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", dist, src,
          *(["--no-build-isolation"] if _has("wheel") else [])])
    wheel = next(dist.glob("*.whl"))
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv])
    py = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", py, "install", "-q", "--no-deps",
          "--no-index", wheel])
    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"])
                .stdout.strip())
    (site / "_harness_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return {"venv": venv, "site": site, "tmp": tmp, "wheel": wheel}


def _has(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def _env(tmp: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    env["XDG_CACHE_HOME"] = str(tmp / "cache")
    return env


def test_the_wheel_ships_aircraft_profiles_and_templates(installed):
    import zipfile

    names = set(zipfile.ZipFile(installed["wheel"]).namelist())
    for p in ("harness/shipped/aircraft/c172x.toml", "harness/shipped/trajectories/acceptance.toml",
              "harness/shipped/trajectories/nightly.toml", "analysis/templates/nightly.html.j2",
              "analysis/templates/compare.html.j2", "harness/sensors/presets/tactical.toml"):
        assert p in names, p


def test_installed_harness_flies_from_any_directory(installed):
    venv, tmp = installed["venv"], installed["tmp"]
    work = tmp / "elsewhere"
    work.mkdir()
    env = _env(tmp)
    which = _run([venv / "bin" / "python", "-c", "import harness; print(harness.__file__)"],
                 cwd=work, env=env).stdout
    assert which.startswith(str(installed["site"])), which  # the wheel, not the checkout
    listed = _run([venv / "bin" / "harness", "list", "profiles"], cwd=work, env=env).stdout
    assert "acceptance" in listed and "cruise_1h" in listed
    mine = work / "my_profiles"
    mine.mkdir()
    shutil.copy2(LEVEL_SHORT, mine / "my_level.toml")
    _run([venv / "bin" / "harness", "--profile-dir", mine, "fly", "my_level", "--truth-only",
          "--quiet", "--out", "run"], cwd=work, env=env)
    assert (work / "run" / "truth.parquet").is_file()
    # numba compiled the truth kernels: into the user cache, never into site-packages
    assert not list((installed["site"] / "harness").rglob("*.nbi"))
    assert list((tmp / "cache").rglob("*.nbi"))


@pytest.mark.slow
def test_installed_harness_flies_acceptance(installed):
    venv, tmp = installed["venv"], installed["tmp"]
    work = tmp / "acceptance"
    work.mkdir()
    _run([venv / "bin" / "harness", "fly", "acceptance", "--truth-only", "--quiet"],
         cwd=work, env=_env(tmp))
    assert (work / "runs" / "acceptance-c172x" / "truth.parquet").is_file()
