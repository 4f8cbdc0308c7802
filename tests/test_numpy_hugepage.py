"""The harness switches off numpy's transparent-huge-page advice (harness/__init__.py):
on this project's VM a first touch of a madvised array stalled in memory compaction and
cost loose + RTS more than half its time. Checked in fresh interpreters, since the
setting is process-wide and read when numpy is imported.

numpy's ``_set_madvise_hugepage(flag)`` returns the setting it replaces, so calling it
tells what the process ran with."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(code: str, **env) -> str:
    e = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    e.update(env)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=e, check=True, timeout=120)
    return out.stdout.strip()


PROBE = "import numpy; print(numpy._core.multiarray._set_madvise_hugepage(True))"


@pytest.mark.skipif(sys.platform != "linux", reason="numpy advises huge pages on Linux only")
def test_numpy_enables_the_advice_without_the_harness():
    # the control: without the harness, numpy on this kernel turns the advice on, so the
    # next two tests could fail
    assert _run(PROBE) == "True"


@pytest.mark.parametrize("numpy_first", [False, True])
def test_harness_switches_the_advice_off(numpy_first):
    code = ("import numpy\nimport harness\n" if numpy_first else "import harness\n") + PROBE
    assert _run(code) == "False"


def test_harness_passes_it_to_child_processes():
    code = ("import harness, subprocess, sys\n"
            "print(subprocess.run([sys.executable, '-c', %r], capture_output=True, "
            "text=True).stdout.strip())" % PROBE)
    assert _run(code) == "False"


def test_an_explicit_user_setting_is_kept():
    assert _run("import harness\n" + PROBE, NUMPY_MADVISE_HUGEPAGE="1") == "True"
