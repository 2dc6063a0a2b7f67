"""SNK cost per iteration, split by stage, on a 5k-vertex FAUST_r pair (default: the fixture pair).

    SNK_BENCH_DATA=/path/to/data python bench/snk_speed.py [--iterations 20] [--threads 2] [--dataset fixture]

Runs the faithful configuration for a few iterations on the full-resolution pair and prints seconds per
iteration for each stage (feature nets, fmap layer, soft maps, encoder, decoder, losses, PriMo,
backward, optimiser), the set-up time, and the projected seconds per pair at 1000 iterations.
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    import torch

    from eval import datasets as ds
    from eval.matchers import resolve_config
    from protocols import get_protocol
    from snk.matcher import pair_arrays
    from snk.optimize import Timers, fit_pair

    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="fixture")
    ap.add_argument("--pair", default=None, help="A,B (default: the protocol's first test pair)")
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--method", default="snk")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    entry, root = get_protocol(args.dataset), ds.data_root()
    pairs, _ = ds.all_pairs(entry, root)
    pair = pairs[0] if not args.pair else next(p for p in pairs if f"{p.a},{p.b}" == args.pair)
    s1, s2 = ds.load_shape(entry, root, pair.shape1), ds.load_shape(entry, root, pair.shape2)
    from eval.matchers import parse_value

    sets = {k: parse_value(v) for k, v in (s.split("=", 1) for s in args.sets)}
    cfg = resolve_config(args.method, {"iterations": args.iterations, "patience": 10**9, **sets})
    t = time.perf_counter()
    a1, a2 = pair_arrays(s1, cfg), pair_arrays(s2, cfg)
    geometry_s = time.perf_counter() - t
    timers = Timers(cfg["device"])
    out = fit_pair(a1, a2, cfg, progress=False, timers=timers)
    n = out["info"]["iterations"]
    per_it = out["info"]["seconds_per_iteration"]
    print(f"{args.method} on {entry['name']} {pair.a},{pair.b} ({s1.n} + {s2.n} vertices), {n} iterations, "
          f"{torch.get_num_threads()} threads, device {cfg['device']}, {cfg['dtype']}")
    for stage, secs in timers.items():
        print(f"  {stage:<14} {secs / n:8.3f} s/iteration  ({100 * secs / (per_it * n):5.1f} %)")
    print(f"  {'total':<14} {per_it:8.3f} s/iteration")
    print(f"set-up: geometry {geometry_s:.2f} s, tensors and networks {out['info']['setup_s']:.2f} s")
    print(f"projected per pair at {cfg['iterations'] if args.iterations == 1000 else 1000} iterations: "
          f"{1000 * per_it / 60:.1f} min (the early stop can end it sooner)")


if __name__ == "__main__":
    main()
