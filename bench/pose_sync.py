"""Does the collection's pose synchronisation (`pose_sync`, eval.pose_sync) choose poses closer to the
oracle than each pair's own rule? Measured on the pairs of a split, against the oracle rotations.

    SNK_BENCH_DATA=DATA OMP_NUM_THREADS=1 python bench/pose_sync.py collect --dataset scape --split train \
        --edges 160 [--sample 60] [--rotate] --out FILE.jsonl
    python bench/pose_sync.py score FILE.jsonl [FILE.jsonl ...]

`collect` stores, for every pair of the split (or `--edges` random ones, plus `--sample` pairs of its
spread sample), `auto`'s hypotheses and choice (no ground truth) and the oracle rotation; it resumes
from FILE. `--rotate` turns every shape by a rotation of its own, seeded by its name and the same in
each of its pairs (regime ii: only the no-prior rule applies). `score` synchronises each file's pairs as
a run does and prints, for the rule's choice, the synchronised choice and the best candidate (which
needs the truth), the angle from the oracle: mean, median, pairs over 30 and over 90 degrees; then how
many pairs the synchronisation overrides, mends (over 30 degrees before, within after) and breaks.
"""

from __future__ import annotations

import argparse
import json
import zlib
from pathlib import Path

import numpy as np


def shape_rotation(name: str) -> np.ndarray:
    """A random rotation seeded by the shape's name (the same in every pair it is in)."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def collect(args) -> None:
    from tqdm import tqdm

    from eval import datasets as ds
    from eval.align import auto_hypotheses, oracle_rotation, resolve_prior, rotated
    from protocols import get_protocol

    entry, root = get_protocol(args.dataset), ds.data_root()
    pairs = ds.all_pairs(entry, root, args.split)[0]
    if args.edges and args.edges < len(pairs):
        rng = np.random.default_rng(0)
        chosen = [pairs[i] for i in sorted(rng.choice(len(pairs), args.edges, replace=False))]
        pairs = chosen + [p for p in ds.spread_sample(pairs, args.sample) if p not in chosen]
    out = Path(args.out)
    done = {json.loads(line)["pair"] for line in out.read_text().splitlines()} if out.exists() else set()
    prior = "none" if args.rotate else resolve_prior("protocol", entry)
    for p in tqdm([p for p in pairs if p.id not in done], desc="pairs"):
        s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
        if args.rotate:
            s1, s2 = rotated(s1, shape_rotation(p.shape1)), rotated(s2, shape_rotation(p.shape2))
        info = auto_hypotheses(s1, s2, prior)
        row = {"dataset": entry["name"], "rotate": args.rotate, "prior": prior, "pair": p.id,
               "target": p.shape1, "source": p.shape2, "choice": info["align_choice"],
               "candidates": {k: v["rotation"] for k, v in info["align_candidates"].items()},
               "oracle": oracle_rotation(s1.verts_unit, s2.verts_unit, ds.pair_truth(entry, root, p)).tolist()}
        with out.open("a") as fh:
            fh.write(json.dumps(row) + "\n")


def summary(rows: list[dict]) -> dict:
    """Degrees from the oracle of the rule's choice, the synchronised choice and the best candidate."""
    from eval.pose_sync import angle_between, sync_override, synchronise_collection

    sync = synchronise_collection({r["pair"]: r for r in rows})
    off = {"rule": [], "synchronised": [], "best candidate": []}
    applied = 0
    for r in rows:
        verdict = sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync)
        name = verdict["collection_choice"] if verdict["applied"] else r["choice"]
        applied += verdict["applied"]
        R_oracle = np.asarray(r["oracle"])
        off["rule"].append(angle_between(np.asarray(r["candidates"][r["choice"]]), R_oracle))
        off["synchronised"].append(angle_between(np.asarray(r["candidates"][name]), R_oracle))
        off["best candidate"].append(min(angle_between(np.asarray(R), R_oracle) for R in r["candidates"].values()))
    off = {k: np.asarray(v) for k, v in off.items()}
    return {"off": off, "applied": applied, "mended": int(((off["rule"] > 30) & (off["synchronised"] <= 30)).sum()),
            "broken": int(((off["rule"] <= 30) & (off["synchronised"] > 30)).sum()),
            "shapes": len({r[k] for r in rows for k in ("source", "target")})}


def score(args) -> None:
    rows = [json.loads(line) for f in args.files for line in Path(f).read_text().splitlines()]
    by_set: dict = {}
    for r in rows:
        by_set.setdefault((r["dataset"], r["rotate"]), []).append(r)
    for (name, rot), rs in by_set.items():
        s = summary(rs)
        print(f"{name}{' under per-shape random rotations' if rot else ''}: {len(rs)} pairs over {s['shapes']} "
              "shapes; degrees from the oracle: mean, median, pairs over 30, over 90")
        for label, v in s["off"].items():
            print(f"  {label:<24} {v.mean():6.1f} {np.median(v):6.1f} {int((v > 30).sum()):4d} {int((v > 90).sum()):4d}")
        print(f"  overridden {s['applied']}: mended {s['mended']}, broken {s['broken']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("--dataset", required=True)
    c.add_argument("--split", default="train")
    c.add_argument("--edges", type=int, default=0, help="random pairs of the split (0: every pair)")
    c.add_argument("--sample", type=int, default=0, help="with --edges: add the split's spread sample of this many pairs")
    c.add_argument("--rotate", action="store_true")
    c.add_argument("--out", required=True)
    s = sub.add_parser("score")
    s.add_argument("files", nargs="+")
    args = ap.parse_args()
    collect(args) if args.cmd == "collect" else score(args)


if __name__ == "__main__":
    main()
