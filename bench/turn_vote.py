"""The half-turn vote on training pairs: every pair among a few shapes of a split, each contested between
its pose and the half-turn about the target's long axis (`snk --set pose_contest=turns`), then each
contest settled by the run's own pick, by the vote over all of the pairs (eval.pose_sync.voted_picks),
by the better fit (ground truth) and without the contest.

    SNK_BENCH_DATA=DATA OMP_NUM_THREADS=1 python bench/turn_vote.py --dataset scape --split train --shapes 8 \
        [--rotate] [--seed 7] [--jobs 1] [--set KEY=VALUE ...] [--reuse RUN_FOLDER] --results RESULTS

The vote needs a graph in which each shape meets several others, which a spread sample of a split's
pairs does not give; so the run holds every pair among `--shapes` shapes spread over the split's list
(8 shapes: 28 pairs, two or three SNK fits each, after the split's pose synchronisation). `--rotate`
runs on a copy with every shape turned by its own seeded rotation (bench/invariance.py; regime ii, as
SHREC'19 is stored). Rows go under RESULTS like any run's, so the script resumes. `--set` runs the same
pairs under other options (`--set pose_contest=far`: the default, to compare with; without contests it
prints the run's mean alone); `--reuse` is `run --reuse`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def spread(names: list, k: int) -> list:
    """`k` of the sorted `names`, spread evenly over them (the first and the last included)."""
    import numpy as np

    return [names[i] for i in np.unique(np.round(np.linspace(0, len(names) - 1, k)).astype(int))]


def clique_pairs(pairs: list, k: int, outside: int | tuple = 0) -> list:
    """The pairs among `k` shapes spread evenly over the (sorted) shapes of `pairs`; with `outside`, over
    the shapes left once the `outside`-shape clique is taken out (a second clique, disjoint from the first).
    A tuple of sizes takes out each clique in turn, each spread over what the earlier ones left (a third
    clique disjoint from the first two, and so on)."""
    names = sorted({s for p in pairs for s in (p.shape1, p.shape2)})
    for size in (outside,) if isinstance(outside, int) else outside:
        if size:
            taken = set(spread(names, size))
            names = [n for n in names if n not in taken]
    keep = set(spread(names, k))
    return [p for p in pairs if p.shape1 in keep and p.shape2 in keep]


def main() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from invariance import turned_dataset
    from pose_gap import contest_readoff, print_picks

    from eval import datasets as ds
    from eval.cli import parse_sets
    from eval.runner import RunOptions, execute, plan_run
    from eval.store import read_run
    from protocols import get_protocol

    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="scape")
    ap.add_argument("--split", default="train")
    ap.add_argument("--shapes", type=int, default=8)
    ap.add_argument("--rotate", action="store_true")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--results", required=True)
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--reuse", default=None, help="a run folder to read fits from (run --reuse)")
    args = ap.parse_args()
    results, entry, data_root = Path(args.results), get_protocol(args.dataset), None
    name = entry["name"]
    if args.rotate:
        name, turned_root = turned_dataset(entry, ds.data_root(), results, args.seed)
        data_root = str(turned_root)
    sets = {"pose_contest": "turns", **parse_sets(args.sets)}
    options = RunOptions(jobs=args.jobs, reuse=Path(args.reuse) if args.reuse else None)
    plan = plan_run(name, "snk", sets, out=results, data_root=data_root, split=args.split, options=options)
    plan.pairs = clique_pairs(plan.pairs, args.shapes)
    execute(plan, jobs=args.jobs)
    chosen = {p.id for p in plan.pairs}
    rows = [r for r in read_run(plan.rdir).ok if r["pair_id"] in chosen]
    readoff = contest_readoff(rows)
    contests = next(iter(readoff.values()))["contests"]
    if not contests:
        print(f"{name} {args.split}, {len(rows)} pairs among {args.shapes} shapes, {sets}: mean x100 "
              f"{sum(r['mean_error_x100'] for r in rows) / len(rows):.2f} (no contest)")
        return
    print(f"{name} {args.split}, {len(rows)} pairs among {args.shapes} shapes ({contests} contested), mean x100:")
    print_picks(readoff)


if __name__ == "__main__":
    main()
