"""Benchmark protocols as data: one TOML entry per dataset (split, pairs, direction, ground truth).

A new dataset in the common off/ + corres/ layout needs only a new `<name>.toml` beside this file, or a
file passed through SNK_BENCH_PROTOCOLS (a path list of extra folders).
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

HERE = Path(__file__).parent
PUBLISHED = HERE / "published_results.csv"  # the SNK paper's tables 1 and 2
LATER = HERE / "later_results.csv"  # later papers on the same datasets, each row with its source
ABLATIONS_QUOTED = HERE / "published_ablations.csv"  # the SNK paper's supplementary ablation tables, by our method names


def _folders() -> list[Path]:
    extra = [Path(p) for p in os.environ.get("SNK_BENCH_PROTOCOLS", "").split(os.pathsep) if p]
    return [HERE, *extra]


def all_protocols() -> dict[str, dict]:
    """Every protocol entry by its canonical name."""
    out = {}
    for folder in _folders():
        for path in sorted(folder.glob("*.toml")):
            with open(path, "rb") as fh:
                entry = tomllib.load(fh)
            entry.setdefault("aliases", [])
            entry["file"] = str(path)
            out[entry["name"]] = entry
    return out


def get_protocol(name: str) -> dict:
    """The entry for a dataset name or alias, case-insensitive (`faust`, `FAUST_r`, `shrec19`, ...)."""
    entries = all_protocols()
    wanted = name.lower()
    for entry in entries.values():
        if wanted == entry["name"].lower() or wanted in (a.lower() for a in entry["aliases"]):
            return entry
    known = ", ".join(sorted(e["name"] + (f" ({'/'.join(e['aliases'])})" if e["aliases"] else "") for e in entries.values()))
    raise KeyError(f"unknown dataset {name!r}; known: {known}")
