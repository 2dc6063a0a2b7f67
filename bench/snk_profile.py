"""Where one fast-mode SNK iteration spends its time, operator by operator (torch profiler).

    SNK_BENCH_DATA=DATA python bench/snk_profile.py [--dataset faust] [--pair tr_reg_012,tr_reg_034] [--split train]
        [--threads 1] [--warmup 3] [--iterations 10] [--top 15] [--set KEY=VALUE ...]

Builds the `snk` defaults' copies for one pair and runs the matcher's own fit (`snk.optimize.fit_pair`):
a `--warmup`-iteration fit, a timed `--iterations` fit, then a profiled 5-iteration fit: the share of
its operator time in dense matrix products (mm, addmm, bmm) and the rate they run at (GFLOP/s, from
the profiler's flop counts), and the costliest operators with their input shapes. A low rate would
mean overhead to remove; a rate near the BLAS speed of the machine means the time is the networks'
arithmetic itself.
"""

from __future__ import annotations

import argparse


def main() -> None:
    from torch.profiler import ProfilerActivity, profile

    from eval import datasets as ds
    from eval.cli import parse_sets
    from eval.matchers import resolve_config
    from protocols import get_protocol
    from snk.matcher import coarse_copy, pair_arrays
    from snk.optimize import fit_pair

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default="faust")
    ap.add_argument("--pair", default="tr_reg_012,tr_reg_034")
    ap.add_argument("--split", default="train")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE", help="an `snk` option")
    args = ap.parse_args()
    entry, root = get_protocol(args.dataset), ds.data_root()
    a, b = args.pair.split(",")
    sets = parse_sets(tuple(args.sets))  # rejects malformed items as the CLI does
    cfg = resolve_config("snk", {**sets, "threads": args.threads, "patience": 10**9})
    copies = [coarse_copy(ds.load_shape(entry, root, name), cfg["coarse_verts"]) for name in (a, b)]
    a1, a2 = (pair_arrays(c, cfg) for c in copies)

    def fit(iterations: int) -> dict:  # the matcher's own fit, from a fresh start each time
        return fit_pair(a1, a2, {**cfg, "iterations": iterations}, progress=False)

    fit(args.warmup)  # first-call costs (allocations, lazy initialisation) stay out of the timing
    per_it = fit(args.iterations)["info"]["seconds_per_iteration"]
    print(f"{entry['name']} {args.pair}: copies of {copies[0].n} + {copies[1].n} vertices, {args.threads} thread(s), "
          f"{per_it:.3f} s per iteration ({args.iterations} timed after a {args.warmup}-iteration warm-up fit)")
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True, with_flops=True) as prof:
        fit(5)  # its set-up (tensors, networks) is in the profile too: a few % of five iterations
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    dense = [e for e in events if e.key in ("aten::mm", "aten::addmm", "aten::bmm")]
    dense_us = sum(e.self_cpu_time_total for e in dense)
    flops = sum(e.flops for e in dense)
    print(f"dense matrix products: {100 * dense_us / total:.0f} % of the fit's operator time, "
          f"{flops / dense_us / 1e3:.1f} GFLOP/s")
    print(f"{'operator':<28}{'share':>7}{'calls/it':>10}  input shapes")
    shaped = sorted(prof.key_averages(group_by_input_shape=True), key=lambda e: -e.self_cpu_time_total)
    for e in shaped[:args.top]:
        print(f"{e.key:<28}{100 * e.self_cpu_time_total / total:6.1f}%{e.count / 5:10.0f}  {e.input_shapes}")


if __name__ == "__main__":
    main()
