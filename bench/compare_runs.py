"""Variants of one method pair by pair, from stored runs: the table a choice of defaults is made from.

    snk-bench run -d faust --split train --pairs 8 -m snk [--set KEY=VALUE ...] --results RESULTS   # each variant
    python bench/compare_runs.py --results RESULTS [--results results] --dataset FAUST_r [--method snk] [--split train] [--reference KEY] \
        [--keys KEY,KEY] [--pick-with I]

Every stored run of the method on that dataset and split is a column, labelled by the options in which it
differs from the reference, column [0]: the run of key KEY (its folder's name), or else the run of the
method's current defaults (the key `snk-bench run` would give it), or else the closest to them.
`--results` may be given more than once (a shipped folder among them): each run is then named by its
folder and key, so that a rerun of a shipped row on another machine is compared with it pair by pair. Per
pair the mean error x100, then over the pairs every run finished the mean, the median, the median of the
pair ratios to the reference, how many pairs are within 10 % of it (or better), how many are lower and
higher than it by more than 2, the standard deviation of the pair differences and the 95 % interval of
their mean (a paired bootstrap: what another seed or machine moves), the mean seconds a pair (as stored:
a timing only where the runs had the machine to themselves) and the mean fit iterations. `--keys` keeps
only the runs of those keys.

`--pick-with I` (repeatable) adds what a rule that runs both the reference and column [I] and keeps one
map per pair would give, without ground truth: the map of lower geodesic distortion, the map of
higher orientation score (the rows' `diagnostics`); and, for reference, the better map by the truth.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path


def label(cfg: dict, ref: dict) -> str:
    diff = {k: v for k, v in cfg.items() if ref.get(k) != v}
    missing = [k for k in ref if k not in cfg]
    text = ",".join(f"{k}={v}" for k, v in sorted(diff.items()))
    return text + ("" if not missing else (" " if text else "") + "(without " + ",".join(sorted(missing)) + ")")


PICKS = ("lower distortion", "higher orientation", "lower error (truth)")
CONTEST_PICK_OF = {"lower distortion": "distortion", "higher orientation": "orientation"}


def prefers(by: str, a: dict, b: dict) -> bool:
    """Whether the pick `by` (PICKS) keeps row b's map over row a's (a on ties): the diagnostics' picks
    are the harness's own contest rule (eval.align.contest_winner), the last one reads the truth."""
    from eval.align import contest_winner

    if by in CONTEST_PICK_OF:
        return contest_winner(CONTEST_PICK_OF[by], {}, {"a": a["diagnostics"], "b": b["diagnostics"]}) == "b"
    return b["mean_error_x100"] < a["mean_error_x100"]


def default_key(dataset: str, method: str, split: str) -> str | None:
    """The run key a run of the method's current defaults gets on this dataset and split (None where
    the dataset cannot be planned here, e.g. its data are absent)."""
    import tempfile

    from eval.runner import plan_run

    try:
        with tempfile.TemporaryDirectory() as tmp:
            return plan_run(dataset, method, {}, split=split, out=tmp).rdir.name
    except Exception:
        return None


def bootstrap_interval(diffs: list[float], draws: int = 10000, seed: int = 0) -> tuple[float, float]:
    """The 95 % interval of the mean of paired differences, by resampling the pairs (seeded): the run
    summaries' bootstrap (eval.metrics.bootstrap_ci), every pair weighed alike."""
    import numpy as np

    from eval.metrics import bootstrap_ci

    ci = bootstrap_ci(diffs, np.ones(len(diffs)), n_boot=draws, seed=seed)
    return tuple(ci) if ci else (float(diffs[0]), float(diffs[0]))  # one pair: its own difference


def differences(cfg: dict, defaults: dict) -> int:
    """How many options a run's configuration sets otherwise than the defaults, or lacks (a run stored
    before an option existed)."""
    return sum(defaults.get(k) != v for k, v in cfg.items()) + sum(k not in cfg for k in defaults)


