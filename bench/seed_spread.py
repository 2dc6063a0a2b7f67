"""How much the seed moves a method's numbers, and what best-of-N restarts buy, from stored runs that
differ only in `seed` (same method, dataset, split and every other option).

    snk-bench run -d faust --split train --pairs 10 -m snk --set seed=S --results RESULTS   # S = 0, 1, 2
    python bench/seed_spread.py --results RESULTS [--dataset FAUST_r] [--method snk] [--split train]

Per pair: the mean error x100 of each seed, their standard deviation, and the error that
`--set restarts=N` gives from the first seed (seeds seed, ..., seed + N - 1; the fit of lowest own
objective is kept, no ground truth). That choice is computed here from the rows, exactly: a restart
of seed s is the fit of a run with seed s, and a pose contest compares each hypothesis's best of the
restarts, so the kept fit is the one of lowest objective over every seed and hypothesis, which is the
chosen hypothesis of the seed whose row has the lowest objective. On a contested pair that holds only
for rows with `contest_pick=objective`; under the default orientation pick the read-off is exact on
pairs without a contest. Rows must be from one thread a fit (the default), where a seed gives the
same fit every time.

`--pick distortion` / `--pick orientation` read off what a choice by a ground-truth-free diagnostic of
each seed's map would keep instead (exact where no pose contest ran: there a row's map is the chosen
hypothesis's); `--above T` what trying a further seed only while the maps so far have a distortion
above T would keep, and how many fits that costs.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def groups(results: Path, dataset: str, method: str, split: str) -> dict[str, dict[int, dict]]:
    """configuration without the seed -> seed -> pair id -> row (finished pairs only)."""
    from eval import store

    out: dict[str, dict[int, dict]] = defaultdict(dict)
    for run in store.read_runs(results):
        spec = run.spec
        if (spec.get("dataset"), spec.get("method"), spec.get("split")) != (dataset, method, split):
            continue
        config = {k: v for k, v in spec["config"].items() if k != "seed"}
        key = json.dumps({**{k: v for k, v in spec.items() if k != "config"}, "config": config}, sort_keys=True)
        out[key][int(spec["config"]["seed"])] = {r["pair_id"]: r for r in run.ok}
    return out


PICKS = ("objective", "distortion", "orientation")


def pick_value(row: dict, pick: str) -> float:
    """What a restart is chosen by (lower is better): SNK's own objective, or a ground-truth-free
    diagnostic of the row's map (the geodesic distortion, or one minus the orientation score)."""
    if pick == "objective":
        return row["info"]["objective"]
    value = row.get("diagnostics", {}).get(pick)
    if value is None:
        raise SystemExit(f"pair {row['pair_id']}: no {pick} diagnostic stored")
    return 1.0 - value if pick == "orientation" else value


def restart_choice(rows_by_seed: dict[int, dict], first: int, n: int, pick: str = "objective") -> dict:
    """The row that `restarts=n` from seed `first` keeps: the lowest objective among those seeds (or,
    with `pick`, the lowest distortion or the highest orientation score)."""
    candidates = [rows_by_seed[s] for s in range(first, first + n)]
    return min(candidates, key=lambda r: pick_value(r, pick))


def flagged_choice(rows_by_seed: dict[int, dict], first: int, n: int, above: float) -> tuple[dict, int]:
    """(row kept, fits run) when a further seed is tried only while every map so far has a geodesic
    distortion above `above`, at most n seeds, and the lowest distortion is kept."""
    tried = []
    for s in range(first, first + n):
        tried.append(rows_by_seed[s])
        if pick_value(tried[-1], "distortion") <= above:
            break
    return min(tried, key=lambda r: pick_value(r, "distortion")), len(tried)


