"""Which code produced a row: the git commit of this checkout and the versions of the packages that
make the numbers (stored in every row, not part of the run key)."""

from __future__ import annotations

import functools
import platform
import subprocess
import sys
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
def this_commit() -> str | None:
    return code_revision()  # once per process: every row of a worker comes from the same code


@functools.cache
def processor() -> str:
    """The processor's model name (Linux: /proc/cpuinfo; elsewhere what platform reports). SNK's fit is
    sensitive enough that the last bits of float arithmetic can move a pair's error, and those bits
    differ between processors, so a row names the one it ran on."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def versions() -> dict:
    """Python, this checkout's commit, the package versions and the processor (with the vector
    instruction set torch's CPU kernels use, where torch is loaded), for one row."""
    out = {"python": platform.python_version(), "snk-bench-commit": this_commit(), "cpu": processor()}
    if "torch" in sys.modules:  # a torch-free method does not load it only to say so
        out["torch-cpu-capability"] = sys.modules["torch"].backends.cpu.get_cpu_capability()
    for pkg in PACKAGES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out
