"""Does the collection's pose synchronisation (`pose_sync`, eval.pose_sync) choose poses closer to the
oracle than each pair's own rule? Measured on the pairs of a split, against the oracle rotations.

    SNK_BENCH_DATA=DATA OMP_NUM_THREADS=1 python bench/pose_sync.py collect --dataset scape --split train \
        --edges 160 [--sample 60] [--rotate] --out FILE.jsonl
    python bench/pose_sync.py score FILE.jsonl [FILE.jsonl ...] [--min-agreement 0.5] [--far-deg 45] [--trust both]
    SNK_BENCH_DATA=DATA OMP_NUM_THREADS=1 python bench/pose_sync.py fit FILE.jsonl --out FITS.jsonl [--part 0/2] \
        [--trust support] [--only-beyond both] [--fitted DEG --limit N] [--band LO HI]

`collect` stores, for every pair of the split (or `--edges` random ones, plus `--sample` pairs of its
spread sample), `auto`'s hypotheses and choice (no ground truth), both shapes' canonical frames and the
oracle rotation; it resumes
from FILE. `--rotate` turns every shape by a rotation of its own, seeded by its name and the same in
each of its pairs (regime ii: only the no-prior rule applies). `score` synchronises each file's pairs as
a run does and prints, for the rule's choice, the synchronised choice, the collection's fitted rotation
(`pose_sync_pose=fitted`), the shapes' turned canonical frames (`pose_sync_pose=canonical`), the oracle rotations synchronised (how consistent a pose a shape is) and the
best candidate (the last two need the truth), the angle from the oracle: mean, median, pairs over 30
and over 90 degrees; then how many pairs the synchronisation overrides, mends (over 30 degrees before,
within after) and breaks.
`fit` runs `snk` (defaults, no alignment of its own) on every pair the synchronisation overrides, from
the rule's choice and from the collection's, as a run would pose them, and prints both errors (training
pairs: the error needs the truth); one line of FITS a fit, resumed; `--part K/N` fits every N-th pair;
`--only-beyond T` fits only the pairs that `--trust` overrides and trust T does not; `--fitted DEG`
instead fits, from the rule's choice and from the fitted rotation, a seeded random sample (`--limit`)
of the pairs where the two lie at least DEG degrees apart; `--band LO HI` instead fits every contestant
of the fitted pose's contest (the fitted rotation `collection`, the rule's choice, and the stored pose
`none` where the rule's own contest would weigh it) on every pair whose fitted rotation lies more than LO
and at most HI degrees from the rule's choice, one line a contestant.
`contest` reads such fits (of any mode, by pair and hypothesis name) and prints, for each contest
threshold (`SYNC_FAR_DEG`: the fitted rotation is contested beyond it), the mean error of the
hypothesis the contest keeps (`--pick`, no ground truth) on the pairs whose contestants are all fitted,
the contests held, and the pairs whose pick changes with the threshold.

    python bench/pose_sync.py contest FILE.jsonl FITS.jsonl [FITS.jsonl ...] [--thresholds 15,20,25,30,35,40,45]
"""

from __future__ import annotations

import argparse
import json
import zlib
from pathlib import Path

import numpy as np


def shape_rotation(name: str) -> np.ndarray:
    """A random rotation seeded by the shape's name (the same in every pair it is in)."""
    from eval.align import random_rotation

    return random_rotation(np.random.default_rng(zlib.crc32(name.encode())))


def collect(args) -> None:
    from tqdm import tqdm

    from eval import datasets as ds
    from eval.align import DEFAULT_POSE_CONTEST, oracle_rotation, resolve_prior, rotated
    from eval.pose_sync import hypotheses_record
    from protocols import get_protocol

    entry, root = get_protocol(args.dataset), ds.data_root()
    pairs = ds.all_pairs(entry, root, args.split)[0]
    if args.edges and args.edges < len(pairs):
        rng = np.random.default_rng(0)
        chosen = [pairs[i] for i in sorted(rng.choice(len(pairs), args.edges, replace=False))]
        pairs = chosen + [p for p in ds.spread_sample(pairs, args.sample) if p not in chosen]
    out = Path(args.out)
    done = {json.loads(line)["pair"] for line in out.read_text().splitlines()} if out.exists() else set()
    prior = "none" if args.rotate else resolve_prior("protocol", entry)
    for p in tqdm([p for p in pairs if p.id not in done], desc="pairs"):
        s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
        if args.rotate:
            s1, s2 = rotated(s1, shape_rotation(p.shape1)), rotated(s2, shape_rotation(p.shape2))
        row = {"dataset": entry["name"], "rotate": args.rotate, "prior": prior,
               **hypotheses_record(p, s1, s2, prior, DEFAULT_POSE_CONTEST),
               "oracle": oracle_rotation(s1.verts_unit, s2.verts_unit, ds.pair_truth(entry, root, p)).tolist()}
        with out.open("a") as fh:
            fh.write(json.dumps(row) + "\n")


