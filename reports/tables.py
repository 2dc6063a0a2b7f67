"""Leaderboard tables from stored rows only (never recomputes), with the paper's numbers as quoted rows."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from eval import store
from eval.align import resolve_prior
from eval.matchers import available, get_matcher
from eval.metrics import summarise_run
from eval.plan import AUTO_BEFORE, auto_defaults_for, fill_auto, protocol_sync_pose
from eval.pose_sync import NO_PRIOR_SYNC_POSE
from protocols import ABLATIONS_QUOTED, LATER, PUBLISHED, all_protocols, get_protocol

# Quoted results name datasets as the papers do; this maps them onto our protocol names.
QUOTED_DATASET = {"SHREC19_r": "SHREC19_r_rebuilt"}


def run_label(spec: dict) -> str:
    """The method name, plus the options that differ from its defaults (and a non-default solver).

    An `align_prior` the harness resolved from the default (`protocol`: upright or none, by dataset), and
    the default `pose_contest` and `contest_pick`, are not choices and are not shown: `snk` on FAUST_r is
    labelled `snk`. A zero-shot run from before `contest_pick`, on data where a contest can start, settled
    its contests by the objective and is labelled so; one from before `pose_sync` is labelled
    `pose_sync=off`, one from before `pose_sync_contest` (where contests can start) `pose_sync_contest=off`,
    one without a prior from before its own `pose_sync_trust` default `pose_sync_trust=both`, one on data
    whose protocol declares `shared_principal_axes` from before its canonical default `pose_sync_pose=candidate`.
    """
    if spec["method"] == "imported":  # maps made elsewhere: the name they were scored under
        return f"{spec['config'].get('name') or 'maps'} (imported)"
    try:
        entry = get_matcher(spec["method"])
    except KeyError:
        entry = {"defaults": {}, "before_option": {}}
    defaults = dict(entry["defaults"])
    config = {**entry.get("before_option", {}), **spec["config"]}  # a run from before an option: what it ran with
    if spec["config"].get("align") == "auto":
        try:
            protocol = get_protocol(spec["dataset"])
            defaults["align_prior"] = resolve_prior(defaults.get("align_prior", "protocol"), protocol)
        except (KeyError, ValueError):  # a protocol not installed here: compare with the default as it is
            protocol = {}
        config = fill_auto(config, AUTO_BEFORE)  # a run from before an option: what it ran with
        shared_pose = protocol_sync_pose(protocol, config, AUTO_BEFORE["pose_sync"])
        if shared_pose:  # the protocol's default; a run from before it posed the collection by `candidate`
            defaults["pose_sync_pose"] = shared_pose
            config.setdefault("pose_sync_pose", NO_PRIOR_SYNC_POSE)
        for key, value in auto_defaults_for(config).items():
            defaults.setdefault(key, value)
    diff = [f"{k}={v}" for k, v in sorted(config.items()) if defaults.get(k, object()) != v]
    label = spec["method"] + (f"[{','.join(diff)}]" if diff else "")
    if spec.get("geodesic", "heat") != "heat":
        label += f" ({spec['geodesic']} geodesics)"
    return label


GT_ALIGNED = "ground-truth alignment, not zero-shot"


def measured_kind(spec: dict) -> str:
    """'measured' for our implementations, 'measured (peer)' for wrapped outside ones, 'measured
    (imported)' for maps made elsewhere and scored here; a run whose alignment used the ground truth
    (`align=oracle`) is marked as such, in a group of its own."""
    try:
        registered = get_matcher(spec["method"]).get("kind")
    except KeyError:
        registered = None
    kind = f"measured ({registered})" if registered in ("peer", "imported") else "measured"
    return f"{kind}, {GT_ALIGNED}" if spec["config"].get("align") == "oracle" else kind


def dataset_label(name: str, rebuilt: bool, split: str = "test") -> str:
    """The column a run belongs to: runs on another split than the test one get a column of their own."""
    label = f"{name} (rebuilt)" if rebuilt and "rebuilt" not in name else name
    return label if split == "test" else f"{label} ({split})"


def run_dataset_label(spec: dict) -> str:
    """The leaderboard column of a stored run, from its spec."""
    return dataset_label(spec["dataset"], spec.get("rebuilt", False), spec.get("split", "test"))


def total_pairs(dataset: str, split: str = "test", data_root: str | None = None) -> int | None:
    """The protocol's pair count, where its data is reachable (for 'n of N' in tables)."""
    from eval import datasets as ds

    try:
        entry = next(e for e in all_protocols().values() if e["name"] == dataset)
        return len(ds.all_pairs(entry, ds.data_root(data_root), split)[0])
    except Exception:
        return None


