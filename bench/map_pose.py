"""Would refitting from a fit's own map fix its pose? For each stored `snk` row: how far from the oracle
pose (the rigid fit through the ground truth) were the start it fitted from and the rigid fits through
its own output map (plain and trimmed), and how far the map's fit moves from the start. A rule that
refits where the map's pose moves away from the start helps only where the map's pose is the closer.

    SNK_BENCH_DATA=DATA python bench/map_pose.py --results RESULTS_RUN_FOLDER --dataset scape --split train

Training pairs only: this reads the ground truth to measure, and its answer would choose a method.
"""

from __future__ import annotations

import argparse
import glob
import json
import os

import numpy as np


def map_pose_angles(x1: np.ndarray, x2: np.ndarray, p2p_21: np.ndarray, truth: dict, R_start: np.ndarray) -> dict:
    """Degrees between the oracle pose and the start, and the fits through the map (row-vector
    rotations of the source's unit-area vertices x2 onto the target's x1)."""
    from eval.align import oracle_rotation, rigid_rotation, rotation_angle, trimmed_rotation

    def apart(A, B):
        return rotation_angle(A.T @ B)

    R_oracle = oracle_rotation(x1, x2, truth)
    R_map, R_trim = rigid_rotation(x2, x1[p2p_21]), trimmed_rotation(x2, x1[p2p_21])
    return {"start": apart(R_start, R_oracle), "map": apart(R_map, R_oracle), "trimmed": apart(R_trim, R_oracle),
            "move": apart(R_map, R_start)}


def main() -> None:
    from eval import datasets as ds
    from protocols import get_protocol

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", required=True, help="one run's folder (the one holding pairs/)")
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--split", default="train")
    ap.add_argument("--bad", type=float, default=10.0, help="a pair with a larger mean error x100 is a failure")
    args = ap.parse_args()
    entry, root = get_protocol(args.dataset), ds.data_root()
    pairs = {p.id: p for p in ds.all_pairs(entry, root, args.split)[0]}
    rows = []
    for path in sorted(glob.glob(os.path.join(args.results, "pairs", "*.json"))):
        row = json.load(open(path))
        if row["status"] != "ok" or "align_rotation" not in row.get("info", {}):
            continue
        pair = pairs[row["pair_id"]]
        s1, s2 = ds.load_shape(entry, root, pair.shape1), ds.load_shape(entry, root, pair.shape2)
        p2p_21 = np.load(path[:-len(".json")] + ".npz")["p2p_21"]
        a = map_pose_angles(s1.verts_unit, s2.verts_unit, p2p_21, ds.pair_truth(entry, root, pair),
                            np.asarray(row["info"]["align_rotation"]))
        rows.append((row["pair_id"], row["mean_error_x100"], a))
    print(f"{'pair':24s} {'error':>7s} {'start':>6s} {'map':>6s} {'trim':>6s} {'move':>6s}   (degrees from the oracle pose)")
    for pid, err, a in sorted(rows, key=lambda r: -r[1]):
        print(f"{pid:24s} {err:7.2f} {a['start']:6.1f} {a['map']:6.1f} {a['trimmed']:6.1f} {a['move']:6.1f}")
    bad = [a for _, err, a in rows if err > args.bad]
    good = [a for _, err, a in rows if err <= args.bad]
    for name, group in (("failed", bad), ("good", good)):
        if group:
            closer = sum(a["map"] < a["start"] for a in group)
            print(f"{name} ({len(group)} pairs): the map's pose closer to the oracle than the start on {closer}; "
                  f"start median {np.median([a['start'] for a in group]):.1f}, map median {np.median([a['map'] for a in group]):.1f}")


if __name__ == "__main__":
    main()