def fitted_relative(rows: list[dict], sync: dict) -> dict:
    """{pair: the collection's fitted rotation of the pair} (eval.pose_sync.fitted_rotations; None where a
    shape has none), as `pose_sync_pose=fitted` poses it."""
    from eval.pose_sync import fitted_pose, fitted_rotations

    fitted = {"fitted_rotations": fitted_rotations({r["pair"]: r for r in rows}, sync)}
    return {r["pair"]: fitted_pose(r["source"], r["target"], fitted) for r in rows}


def shape_frames(rows: list[dict]) -> dict | None:
    """{shape: its canonical frame}: as `collect` stored them in each row, else from the shapes as collected
    (turned by their own rotations under --rotate; files collected before the frames were stored), or
    None where neither is at hand (a dataset not installed)."""
    from eval import datasets as ds
    from eval.align import canonical_frame, rotated
    from eval.pose_sync import record_frames
    from protocols import get_protocol

    if all("frames" in r for r in rows):
        return record_frames(rows)
    try:
        entry, root, frames = get_protocol(rows[0]["dataset"]), ds.data_root(), {}
    except KeyError:
        return None
    for name in sorted({r[k] for r in rows for k in ("source", "target")}):
        shape = ds.load_shape(entry, root, name)
        frames[name] = canonical_frame((rotated(shape, shape_rotation(name)) if rows[0]["rotate"] else shape).verts_unit)
    return frames


def summary(rows: list[dict], **rule) -> dict:
    """Degrees from the oracle of the rule's choice, the synchronised choice and the best candidate;
    `rule`: sync_override's settings (far_deg, min_agreement) where they are not the defaults."""
    from eval.pose_sync import angle_between, canonical_rotations, sync_override, synchronise, synchronise_collection

    sync = synchronise_collection({r["pair"]: r for r in rows})
    smooth = fitted_relative(rows, sync)
    names = sorted(sync["rotations"])
    idx = {n: i for i, n in enumerate(names)}
    A_oracle = synchronise(len(names), [(idx[r["source"]], idx[r["target"]], np.asarray(r["oracle"]), 1.0) for r in rows])
    frames = shape_frames(rows)
    canonical = canonical_rotations({r["pair"]: r for r in rows}, frames)["rotations"] if frames else None
    off = {"rule": [], "synchronised": [], "fitted": [], **({"canonical": []} if canonical else {}),
           "oracle synchronised": [], "best candidate": []}
    applied = 0
    for r in rows:
        verdict = sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync, **rule)
        name = verdict["collection_choice"] if verdict["applied"] else r["choice"]
        applied += verdict["applied"]
        R_oracle = np.asarray(r["oracle"])
        off["rule"].append(angle_between(np.asarray(r["candidates"][r["choice"]]), R_oracle))
        off["synchronised"].append(angle_between(np.asarray(r["candidates"][name]), R_oracle))
        off["fitted"].append(angle_between(smooth[r["pair"]], R_oracle) if smooth[r["pair"]] is not None else np.nan)
        if canonical:
            off["canonical"].append(angle_between(canonical[r["source"]] @ canonical[r["target"]].T, R_oracle))
        off["oracle synchronised"].append(angle_between(A_oracle[idx[r["source"]]] @ A_oracle[idx[r["target"]]].T, R_oracle))
        off["best candidate"].append(min(angle_between(np.asarray(R), R_oracle) for R in r["candidates"].values()))
    off = {k: np.asarray(v) for k, v in off.items()}
    return {"off": off, "applied": applied, "mended": int(((off["rule"] > 30) & (off["synchronised"] <= 30)).sum()),
            "broken": int(((off["rule"] <= 30) & (off["synchronised"] > 30)).sum()),
            "shapes": len({r[k] for r in rows for k in ("source", "target")})}


