"""SNK's output stage (nearest neighbour from the decoded source, then ZoomOut) recomputed from stored
rows under other output options, without refitting: what an output-only change costs in accuracy.

    python bench/output_stage.py --results RESULTS [--dataset FAUST_r] [--method snk] [--split train]
        [--set zoomout_samples=2000 ...] [--data-root DATA]

Every finished row of the matching runs is rebuilt from its stored decoded source (`X3`) and pose
record, through the matcher's own `snk.matcher.final_zoomout`: first under the row's own
configuration, which must give the stored point map exactly (the check that the rebuilt start is the
run's own), then under the `--set` options. Prints per
pair the stored error, the new one and both output stages' seconds, then the means. Timings are of
this process: quiet machine.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


def rebuilt_start(row: dict, X3_stored: np.ndarray, plan) -> tuple:
    """(shape 1 and 2 as the matcher saw them, their fit copies, the nearest-neighbour start p2p_21)."""
    from eval import datasets as ds
    from eval.align import pose_shapes
    from snk.matcher import coarse_copy, in_frame_of

    s1 = ds.load_shape(plan.entry, plan.root, row["shape1"])
    s2 = ds.load_shape(plan.entry, plan.root, row["shape2"])
    info = row["info"]
    s1_in, s2_in = (pose_shapes(s1, s2, info, info["align_choice"]) if "align_candidates" in info else (s1, s2))
    X3 = X3_stored @ np.asarray(info["align_target_rotation"]) if "align_target_rotation" in info else X3_stored
    c1 = coarse_copy(s1_in, row["config"].get("coarse_verts", 0))
    X1 = in_frame_of(c1, s1_in.verts_unit) if c1 is not s1_in else s1_in.verts_unit
    X3 = (X3 - c1.verts.mean(axis=0)) / np.sqrt(c1.area) if c1 is not s1_in else X3
    return s1, s1_in, s2_in, cKDTree(X1).query(X3)[1].astype(np.int64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", required=True, type=Path)
    ap.add_argument("--dataset", default="FAUST_r")
    ap.add_argument("--method", default="snk")
    ap.add_argument("--split", default="train")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--data-root", default=None)
    args = ap.parse_args()

    from eval import datasets as ds
    from eval.cli import parse_sets
    from eval.evaluate import pair_scorer
    from protocols import all_protocols
    from snk.matcher import final_zoomout

    sets = parse_sets(tuple(args.sets))
    entry = next(e for e in all_protocols().values() if e["name"] == args.dataset)
    root = ds.data_root(args.data_root)
    plan = type("Plan", (), {"entry": entry, "root": root})
    stored_all, new_all = [], []
    print(f"{'run':10s} {'pair':28s} {'stored':>7s} {'new':>7s} {'s stored':>9s} {'s new':>7s}")
    for rdir in sorted((args.results / args.dataset / args.method).glob("*/")):
        spec = json.loads((rdir / "run.json").read_text())
        if spec.get("split") != args.split:
            continue
        for path in sorted((rdir / "pairs").glob("*.json")):
            row = json.loads(path.read_text())
            if row.get("status") != "ok":
                continue
            arrays = np.load(path.with_suffix(".npz"))
            s1, s1_in, s2_in, start = rebuilt_start(row, arrays["X3"].astype(np.float64), plan)
            t0 = time.perf_counter()
            again = final_zoomout(s1_in, s2_in, start, row["config"])
            t1 = time.perf_counter()
            if not np.array_equal(again, arrays["p2p_21"]):
                raise SystemExit(f"{path}: the rebuilt output stage does not give the stored map "
                                 f"({np.mean(again != arrays['p2p_21']):.1%} of entries differ)")
            new = final_zoomout(s1_in, s2_in, start, {**row["config"], **sets})
            t2 = time.perf_counter()
            pair = ds.Pair(entry["name"], *row["pair"], row["shape1"], row["shape2"])
            errors = pair_scorer(entry, root, pair, s1, ds.pair_truth(entry, root, pair), row["geodesic"])
            err = float(errors(new).mean() * 100)
            stored_all.append(row["mean_error_x100"])
            new_all.append(err)
            print(f"{rdir.name:10s} {row['pair_id']:28s} {row['mean_error_x100']:7.2f} {err:7.2f} {t1 - t0:9.2f} {t2 - t1:7.2f}")
    if not stored_all:
        raise SystemExit(f"no finished {args.method} rows of {args.dataset} {args.split} under {args.results}")
    print(f"{len(stored_all)} rows: mean stored {np.mean(stored_all):.3f}, with {sets} {np.mean(new_all):.3f}")
    print(json.dumps({"rows": len(stored_all), "stored": float(np.mean(stored_all)), "new": float(np.mean(new_all)), "sets": sets}))


if __name__ == "__main__":
    main()