def largest_runs(runs: list[store.StoredRun], label: str) -> dict[str, store.StoredRun]:
    """Dataset column -> the run labelled `label` with the most finished pairs there."""
    best: dict[str, store.StoredRun] = {}
    for run in runs:
        col = run_dataset_label(run.spec)
        if run_label(run.spec) == label and run.ok and (col not in best or len(run.ok) > len(best[col].ok)):
            best[col] = run
    return best


def pairs_finished_by(runs: list[store.StoredRun], label: str) -> dict[str, set]:
    """Dataset column -> ids of the pairs the run `label` has finished (its largest run, if several)."""
    return {col: {r["pair_id"] for r in run.ok} for col, run in largest_runs(runs, label).items()}


def summarised_runs(out: Path, pairs_of: str | None = None,
                    stored: list[store.StoredRun] | None = None) -> list[tuple[store.StoredRun, dict]]:
    """Every stored run with rows, and its summary (eval.metrics.summarise_run): what every report shows.

    `pairs_of` (a run label, as the leaderboard names it) restricts every run of a dataset to the pairs
    that run has finished, to compare methods on the same pairs while one of them is still running;
    those pairs are then the total, and datasets without such a run are left out. `stored`: the runs
    of `out` when the caller has read them already.
    """
    runs = store.read_runs(out) if stored is None else stored
    ref = pairs_finished_by(runs, pairs_of) if pairs_of else {}
    summarised = []
    for run in runs:
        col = run_dataset_label(run.spec)
        if pairs_of:
            if col not in ref:
                continue
            run, total = run.only(ref[col]), len(ref[col])
        elif run.shipped:  # recorded at export: a clone without the data still knows the split's size
            total = run.pairs_total
        else:
            total = total_pairs(run.spec["dataset"], run.spec.get("split", "test"))
        if run.rows:
            summarised.append((run, summarise_run(run, total)))
    return summarised


# Report columns of the summary's figures (the names the tables and their JSON have always used).
SUMMARY_COLUMNS = {"pairs_ok": "pairs", "pairs_total": "pairs_total", "pairs_failed": "failed",
                   "mean_error_x100": "mean_error_x100", "median_error_x100": "median_error_x100", "auc": "auc",
                   "mean_error_flip_x100": "flip_mean_x100", "ci95": "ci95", "seconds_per_pair": "s_per_pair",
                   "preprocess_s_per_pair": "preprocess_s", "match_s_per_pair": "match_s",
                   "peak_rss_mb": "peak_rss_mb", "orientation": "orientation", "distortion": "distortion"}


def collect_runs(out: Path, pairs_of: str | None = None, stored: list[store.StoredRun] | None = None) -> pd.DataFrame:
    """One row per stored run: its summary over every pair stored for it (see `summarised_runs`)."""
    records = []
    for run, summary in summarised_runs(out, pairs_of, stored):
        record = {"dataset": run_dataset_label(run.spec), "method": run_label(run.spec),
                  "kind": measured_kind(run.spec), "run": run.rdir.name, "path": str(run.rdir)}
        for key, column in SUMMARY_COLUMNS.items():
            value = summary[key]
            record[column] = np.nan if value is None and key not in ("ci95", "pairs_total") else value
        if record["kind"].startswith("measured (imported)"):  # reading a file is not the method's runtime
            record.update({c: np.nan for c in ("s_per_pair", "preprocess_s", "match_s", "peak_rss_mb")})
        record.update({"geodesic": run.spec.get("geodesic", "heat"), "align": run.spec["config"].get("align", "n/a")})
        records.append(record)
    runs = pd.DataFrame.from_records(records)
    if len(runs):
        runs["pairs_total"] = runs["pairs_total"].astype("Int64")  # 190, not 190.0, beside unknown totals
    return runs


