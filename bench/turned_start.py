"""How far from the right pose does a matcher still converge? Each training pair starts from the oracle
pose (the rigid fit through the ground truth) turned by THETA degrees about the target's long axis (the
body's height for a standing human), and `snk` (or another method) fits from there with `align=none`:

    SNK_BENCH_DATA=DATA OMP_NUM_THREADS=1 python bench/turned_start.py --dataset scape --pairs 3 \
        --theta 0,40,70,100 [--method snk] [--set pose_lr=0.01 ...] --out FILE.jsonl

Prints the error x100 per pair and angle (and, for `pose_lr`, the fit's own turn); each fit is one line of
FILE.jsonl, which the script resumes from. Training pairs only: the start is made from the truth.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np


def long_axis(points: np.ndarray) -> np.ndarray:
    """The unit direction of largest spread of the points."""
    c = points - points.mean(axis=0)
    return np.linalg.eigh(c.T @ c)[1][:, -1]


def turn_about(axis: np.ndarray, degrees: float) -> np.ndarray:
    """Row-vector rotation (x @ T) by `degrees` about the unit `axis` (Rodrigues)."""
    a, t = np.asarray(axis, float) / np.linalg.norm(axis), np.radians(degrees)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return (np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K).T


def turned_start(x1: np.ndarray, x2: np.ndarray, truth: dict, degrees: float) -> np.ndarray:
    """The oracle rotation of source x2 onto target x1, then turned by `degrees` about x1's long axis."""
    from eval.align import oracle_rotation

    return oracle_rotation(x1, x2, truth) @ turn_about(long_axis(x1), degrees)


def main() -> None:
    from eval import datasets as ds
    from eval.align import rotated
    from eval.cli import parse_sets
    from eval.matchers import resolve_config, run_matcher
    from eval.evaluate import pair_scorer
    from protocols import get_protocol

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--pairs", type=int, default=3, help="a spread sample of this many training pairs")
    ap.add_argument("--theta", default="0,40,70,100", help="turns in degrees, comma-separated")
    ap.add_argument("--method", default="snk")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a method option")
    ap.add_argument("--out", required=True, help="JSON lines, one a fit (resumed)")
    args = ap.parse_args()
    cfg = resolve_config(args.method, {**parse_sets(tuple(args.set)), "align": "none"})
    entry, root = get_protocol(args.dataset), ds.data_root()
    done = {}
    if os.path.isfile(args.out):
        for line in open(args.out):
            r = json.loads(line)
            done[(r["pair"], r["theta"], r["options"])] = r
    key = ",".join(args.set)
    thetas = [float(t) for t in args.theta.split(",")]
    print(f"{'pair':24s} " + " ".join(f"{t:>8.0f}" for t in thetas) + "   (error x100 from the oracle pose turned by)")
    for pair in ds.spread_sample(ds.all_pairs(entry, root, "train")[0], args.pairs):
        s1, s2 = ds.load_shape(entry, root, pair.shape1), ds.load_shape(entry, root, pair.shape2)
        truth = ds.pair_truth(entry, root, pair)
        errors = pair_scorer(entry, root, pair, s1, truth)
        cells = []
        for theta in thetas:
            rec = done.get((pair.id, theta, key))
            if rec is None:
                R = turned_start(s1.verts_unit, s2.verts_unit, truth, theta)
                out = run_matcher(args.method, s1, rotated(s2, R), cfg)
                err = errors(out["p2p_21"])
                rec = {"pair": pair.id, "theta": theta, "options": key, "error_x100": float(err.mean() * 100),
                       "fit_turn_deg": out.get("info", {}).get("pose_turn_deg")}
                with open(args.out, "a") as f:
                    f.write(json.dumps(rec) + "\n")
            cells.append(f"{rec['error_x100']:8.2f}")
        print(f"{pair.id:24s} " + " ".join(cells), flush=True)


if __name__ == "__main__":
    main()
