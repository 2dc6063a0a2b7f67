"""How well does the map synchronisation (`map_sync`, eval.map_sync) choose? For a synchronised run:
the pairwise run's mean, the synchronised mean, the mean of the best candidate of each pair (the lowest
error among the own map and its compositions: needs the truth), and the pairs it mends (over 5 before,
within after) and breaks.

    SNK_BENCH_DATA=DATA python bench/map_sync.py --results RESULTS --dataset faust --method snk [--split train] \
        [--shapes K [--outside K0[,K1]] [--as-split] [--jobs J]] [--mode distortion|pose] [--turned SEED] [--set KEY=VALUE ...]

The run is the one `snk-bench run -d D -m M --set map_sync=MODE [--set ...]` stores. `--shapes K`
first runs it (the pairwise run, then the step) on every pair among K shapes spread over the split (a
training clique: a spread sample of pairs would give the step few compositions), and reads off those
pairs; `--outside K0` spreads the K shapes over those outside the K0-shape clique instead (a second,
disjoint clique; `--outside K0,K1` outside both the K0-shape clique and the K1-shape clique spread over
what the first left, a third; `--as-split` runs the clique as a split of its own, so that the pose
synchronisation's graph is its pairs, as on a test split of its size). `--turned SEED` does the same on bench/invariance.py's copy of the dataset with every shape
turned by its own seeded rotation (regime ii; written to RESULTS/turned-data). Reading the best
candidate's error chooses nothing: the step never reads the truth, and the best
candidate only says how much room the choice leaves.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def subset_dataset(entry: dict, root: Path, results: Path, names: list) -> tuple[str, Path]:
    """(name, data root) of a dataset holding only the shapes `names` of `entry`'s (links to its meshes
    and ground truth under RESULTS/subset-data, written where missing), every split of it all of them,
    and its protocol entry made visible to this process and the workers it starts (SNK_BENCH_PROTOCOLS).
    A split of a few shapes, as a test split is: the steps that read a whole split (the pose
    synchronisation's graph) then see only these shapes' pairs."""
    from eval import datasets as ds

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from invariance import copied_protocol, write_protocol

    if entry.get("layout") != "off_corres":
        raise SystemExit(f"{entry['name']}: --as-split needs an off/corres layout")
    dest = results / "subset-data"
    name = f"{entry['name']}_{len(names)}of_{names[0]}-{names[-1]}"
    src = ds.dataset_dir(entry, root)
    (dest / name / "off").mkdir(parents=True, exist_ok=True)
    for n in names:
        link = dest / name / "off" / f"{n}.off"
        if not link.exists():
            link.symlink_to((src / "off" / f"{n}.off").resolve())
    if not (dest / name / "corres").exists():
        (dest / name / "corres").symlink_to((src / "corres").resolve())
    text = copied_protocol(entry, name, drop=("test =", "train =", "test=", "train="))
    write_protocol(dest, name, text.replace("[split]", "[split]\ntrain = { all = true }\ntest = { all = true }"))
    return name, dest


def main() -> None:
    from eval import datasets as ds
    from eval.cli import parse_sets
    from eval.evaluate import pair_scorer
    from eval.map_sync import OWN, both_ways, candidates, stored_legs
    from eval.plan import pairwise_plan
    from eval.runner import execute, plan_run
    from eval.store import read_run

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", required=True)
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--method", default="snk")
    ap.add_argument("--split", default="test")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--shapes", type=int, default=None, help="run every pair among this many spread shapes first")
    ap.add_argument("--outside", default="0",
                    help="with --shapes: spread them over the shapes outside the clique of this many (a disjoint "
                         "clique); K0,K1: outside the K0-shape clique and the K1-shape clique spread over the rest")
    ap.add_argument("--as-split", action="store_true",
                    help="with --shapes: run the clique as a split of its own (a copy of links under RESULTS/subset-data), "
                         "so that the split-wide steps see its shapes alone, as on a test split of that size")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--mode", default="distortion", help="the map_sync rule (distortion, pose)")
    ap.add_argument("--turned", type=int, default=None, metavar="SEED",
                    help="on bench/invariance.py's copy with every shape turned by a random rotation (regime ii)")
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    dataset, data_root = args.dataset, None
    if args.turned is not None:
        from invariance import turned_dataset
        from protocols import get_protocol

        dataset, data_root = turned_dataset(get_protocol(args.dataset), ds.data_root(), Path(args.results), args.turned)
    plan = plan_run(dataset, args.method, {**parse_sets(args.sets), "map_sync": args.mode},
                    out=args.results, data_root=data_root, split=args.split)
    if args.shapes:
        from turn_vote import clique_pairs

        plan.pairs = clique_pairs(plan.pairs, args.shapes, tuple(int(k) for k in args.outside.split(",")))
        if args.as_split:  # the clique as a split of its own: the pose synchronisation's graph is its pairs
            names = sorted({s for p in plan.pairs for s in (p.shape1, p.shape2)})
            dataset, data_root = subset_dataset(plan.entry, plan.root, Path(args.results), names)
            plan = plan_run(dataset, args.method, {**parse_sets(args.sets), "map_sync": args.mode},
                            out=args.results, data_root=data_root, split=args.split)
        execute(plan, jobs=args.jobs)
    own = pairwise_plan(plan)
    chosen = {p.id for p in plan.pairs}
    rows = {r["pair_id"]: r for r in read_run(plan.rdir).ok if r["pair_id"] in chosen}
    if not rows:
        raise SystemExit(f"{plan.rdir}: no synchronised rows; run snk-bench run ... --set map_sync={args.mode} first")
    _, _, maps, shapes = stored_legs(own, lambda n: ds.load_shape(plan.entry, plan.root, n))
    verts = {n: s.verts for n, s in shapes.items()}
    legs = both_ways(maps, verts)  # every leg inverted once, as the step does
    by_id = {p.id: p for p in ds.all_pairs(plan.entry, plan.root, args.split)[0]}
    own_err, kept_err, best_err = [], [], []
    for pid, r in sorted(rows.items()):
        pair = by_id[pid]
        errors = pair_scorer(plan.entry, plan.root, pair, shapes[r["shape1"]], ds.pair_truth(plan.entry, plan.root, pair),
                             plan.geodesic)
        cands = candidates(legs, verts, r["shape2"], r["shape1"])
        own_err.append(r["info"]["map_sync"]["own"]["mean_error_x100"])
        kept_err.append(r["mean_error_x100"])
        best_err.append(min(100 * errors(m).mean() for m in cands.values()))
    own_err, kept_err, best_err = map(np.asarray, (own_err, kept_err, best_err))
    moved = sum(r["info"]["map_sync"]["kept"] != OWN for r in rows.values())
    print(f"{plan.entry['name']} {args.split}, {len(rows)} pairs over {len(shapes)} shapes, {args.method}: mean x100 "
          "(median pair, pairs over 5)")
    for label, v in (("pairwise", own_err), (f"map_sync={args.mode}", kept_err), ("best candidate (truth)", best_err)):
        print(f"  {label:<24} {v.mean():6.2f} ({np.median(v):5.2f}, {int((v > 5).sum())})")
    print(f"  compositions kept on {moved} pairs; mended {int(((own_err > 5) & (kept_err <= 5)).sum())}, "
          f"broken {int(((own_err <= 5) & (kept_err > 5)).sum())}; "
          f"lower by over 1 on {int((kept_err < own_err - 1).sum())}, higher by over 1 on {int((kept_err > own_err + 1).sum())}")
    stored = json.loads((plan.rdir / "map_sync.json").read_text())
    agreement, apart = stored.get("agreement"), stored.get("pose_sync_degrees")
    if agreement:  # map_sync=pose: the shapes whose maps the collection's pose agrees with least (no truth)
        low = sorted(agreement.items(), key=lambda kv: kv[1])[:5]
        print(f"  maps agreeing with the collection's pose: {np.mean(list(agreement.values())):.2f} a shape; lowest "
              + ", ".join(f"{n} {v:.2f}" for n, v in low))
    if apart:  # and those the maps place farthest from the pose synchronisation's pose (no truth)
        far = sorted(apart.items(), key=lambda kv: -kv[1])[:5]
        print("  degrees from the pose synchronisation's pose: farthest " + ", ".join(f"{n} {v:.0f}" for n, v in far))


if __name__ == "__main__":
    main()
