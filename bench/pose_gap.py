"""Where the zero-shot `snk` row loses to the `align=oracle` row of the same dataset, pair by pair: in the
pose the zero-shot pipeline chose, or in fits that differ from nearly the same pose.

    python bench/pose_gap.py --results RESULTS --dataset faust [--oracle-results results] [--near 30]
        [--zero-shot snk] [--oracle "snk[align=oracle]"] [--worse 5]

The zero-shot run must be a results folder (its rows hold the pose candidates and the choice); the
oracle run may be a shipped folder (`--oracle-results`, default RESULTS). For every pair both runs
finished, the angle between the rotation the zero-shot pipeline chose and the oracle rotation
(Procrustes on the ground truth, recomputed here from the data) sorts the pair into "near" (at most
`--near` degrees) or "far"; the candidate closest to the oracle tells whether a right pose was among
the hypotheses. Prints both means, their gap, how much of the gap each group carries
(its summed differences over all pairs), and the pairs where one row is worse than the other by more
than `--worse`, with the zero-shot choice, its angle and its flip-aware error, and the shapes that
recur in the pairs where the zero-shot row is worse. Where the zero-shot rows
store each contested hypothesis's error (from 954cc46), also the run's mean under every `contest_pick`,
and without the contest (the pose rule's own pick), read off exactly.

    python bench/pose_gap.py --results RESULTS --dataset smal --zero-shot "snk[pose_contest=turns]" --readoff-only

prints that read-off alone, for a run without an oracle run beside it (training pairs); RESULTS may be a
shipped folder, whose rows carry every contest's record (eval.export). `--outside-sample N` takes the
means over the pairs outside the split's N-pair spread sample, for a rule drawn up on that sample.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np


def candidate_angles(row: dict, R_oracle: np.ndarray) -> dict[str, float]:
    """Degrees between each pose candidate of a zero-shot row and the oracle rotation."""
    from eval.align import rotation_angle

    return {name: rotation_angle(np.asarray(c["rotation"], dtype=np.float64).T @ R_oracle)
            for name, c in row["info"]["align_candidates"].items()}


def split_gap(pairs: list[dict], near: float) -> dict:
    """pairs: {"zs", "oracle", "angle"} per pair -> both means, the gap, and per group ("near", "far")
    its pair count, its means and its share of the gap (summed differences / all pairs)."""
    n = len(pairs)
    out = {"pairs": n, "zero_shot": float(np.mean([p["zs"] for p in pairs])),
           "oracle": float(np.mean([p["oracle"] for p in pairs]))}
    out["gap"] = out["zero_shot"] - out["oracle"]
    for name, members in (("near", [p for p in pairs if p["angle"] <= near]),
                          ("far", [p for p in pairs if p["angle"] > near])):
        out[name] = {"pairs": len(members),
                     "zero_shot": float(np.mean([p["zs"] for p in members])) if members else float("nan"),
                     "oracle": float(np.mean([p["oracle"] for p in members])) if members else float("nan"),
                     "gap_share": float(sum(p["zs"] - p["oracle"] for p in members) / n)}
    return out


def recurring_shapes(pair_ids: list[str], top: int = 5) -> list[tuple[str, int]]:
    """The shapes that occur most often in these pairs (ids `a__b`), with how many pairs hold each: a
    gap carried by one or two shapes points at them rather than at the pose rule."""
    counts = Counter(name for pid in pair_ids for name in pid.split("__"))
    return [(name, n) for name, n in counts.most_common(top) if n > 1]


def contest_readoff(rows: list[dict], scored: set[str] | None = None) -> dict[str, dict]:
    """From a run's rows, what each `contest_pick` (and the better fit, by the truth, the pose rule's own
    pick without the contest, and the half-turn vote over all of the rows, eval.pose_sync.voted_picks)
    would give: the run's mean with each contested pair at that pick's hypothesis, and on how many
    contests it picked the better fit. Exact: contested rows store every hypothesis's objective,
    diagnostics and error. With `scored` (pair ids), the means and counts are over those rows alone; the
    vote still hears every row."""
    from eval.align import CONTEST_PICKS, contest_winner
    from eval.pose_sync import voted_picks

    contested = [r for r in rows if r["info"].get("align_contest_errors_x100")]
    out = {}
    first = all(r["info"].get("align_contest") for r in contested)  # rows that name the rule's own pick
    voted = voted_picks({r["pair_id"]: r["info"] for r in contested})
    extra = (["no contest"] if contested and first else []) + (["half-turn vote"] if voted else [])
    kept = [r for r in rows if scored is None or r["pair_id"] in scored]
    for pick in (*CONTEST_PICKS, "the better fit", *extra):
        total, better = 0.0, 0
        for r in kept:
            info = r["info"]
            errors = info.get("align_contest_errors_x100")
            if not errors:
                total += r["mean_error_x100"]
                continue
            if pick == "the better fit":
                name = min(errors, key=errors.get)
            elif pick == "no contest":  # the hypothesis the pose rule chose before the contest
                name = info["align_contest"][0]
            elif pick == "half-turn vote" and r["pair_id"] in voted:
                name = voted[r["pair_id"]]
            elif pick == "half-turn vote":  # a contest without a vote keeps the run's own pick
                name = info["align_choice"]
            else:
                name = contest_winner(pick, info["align_contest_objectives"], info["align_contest_diagnostics"])
            total += errors[name]
            better += errors[name] == min(errors.values())
        out[pick] = {"mean": total / len(kept), "better": better,
                     "contests": sum(bool(r["info"].get("align_contest_errors_x100")) for r in kept)}
    return out


def print_picks(readoff: dict, indent: str = "  ") -> None:
    """One line a pick of a `contest_readoff`: its mean and how often it kept the better fit."""
    contests = next(iter(readoff.values()))["contests"]
    for pick, r in readoff.items():
        print(f"{indent}{pick:<15} {r['mean']:.2f} (the better fit on {r['better']} of {contests})")


def labelled_runs(results: Path, dataset_name: str, label: str) -> dict:
    """Dataset column -> the largest run labelled `label` on that dataset in a results folder."""
    from eval import store
    from reports.tables import largest_runs

    return largest_runs([r for r in store.read_runs(results) if r.spec.get("dataset") == dataset_name], label)


def measured_pairs(results: Path, oracle_results: Path, dataset: str, zs_label: str,
                   oracle_label: str) -> tuple[list[dict], dict]:
    """One record per pair both runs finished (errors, the zero-shot choice, its angle from the oracle),
    and the zero-shot run's `contest_readoff`."""
    from eval import datasets as ds
    from eval.align import oracle_rotation
    from protocols import get_protocol

    entry, root = get_protocol(dataset), ds.data_root()
    zs_runs = labelled_runs(results, entry["name"], zs_label)
    or_runs = labelled_runs(oracle_results, entry["name"], oracle_label)
    common = sorted(set(zs_runs) & set(or_runs))
    if not common:
        raise SystemExit(f"no {entry['name']} runs labelled {zs_label!r} in {results} and {oracle_label!r} in {oracle_results}")
    col = common[0]
    zs, oracle = zs_runs[col], or_runs[col]
    if zs.shipped:
        raise SystemExit(f"{zs.rdir}: a shipped run holds no pose candidates; point --results at the run's results folder")
    by_id = {p.id: p for p in ds.all_pairs(entry, root, zs.spec.get("split", "test"))[0]}
    oracle_err = {r["pair_id"]: r["mean_error_x100"] for r in oracle.ok}
    readoff = contest_readoff(zs.ok)
    records = []
    for row in sorted(zs.ok, key=lambda r: r["pair_id"]):
        if row["pair_id"] not in oracle_err:
            continue
        p = by_id[row["pair_id"]]
        s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
        truth = ds.pair_truth(entry, root, p)
        R_oracle = oracle_rotation(s1.verts_unit, s2.verts_unit, truth)
        angles = candidate_angles(row, R_oracle)
        closest = min(angles, key=angles.get)
        records.append({"pair": row["pair_id"], "zs": row["mean_error_x100"], "oracle": oracle_err[row["pair_id"]],
                        "zs_flip": row.get("mean_error_flip_x100"), "choice": row["info"]["align_choice"],
                        "contest": list(row["info"].get("align_contest") or []),
                        "angles": angles, "angle": angles[row["info"]["align_choice"]], "closest": closest,
                        "closest_angle": angles[closest]})
    return records, readoff