def main() -> None:
    from eval import store

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", required=True, action="append", help="a results or shipped folder (repeatable)")
    ap.add_argument("--dataset", required=True, help="the stored name, e.g. FAUST_r")
    ap.add_argument("--method", default="snk")
    ap.add_argument("--split", default="train")
    ap.add_argument("--reference", default=None, help="run key (results folder name) of column [0]")
    ap.add_argument("--keys", default=None, help="only the runs of these keys (comma-separated folder names)")
    ap.add_argument("--pick-with", type=int, action="append", default=[], metavar="I",
                    help="also the per-pair pick between column [0] and column [I] (repeatable)")
    args = ap.parse_args()
    runs = [r for folder in args.results for r in store.read_runs(Path(folder))
            if (r.spec.get("dataset"), r.spec.get("method"), r.spec.get("split")) == (args.dataset, args.method, args.split)
            and r.ok and (not args.keys or r.rdir.name in args.keys.split(","))]
    if not runs:
        raise SystemExit(f"no finished {args.method} rows of {args.dataset} ({args.split}) under {', '.join(args.results)}")
    key = args.reference or default_key(args.dataset, args.method, args.split)
    from eval.matchers import resolve_config

    defaults = resolve_config(args.method)
    runs.sort(key=lambda r: (r.rdir.name != key, differences(r.spec["config"], defaults), -len(r.ok), str(r.rdir)))
    if args.reference and runs[0].rdir.name != args.reference:
        raise SystemExit(f"no run {args.reference} among them")
    ref = runs[0].spec["config"]
    rows = [{row["pair_id"]: row for row in r.ok} for r in runs]
    for i, r in enumerate(runs):
        name = f"{r.rdir.parents[2]}: {r.rdir.name}" if len(args.results) > 1 else r.rdir.name
        print(f"[{i}] {label(r.spec['config'], ref) if i else 'reference'}  ({name}, {len(r.ok)} pairs)")
    pairs = sorted(set().union(*rows))
    print(f"{'pair':<30}" + "".join(f"{'[' + str(i) + ']':>9}" for i in range(len(runs))))
    for pid in pairs:
        print(f"{pid:<30}" + "".join(f"{r[pid]['mean_error_x100']:9.2f}" if pid in r else f"{'-':>9}" for r in rows))
    common = [pid for pid in pairs if all(pid in r for r in rows)]
    if not common:
        print("no pair finished in every run")
        return
    err = [[r[pid]["mean_error_x100"] for pid in common] for r in rows]
    ratios = [[e / e0 for e, e0 in zip(es, err[0])] for es in err]

    def line(name, values, fmt="9.2f"):
        print(f"{name:<30}" + "".join(f"{v:{fmt}}" for v in values))

    line(f"mean ({len(common)} pairs)", [statistics.mean(e) for e in err])
    line("median", [statistics.median(e) for e in err])
    line("median pair ratio to [0]", [statistics.median(q) for q in ratios], "9.3f")
    line("pairs within 10 % of [0]", [sum(x <= 1.1 for x in q) for q in ratios], "9d")
    diffs = [[e - e0 for e, e0 in zip(es, err[0])] for es in err]
    line("lower than [0] by over 2", [sum(d < -2 for d in ds) for ds in diffs], "9d")
    line("higher than [0] by over 2", [sum(d > 2 for d in ds) for ds in diffs], "9d")
    line("sd of the difference to [0]", [statistics.pstdev(ds) for ds in diffs])
    bounds = [bootstrap_interval(ds) for ds in diffs]
    line("mean diff. to [0], 95 % from", [b[0] for b in bounds])
    line("                   95 % to", [b[1] for b in bounds])
    line("seconds a pair", [statistics.mean(r[pid]["timings"]["total_s"] for pid in common) for r in rows], "9.1f")
    line("iterations", [statistics.mean(r[pid]["info"].get("iterations", 0) for pid in common) for r in rows], "9.0f")
    for i in args.pick_with:
        if not 0 < i < len(rows):
            raise SystemExit(f"--pick-with {i}: no column [{i}] (columns 1 to {len(rows) - 1})")
        both = [(rows[0][pid], rows[i][pid]) for pid in common]
        print(f"[0] or [{i}], a map a pair kept by:")
        for by in PICKS:
            kept = [b if prefers(by, a, b) else a for a, b in both]
            took = sum(k is b for k, (_, b) in zip(kept, both))
            print(f"  {by:<28}{statistics.mean(k['mean_error_x100'] for k in kept):9.2f}   ([{i}] on {took} of {len(both)})")


if __name__ == "__main__":
    main()
