"""Time and peak memory of one pair (SNK by default) at about 1k to 60k vertices per shape.

    SNK_BENCH_DATA=/path/to/data python bench/snk_scaling.py [--method snk] [--sizes 1000,5000,10000,20000,40000,60000]

The meshes are the FAUST_r fixture pair (5k vertices), midpoint-subdivided as often as a size needs (~20k,
~80k) and decimated to each size. Each size runs in a fresh process with an empty operator cache, so the time
includes every precomputation and the peak resident memory is that size's alone. The last two
columns give the growth of the vertex count and of the peak against the first size: the peak must
grow no faster than the vertex count (linear memory, no n x n matrix).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time


def pair_at(n: int):
    """The fixture pair at about n vertices per shape."""
    import trimesh

    from eval import datasets as ds
    from eval.shapes import Shape, decimate
    from protocols import get_protocol

    entry, root = get_protocol("fixture"), ds.data_root()
    pair = ds.all_pairs(entry, root)[0][0]
    shapes = []
    for name in (pair.shape1, pair.shape2):
        s = ds.load_shape(entry, root, name)
        verts, faces = s.verts, s.faces
        while n > 1.05 * len(verts):  # each midpoint subdivision quadruples the faces (5k, 20k, 80k)
            verts, faces = trimesh.remesh.subdivide(verts, faces)
        verts, faces = decimate(verts, faces, n)
        shapes.append(Shape(f"{name}@{len(verts)}", verts, faces, source=f"{s.source} at ~{n} vertices"))
    return shapes


def child(n: int, method: str, sets: dict) -> None:
    import torch

    from eval.matchers import resolve_config, run_matcher

    s1, s2 = pair_at(n)
    cfg = resolve_config(method, sets)
    t = time.perf_counter()
    out = run_matcher(method, s1, s2, cfg)
    seconds = time.perf_counter() - t
    info = out.get("info", {})
    print(json.dumps({"n1": s1.n, "n2": s2.n, "seconds": seconds, "iterations": info.get("iterations"),
                      "s_per_it": info.get("seconds_per_iteration"),
                      "fit_s": info.get("loop_s"), "output_s": info.get("output_s"),
                      "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                      "threads": torch.get_num_threads()}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--method", default="snk")
    ap.add_argument("--sizes", default="1000,5000,10000,20000,40000,60000")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    from eval.matchers import parse_value

    sets = {k: parse_value(v) for k, v in (s.split("=", 1) for s in args.sets)}
    if args.child:
        child(args.child, args.method, sets)
        return
    print(f"{args.method} {' '.join(args.sets)}: one pair per size, fresh process, empty operator cache")
    print(f"{'vertices':>13} {'seconds':>8} {'fit s':>6} {'output s':>8} {'its':>5} {'s/it':>6} {'peak MB':>8} "
          f"{'x vertices':>10} {'x peak':>7}")
    first = None
    for n in (int(x) for x in args.sizes.split(",")):
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "SNK_BENCH_CACHE": cache, "SNK_BENCH_QUIET": "1"}
            cmd = [sys.executable, __file__, "--method", args.method, "--child", str(n)]
            cmd += [a for s in args.sets for a in ("--set", s)]
            res = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if res.returncode != 0:
            print(f"{n:>13} failed: {res.stderr.strip().splitlines()[-1] if res.stderr.strip() else res.returncode}")
            continue
        r = json.loads(res.stdout.strip().splitlines()[-1])
        first = first or r
        x_n = (r["n1"] + r["n2"]) / (first["n1"] + first["n2"])
        fmt = lambda v, f: format(v, f) if v is not None else "-"  # noqa: E731
        print(f"{r['n1']:>6}+{r['n2']:<6} {r['seconds']:8.1f} {fmt(r['fit_s'], '6.1f')} {fmt(r['output_s'], '8.1f')} "
              f"{r['iterations'] or '-':>5} {fmt(r['s_per_it'], '6.3f')} {r['peak_mb']:8.0f} {x_n:10.1f} "
              f"{r['peak_mb'] / first['peak_mb']:7.2f}", flush=True)
    print(f"threads: {r['threads'] if first else '?'}; machine: {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
