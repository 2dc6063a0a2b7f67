"""How far each ground-truth-free alignment lands from the oracle rotation, on training pairs.

    SNK_BENCH_DATA=/path/to/data python bench/align_check.py --dataset faust --pairs 24

Prints, per pair of a spread sample of the training split, the angle in degrees between the oracle
rotation (Procrustes on the ground truth) and: the identity (the data's own orientation), the `wks`
rigid fit, `auto` (whichever of the two has the lower symmetric Chamfer distance), and `agree`, a rule
tried against `auto` and not adopted (whichever of the two sends the source by nearest neighbour
closer, median over vertices, to where the `wks` map sends it); then the mean and the number of pairs
above 15 degrees for each.
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    from scipy.spatial import cKDTree

    from eval import datasets as ds
    from eval.align import align_source, rigid_rotation, rotation_angle
    from eval.matchers import resolve_config, run_matcher
    from protocols import get_protocol

    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default="faust")
    ap.add_argument("--pairs", type=int, default=24)
    args = ap.parse_args()
    entry, root = get_protocol(args.dataset), ds.data_root()
    pairs = ds.spread_sample(ds.all_pairs(entry, root, "train")[0], args.pairs)
    rows = []
    for p in pairs:
        s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
        truth = ds.pair_truth(entry, root, p)
        R_oracle = rigid_rotation(s2.verts_unit[truth["idx2"]], s1.verts_unit[truth["idx1"]])
        info = align_source("auto", s1, s2, truth)[1]  # records the wks candidate beside its choice
        R_wks = np.asarray(info["align_wks_rotation"])
        x1, x2 = s1.verts_unit, s2.verts_unit  # already centred
        on_wks = x1[run_matcher("wks", s1, s2, resolve_config("wks"))["p2p_21"]]
        tree = cKDTree(x1)
        gaps = [np.median(np.linalg.norm(x1[tree.query(x2 @ R)[1]] - on_wks, axis=1)) for R in (np.eye(3), R_wks)]
        R_agree = np.eye(3) if gaps[0] <= gaps[1] else R_wks
        row = {"identity": rotation_angle(R_oracle), "wks": rotation_angle(R_wks.T @ R_oracle),
               "auto": rotation_angle(np.asarray(info["align_rotation"]).T @ R_oracle),
               "agree": rotation_angle(R_agree.T @ R_oracle)}
        rows.append(row)
        print(f"{p.shape1} {p.shape2}  " + "  ".join(f"{k} {v:6.1f}" for k, v in row.items())
              + f"  (auto chose {info['align_choice']})", flush=True)
    print(f"{entry['name']}, {len(rows)} training pairs, degrees from the oracle rotation:")
    for k in rows[0]:
        vals = np.array([r[k] for r in rows])
        print(f"  {k:<9} mean {vals.mean():6.1f}   above 15 degrees: {int((vals > 15).sum())}")


if __name__ == "__main__":
    main()