def score(args) -> None:
    rows = [json.loads(line) for f in args.files for line in Path(f).read_text().splitlines()]
    by_set: dict = {}
    for r in rows:
        by_set.setdefault((r["dataset"], r["rotate"]), []).append(r)
    for (name, rot), rs in by_set.items():
        s = summary(rs, far_deg=args.far_deg, min_agreement=args.min_agreement, trust=args.trust)
        print(f"{name}{' under per-shape random rotations' if rot else ''}: {len(rs)} pairs over {s['shapes']} "
              "shapes; degrees from the oracle: mean, median, pairs over 30, over 90")
        for label, v in s["off"].items():
            n = "" if np.isfinite(v).all() else f"  ({int(np.isfinite(v).sum())} pairs whose shapes have one)"
            print(f"  {label:<24} {np.nanmean(v):6.1f} {np.nanmedian(v):6.1f} {int((v > 30).sum()):4d} {int((v > 90).sum()):4d}{n}")
        print(f"  overridden {s['applied']}: mended {s['mended']}, broken {s['broken']}")


def rule_contest(r: dict) -> list[str]:
    """The rule's own contest of a collected pair under the default `pose_contest=far` (eval.align.choose_pose):
    an upright choice turned more than UPRIGHT_ANGLE from the stored pose against the stored pose."""
    from eval.align import rotation_angle, upright_contest

    if r["prior"] == "none":
        return []
    return upright_contest(r["choice"], rotation_angle(np.asarray(r["candidates"][r["choice"]])))


def fitted_apart(rows: list[dict], sync: dict) -> list[tuple[dict, float]]:
    """[(row, degrees)] for the pairs whose shapes both have a fitted rotation: the angle between it and the
    rule's choice; each such row gains its fitted rotation as the candidate `collection`."""
    from eval.pose_sync import angle_between

    smooth, out = fitted_relative(rows, sync), []
    for r in rows:
        R = smooth[r["pair"]]
        if R is not None:
            r["candidates"]["collection"] = R.tolist()
            out.append((r, angle_between(R, np.asarray(r["candidates"][r["choice"]]))))
    return out


def contestants(r: dict) -> list[str]:
    """Every hypothesis the fitted pose's contest can weigh on a pair (eval.align.fitted_alignment)."""
    return list(dict.fromkeys(["collection", r["choice"], *rule_contest(r)]))