# Zero-shot methods of SNK's line align the non-oriented sets with a ground-truth rigid fit in their
# public code (docs/snk.md, Alignment): their quoted rows say so, as our align=oracle rows do.
GT_ALIGNED_QUOTED = {"zero-shot"}


def quoted_rows(datasets: set[str] | None = None) -> pd.DataFrame:
    """The papers' numbers: the SNK paper's tables, then later results on the same datasets."""
    q = pd.concat([pd.read_csv(PUBLISHED), pd.read_csv(LATER)], ignore_index=True)
    q["dataset"] = q["dataset"].map(lambda d: dataset_label(QUOTED_DATASET.get(d, d), d in QUOTED_DATASET))
    q = q.rename(columns={"mean_geodesic_error_x100": "mean_error_x100"})
    q["kind"] = "quoted: " + q["source"].str.replace(r" (comparison )?tables?( [\d\-, ]+)?$", "", regex=True)
    family = q["family"].where(~q["family"].isin(GT_ALIGNED_QUOTED), q["family"] + ", ground-truth-aligned")
    q["method"] = q["method"] + " (" + family + ")"
    if datasets is not None:
        q = q[q["dataset"].isin(datasets)]
    return q[["dataset", "method", "kind", "mean_error_x100"]]


def coverage_cell(mean: float, pairs: int, total: int | None, failed: int = 0) -> str:
    """A leaderboard cell; a run over part of the split says how many pairs it covers (when that is known),
    and a run that reached every pair but stored some as failed says how many."""
    partial = total is not None and not pd.isna(total) and pairs < total
    if not partial:
        return _fmt(float(mean))
    failed = 0 if failed is None or pd.isna(failed) else int(failed)
    every = failed and pairs + failed >= total
    return _fmt(float(mean)) + f" ({pairs}/{int(total)} pairs{f', {failed} failed' if every else ''})"