def report(records: list[dict], near: float, worse: float, readoff: dict | None = None) -> None:
    s = split_gap(records, near)
    print(f"{s['pairs']} pairs: zero-shot {s['zero_shot']:.2f}, oracle {s['oracle']:.2f}, gap {s['gap']:+.2f} "
          f"({100 * s['gap'] / s['oracle']:+.0f} % of the oracle mean)")
    for name, text in (("near", f"chosen pose within {near:g} degrees of the oracle"), ("far", f"beyond {near:g} degrees")):
        g = s[name]
        print(f"  {text}: {g['pairs']} pairs, zero-shot {g['zero_shot']:.2f}, oracle {g['oracle']:.2f}, "
              f"share of the gap {g['gap_share']:+.2f}")
    print(f"  pose contests run: {sum(bool(r['contest']) for r in records)}; far pairs with a candidate within "
          f"{near:g} degrees: {sum(r['angle'] > near >= r['closest_angle'] for r in records)}")
    contests = next(iter(readoff.values()))["contests"] if readoff else 0
    if contests:
        print(f"  the zero-shot run's mean under each contest pick, read off its {contests} contested rows:")
        print_picks(readoff, "    ")
    for title, keep in ((f"zero-shot worse by more than {worse:g}", lambda r: r["zs"] - r["oracle"] > worse),
                        (f"oracle worse by more than {worse:g}", lambda r: r["oracle"] - r["zs"] > worse)):
        rows = [r for r in records if keep(r)]
        print(f"\n{title}: {len(rows)} pairs")
        for r in sorted(rows, key=lambda r: abs(r["zs"] - r["oracle"]), reverse=True):
            flip = "" if r["zs_flip"] is None else f", flip-aware {r['zs_flip']:.2f}"
            contest = f" (contest of {', '.join(r['contest'])})" if r["contest"] else ""
            print(f"  {r['pair']:<30} zero-shot {r['zs']:6.2f}{flip}, oracle {r['oracle']:6.2f}; chose {r['choice']} "
                  f"{r['angle']:.0f} degrees from the oracle{contest}, closest candidate {r['closest']} "
                  f"{r['closest_angle']:.0f}")
        shapes = recurring_shapes([r["pair"] for r in rows])
        if shapes:
            print("  shapes in several of them: " + ", ".join(f"{name} ({n})" for name, n in shapes))


