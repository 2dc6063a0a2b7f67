"""ZoomOut speed against pyfmaps' zoomout_refine: same FAUST_r pair, same start, same run.

    SNK_BENCH_DATA=/path/to/data python bench/zoomout.py [--pair tr_reg_080,tr_reg_081] [--repeats 3]

Prints each implementation's seconds (best of the repeats), the ratio, and how far the outputs agree.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp


def main() -> None:
    from pyFM.refine.zoomout import zoomout_refine

    from baselines.fmaps import p2p_to_fm, zoomout
    from eval import datasets as ds
    from eval.matchers import resolve_config, run_matcher
    from protocols import get_protocol

    ap = argparse.ArgumentParser()
    ap.add_argument("--pair", default="tr_reg_080,tr_reg_081")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data-root", default=None)
    args = ap.parse_args()
    entry, root = get_protocol("faust"), ds.data_root(args.data_root)
    if root is None:
        raise SystemExit("set SNK_BENCH_DATA or pass --data-root")
    a, b = args.pair.split(",")
    s1, s2 = ds.load_shape(entry, root, a), ds.load_shape(entry, root, b)
    _, E1, M1 = s1.spectral(128)
    _, E2, M2 = s2.spectral(128)
    E1, E2 = np.ascontiguousarray(E1), np.ascontiguousarray(E2)
    start = run_matcher("wks", s1, s2, resolve_config("wks"))["p2p_21"]
    C0 = p2p_to_fm(start, E1[:, :30], E2[:, :30], M2)

    def best(fn):
        times, out = [], None
        for _ in range(args.repeats):
            t = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t)
        return min(times), out

    t_ours, (C_ours, p_ours) = best(lambda: zoomout(C0, E1, E2, M2, k_final=128, step=1))
    t_ref, (C_ref, p_ref) = best(lambda: zoomout_refine(C0, E1, E2, nit=98, step=1, A2=sp.diags(M2), return_p2p=True))
    print(f"pair {a},{b} ({s1.n} + {s2.n} vertices), ZoomOut 30 -> 128 step 1 from the wks map, best of {args.repeats}")
    print(f"pyfmaps zoomout_refine: {t_ref:7.2f} s")
    print(f"snk-bench zoomout:      {t_ours:7.2f} s")
    print(f"speed ratio (pyfmaps / ours): {t_ref / t_ours:.2f}x")
    print(f"identical point-map entries: {np.mean(p_ours == p_ref):.4%}; max |C_ours - C_pyfmaps| = {np.abs(C_ours - C_ref).max():.2e}")


if __name__ == "__main__":
    main()
