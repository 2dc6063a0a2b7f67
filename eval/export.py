"""Shipped results: the per-pair records of stored runs as compact text, without arrays, from which every
report table regenerates on a clone that has neither the data nor the results folder.

A shipped folder holds `runs.jsonl` (one line a run: its path, full specification and the protocol's
pair count) and `pairs.csv.gz` (one line a pair: the figures a report reads, and for a contested pair
every hypothesis's record). `eval.store.read_runs` reads such a folder as it reads a results folder;
figures that need per-point errors (the median over all points, the curves) are stored once per run at
export and shown only for exactly those pairs.
"""

from __future__ import annotations

import gzip
import io
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .map_sync import OWN
from .metrics import FIGURES
from .pose_sync import collection_degrees
from .provenance import PACKAGES

RUNS_FILE, PAIRS_FILE = "runs.jsonl", "pairs.csv.gz"
TIMINGS = ("load_s", "preprocess_s", "match_s", "total_s", "eval_s")
DIAGNOSTICS = ("orientation", "distortion")


def run_path(run) -> str:
    """A stored run's (or a run plan's) path as a shipped folder names it: dataset/method/run key."""
    return "/".join(run.rdir.parts[-3:])


def is_shipped(folder: Path) -> bool:
    return (Path(folder) / RUNS_FILE).is_file()


# What `provenance.versions` records of the libraries and the interpreter (this package's own commit is
# shipped apart, as `commit`).
LIBRARIES = (*(p for p in PACKAGES if p != "snk-bench"), "torch-cpu-capability", "python")


def libraries(versions: dict) -> str | None:
    """The numeric libraries a row ran with, as one field ("torch=2.13.0+cpu numpy=..."): a fit moves
    with their builds as with the processor, so a shipped row says which it had."""
    have = [f"{k}={versions[k]}" for k in LIBRARIES if versions.get(k)]
    return " ".join(have) or None


def library_versions(text) -> dict:
    """`libraries` read back into versions entries."""
    if not isinstance(text, str):
        return {}
    return dict(item.split("=", 1) for item in text.split() if "=" in item)


# What a pose contest stored per hypothesis, shipped so that another `contest_pick` reads off shipped rows.
# With each hypothesis's degrees from the pose the collection gives the pair (stored by the run from
# the code of the vote on; computed here from older rows' candidates), for the half-turn vote.
CONTEST_FIELDS = ("align_contest", "align_contest_objectives", "align_contest_diagnostics", "align_contest_errors_x100",
                  "align_contest_collection_deg", "align_vote")


def _rounded(value):
    """Floats to the 6 significant digits the CSV keeps, nested; a diagnostic's seconds are left out."""
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items() if k != "seconds"}
    return float(f"{value:.6g}") if isinstance(value, float) else value


def contest_record(info: dict) -> str | None:
    """A contested row's hypotheses (the rule's order), each one's objective, map diagnostics, error and,
    where the collection named a pose for the pair, degrees from it, as one JSON field; None without a
    contest."""
    if not info.get("align_contest_errors_x100"):
        return None
    degrees = collection_degrees(info)
    info = {**info, **({"align_contest_collection_deg": degrees} if degrees else {})}
    return json.dumps({k: _rounded(info[k]) for k in CONTEST_FIELDS if k in info}, sort_keys=True)


def map_sync_record(info: dict) -> str | None:
    """A synchronised row's choice (eval.map_sync): the kept candidate, how many there were and over how
    many shapes, the kept and the own map's distortion (and, under `map_sync=pose`, their distance to the
    collection's pose) and the own map's error, as one JSON field; None for a pairwise row."""
    rec = info.get("map_sync")
    if not rec:
        return None
    if "distortion_kept" in rec:  # a shipped row read back: already in this form
        return json.dumps(rec, sort_keys=True)
    pose = rec.get("pose_degrees")  # map_sync=pose: the kept and the own map's distance to the collection's pose
    return json.dumps(_rounded({"kept": rec["kept"], "candidates": rec["candidates"], "shapes": rec["shapes"],
                                "distortion_kept": rec["distortion"][rec["kept"]],
                                "distortion_own": rec["distortion"][OWN],
                                "own_mean_error_x100": rec["own"]["mean_error_x100"],
                                **({"pose_degrees_kept": pose[rec["kept"]], "pose_degrees_own": pose[OWN]} if pose else {})}),
                      sort_keys=True)