def fit(args) -> None:
    from eval import datasets as ds
    from eval.align import canonical_frame, pose_shapes, rotated
    from eval.matchers import resolve_config, run_matcher
    from eval.diagnostics import map_diagnostics
    from eval.evaluate import pair_scorer
    from eval.pose_sync import angle_between, sync_override, synchronise_collection
    from protocols import get_protocol

    rows = [json.loads(line) for line in Path(args.file).read_text().splitlines()]
    sync = synchronise_collection({r["pair"]: r for r in rows})
    todo = []  # [(row, [(which, hypothesis name)])]
    if args.band:
        lo, hi = args.band
        todo = [(r, [("band", name) for name in contestants(r)]) for r, deg in fitted_apart(rows, sync) if lo < deg <= hi]
    elif args.fitted:  # the pairs whose fitted rotation lies at least that far from the rule's choice
        todo = [(r, [("rule", r["choice"]), ("sync", "collection")]) for r, deg in fitted_apart(rows, sync)
                if deg >= args.fitted]
        order = np.random.default_rng(0).permutation(len(todo))  # a seeded random sample, not the first shapes'
        todo = [todo[i] for i in order[:args.limit or len(todo)]]
    else:
        for r in rows:
            verdict = sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync, trust=args.trust)
            beyond = args.only_beyond and sync_override(r["source"], r["target"], r["candidates"], r["choice"], sync,
                                                        trust=args.only_beyond)["applied"]
            if verdict["applied"] and not beyond:
                todo.append((r, [("rule", r["choice"]), ("sync", verdict["collection_choice"])]))
    part, parts = (int(x) for x in args.part.split("/"))
    out = Path(args.out)
    done = set()  # (pair, which) fitted; in band mode (pair, hypothesis name), whichever mode fitted it
    for f in map(json.loads, out.read_text().splitlines()) if out.exists() else []:
        done.add((f["pair"], f["name"] if args.band else f["which"]))
    entry, root = get_protocol(rows[0]["dataset"]), ds.data_root()
    split = "train" if "train" in entry["split"] else "test"
    pairs = {p.id: p for p in ds.all_pairs(entry, root, split)[0]}
    cfg = resolve_config("snk", {"align": "none"})
    what = "pairs in the band; error x100 from each contestant" if args.band else \
        "pairs overridden; error x100 from the rule's choice and the collection's"
    print(f"{entry['name']}: {len(todo)} {what}")
    for i, (r, fits_wanted) in enumerate(todo):
        if i % parts != part:
            continue
        fits_wanted = [(which, name) for which, name in fits_wanted if (r["pair"], name if args.band else which) not in done]
        if not fits_wanted:
            continue
        p = pairs[r["pair"]]
        s1, s2 = ds.load_shape(entry, root, p.shape1), ds.load_shape(entry, root, p.shape2)
        if r["rotate"]:
            s1, s2 = rotated(s1, shape_rotation(p.shape1)), rotated(s2, shape_rotation(p.shape2))
        errors = pair_scorer(entry, root, p, s1, ds.pair_truth(entry, root, p))
        posed = {"align_candidates": {k: {"rotation": R} for k, R in r["candidates"].items()}}
        if r["prior"] == "none":  # the record `auto` keeps: the pair is posed in the target's canonical frame
            posed["align_target_rotation"] = canonical_frame(s1.verts_unit).tolist()
        for which, name in fits_wanted:
            R = np.asarray(r["candidates"][name])
            a, b = pose_shapes(s1, s2, posed, name)
            out_m = run_matcher("snk", a, b, cfg)
            p2p_21 = np.asarray(out_m["p2p_21"])
            rec = {"pair": r["pair"], "which": which, "name": name, "off": angle_between(R, np.asarray(r["oracle"])),
                   "error_x100": float(errors(p2p_21).mean() * 100), "objective": out_m.get("info", {}).get("objective"),
                   **map_diagnostics(p2p_21, s1, s2)}
            with out.open("a") as fh:
                fh.write(json.dumps(rec) + "\n")
        print(f"  fitted {r['pair']}", flush=True)
    if args.band:
        print(f"  read each contest threshold's pick with: python bench/pose_sync.py contest {args.file} {args.out}")
        return
    fits: dict = {}
    for f in map(json.loads, out.read_text().splitlines()):
        fits.setdefault(f["pair"], {})[f["which"]] = f
    both = [v for v in fits.values() if "rule" in v and "sync" in v]
    for v in both:
        print(f"  {v['rule']['pair']:<48} rule {v['rule']['name']:<12} {v['rule']['off']:5.0f} deg {v['rule']['error_x100']:6.2f}"
              f" | collection {v['sync']['name']:<12} {v['sync']['off']:5.0f} deg {v['sync']['error_x100']:6.2f}")
    if both:
        a, b = (np.array([v[k]["error_x100"] for v in both]) for k in ("rule", "sync"))
        print(f"  mean over {len(both)} pairs: rule {a.mean():.2f}, collection {b.mean():.2f}; lower on {(b < a).sum()}")