def print_readoff(results: Path, dataset: str, label: str, outside_sample: int | None = None) -> None:
    """The contest read-off of the largest run labelled `label` on `dataset`, whatever its split; with
    `outside_sample` N, the means over the pairs outside the split's N-pair spread sample (pairs held out
    from an analysis of that sample)."""
    from eval import datasets as ds
    from protocols import get_protocol

    entry = get_protocol(dataset)
    runs = labelled_runs(results, entry["name"], label)
    if not runs:
        raise SystemExit(f"no {entry['name']} run labelled {label!r} in {results}")
    run = next(iter(runs.values()))
    scored = None
    if outside_sample:
        pairs = ds.all_pairs(entry, ds.data_root(), run.spec.get("split", "test"))[0]
        sample = {p.id for p in ds.spread_sample(pairs, outside_sample)}
        scored = {r["pair_id"] for r in run.ok} - sample
    readoff = contest_readoff(run.ok, scored)
    contests = next(iter(readoff.values()))["contests"]
    rows = [r for r in run.ok if scored is None or r["pair_id"] in scored]
    where = f" outside the {outside_sample}-pair spread sample" if outside_sample else ""
    print(f"{run.rdir}: {len(rows)} pairs{where}, mean of the pair means {np.mean([r['mean_error_x100'] for r in rows]):.2f}, "
          f"{contests} contested")
    print_picks(readoff)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", required=True, type=Path)
    ap.add_argument("--oracle-results", type=Path, default=None)
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--zero-shot", default="snk", help="label of the zero-shot run, as the leaderboard names it")
    ap.add_argument("--oracle", default="snk[align=oracle]")
    ap.add_argument("--near", type=float, default=30.0)
    ap.add_argument("--worse", type=float, default=5.0)
    ap.add_argument("--readoff-only", action="store_true",
                    help="only the contest read-off of the --zero-shot run (no oracle run needed: training pairs)")
    ap.add_argument("--outside-sample", type=int, default=None, metavar="N",
                    help="with --readoff-only: means over the pairs outside the split's N-pair spread sample")
    args = ap.parse_args()
    if args.readoff_only:
        print_readoff(args.results, args.dataset, args.zero_shot, args.outside_sample)
        return
    records, readoff = measured_pairs(args.results, args.oracle_results or args.results, args.dataset, args.zero_shot,
                                      args.oracle)
    report(records, args.near, args.worse, readoff)


if __name__ == "__main__":
    main()
