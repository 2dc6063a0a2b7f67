"""How far from the oracle pose does each stored collection pose place the pairs? For one or more run
folders with a `pose_sync.json`: over the pose synchronisation's graph pairs of the split, the degrees
between the oracle rotation (the rigid fit through the ground truth) and each one-rotation-a-shape pose
the file stores (`fitted_rotations`, `map_rotations` of `pose_sync_pose=zoomout`, `canonical_rotations`):
mean, median, pairs over 20, 30 and 90 degrees. Then, for the runs' own rows, the pose each pair was
fitted from and the pairs over 5.

    SNK_BENCH_DATA=DATA python bench/collection_pose.py --dataset scape --split train RUN_FOLDER [RUN_FOLDER ...]

Training pairs only: this reads the ground truth to measure, and its answer would choose a method.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

POSE_KEYS = ("fitted_rotations", "map_rotations", "canonical_rotations")


def degrees_line(label: str, v: np.ndarray) -> str:
    v = v[np.isfinite(v)]
    return (f"  {label:<44} {np.mean(v):6.1f} {np.median(v):6.1f} {int((v > 20).sum()):4d} {int((v > 30).sum()):4d} "
            f"{int((v > 90).sum()):4d}   ({len(v)} pairs)")


def pose_off(sync: dict, key: str, pairs: list, oracle: dict) -> np.ndarray:
    """Degrees from the oracle of A_s A_t^T from `sync[key]`, one a pair (NaN where a shape has none)."""
    from eval.pose_sync import angle_between, fitted_pose

    out = []
    for p in pairs:
        R = fitted_pose(p.shape2, p.shape1, sync, key)
        out.append(np.nan if R is None else angle_between(R, oracle[p.id]))
    return np.asarray(out)


def main() -> None:
    from eval import datasets as ds
    from eval import store
    from eval.align import oracle_rotation
    from eval.pose_sync import angle_between, graph_pairs
    from protocols import get_protocol

    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--split", default="train")
    args = ap.parse_args()
    entry, root = get_protocol(args.dataset), ds.data_root()
    split_pairs = ds.all_pairs(entry, root, args.split)[0]
    graph, by_id = graph_pairs(split_pairs), {p.id: p for p in split_pairs}
    rows = {d: {r["pair_id"]: r for r in store.read_run(d).ok} for d in args.runs}
    syncs = {d: json.loads((d / "pose_sync.json").read_text()) for d in args.runs}
    wanted = {p.id for p in graph} | {pid for rs in rows.values() for pid in rs}
    shapes: dict = {}

    def shape(name):
        if name not in shapes:
            shapes[name] = ds.load_shape(entry, root, name)
        return shapes[name]

    oracle = {pid: oracle_rotation(shape(by_id[pid].shape1).verts_unit, shape(by_id[pid].shape2).verts_unit,
                                   ds.pair_truth(entry, root, by_id[pid])) for pid in sorted(wanted)}
    print(f"{entry['name']} {args.split}: degrees from the oracle pose: mean, median, pairs over 20, 30, 90")
    print(f"over the pose synchronisation's {len(graph)} graph pairs:")
    for d, sync in syncs.items():
        for key in POSE_KEYS:
            if sync.get(key):
                print(degrees_line(f"{d.name} {key}", pose_off(sync, key, graph, oracle)))
    for d, sync in syncs.items():
        pids = sorted(rows[d])
        print(f"{d.name}, its {len(pids)} rows:")
        for key in POSE_KEYS:
            if sync.get(key):
                print(degrees_line(key, pose_off(sync, key, [by_id[p] for p in pids], oracle)))
        start = np.asarray([angle_between(np.asarray(rows[d][p]["info"]["align_rotation"]), oracle[p])
                            if rows[d][p]["info"].get("align_rotation") is not None else np.nan for p in pids])
        err = np.asarray([rows[d][p]["mean_error_x100"] for p in pids])
        print(degrees_line("the pose each pair was fitted from", start))
        print(f"  mean error x100 {err.mean():.2f}, pairs over 5: {int((err > 5).sum())}; "
              f"of them fitted from over 20 degrees: {int(((err > 5) & (start > 20)).sum())}")


if __name__ == "__main__":
    main()