def pair_record(run_path: str, row: dict) -> dict:
    """One row as shipped: the figures, the seconds split, memory, diagnostics, seed, commit, processor,
    libraries, pose choice and, for a contested pair, every hypothesis's record (`contest_record`)."""
    rec = {"run": run_path, "pair_id": row["pair_id"], "status": row.get("status"),
           "error": (row.get("error") or "")[:200]}
    rec.update({k: row.get(k) for k in FIGURES})
    rec.update({k: (row.get("timings") or {}).get(k) for k in TIMINGS})
    rec.update({k: (row.get("diagnostics") or {}).get(k) for k in DIAGNOSTICS})
    rec.update({"peak_rss_mb": row.get("peak_rss_mb"), "seed": row.get("seed"),
                "commit": (row.get("versions") or {}).get("snk-bench-commit"),
                "cpu": (row.get("versions") or {}).get("cpu"),
                "align_choice": (row.get("info") or {}).get("align_choice"),
                "libraries": libraries(row.get("versions") or {}),
                "align_contest": contest_record(row.get("info") or {}),
                "map_sync": map_sync_record(row.get("info") or {})})
    return rec


def pooled_figures(run) -> dict:
    """What needs every point of every pair, computed once at export over the run's finished pairs: the
    median over all points and the cumulative curves (rounded; a report reads them only for exactly
    these pairs)."""
    from .metrics import summarise_run

    summary = summarise_run(run, None)
    return {"pairs_ok": summary["pairs_ok"],
            "median_error_x100": None if summary["median_error_x100"] is None else round(summary["median_error_x100"], 6),
            **{k: [round(v, 6) for v in summary[k]] if summary[k] else None for k in ("curve_025", "curve_010")}}


def export_runs(runs: list, dest: Path, totals: dict, keep: list[tuple[dict, list[dict]]] = (),
                merge: dict[str, tuple[dict, list[dict]]] | None = None) -> tuple[int, int]:
    """Write the runs (eval.store.StoredRun, with `totals[run path]` their protocol pair counts) to `dest`,
    with `keep` (runs already shipped, from `shipped_parts`) beside them, in path order; (runs, pair
    rows) written. A run whose path is in `merge` (shipped parts by path) keeps that part's pairs it
    lacks (`merge_parts`). The files are byte-for-byte the same for the same rows."""
    dest, merge = Path(dest), merge or {}
    dest.mkdir(parents=True, exist_ok=True)
    parts = [({"path": run_path(run), "spec": run.spec, "pairs_total": totals.get(run_path(run)),
               "pooled": pooled_figures(run)},
              [pair_record(run_path(run), r) for r in sorted(run.rows, key=lambda r: r["pair_id"])]) for run in runs]
    parts = [merge_parts(part, merge[part[0]["path"]]) if part[0]["path"] in merge else part for part in parts]
    parts = sorted([*parts, *keep], key=lambda part: part[0]["path"])
    lines = [json.dumps(line, sort_keys=True) for line, _ in parts]
    records = [rec for _, recs in parts for rec in recs]
    (dest / RUNS_FILE).write_text("\n".join(lines) + "\n")
    text = pd.DataFrame.from_records(records, columns=list(pair_record("", {"pair_id": ""}))).to_csv(
        index=False, float_format="%.6g")
    buf = io.BytesIO()
    with gzip.GzipFile(fileobj=buf, mode="wb", mtime=0) as gz:  # no timestamp: same rows, same bytes
        gz.write(text.encode())
    (dest / PAIRS_FILE).write_bytes(buf.getvalue())
    return len(lines), len(records)


