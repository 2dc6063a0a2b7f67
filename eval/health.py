"""What `snk-bench datasets` prints: per protocol, the shapes and pairs found and every problem seen."""

from __future__ import annotations

from pathlib import Path

from protocols import all_protocols

from . import datasets as ds
from .io import DataError


def file_problems(entry: dict, root: Path | None) -> list[str]:
    """Problems visible from file names alone: missing ground truth, stray files, missing pair shapes."""
    problems = []
    if entry["layout"] == "synthetic":
        return problems
    d = ds.dataset_dir(entry, root)
    names = set(ds.shape_names(entry, root))
    kind = entry["ground_truth"]["kind"]
    if entry["layout"] == "off_corres":
        corres = d / "corres"
        stems = {p.name[:-4] for p in corres.glob("*.vts") if not p.name.endswith(".sym.vts")} if corres.is_dir() else set()
        if kind == "vts":
            missing = sorted(names - stems)
            if missing:
                problems.append(f"{len(missing)} shapes have no corres/<shape>.vts: {', '.join(missing[:5])}")
            if entry["ground_truth"].get("sym"):
                sym = {p.name[:-8] for p in corres.glob("*.sym.vts")}
                if names - sym:
                    problems.append(f"{len(names - sym)} shapes have no .sym.vts (flip-aware column unavailable for them)")
        stray = sorted(stems - names)
        if stray:
            problems.append(f"{len(stray)} ground-truth files name no mesh (ignored): {', '.join(s + '.vts' for s in stray[:5])}")
    if entry["pairs"]["kind"] == "list":
        try:
            listed = ds.read_pair_list(entry, root)
        except DataError as exc:
            return problems + [str(exc)]
        absent = sorted({s for p in listed for s in p} - names, key=lambda s: (len(s), s))
        if absent:
            problems.append(f"pair list names {len(absent)} shapes that are absent: {', '.join(absent)}")
        if kind == "dense":
            pairs, _ = ds.all_pairs(entry, root)
            no_gt = [p.id for p in pairs if not (d / entry["ground_truth"]["dir"] / f"{p.a}_{p.b}.txt").is_file()]
            if no_gt:
                problems.append(f"{len(no_gt)} evaluable pairs have no ground-truth file, e.g. {no_gt[0]}")
    return problems


def deep_problems(entry: dict, root: Path | None) -> list[str]:
    """Read every shape of the test split and its truth; report each failure with its file."""
    problems = []
    for name in ds.split_shapes(entry, root, "test"):
        try:
            ds.load_shape(entry, root, name)
            ds.shape_truth(entry, root, name)
        except DataError as exc:
            problems.append(str(exc))
    return problems


def pose_facts(entry: dict) -> str:
    """What the protocol says of its shapes' poses, which sets `align=auto`'s defaults there."""
    if entry.get("pre_aligned"):
        return "stored upright"
    return "arbitrary" + (", principal axes shared" if entry.get("shared_principal_axes") else "")


def dataset_report(root: Path | None, check: bool = False) -> list[str]:
    lines = []
    for entry in all_protocols().values():
        title = f"{entry['name']}" + (f" (aliases: {', '.join(entry['aliases'])})" if entry["aliases"] else "")
        try:
            where = ds.dataset_dir(entry, root)
            names = ds.shape_names(entry, root)
            splits = {s: len(ds.split_shapes(entry, root, s)) for s in entry["split"]}
            pairs, notes = ds.all_pairs(entry, root, "test")
        except DataError as exc:
            lines.append(f"- {title}: unavailable: {exc}")
            continue
        split_txt = ", ".join(f"{s} {n}" for s, n in splits.items())
        rebuilt = " [REBUILT copy]" if entry.get("rebuilt") else ""
        lines.append(f"- {title}{rebuilt}: {where}: {len(names)} shapes ({split_txt}), {len(pairs)} test pairs "
                     f"({entry['pairs']['kind']}, truth: {entry['ground_truth']['kind']}; poses: {pose_facts(entry)})")
        for problem in notes + file_problems(entry, root) + (deep_problems(entry, root) if check else []):
            lines.append(f"    problem: {problem}")
    return lines
