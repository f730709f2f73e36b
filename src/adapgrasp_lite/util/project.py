"""Where the project is and which code made something: its root folder and its git commit.

The lowest layer: everything that names a project file (results, pages, runs) goes through
`home()` and `project_relative()`, and every results file records `git_commit()`.
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path


def home() -> Path:
    """The project root: $ADAPGRASP_HOME, else the nearest parent holding pyproject.toml, else the cwd."""
    env = os.environ.get("ADAPGRASP_HOME")
    if env:
        return Path(env).resolve()
    for p in [Path.cwd(), *Path.cwd().parents]:
        if (p / "pyproject.toml").exists() and (p / "src" / "adapgrasp_lite").exists():
            return p
    here = Path(__file__).resolve()
    for p in here.parents:
        if (p / "pyproject.toml").exists():
            return p
    return Path.cwd()


# Folders the build itself writes into while it runs: a change there says nothing about the code
# that made a result, so it does not make the recorded commit "-dirty".
BUILD_OUTPUTS = ("results",)


def git_commit() -> str:
    """The current git commit, with '-dirty' if tracked files outside BUILD_OUTPUTS changed; else 'unknown'."""
    try:
        root = home()
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             check=True).stdout.strip()
        excluded = [f":(exclude){d}" for d in BUILD_OUTPUTS]
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *excluded],
                               cwd=root, capture_output=True, text=True).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def project_relative(path) -> str:
    """`path` relative to the project root (POSIX separators) when it lies inside it, else unchanged.

    Results and pages name files this way, so no folder of the machine that built them shows.
    """
    p = Path(path)
    if not p.is_absolute():
        return p.as_posix()
    try:
        return p.resolve().relative_to(home().resolve()).as_posix()
    except ValueError:
        return str(path)
