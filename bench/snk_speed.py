"""SNK against a reference SNK on the same pairs: time per iteration (split by stage), iterations, time per
pair (split into alignment, preprocessing, fit loop and output), peak memory, mean error, and the ratios.

    SNK_BENCH_DATA=/path/to/data python bench/snk_speed.py [--dataset fixture] [--pair A,B ... | --pairs N]
        [--split test] [--reference snk-faithful|snk] [--reference-set KEY=VALUE ...] [--reference-out DIR]
        [--fast-set KEY=VALUE ...] [--fast-out DIR] [--probe-iterations 20] [--threads 2]

Each run is a `snk-bench run` in a fresh process with an empty operator cache (so preprocessing is
paid and each peak is its own). With `--reference snk-faithful` (the default):
  1. faithful probe: `snk-faithful` for --probe-iterations iterations, the seconds per iteration and
     the stage split of the faithful mode on this machine now;
  2. faithful: `snk-faithful` in full (1000 iterations or the early stop). At about an hour a pair on
     a CPU, point --reference-out at the results folder of an earlier faithful run: finished pairs are
     read from there (their time is the time they took then) and only missing pairs are computed;
  3. fast: `snk` in full, computed now, or read from --fast-out where that folder has the pair (for
     a table of errors from stored runs; their seconds are then the stored runs' own).
With `--reference snk`, the reference is `snk` itself with --reference-set (an earlier set of defaults,
spelled out), against `snk` with --fast-set: the ratio of a change of the defaults on the same pairs,
in one command (no probe).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

STAGES = ("feature nets", "fmap layer", "soft maps", "encoder", "decoder", "losses", "primo", "backward", "optimiser")


def run(method: str, args, out: str, sets: list[str], cache: str, pairs: list | None = None) -> list[dict]:
    """`snk-bench run` of METHOD in a fresh process per pair (each with its own empty operator cache)."""
    from eval import store
    from eval.cli import parse_sets
    from eval.runner import plan_run

    rows = []
    for i, pair in enumerate(pairs or args.pair or [None]):
        cmd = [sys.executable, "-m", "eval.cli", "run", "-d", args.dataset, "-m", method, "--split", args.split,
               "--results", out, "--no-plot"]
        cmd += ["--pair", pair] if pair else (["--pairs", str(args.pairs)] if args.pairs else [])
        cmd += [a for s in sets for a in ("--set", s)]
        env = {**os.environ, "SNK_BENCH_CACHE": f"{cache}-{i}", "SNK_BENCH_QUIET": "1"}
        if args.threads:
            env["OMP_NUM_THREADS"] = str(args.threads)
        res = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if res.returncode != 0:
            sys.exit(f"{method} failed:\n{res.stderr[-2000:]}")
        plan = plan_run(args.dataset, method, parse_sets(tuple(sets)),
                        None if pair else args.pairs, pair, out=Path(out), split=args.split)
        wanted = {p.id for p in plan.pairs}
        rows += [r for r in store.load_rows(plan.rdir) if r["pair_id"] in wanted]
    failed = [r["pair_id"] for r in rows if r["status"] != "ok"]
    if failed:
        sys.exit(f"{method}: pairs failed: {failed}")
    return rows


def summary(rows: list[dict]) -> dict:
    mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
    its = [r["info"]["iterations"] for r in rows]
    split = {"align": mean([r["info"].get("align_s", 0.0) for r in rows]),
             "preprocess": mean([r["timings"]["preprocess_s"] for r in rows]),
             "fit loop": mean([r["info"]["loop_s"] for r in rows]), "output": mean([r["info"]["output_s"] for r in rows])}
    split["other"] = mean([r["timings"]["total_s"] for r in rows]) - sum(split.values())
    return {"s_per_it": mean([r["info"]["loop_s"] for r in rows]) / mean(its), "split": split, "iterations": mean(its),
            "s_per_pair": mean([r["timings"]["total_s"] for r in rows]), "peak_mb": max(r["peak_rss_mb"] for r in rows),
            "error": mean([r["mean_error_x100"] for r in rows]), "threads": rows[0]["info"].get("threads"),
            "stages": {k: mean([r["info"].get("stage_s", {}).get(k, 0.0) / r["info"]["iterations"] for r in rows])
                       for k in STAGES}, "fit_vertices": rows[0]["info"].get("fit_vertices")}


def print_pairs(ref_rows: list[dict], fast_rows: list[dict], ref: str = "faithful") -> None:
    """Pair by pair: mean (median) error of each mode, their ratio, and how many pairs fast is within 10 %."""
    by_id = {r["pair_id"]: r for r in ref_rows}
    print(f"{'pair':<28}{ref:>16}{'fast':>16}{'fast/' + ref:>15}{ref + ' its':>14}{'fast s':>8}")
    ratios = []
    for r in fast_rows:
        f = by_id[r["pair_id"]]
        ratios.append(r["mean_error_x100"] / f["mean_error_x100"])
        print(f"{r['pair_id']:<28}{f['mean_error_x100']:9.2f} ({f['median_error_x100']:4.2f}){r['mean_error_x100']:9.2f} "
              f"({r['median_error_x100']:4.2f}){ratios[-1]:15.3f}{f['info']['iterations']:14d}{r['timings']['total_s']:8.1f}")
    means = [sum(r["mean_error_x100"] for r in rows) / len(rows) for rows in (ref_rows, fast_rows)]
    print(f"{'mean':<28}{means[0]:16.2f}{means[1]:16.2f}{means[1] / means[0]:15.3f}")
    print(f"median of the pair ratios {sorted(ratios)[len(ratios) // 2]:.3f}; fast within 10 % of {ref} "
          f"(or better) on {sum(x <= 1.1 for x in ratios)} of {len(ratios)} pairs")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default="fixture")
    ap.add_argument("--pair", action="append", default=None,
                    help="A,B; repeat for a sample (default: all pairs of the split, or --pairs N of them)")
    ap.add_argument("--pairs", type=int, default=None)
    ap.add_argument("--split", default="test")
    ap.add_argument("--probe-iterations", type=int, default=20)
    ap.add_argument("--reference", choices=("snk-faithful", "snk"), default="snk-faithful")
    ap.add_argument("--reference-out", "--faithful-out", dest="reference_out", default=None,
                    help="results folder holding (or to hold) the reference rows")
    ap.add_argument("--fast-out", default=None, help="results folder holding (or to hold) the fast rows")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--reference-set", "--faithful-set", dest="reference_set", action="append", default=[],
                    metavar="KEY=VALUE", help="options for the reference run (the default is its method's own)")
    ap.add_argument("--fast-set", action="append", default=[], metavar="KEY=VALUE", help="options for the fast run")
    args = ap.parse_args()

    faithful_ref = args.reference == "snk-faithful"
    ref = "faithful" if faithful_ref else "reference"
    with tempfile.TemporaryDirectory() as tmp:
        def fresh(name):
            return os.path.join(tmp, name + "-cache"), os.path.join(tmp, name + "-results")

        if faithful_ref:
            cache, out = fresh("probe")
            probe = summary(run("snk-faithful", args, out, [f"iterations={args.probe_iterations}", "patience=100000"],
                                cache, pairs=args.pair[:1] if args.pair else None))
        cache, out = fresh("reference")
        ref_rows = run(args.reference, args, args.reference_out or out, args.reference_set, cache)
        cache, out = fresh("fast")
        fast_rows = run("snk", args, args.fast_out or out, args.fast_set, cache)
        reference, fast = summary(ref_rows), summary(fast_rows)

    n = ", ".join(args.pair) if args.pair else (f"{args.pairs} pairs" if args.pairs else "all pairs")
    print(f"SNK {ref} ({args.reference} {' '.join(args.reference_set)}) vs fast (snk {' '.join(args.fast_set)}) on "
          f"{args.dataset} ({args.split}: {n}); {os.cpu_count()} cores, threads {fast['threads']}; fast mode fits on "
          f"{fast['fit_vertices']} vertices")
    print(f"{'':<22}{'s/it':>8}{'its':>7}{'s/pair':>9}{'peak MB':>9}{'mean x100':>11}")
    table = ([(f"faithful probe ({args.probe_iterations} it)", probe)] if faithful_ref else []) + [
        (ref + (" (stored)" if args.reference_out else ""), reference),
        ("fast" + (" (stored)" if args.fast_out else ""), fast)]
    for label, s in table:
        print(f"{label:<22}{s['s_per_it']:8.3f}{s['iterations']:7.0f}{s['s_per_pair']:9.1f}{s['peak_mb']:9.0f}"
              f"{s['error']:11.2f}")
    print("seconds a pair:        " + "".join(f"{k:>11}" for k in reference["split"]))
    for label, s in table[-2:]:
        print(f"  {label:<20}" + "".join(f"{v:11.1f}" for v in s["split"].values()))
    # The faithful mode's seconds per iteration come from its probe, measured now: a resumed stored run's
    # wall time covers only its last process, while its iterations' seconds cover every process.
    per_it = probe if faithful_ref else reference
    projected = ""
    if faithful_ref:
        pair_s = probe["s_per_it"] * reference["iterations"] + (probe["s_per_pair"] - probe["s_per_it"] * probe["iterations"])
        print(f"faithful per pair at the probe's s/it and the faithful run's iterations: {pair_s:.1f} s")
        projected = f"{fast['s_per_pair'] / pair_s:.4f} (vs projected), "
    print(f"ratios fast / {ref}: s/it {fast['s_per_it'] / per_it['s_per_it']:.3f}{' (vs probe)' if faithful_ref else ''}, "
          f"iterations {fast['iterations'] / reference['iterations']:.3f}, s/pair {projected}"
          f"{fast['s_per_pair'] / reference['s_per_pair']:.4f} (vs {'stored' if args.reference_out else 'measured'}), "
          f"peak {fast['peak_mb'] / reference['peak_mb']:.2f}, error {fast['error'] / reference['error']:.3f}")
    if len(fast_rows) > 1:
        print_pairs(ref_rows, fast_rows, ref)
    print("stage split, s/iteration:   " + "  ".join(f"{k}" for k in STAGES))
    for label, s in [("faithful probe" if faithful_ref else ref, per_it), ("fast" + (" (stored)" if args.fast_out else ""), fast)]:
        print(f"  {label:<15}" + "  ".join(f"{s['stages'][k]:.3f}" for k in STAGES))
    print(json.dumps({**({"probe": probe} if faithful_ref else {}), ref: reference, "fast": fast}))


if __name__ == "__main__":
    main()
