"""Where a campaign's numbers came from: the git commit and the package versions."""
from __future__ import annotations

import hashlib
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from harness.config import REPO_ROOT

PACKAGES = ("flight-test-nav-harness", "jsbsim", "numpy", "scipy", "pandas", "pyarrow",
            "numba", "filterpy", "matplotlib", "dask", "distributed")


def git_commit(repo: Path = REPO_ROOT) -> str:
    """HEAD's commit hash, read from the .git folder (no git binary needed); then
    ``git rev-parse HEAD``; else "unknown"."""
    commit = _commit_from_files(Path(repo))
    if commit:
        return commit
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True,
                           text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    out = r.stdout.strip()
    return out if r.returncode == 0 and len(out) == 40 else "unknown"


def _commit_from_files(repo: Path) -> str | None:
    git = repo / ".git"
    try:
        if git.is_file():  # a worktree: "gitdir: PATH"
            text = git.read_text().strip()
            if not text.startswith("gitdir:"):
                return None
            git = (repo / text.split(":", 1)[1].strip()).resolve()
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head if len(head) == 40 else None
        ref = head.split(":", 1)[1].strip()
        common = git
        if (git / "commondir").is_file():
            common = (git / (git / "commondir").read_text().strip()).resolve()
        for base in (git, common):
            if (base / ref).is_file():
                return (base / ref).read_text().strip()
        for base in (git, common):
            packed = base / "packed-refs"
            if packed.is_file():
                for line in packed.read_text().splitlines():
                    if line.endswith(" " + ref):
                        return line.split()[0]
    except OSError:
        return None
    return None


def source_digest(repo: Path = REPO_ROOT) -> str:
    """SHA-256 over the harness and analysis sources: tells two campaigns of the same commit
    apart when the working tree had uncommitted changes."""
    h = hashlib.sha256()
    files = list((repo / "harness").rglob("*.py")) + list((repo / "analysis").rglob("*.py"))
    for p in sorted(files):
        h.update(str(p.relative_to(repo)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def package_versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "platform": platform.platform(),
           "harness_source_sha256": source_digest()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