def leaderboard(out: Path, with_quoted: bool = True, coverage: bool = False, pairs_of: str | None = None,
                stored: list[store.StoredRun] | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(wide table: methods x datasets of mean error x100, long table of every measured run).

    Runs of registered ablations are in the long table and the ablation table, not the wide one: they
    are variants of a method on a sample, not entries. With `coverage`, the cells are text and a run
    over part of its split is marked '(n/N pairs)'.
    """
    runs = collect_runs(out, pairs_of, stored)
    cols = ["dataset", "method", "kind", "mean_error_x100"]
    ablations = ablation_bases()
    entries = runs[[label.split("[")[0] not in ablations for label in runs["method"]]] if len(runs) else runs
    if len(entries):  # the cell of a label is its largest run (the pivot keeps the first), as the curves are
        entries = entries.sort_values("pairs", ascending=False, kind="stable")
    frames = [entries[cols].copy()] if len(entries) else []
    if coverage and frames:
        frames[0]["mean_error_x100"] = [coverage_cell(m, p, t, f) for m, p, t, f in
                                        zip(entries["mean_error_x100"], entries["pairs"], entries["pairs_total"],
                                            entries["failed"])]
    if with_quoted:
        frames.append(quoted_rows().astype({"mean_error_x100": object}) if coverage else quoted_rows())
    both = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=cols)
    wide = both.pivot_table(index=["kind", "method"], columns="dataset", values="mean_error_x100", aggfunc="first")
    wide = wide.reset_index().sort_values(["kind", "method"], key=lambda s: s.map(_kind_order) if s.name == "kind" else s)
    return wide.reset_index(drop=True), runs


def _kind_order(kind: str) -> int:
    if kind.startswith("measured"):
        base = {"measured": 0, "measured (peer)": 1, "measured (imported)": 2}.get(kind.split(",")[0], 2)
        return base + (3 if GT_ALIGNED in kind else 0)
    return 6 if kind == "quoted: SNK paper" else 7


def _fmt(v, digits=2) -> str:
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


DETAIL_COLUMNS = ["dataset", "method", "align", "pairs", "failed", "mean_error_x100", "ci95", "median_error_x100", "auc",
                  "flip_mean_x100", "orientation", "distortion", "s_per_pair", "preprocess_s", "match_s", "peak_rss_mb",
                  "geodesic"]


def details(runs: pd.DataFrame) -> pd.DataFrame:
    if not len(runs):
        return runs
    d = runs.copy()
    d["pairs"] = [f"{p}" if pd.isna(t) else f"{p}/{t}" for p, t in zip(d["pairs"], d["pairs_total"])]
    cols = [c for c in DETAIL_COLUMNS if c != "median_error_x100" or d[c].notna().any()]  # none: shipped, restricted
    return d[cols].sort_values(["dataset", "mean_error_x100"]).reset_index(drop=True)


def to_markdown(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(_fmt(r[c]) for c in cols) + " |")
    return "\n".join(lines)


def to_latex(df: pd.DataFrame, caption: str) -> str:
    cols = list(df.columns)
    esc = lambda s: str(s).replace("_", r"\_").replace("%", r"\%").replace("&", r"\&")
    lines = [r"\begin{table}[t]", r"\centering", r"\begin{tabular}{" + "l" * 2 + "r" * (len(cols) - 2) + "}",
             r"\toprule", " & ".join(esc(c) for c in cols) + r" \\", r"\midrule"]
    for _, r in df.iterrows():
        lines.append(" & ".join(esc(_fmt(r[c])) for c in cols) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", rf"\caption{{{esc(caption)}}}", r"\end{table}"]
    return "\n".join(lines)


def ablation_bases() -> dict[str, str]:
    """Every registered ablation: the method it is an ablation of."""
    return {name: m["ablation_of"] for name, m in available().items() if m.get("ablation_of")}


def processors(run: store.StoredRun) -> set:
    """The processors a run's finished pairs ran on (None for rows recorded before the processor was)."""
    return {(r.get("versions") or {}).get("cpu") for r in run.ok}


def ablation_base(run: store.StoredRun, bases: list[store.StoredRun]) -> store.StoredRun | None:
    """The base-method run an ablation run is set beside, of `bases` (same label and dataset): one that
    ran on the ablation's processors where there is one, since SNK's fits move with the processor
    (docs/experiments.md s46), and of those the one sharing the most pairs with it; None if none shares one."""
    ids = {r["pair_id"] for r in run.ok}
    shared = lambda b: len(ids & {r["pair_id"] for r in b.ok})  # noqa: E731
    bases = [b for b in bases if shared(b)]
    same = [b for b in bases if processors(b) == processors(run)]
    return max(same or bases, key=shared, default=None)


def ablation_table(out: Path, stored: list[store.StoredRun] | None = None) -> pd.DataFrame:
    """Every stored run of a registered ablation beside its base method run with the same options (an
    ablation under `align=oracle` beside `snk[align=oracle]`) on the same pairs: per dataset, the
    ablation's mean, the base method's mean over the pairs the ablation has finished, and the paper's
    number where it quotes one. Empty without such runs."""
    ablations = ablation_bases()
    runs = [r for r in (store.read_runs(out) if stored is None else stored) if r.spec.get("split", "test") == "test"]
    quoted = pd.read_csv(ABLATIONS_QUOTED)
    quoted = {(m, d): v for m, d, v in zip(quoted["method"], quoted["dataset"], quoted["mean_geodesic_error_x100"])}
    labels = sorted({(run_label(r.spec), r.spec["method"]) for r in runs if r.spec["method"] in ablations})
    records = []
    for label, name in labels:
        base = ablations[name]
        base_label = base + label[len(name):]  # the same options on the base method
        for col, run in sorted(largest_runs(runs, label).items()):
            base_run = ablation_base(run, [r for r in runs if run_label(r.spec) == base_label
                                           and run_dataset_label(r.spec) == col])
            if base_run is None:
                continue
            ids = {r["pair_id"] for r in run.ok} & {r["pair_id"] for r in base_run.ok}
            mean = lambda r: summarise_run(r.only(ids), len(ids))["mean_error_x100"]  # as the leaderboard pools it
            dataset = run.spec["dataset"]
            records.append({"dataset": col, "method": label, "pairs": len(ids), "mean_error_x100": mean(run),
                            "base": base_label, "base on the same pairs": mean(base_run),
                            "paper": quoted.get((name, dataset), np.nan),
                            f"paper, {base}": quoted.get((base, dataset), np.nan)})
    table = pd.DataFrame.from_records(records)
    return table.sort_values(["dataset", "method"], ignore_index=True) if len(table) else table


# The SNK paper's two result tables: near-isometric sets, and the non-isometric SMAL_r.
PAPER_TABLES = {"Table 1: near-isometric (FAUST_r, SCAPE_r, SHREC'19)": ("FAUST_r", "SCAPE_r", "SHREC19_r_rebuilt"),
                "Table 2: non-isometric (SMAL_r)": ("SMAL_r",)}


def paper_tables(out: Path, heading_level: int = 2, stored: list[store.StoredRun] | None = None) -> str:
    """The leaderboard (measured and quoted rows) cut as the paper's tables 1 and 2: the test columns of
    each, the rows with a number in one of them."""
    wide, _ = leaderboard(out, with_quoted=True, coverage=True, stored=stored)
    parts = []
    for title, cols in PAPER_TABLES.items():
        cols = [c for c in cols if c in wide.columns]
        if not cols:
            continue
        table = wide[["kind", "method", *cols]]
        table = table[table[cols].notna().any(axis=1)]
        parts.append(f"{'#' * heading_level} {title}\n\n{to_markdown(table.reset_index(drop=True))}\n")
    return "\n".join(parts)


def render(out: Path, fmt: str = "md", with_quoted: bool = True, pairs_of: str | None = None,
           heading_level: int = 2, with_details: bool = True) -> str:
    stored = store.read_runs(out)  # once, for the leaderboard and the ablation table
    wide, runs = leaderboard(out, with_quoted, coverage=fmt in ("md", "tex"), pairs_of=pairs_of, stored=stored)
    if pairs_of and not len(runs):
        raise ValueError(f"no stored run is labelled {pairs_of!r} (the leaderboard's method column names runs)")
    det = details(runs)
    if fmt == "csv":
        return det.to_csv(index=False) + "\n" + wide.to_csv(index=False)
    if fmt == "json":
        return json.dumps({"leaderboard": json.loads(wide.to_json(orient="records")),
                           "runs": json.loads(runs.to_json(orient="records"))}, indent=1)
    cap = ("Mean geodesic error x100 (Princeton protocol, lower is better); quoted rows are the papers' numbers, not measured "
           "here (their SHREC19_r column is the literature's remeshed copy, shown beside our rebuilt one)")
    if fmt == "tex":
        return to_latex(wide, cap) + ("\n\n" + to_latex(det, "Measured runs: error, AUC, pairs evaluated, runtime")
                                      if with_details else "")
    h = "#" * heading_level
    board = f"{h} Leaderboard\n\n{cap}.\n\n{to_markdown(wide)}\n"
    if not with_details:
        return board
    abl = ablation_table(out, stored)
    abl_md = ("" if not len(abl) else
              f"\n{h} Ablations\n\nEach registered ablation of `snk` beside `snk` run with the same options (`base`) on the "
              "pairs both have finished, a base run on the same processor where one is stored (error x100); `paper`: the SNK paper's supplementary tables (FAUST_r only, its "
              "full-resolution configuration on ground-truth-aligned data; the rows here run `snk`'s fast mode).\n\n"
              f"{to_markdown(abl)}\n")
    return (f"{board}{abl_md}\n{h} Measured runs\n\n"
            f"Error x100 over all points of all pairs; AUC of the cumulative curve on [0, 0.10]; "
            f"ci95: bootstrap over pairs when a run covers a sample; seconds per pair = preprocessing + matching."
            + (f" Every run restricted to the pairs that {pairs_of} has finished." if pairs_of else "") + "\n\n"
            f"{to_markdown(det)}\n")
