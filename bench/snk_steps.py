"""What each fast-mode step buys: seconds per SNK iteration on the fixture pair, one variant per fresh
process, printed as ratios to the faithful reference (full resolution, default allocator) of the same
command.

    SNK_BENCH_DATA=/path/to/data python bench/snk_steps.py [--iterations 10] [--threads 2]

Variants: the faithful 5k pair; the same with tcmalloc preloaded (when the library is found); the
fast mode's decimated copies at 2000, 1000 and 500 vertices (tcmalloc when found); 1000 vertices on
one thread. Two warm-up iterations are run and not counted.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import time

TCMALLOC = next(iter(sorted(glob.glob("/usr/lib/*/libtcmalloc.so*") + glob.glob("/usr/lib/libtcmalloc.so*"))), None)


def child(coarse: int, iterations: int) -> None:
    import torch

    from eval import datasets as ds
    from eval.matchers import resolve_config
    from protocols import get_protocol
    from snk.matcher import coarse_copy, pair_arrays
    from snk.optimize import fit_pair

    entry, root = get_protocol("fixture"), ds.data_root()
    pair = ds.all_pairs(entry, root)[0][0]
    s1, s2 = (coarse_copy(ds.load_shape(entry, root, n), coarse) for n in (pair.shape1, pair.shape2))
    # the fit runs on cfg["threads"] whatever the process has: the variant's thread count goes there
    cfg = resolve_config("snk-faithful", {"patience": 10**9, "threads": torch.get_num_threads()})
    a1, a2 = pair_arrays(s1, cfg), pair_arrays(s2, cfg)
    fit_pair(a1, a2, {**cfg, "iterations": 2}, progress=False)  # warm-up
    t = time.perf_counter()
    out = fit_pair(a1, a2, {**cfg, "iterations": iterations}, progress=False)
    print(json.dumps({"n": [s1.n, s2.n], "s_per_it": out["info"]["seconds_per_iteration"],
                      "wall": time.perf_counter() - t, "threads": torch.get_num_threads()}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        child(args.child, args.iterations)
        return
    tc = TCMALLOC
    variants = [("faithful, 5k + 5k", 0, False, args.threads)]
    if tc:
        variants.append(("+ tcmalloc", 0, True, args.threads))
    variants += [(f"+ fit on ~{n} vertices", n, bool(tc), args.threads) for n in (2000, 1000, 500)]
    variants.append(("~1000 vertices, 1 thread", 1000, bool(tc), 1))
    print(f"SNK seconds per iteration, fixture pair, {args.iterations} iterations after 2 warm-up; "
          f"tcmalloc: {tc or 'not found'}")
    ref = None
    for label, coarse, preload, threads in variants:
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "SNK_BENCH_QUIET": "1"}
        env.pop("LD_PRELOAD", None)
        if preload:
            env["LD_PRELOAD"] = tc
        res = subprocess.run([sys.executable, __file__, "--child", str(coarse), "--iterations", str(args.iterations)],
                             env=env, capture_output=True, text=True)
        if res.returncode != 0:
            print(f"  {label}: failed: {res.stderr.strip().splitlines()[-1]}")
            continue
        r = json.loads(res.stdout.strip().splitlines()[-1])
        ref = ref or r["s_per_it"]
        print(f"  {label:<28} {r['n'][0]:>5}+{r['n'][1]:<5} {r['threads']} thr  {r['s_per_it']:7.3f} s/it  "
              f"x{ref / r['s_per_it']:5.2f} faster than the reference", flush=True)


if __name__ == "__main__":
    main()