def contest(args) -> None:
    """Each contest threshold's pick, read off the fits of every contestant (no further fitting)."""
    from eval.align import contest_winner
    from eval.pose_sync import synchronise_collection

    rows = [json.loads(line) for line in Path(args.file).read_text().splitlines()]
    sync = synchronise_collection({r["pair"]: r for r in rows})
    fits: dict = {}
    for f in (json.loads(line) for name in args.fits for line in Path(name).read_text().splitlines()):
        fits.setdefault(f["pair"], {})[f["name"]] = f
    thresholds = [float(t) for t in args.thresholds.split(",")]
    picked: dict = {t: [] for t in thresholds}
    held = dict.fromkeys(thresholds, 0)
    used = []
    for r, between in fitted_apart(rows, sync):
        names, have = contestants(r), fits.get(r["pair"], {})
        rivals = {t: names if between > t else ["collection"] for t in thresholds}
        needed = {name for v in rivals.values() for name in v}
        if any(name not in have or (args.pick == "objective" and have[name].get("objective") is None) for name in needed):
            continue  # a contestant not fitted (or, for `objective`, fitted before fits recorded it)
        errs = {}
        for t, v in rivals.items():
            win = v[0] if len(v) == 1 else contest_winner(args.pick, {k: have[k].get("objective") for k in v},
                                                         {k: have[k] for k in v})
            errs[t] = have[win]["error_x100"]
            picked[t].append(errs[t])
            held[t] += len(v) > 1
        used.append(r["pair"])
        if max(errs.values()) - min(errs.values()) > 1:
            print(f"  {r['pair']:<28} {between:5.1f} deg  " + " ".join(f"{errs[t]:6.2f}" for t in thresholds) + "   "
                  + " ".join(f"{k}:{have[k]['error_x100']:.2f}/{have[k]['orientation']:.3f}" for k in names))
    print(f"{rows[0]['dataset']}: {len(used)} pairs with every contestant fitted; pick: {args.pick}")
    print("  threshold (degrees) " + " ".join(f"{t:6g}" for t in thresholds))
    print("  mean error x100     " + " ".join(f"{np.mean(picked[t]):6.2f}" if used else "     -" for t in thresholds))
    print("  contests held       " + " ".join(f"{held[t]:6d}" for t in thresholds))


def main() -> None:
    from eval.align import CONTEST_PICKS, DEFAULT_CONTEST_PICK
    from eval.pose_sync import DEFAULT_SYNC_TRUST, SYNC_FAR_DEG, SYNC_MIN_AGREEMENT, SYNC_TRUST_MODES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("--dataset", required=True)
    c.add_argument("--split", default="train")
    c.add_argument("--edges", type=int, default=0, help="random pairs of the split (0: every pair)")
    c.add_argument("--sample", type=int, default=0, help="with --edges: add the split's spread sample of this many pairs")
    c.add_argument("--rotate", action="store_true")
    c.add_argument("--out", required=True)
    s = sub.add_parser("score")
    s.add_argument("files", nargs="+")
    s.add_argument("--far-deg", type=float, default=SYNC_FAR_DEG, help="override a choice this far from the collection's")
    s.add_argument("--min-agreement", type=float, default=SYNC_MIN_AGREEMENT, help="... where both shapes agree this much")
    s.add_argument("--trust", choices=SYNC_TRUST_MODES, default=DEFAULT_SYNC_TRUST,
                   help="both: both shapes must agree; support: or one, with the other's candidates supporting it")
    f = sub.add_parser("fit")
    f.add_argument("file")
    f.add_argument("--out", required=True)
    f.add_argument("--part", default="0/1", help="K/N: fit every N-th overridden pair from the K-th")
    f.add_argument("--trust", choices=SYNC_TRUST_MODES, default=DEFAULT_SYNC_TRUST)
    f.add_argument("--only-beyond", choices=SYNC_TRUST_MODES, default=None,
                   help="fit only the pairs --trust overrides and this trust does not")
    f.add_argument("--fitted", type=float, default=0.0, metavar="DEG",
                   help="instead: fit a seeded random sample of the pairs whose fitted rotation (pose_sync_pose=fitted) "
                        "lies at least DEG degrees from the rule's choice, from both")
    f.add_argument("--limit", type=int, default=0, help="with --fitted: at most this many pairs (0: all)")
    f.add_argument("--band", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="instead: fit every contestant of the pairs whose fitted rotation lies in (LO, HI] degrees "
                        "of the rule's choice")
    k = sub.add_parser("contest")
    k.add_argument("file")
    k.add_argument("fits", nargs="+")
    k.add_argument("--thresholds", default="15,20,25,30,35,40,45", help="contest thresholds in degrees, comma-separated")
    k.add_argument("--pick", choices=CONTEST_PICKS, default=DEFAULT_CONTEST_PICK)
    args = ap.parse_args()
    {"collect": collect, "score": score, "fit": fit, "contest": contest}[args.cmd](args)


if __name__ == "__main__":
    main()