def merge_parts(new: tuple[dict, list[dict]], old: tuple[dict, list[dict]]) -> tuple[dict, list[dict]]:
    """One run shipped in parts (continued on a machine without the earlier part's results folder): the
    new part's records, and the old part's for the pairs the new one lacks. The curves over all points
    are the point-count-weighted means of the parts' (exact); the median over all points needs every
    point's error, so the merged run ships none."""
    (line, recs), (old_line, old_recs) = new, old
    if old_line["spec"] != line["spec"]:
        raise ValueError(f"{line['path']}: the shipped run of this path has another specification; not merged")
    have = {rec["pair_id"] for rec in recs}
    extra = [rec for rec in old_recs if rec["pair_id"] not in have]
    if not extra:
        return new
    merged = sorted([*recs, *extra], key=lambda rec: rec["pair_id"])
    pooled = {"pairs_ok": sum(rec["status"] == "ok" for rec in merged), "median_error_x100": None,
              "curve_025": None, "curve_010": None}
    new_ok = [rec for rec in recs if rec["status"] == "ok"]
    old_ok = [rec for rec in old_recs if rec["status"] == "ok"]
    old_pooled = old_line.get("pooled") or {}
    # the old part's curves are over all of its finished pairs: usable when the new part redid none of them
    if old_pooled.get("pairs_ok") == len(old_ok) and not have & {rec["pair_id"] for rec in old_ok}:
        parts = [(p, sum(rec["n_points"] for rec in ok)) for p, ok in ((line["pooled"], new_ok), (old_pooled, old_ok)) if ok]
        if all(p.get("curve_025") and p.get("curve_010") for p, _ in parts):
            total = sum(w for _, w in parts)
            for k in ("curve_025", "curve_010"):
                pooled[k] = [round(float(v), 6) for v in sum(np.asarray(p[k]) * w for p, w in parts) / total]
    return {**line, "pooled": pooled}, merged


def shipped_parts(folder: Path) -> list[tuple[dict, list[dict]]]:
    """(run line, pair records) of every run of a shipped folder, as written: what an export that adds
    runs to the folder keeps of it (the runs of results folders that may no longer exist)."""
    folder = Path(folder)
    runs = [json.loads(line) for line in (folder / RUNS_FILE).read_text().splitlines() if line.strip()]
    pairs = pd.read_csv(folder / PAIRS_FILE, keep_default_na=True, dtype={"pair_id": str, "error": str})
    by_run: dict[str, list[dict]] = {}
    for rec in pairs.to_dict("records"):
        by_run.setdefault(rec["run"], []).append(rec)
    return [(r, by_run.get(r["path"], [])) for r in runs]


def shipped_pair_ids(folder: Path, path: str, retry_failed: bool = False) -> set[str]:
    """The pairs a shipped folder holds for the run of `path` (`run_path`: the same configuration, the
    same run key), failed ones included unless `retry_failed`."""
    return {rec["pair_id"] for line, recs in shipped_parts(folder) if line["path"] == path
            for rec in recs if not retry_failed or rec["status"] == "ok"}


def _row(rec: dict) -> dict:
    """A shipped pair record back in the shape of a stored row (what summaries and tables read)."""
    def val(k):
        v = rec.get(k)
        return None if v is None or (isinstance(v, float) and v != v) else v

    row = {"pair_id": rec["pair_id"], "status": rec["status"], "error": val("error")}
    row.update({k: val(k) for k in FIGURES})
    row["timings"] = {k: val(k) for k in TIMINGS}
    row["diagnostics"] = {k: val(k) for k in DIAGNOSTICS}
    row.update({"peak_rss_mb": val("peak_rss_mb"), "seed": val("seed"),
                "versions": {"snk-bench-commit": val("commit"), "cpu": val("cpu"), **library_versions(val("libraries"))},
                "info": {"align_choice": val("align_choice"), **json.loads(val("align_contest") or "{}"),
                         **({"map_sync": json.loads(val("map_sync"))} if val("map_sync") else {})}})
    return row


def read_shipped(folder: Path) -> list[tuple[str, dict, int | None, list[dict], dict | None]]:
    """(run path, spec, protocol pair count, rows, pooled figures) for every run of a shipped folder."""
    return [(r["path"], r["spec"], r.get("pairs_total"), [_row(rec) for rec in recs], r.get("pooled"))
            for r, recs in shipped_parts(folder)]
