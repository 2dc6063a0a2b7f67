"""Regime ii on real data: the same pairs as stored and with every shape turned by a random rotation.

    SNK_BENCH_DATA=DATA OMP_NUM_THREADS=1 python bench/invariance.py --dataset scape --pairs 20 [--methods zoomout,snk]
        [--split train] [--seed 7] [--jobs 1] --results RESULTS

Writes a copy of the dataset's shapes, each turned by its own seeded random rotation (same meshes and
ground truth), to RESULTS/turned-data (outside the project), with a protocol entry that marks it as not
stored upright, and runs every method through the harness on a spread sample of pairs of both copies
(rows under RESULTS, so the script resumes). Prints per pair the error as stored, as stored with the
no-prior rule (`align_prior=none`, what the turned copy gets) and turned, then the means and the ratio
turned / stored. An intrinsic method (`zoomout`) must give the same numbers to rounding.
"""

from __future__ import annotations

import argparse
import os
import shutil
import zlib
from pathlib import Path

import numpy as np


def write_turned_copy(entry: dict, root: Path, dest: Path, seed: int) -> str:
    """The dataset's meshes turned (ground truth copied as is) and a protocol entry for it; its name."""
    from eval import datasets as ds
    from eval.align import random_rotation
    from eval.io import write_off

    name = f"{entry['name']}_turned"
    src = root / entry["folder"]
    for off in sorted((src / "off").glob("*.off")):
        target = dest / name / "off" / off.name
        if not target.exists():  # each shape's rotation seeded by its name: a resumed copy is the same copy
            s = ds.load_shape(entry, root, off.stem)
            write_off(target, s.verts @ random_rotation(np.random.default_rng([seed, zlib.crc32(off.stem.encode())])),
                      s.faces)
    for extra in ("corres", "train.txt", "test.txt"):
        if (src / extra).is_dir() and not (dest / name / extra).exists():
            shutil.copytree(src / extra, dest / name / extra)
        elif (src / extra).is_file():
            shutil.copy(src / extra, dest / name / extra)
    write_protocol(dest, name, copied_protocol(entry, name).replace("pre_aligned = true", "pre_aligned = false"))
    return name


def copied_protocol(entry: dict, name: str, drop: tuple = ()) -> str:
    """The text of `entry`'s protocol file for a copy of its data named `name` (its own name and folder,
    no aliases), less the lines starting with `drop`."""
    text = Path(entry["file"]).read_text().replace(f'name = "{entry["name"]}"', f'name = "{name}"')
    text = text.replace(f'folder = "{entry["folder"]}"', f'folder = "{name}"')
    return "\n".join(line for line in text.splitlines() if not line.startswith(("aliases", *drop)))


def write_protocol(dest: Path, name: str, text: str) -> None:
    """A copy's protocol entry under DEST/protocols, made visible to this process and the workers it
    starts (SNK_BENCH_PROTOCOLS)."""
    (dest / "protocols").mkdir(parents=True, exist_ok=True)
    (dest / "protocols" / f"{name.lower()}.toml").write_text(text + "\n")
    if str(dest / "protocols") not in os.environ.get("SNK_BENCH_PROTOCOLS", "").split(os.pathsep):
        os.environ["SNK_BENCH_PROTOCOLS"] = os.pathsep.join(filter(None, [os.environ.get("SNK_BENCH_PROTOCOLS"),
                                                                          str(dest / "protocols")]))


def turned_dataset(entry: dict, root: Path, results: Path, seed: int) -> tuple[str, Path]:
    """(name, data root) of the turned copy under RESULTS/turned-data (written where missing), its
    protocol entry made visible to this process and the workers it starts (SNK_BENCH_PROTOCOLS)."""
    dest = Path(results) / "turned-data"
    return write_turned_copy(entry, root, dest, seed), dest


def errors(dataset, method, sets, pairs, split, results, data_root, jobs: int = 1) -> dict:
    from eval.runner import execute, plan_run
    from eval.store import read_run

    plan = plan_run(dataset, method, sets, pairs, out=results, data_root=data_root, split=split)
    execute(plan, jobs=jobs)
    return {r["pair_id"]: r["mean_error_x100"] for r in read_run(plan.rdir).ok}


def main() -> None:
    from eval import datasets as ds
    from protocols import get_protocol

    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="scape")
    ap.add_argument("--pairs", type=int, default=20)
    ap.add_argument("--methods", default="zoomout,snk")
    ap.add_argument("--split", default="train")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--jobs", type=int, default=1, help="pairs side by side (one thread each with OMP_NUM_THREADS=1)")
    ap.add_argument("--results", required=True)
    args = ap.parse_args()
    results, root = Path(args.results), ds.data_root()
    entry = get_protocol(args.dataset)
    turned, turned_root = turned_dataset(entry, root, results, args.seed)
    for method in args.methods.split(","):
        stored = errors(entry["name"], method, {}, args.pairs, args.split, results, None, args.jobs)
        variants = {"stored": stored}
        if method.startswith("snk"):
            variants["stored, no prior"] = errors(entry["name"], method, {"align_prior": "none"}, args.pairs,
                                                  args.split, results, None, args.jobs)
        variants["turned"] = errors(turned, method, {}, args.pairs, args.split, results, str(turned_root), args.jobs)
        names = list(variants)
        print(f"\n{method} on {args.pairs} {args.split} pairs of {entry['name']}: error x100")
        print(f"{'pair':<24}" + "".join(f"{n:>18}" for n in names))
        common = sorted(set.intersection(*(set(v) for v in variants.values())))
        for pid in common:
            print(f"{pid:<24}" + "".join(f"{variants[n][pid]:18.2f}" for n in names))
        means = {n: float(np.mean([variants[n][p] for p in common])) for n in names}
        print(f"{'mean':<24}" + "".join(f"{means[n]:18.2f}" for n in names))
        print(f"turned / stored: {means['turned'] / means['stored']:.3f}; largest per-pair difference "
              f"{max(abs(variants['turned'][p] - stored[p]) for p in common):.3g}")


if __name__ == "__main__":
    main()