def report(by_seed: dict[int, dict], picks: tuple[str, ...] = ("objective",), above: tuple[float, ...] = ()) -> None:
    seeds = sorted(by_seed)
    pairs = sorted(set.intersection(*(set(by_seed[s]) for s in seeds)))
    if not pairs:
        print("  no pair finished under every seed")
        return
    first = seeds[0]
    runs_of = [n for n in range(2, len(seeds) + 1) if seeds[:n] == list(range(first, first + n))]
    columns = [(n, pick) for pick in picks for n in runs_of]
    name = lambda n, pick: f"restarts={n}" + ("" if pick == "objective" else f",{pick[:6]}")  # noqa: E731
    head = "".join(f"{'seed ' + str(s):>9}" for s in seeds)
    print(f"  {'pair':<28}{head}{'std':>8}" + "".join(f"{name(n, p):>20}" for n, p in columns)
          + "".join(f"{'dist>' + format(a, 'g'):>12}" for a in above))
    table = {s: [] for s in seeds}
    stds, chosen = [], {c: [] for c in columns}
    flagged = {a: ([], []) for a in above}
    for pid in pairs:
        errs = [by_seed[s][pid]["mean_error_x100"] for s in seeds]
        for s, e in zip(seeds, errs):
            table[s].append(e)
        stds.append(float(np.std(errs, ddof=1)))
        line = f"  {pid:<28}" + "".join(f"{e:9.2f}" for e in errs) + f"{stds[-1]:8.2f}"
        rows = {s: by_seed[s][pid] for s in seeds}
        for n, pick in columns:
            row = restart_choice(rows, first, n, pick)
            chosen[(n, pick)].append(row["mean_error_x100"])
            line += f"{row['mean_error_x100']:20.2f}"
        for a in above:
            row, fits = flagged_choice(rows, first, len(seeds), a)
            flagged[a][0].append(row["mean_error_x100"])
            flagged[a][1].append(fits)
            line += f"{row['mean_error_x100']:9.2f} ({fits})"
        print(line)
    means = [float(np.mean(table[s])) for s in seeds]
    print(f"  {'mean':<28}" + "".join(f"{m:9.2f}" for m in means) + f"{np.mean(stds):8.2f}"
          + "".join(f"{np.mean(chosen[c]):20.2f}" for c in columns)
          + "".join(f"{np.mean(flagged[a][0]):9.2f} ({np.mean(flagged[a][1]):.1f})" for a in above))
    if above:
        print(f"  dist>T: a further seed (up to {len(seeds)}) only while every map so far has distortion above T, "
              "the lowest distortion kept; in brackets the fits run (a pair's, then the mean)")
    print(f"  {len(pairs)} pairs x {len(seeds)} seeds: per-pair standard deviation mean {np.mean(stds):.2f}, "
          f"median {np.median(stds):.2f}, largest {max(stds):.2f}; the mean over the pairs moves by "
          f"{max(means) - min(means):.2f} between seeds (std {np.std(means, ddof=1):.2f})")
    best = np.mean([min(by_seed[s][pid]["mean_error_x100"] for s in seeds) for pid in pairs])
    print(f"  for reference, the best seed of each pair picked with the ground truth: {best:.2f}")
    threads = {r["info"].get("threads") for s in seeds for r in by_seed[s].values()}
    if threads != {1}:
        print(f"  warning: fits ran on {sorted(threads)} threads; restarts are exact only on one thread")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", required=True, type=Path)
    ap.add_argument("--dataset", default="FAUST_r", help="the dataset's name as stored (FAUST_r, SCAPE_r, ...)")
    ap.add_argument("--method", default="snk")
    ap.add_argument("--split", default="train")
    ap.add_argument("--pick", action="append", choices=PICKS, default=None,
                    help="what restarts are chosen by (repeatable; default: objective, SNK's own loss)")
    ap.add_argument("--above", action="append", type=float, default=[],
                    help="also: a further seed only while the distortion stays above this (repeatable)")
    args = ap.parse_args()
    found = {k: v for k, v in groups(args.results, args.dataset, args.method, args.split).items() if len(v) > 1}
    if not found:
        raise SystemExit(f"no runs of {args.method} on {args.dataset} {args.split} under {args.results} "
                         "that differ only in seed")
    for key, by_seed in found.items():
        config = json.loads(key)["config"]
        print(f"{args.method} on {args.dataset} {args.split}, align={config.get('align')}, "
              f"seeds {sorted(by_seed)}:")
        report(by_seed, tuple(args.pick or ["objective"]), tuple(args.above))


if __name__ == "__main__":
    main()
