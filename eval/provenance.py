"""Which code produced a row: the git commit of this checkout and the versions of the packages that
make the numbers (stored in every row, not part of the run key)."""

from __future__ import annotations

import functools
import platform
import subprocess
from importlib import metadata
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parent.parent  # the folder holding eval/, a git checkout or not
PACKAGES = ("snk-bench", "numpy", "scipy", "torch", "potpourri3d", "trimesh")


def code_revision(root: Path = CHECKOUT) -> str | None:
    """The commit checked out at `root` (with "+dirty" for uncommitted changes to tracked files), or
    None unless `root` is the top of a git checkout: the package version alone does not say which code
    produced a row, and an installed copy inside someone else's repository is not theirs."""
    root = Path(root).resolve()
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        lines = head.stdout.split()
        if head.returncode != 0 or len(lines) != 2 or Path(lines[0]).resolve() != root:
            return None
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return lines[1] + ("+dirty" if dirty else "")


@functools.cache
def _this_revision() -> str | None:
    return code_revision()  # once per process: every row of a worker comes from the same code


def versions() -> dict:
    """Python, this checkout's commit and the package versions, for one row."""
    out = {"python": platform.python_version(), "snk-bench-commit": _this_revision()}
    for pkg in PACKAGES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out
