"""The declared minimum versions as `==` pins, read from pyproject.toml's `>=` bounds, so that CI's
minimum-version environment cannot drift from what the package declares.

    python .ci/min_pins.py [pyproject.toml] > pins.txt

One requirement a line: every direct dependency and test extra at its lower bound, except those named in
SKIP (torch: CI keeps the CPU build on disk rather than pull another, multi-GB one). A dependency without
a single `>=` bound is an error, since it has no minimum to test.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

SKIP = {"torch"}
EXTRAS = ("test",)
BOUND = re.compile(r"(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)(?P<extras>\[[^\]]*\])?\s*>=\s*(?P<version>[0-9][^\s,;]*)")


def min_pins(pyproject: Path) -> list[str]:
    project = tomllib.loads(pyproject.read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in EXTRAS:
        requirements += project["optional-dependencies"][extra]
    pins = []
    for req in requirements:
        m = BOUND.fullmatch(req.strip())
        if m is None:
            raise SystemExit(f"{pyproject}: {req!r} is not NAME>=VERSION; give it one lower bound to test")
        if m["name"].lower() not in SKIP:
            pins.append(f"{m['name']}{m['extras'] or ''}=={m['version']}")
    return pins


if __name__ == "__main__":
    here = Path(__file__).resolve().parent
    print("\n".join(min_pins(Path(sys.argv[1]) if len(sys.argv) > 1 else here.parent / "pyproject.toml")))
