"""How many SNK iterations a result needs: the final error (after the output map and its ZoomOut) of the
lowest-loss outputs at several iteration counts of one fit, per pair of a training sample.

    SNK_BENCH_DATA=/path/to/data python bench/snk_iterations.py --dataset faust --pairs 8 \
        [--align oracle] [--seeds 0 1 2] [--set key=value ...] [--at 50 100 150 200 250 300] --out FILE.jsonl

One fit per pair and seed, with snapshots of its best outputs at the iteration counts of --at; each is
turned into a point map exactly as the `snk` matcher does and scored. Rows are appended to --out, one
JSON line per pair, seed and variant, and rows already there are not recomputed (the script resumes).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def score(entry, root, pair, shape1, p2p_21, truth) -> float:
    from eval.evaluate import pair_scorer

    return float(100 * pair_scorer(entry, root, pair, shape1, truth)(p2p_21).mean())


def main() -> None:
    from eval import datasets as ds
    from eval.align import align_source, oracle_rotation, resolve_prior, rigid_rotation, rotation_angle
    from eval.cli import parse_sets
    from eval.matchers import resolve_config
    from protocols import get_protocol
    from snk.matcher import fit_copies, output_map

    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="faust")
    ap.add_argument("--split", default="train")
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--align", default="oracle")
    ap.add_argument("--prior", default="protocol", help="align_prior for --align auto (protocol, facing, upright, none)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--at", type=int, nargs="+", default=[50, 100, 150, 200, 250, 300])
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    sets = parse_sets(tuple(args.sets))  # rejects malformed items as the CLI does
    entry, root = get_protocol(args.dataset), ds.data_root()
    pairs = ds.spread_sample(ds.all_pairs(entry, root, args.split)[0], args.pairs)
    out = Path(args.out)
    done = set()
    if out.is_file():
        for line in out.read_text().splitlines():
            r = json.loads(line)
            done.add((r["pair"], r["seed"], json.dumps(r["sets"], sort_keys=True), r["align"]))
    align_label = args.align + ("/" + args.prior if args.align == "auto" else "")
    for p in pairs:
        s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
        truth = ds.pair_truth(entry, root, p)
        s1a, s2a, align_info = align_source(args.align, s1, s2, truth, resolve_prior(args.prior, entry))
        for seed in args.seeds:
            key = (p.id, seed, json.dumps(sets, sort_keys=True), align_label)
            if key in done:
                continue
            cfg = resolve_config("snk", {**sets, "seed": seed, "iterations": max(args.at)})
            t0 = time.perf_counter()
            res = fit_copies(s1a, s2a, cfg, snapshots=tuple(args.at))
            fit_s = time.perf_counter() - t0
            errors = {}
            for at in args.at:
                snap = res["fit"]["snapshots"].get(at, res["fit"])  # a fit stopped early: its final best
                p2p_21, _ = output_map(s1a, s2a, res["c1"], res["c2"], snap["X3"], snap["C12"], cfg)
                errors[at] = score(entry, root, p, s1, p2p_21, truth)
            # how far a rigid fit on the final map lands from the oracle (would a second pass fix the pose?)
            R_oracle = oracle_rotation(s1.verts_unit, s2.verts_unit, truth)
            R_used = rigid_rotation(s2.verts_unit, s2a.verts_unit) if s1a is s1 else None
            R_refit = rigid_rotation(s2.verts_unit, s1.verts_unit[p2p_21])
            info = res["fit"]["info"]
            row = {"dataset": entry["name"], "pair": p.id, "seed": seed, "sets": sets, "align": align_label,
                   "errors": errors, "iterations": info["iterations"], "best_iteration": info["best_iteration"],
                   "fit_s": fit_s, "s_per_it": info["seconds_per_iteration"], "best_loss": info["best_loss"],
                   "pose_degrees_from_oracle": None if R_used is None else rotation_angle(R_used.T @ R_oracle),
                   "refit_degrees_from_oracle": rotation_angle(R_refit.T @ R_oracle),
                   "align_choice": align_info.get("align_choice")}
            with out.open("a") as fh:
                fh.write(json.dumps(row) + "\n")
            print(f"{p.id} seed {seed}: " + " ".join(f"{a}:{e:.2f}" for a, e in errors.items())
                  + f"  ({info['iterations']} its, {info['seconds_per_iteration']:.3f} s/it)", flush=True)
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    rows = [r for r in rows if r["sets"] == sets and r["align"] == align_label and r["dataset"] == entry["name"]]
    if rows:
        print(f"{entry['name']} {args.split}, {len(rows)} fits, align={align_label}, sets={sets}: mean error x100 by iterations")
        for at in args.at:
            print(f"  {at:>5} iterations: {np.mean([r['errors'][str(at)] if str(at) in r['errors'] else r['errors'][at] for r in rows]):6.2f}")


if __name__ == "__main__":
    main()
