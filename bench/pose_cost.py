"""What the pose hypotheses and the map diagnostics add to a pair: seconds of `align=auto` (the wks
map and its mirror check, every pose candidate, their scores and the choice) and of the two
ground-truth-free diagnostics, against `align=none`.

    SNK_BENCH_DATA=DATA python bench/pose_cost.py [--dataset faust] [--pairs 5] [--split train] [--threads 1]

Runs in a fresh operator cache (a temporary folder). The Laplacian eigenpairs are computed first and
timed apart, since SNK's output ZoomOut needs them whatever the alignment; the first pass then pays
what the alignment alone computes (descriptors, the wks map and its check), and a second pass over
the same pairs gives the warm figure. A pose
contest's extra SNK fit is not in these seconds: it is one more fit on the pairs contested (the rows
record which). A timing script: quiet machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default="faust")
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--split", default="train")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    os.environ["SNK_BENCH_CACHE"] = tempfile.mkdtemp(prefix="snk-bench-pose-cost-")
    import torch

    torch.set_num_threads(args.threads)
    from eval import datasets as ds
    from eval.align import align_source, resolve_prior
    from eval.diagnostics import map_diagnostics
    from protocols import get_protocol

    entry, root = get_protocol(args.dataset), ds.data_root()
    prior = resolve_prior("protocol", entry)
    pairs = ds.spread_sample(ds.all_pairs(entry, root, args.split)[0], args.pairs)
    passes = {"cold": [], "warm": []}
    for name, rows in passes.items():
        for p in pairs:
            s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
            truth = ds.pair_truth(entry, root, p)
            t_eig = time.perf_counter()
            s1.spectral(), s2.spectral()  # computed once a shape; SNK's output ZoomOut needs them too
            t0 = time.perf_counter()
            align_source("none", s1, s2, truth)
            t1 = time.perf_counter()
            _, _, info = align_source("auto", s1, s2, truth, prior)
            t2 = time.perf_counter()
            p2p_21 = np.arange(s2.n) % s1.n  # the checks' cost does not depend on the map's quality
            diag = map_diagnostics(p2p_21, s1, s2)
            rows.append({"none": t1 - t0, "auto": t2 - t1, "diagnostics": diag["seconds"], "eigen": t0 - t_eig,
                         "contest": len(info.get("align_contest") or []) > 1})
            print(f"{name} {p.id:<30} {s1.n}+{s2.n} vertices: align=auto {t2 - t1:6.2f} s, diagnostics "
                  f"{diag['seconds']:5.2f} s, choice {info['align_choice']}"
                  + (f", contest {info['align_contest']}" if rows[-1]["contest"] else ""), flush=True)
    print(f"\n{entry['name']} {args.split}, {len(pairs)} pairs, {args.threads} thread(s), align_prior={prior}: "
          "seconds a pair added to align=none")
    for name, rows in passes.items():
        added = [r["auto"] - r["none"] + r["diagnostics"] for r in rows]
        print(f"  {name}: eigenpairs of both shapes (shared with the matcher) {np.mean([r['eigen'] for r in rows]):.2f}; "
              f"hypotheses {np.mean([r['auto'] - r['none'] for r in rows]):.2f}, diagnostics "
              f"{np.mean([r['diagnostics'] for r in rows]):.2f}, together {np.mean(added):.2f} (largest {max(added):.2f})")
    print(f"  pairs that would get a pose contest (one more SNK fit each): "
          f"{sum(r['contest'] for r in passes['cold'])} of {len(pairs)}")


if __name__ == "__main__":
    main()
