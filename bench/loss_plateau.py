"""Is there a plateau for a stop rule to see? From stored runs' loss curves: where each fit reached its
lowest loss, and how much the lowest loss still fell after a given iteration.

    python bench/loss_plateau.py --results RESULTS [--method snk] [--after 100 150 200 250]

Uses every finished row of the method whose fit ran its whole iteration budget (a fit stopped early by
`patience` has found its plateau already). Reads rows only; computes nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    from eval import store

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", required=True, type=Path)
    ap.add_argument("--method", default="snk")
    ap.add_argument("--after", type=int, nargs="+", default=[100, 150, 200, 250])
    args = ap.parse_args()
    best, curves, budgets = [], [], set()
    for run in store.read_runs(args.results):
        if run.spec.get("method") != args.method:
            continue
        budget = int(run.spec["config"]["iterations"])
        for row in run.ok:
            curve = np.asarray(row["info"]["loss_curve"]["total"], dtype=float)
            if len(curve) == budget:
                best.append(row["info"]["best_iteration"])
                curves.append(curve)
                budgets.add(budget)
    if not curves:
        raise SystemExit(f"no finished {args.method} row under {args.results} ran its whole iteration budget")
    best = np.asarray(best)
    print(f"{len(curves)} fits of {args.method} that ran their whole budget ({sorted(budgets)} iterations): lowest "
          f"loss at iteration median {np.median(best):.0f}, 10th percentile {np.percentile(best, 10):.0f}, "
          f"earliest {best.min()}")
    for k in args.after:
        drops = [1 - c.min() / c[:k].min() for c in curves if len(c) > k]
        print(f"  after iteration {k}: the lowest loss still fell by a median {100 * np.median(drops):.1f} % "
              f"(10th percentile {100 * np.percentile(drops, 10):.1f} %)")


if __name__ == "__main__":
    main()
