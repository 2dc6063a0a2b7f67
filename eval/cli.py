"""`snk-bench`: run methods on benchmarks, list datasets, build reports and plots, prepare data."""

from __future__ import annotations

import functools
import json
import sys
from pathlib import Path

import click

from . import datasets as ds
from .io import DataError
from .shapes import GEODESIC_SOLVERS

DATA_ROOT = click.option("--data-root", type=click.Path(file_okay=False), default=None,
                         help="Benchmark data root (default: $SNK_BENCH_DATA).")
RESULTS = click.option("--results", type=click.Path(file_okay=False), default=None,
                       help="Results folder (default: $SNK_BENCH_RESULTS or ./snk-results).")


def renamed(old: str, new: str, **kwargs):
    """Accept the former spelling `old` of the option `new` for now: hidden from --help, it passes its
    value on as `new` and prints a one-line note that it is deprecated."""
    name, old_name = new.lstrip("-").replace("-", "_"), "old_" + old.lstrip("-").replace("-", "_")

    def decorate(fn):
        @functools.wraps(fn)
        def command(*args, **params):
            value = params.pop(old_name)
            if value is not None:
                click.echo(f"note: {old} is deprecated here; use {new}", err=True)
                if params.get(name) not in (None, value):
                    raise click.UsageError(f"{old} and {new} name different paths; give {new} only")
                params[name] = value
            return fn(*args, **params)

        return click.option(old, old_name, hidden=True, default=None, **kwargs)(command)

    return decorate


def parse_sets(values: tuple[str, ...]) -> dict:
    from .matchers import parse_value

    sets = {}
    for item in values:
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise click.BadParameter(f"expected key=value, got {item!r}", param_hint="--set")
        sets[key.strip()] = parse_value(value.strip())
    return sets


class _Group(click.Group):
    def invoke(self, ctx):
        """A plugin that fails to load is a one-line error for every command, not a traceback."""
        from .matchers import PluginError

        try:
            return super().invoke(ctx)
        except PluginError as exc:
            raise click.ClickException(str(exc)) from None


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
def main():
    """Evaluation and leaderboard harness for non-rigid shape matching (SNK and axiomatic baselines)."""


@main.command()
@click.option("--dataset", "-d", default="synthetic", show_default=True,
              help="faust, scape, smal, shrec19 (rebuilt copy), shrec19-original, synthetic (built in).")
@click.option("--method", "-m", default="zoomout", show_default=True, help="A registered method (see `snk-bench methods`).")
@click.option("--pairs", "n_pairs", type=int, default=None, help="Evaluate a deterministic spread sample of N pairs.")
@click.option("--sample", type=click.Choice(["spread", "first"]), default="spread", show_default=True,
              help="How --pairs N picks: spread evenly over the protocol's list, or its first N pairs.")
@click.option("--pair", default=None, help="Evaluate one pair, named as the protocol lists it: A,B.")
@click.option("--jobs", "-j", type=int, default=1, show_default=True, help="Pairs run in parallel (joblib processes).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a method option (repeatable); map_sync=distortion, for any method, weighs each "
                   "map against its compositions through the run's other shapes once every pair is done.")
@click.option("--geodesic", type=click.Choice(GEODESIC_SOLVERS), default="heat", show_default=True,
              help="Geodesic solver for the error metric.")
@click.option("--split", default="test", show_default=True, help="Protocol split (test, or train for tuning).")
@click.option("--retry-failed", is_flag=True, help="Recompute pairs stored as failed.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON summary object as the last line.")
@click.option("--no-plot", is_flag=True, help="Do not write the error-curve figure after the run.")
@click.option("--timeout-per-pair", type=float, default=None, metavar="SECONDS",
              help="Store a pair as failed when it runs longer (the run goes on).")
@click.option("--max-memory", type=float, default=None, metavar="MB",
              help="Store a pair as failed when its process's resident memory passes this (the run goes on).")
@click.option("--backend", type=click.Choice(["local", "dask", "dask-local"]), default="local", show_default=True,
              help="local: joblib processes; dask: a Dask cluster (--scheduler); dask-local: a LocalCluster (--workers).")
@click.option("--scheduler", default=None, help="Dask scheduler address for --backend dask, e.g. tcp://host:8786.")
@click.option("--workers", type=int, default=2, show_default=True, help="LocalCluster workers for --backend dask-local.")
@click.option("--skip-shipped", type=click.Path(file_okay=False, exists=True), default=None, metavar="FOLDER",
              help="Also skip the pairs a shipped folder (e.g. results/) holds for this configuration: a run "
                   "continued where its earlier results folder is gone (then `export --add --merge`).")
@click.option("--reuse", type=click.Path(file_okay=False, exists=True), default=None, metavar="RUN",
              help="A run folder (RESULTS/DATASET/METHOD/KEY) of the same method and pairs whose work this "
                   "configuration would redo exactly, e.g. SNK's first restart: read from its rows, not redone.")
@DATA_ROOT
@RESULTS
@renamed("--out", "--results", type=click.Path(file_okay=False))
def run(dataset, method, n_pairs, sample, pair, jobs, sets, geodesic, split, retry_failed, as_json, no_plot,
        timeout_per_pair, max_memory, backend, scheduler, workers, skip_shipped, reuse, data_root, results):
    """Run METHOD on the pairs of DATASET; finished pairs of the same configuration are skipped."""
    from .runner import RunOptions, execute, plan_run

    options = RunOptions(jobs=jobs, retry_failed=retry_failed, timeout_s=timeout_per_pair, max_mem_mb=max_memory,
                         backend=backend, scheduler=scheduler, workers=workers,
                         reuse=None if reuse is None else Path(reuse).resolve())
    try:
        plan = plan_run(dataset, method, parse_sets(sets), n_pairs, pair, results, data_root, geodesic, split, sample,
                        options)
    except (DataError, KeyError) as exc:
        raise click.ClickException(str(exc).strip('"'))
    if reuse:
        check_reuse(Path(reuse), plan)
    if skip_shipped:
        from .export import is_shipped, run_path, shipped_pair_ids

        if not is_shipped(Path(skip_shipped)):
            raise click.ClickException(f"{skip_shipped}: not a shipped results folder (no runs.jsonl)")
        shipped = shipped_pair_ids(Path(skip_shipped), run_path(plan), retry_failed)
        plan.pairs = [p for p in plan.pairs if p.id not in shipped]
        plan.notes.append(f"{len(shipped)} pairs of this configuration are shipped in {skip_shipped}: skipped "
                          f"({len(plan.pairs)} to run or stored here)")
        if not plan.pairs:
            raise click.ClickException(f"every selected pair is shipped in {skip_shipped}: nothing to run")
    for note in plan.notes:
        click.echo(f"note: {note}", err=True)
    _finish(plan, execute(plan), results, no_plot, as_json)


@main.command()
@click.option("--dataset", "-d", required=True, help="Dataset the maps are for (see `snk-bench datasets`).")
@click.option("--maps", "maps_dir", required=True, type=click.Path(file_okay=False),
              help="Folder of point maps, DIR/<pair id>.txt or .npy: one target vertex per source vertex.")
@click.option("--name", "label", required=True, help="The method's name in the reports (shown as 'NAME (imported)').")
@click.option("--one-based", is_flag=True, help="The files count vertices from 1 (Matlab), not 0.")
@click.option("--skip-missing", is_flag=True, help="Score the pairs that have a map; by default a missing map is an error.")
@click.option("--split", default="test", show_default=True, help="Protocol split the maps cover.")
@click.option("--jobs", "-j", type=int, default=1, show_default=True, help="Pairs scored in parallel.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON summary object as the last line.")
@click.option("--no-plot", is_flag=True, help="Do not write the error-curve figure.")
@DATA_ROOT
@RESULTS
def score(dataset, maps_dir, label, one_based, skip_missing, split, jobs, as_json, no_plot, data_root, results):
    """Score point maps made elsewhere on DATASET exactly as a run scores a method's maps; the rows are
    stored under --results and every report shows them as NAME (imported). Pair ids: `snk-bench pairs`."""
    from .runner import RunOptions, execute, plan_run
    from .score import check_maps

    maps = Path(maps_dir).resolve()
    if not maps.is_dir():
        raise click.ClickException(f"{maps}: no such folder of maps")
    try:
        plan = plan_run(dataset, "imported", {"maps": str(maps), "name": label, "one_based": one_based}, out=results,
                        data_root=data_root, split=split, options=RunOptions(jobs=jobs))
        keep, problems = check_maps(plan, maps, one_based, skip_missing)
    except (DataError, KeyError) as exc:
        raise click.ClickException(str(exc).strip('"'))
    if problems:
        shown = "\n  ".join(problems[:20]) + (f"\n  ... and {len(problems) - 20} more" if len(problems) > 20 else "")
        tip = "\n(--skip-missing scores the pairs that have a map)" if any("no map for pair" in m for m in problems) else ""
        raise click.ClickException(f"{len(problems)} problem(s) with the maps in {maps}, nothing scored:\n  {shown}{tip}")
    if not keep:
        raise click.ClickException(f"{maps}: no map for any {split} pair of {plan.entry['name']}")
    plan.pairs = keep
    _finish(plan, execute(plan), results, no_plot, as_json)


def check_reuse(folder: Path, plan) -> None:
    """`run --reuse`: the folder must be a run of the same dataset, split and method."""
    from .store import read_row

    spec = read_row(folder / "run.json")
    if spec is None:
        raise click.ClickException(f"{folder}: not a run folder (no run.json); name RESULTS/DATASET/METHOD/KEY")
    mine = {k: plan.spec[k] for k in ("dataset", "split", "method")}
    theirs = {k: spec.get(k) for k in mine}
    if theirs != mine:
        raise click.ClickException(f"{folder}: a run of {theirs}, not of {mine}: nothing to reuse")
    plan.notes.append(f"reusing the rows of {folder.name} where this configuration would redo their work exactly")


def _finish(plan, summary: dict, results, no_plot: bool, as_json: bool) -> None:
    """A run's summary line, curves and JSON; exit status 1 when every pair failed."""
    from reports.plots import plot_curves
    from reports.tables import run_label

    from .store import results_root

    summary["label"] = run_label(plan.spec)
    _print_summary(summary)
    if not no_plot and summary["pairs_ok"]:
        paths = plot_curves(results_root(results), results_root(results) / "plots", [plan.entry["name"]])
        click.echo(f"curves: {', '.join(str(p) for p in paths if p.suffix == '.png')}")
    if as_json:
        keys = ("dataset", "rebuilt", "method", "label", "run", "align", "geodesic", "pairs_selected", "pairs_total",
                "pairs_ok", "pairs_failed", "mean_error_x100", "median_error_x100", "auc", "mean_error_flip_x100",
                "ci95", "seconds_per_pair", "preprocess_s_per_pair", "match_s_per_pair", "results")
        click.echo(json.dumps({k: summary.get(k) for k in keys}))
    if summary["pairs_ok"] == 0 and summary["pairs_failed"]:
        sys.exit(1)


def _print_summary(s: dict) -> None:
    def f(v, d=2):
        return "-" if v is None else f"{v:.{d}f}"

    ci = f" [{f(s['ci95'][0])}, {f(s['ci95'][1])}]" if s.get("ci95") else ""
    name = s["dataset"] + (" (rebuilt)" if s["rebuilt"] and "rebuilt" not in s["dataset"] else "")
    header = f"{'dataset':<22} {'method':<24} {'pairs':>9} {'failed':>6} {'mean x100':>16} {'median':>7} {'AUC':>6} {'flip':>6} {'s/pair':>7}"
    click.echo(header)
    click.echo(f"{name:<22} {s['label']:<24} {s['pairs_ok']:>4}/{s['pairs_selected']:<4} {s['pairs_failed']:>6} "
               f"{f(s['mean_error_x100']) + ci:>16} {f(s['median_error_x100']):>7} {f(s['auc'], 3):>6} "
               f"{f(s['mean_error_flip_x100']):>6} {f(s['seconds_per_pair']):>7}")
    click.echo(f"results: {s['results']} (geodesics: {s['geodesic']}, align: {s['align']}, "
               f"{s['pairs_total']} pairs in the protocol)")


@main.command()
@click.option("--check", is_flag=True, help="Also read every mesh and ground-truth file (slower).")
@DATA_ROOT
def datasets(check, data_root):
    """List the datasets under the data root: shapes, pairs, and every problem found."""
    from .health import dataset_report

    root = ds.data_root(data_root)
    click.echo(f"data root: {root or '(none: pass --data-root or set SNK_BENCH_DATA)'}; "
               f"prepared copies: {ds.prepared_root()}")
    for line in dataset_report(root, check):
        click.echo(line)


@main.command()
@click.option("--dataset", "-d", required=True)
@click.option("--split", default="test", show_default=True)
@DATA_ROOT
def pairs(dataset, split, data_root):
    """List the pairs of DATASET: pair id (as rows and map files name it), source, target."""
    from protocols import get_protocol

    try:
        found, notes = ds.all_pairs(get_protocol(dataset), ds.data_root(data_root), split)
    except (DataError, KeyError) as exc:
        raise click.ClickException(str(exc).strip('"'))
    for note in notes:
        click.echo(f"note: {note}", err=True)
    click.echo("pair_id\tsource\ttarget")
    for p in found:
        click.echo(f"{p.id}\t{p.shape2}\t{p.shape1}")


@main.command()
def methods():
    """List the registered methods and their options."""
    from .matchers import available

    matchers = available()
    for name, m in sorted(matchers.items()):
        click.echo(f"{name}: {m['description']}")
        parent = matchers.get(name.split("-")[0]) if "-" in name else None
        if parent and parent is not m and set(parent["defaults"]) == set(m["defaults"]):
            diff = {k: v for k, v in m["defaults"].items() if parent["defaults"][k] != v}
            click.echo(f"    as {name.split('-')[0]}, with " + ", ".join(f"{k}={v}" for k, v in diff.items()))
        else:
            click.echo("    " + ", ".join(f"{k}={v}" for k, v in m["defaults"].items()))


@main.command()
@click.option("--format", "fmt", type=click.Choice(["md", "tex", "csv", "json", "html"]), default="md", show_default=True)
@click.option("--output", "-o", type=click.Path(), default=None,
              help="Where to write: a file (md, tex, csv, json; default stdout) or a folder (html; default ./snk-report).")
@renamed("--out", "--output", type=click.Path())
@RESULTS
@click.option("--no-quoted", is_flag=True, help="Leave out the papers' quoted numbers.")
@click.option("--no-gallery", is_flag=True, help="html: leave out the pictures of best, median and worst pairs.")
@click.option("--pairs-of", default=None, metavar="LABEL",
              help="Restrict every run to the pairs the run LABEL (as the leaderboard names it, e.g. snk) has "
                   "finished: methods on the same pairs while one is still running. Not for html.")
@click.option("--heading-level", type=click.IntRange(1, 6), default=2, show_default=True,
              help="md: level of the report's headings (3 to paste it under a section of your own).")
@click.option("--no-details", is_flag=True, help="md, tex: the leaderboard only, without the table of every run.")
@DATA_ROOT
def report(fmt, output, results, no_quoted, no_gallery, pairs_of, heading_level, no_details, data_root):
    """Leaderboard from stored rows only: methods x datasets, with quoted published rows marked as quoted."""
    from .store import results_root

    root = results_root(results)
    if fmt == "html" and pairs_of:
        raise click.UsageError("--pairs-of applies to md, tex, csv and json reports")
    if fmt == "html":
        from reports.html import write_html

        path = write_html(root, Path(output or "snk-report"), gallery=not no_gallery, data_root=data_root)
        click.echo(f"wrote {path}")
        return
    from reports.tables import render

    try:
        text = render(root, fmt, with_quoted=not no_quoted, pairs_of=pairs_of, heading_level=heading_level,
                      with_details=not no_details)
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    if output:
        Path(output).write_text(text)
        click.echo(f"wrote {output}")
    else:
        click.echo(text)


@main.command()
@click.option("--dataset", "-d", "dsets", multiple=True, help="Only these datasets (default: all stored).")
@click.option("--output", "-o", type=click.Path(file_okay=False), default=None,
              help="Folder for the figures (default: RESULTS/plots).")
@renamed("--dest", "--output", type=click.Path(file_okay=False))
@click.option("--t-max", type=float, default=0.25, show_default=True, help="Right end of the error axis.")
@click.option("--pairs-of", default=None, metavar="LABEL",
              help="Every curve over only the pairs the run LABEL (e.g. snk) has finished, as report --pairs-of.")
@RESULTS
@renamed("--out", "--results", type=click.Path(file_okay=False))
def plot(dsets, output, t_max, pairs_of, results):
    """Cumulative error curves (PNG and PDF), one figure per dataset with every stored run on it."""
    from reports.plots import plot_curves

    from .store import results_root

    root = results_root(results)
    paths = plot_curves(root, Path(output) if output else root / "plots", list(dsets) or None, t_max, pairs_of)
    if not paths:
        raise click.ClickException(f"no stored results under {root}"
                                   + (f" for a run labelled {pairs_of!r}" if pairs_of else ""))
    for p in paths:
        click.echo(str(p))


@main.command()
@click.option("--dataset", "-d", required=True)
@click.option("--method", "-m", required=True)
@click.option("--pair", required=True, help="A,B as the protocol lists it (stored by an earlier run).")
@click.option("--output", "-o", type=click.Path(dir_okay=False), default=None,
              help="PNG to write (default: RESULTS/pictures/<dataset>_<method>_<A>_<B>.png).")
@DATA_ROOT
@RESULTS
@renamed("--out", "--results", type=click.Path(file_okay=False))
def show(dataset, method, pair, output, data_root, results):
    """Picture of a stored map: colour transfer, per-point error, and SNK's deformed source."""
    from reports.pictures import render_pair

    from .store import results_root

    root = results_root(results)
    dest = Path(output) if output else root / "pictures" / f"{dataset}_{method}_{pair.replace(',', '_')}.png"
    try:
        path = render_pair(root, dataset, method, pair, dest, data_root)
    except (FileNotFoundError, RuntimeError, DataError, KeyError) as exc:
        raise click.ClickException(str(exc).strip('"'))
    click.echo(str(path))


@main.command()
@click.argument("dataset", type=click.Choice(["shrec19"], case_sensitive=False))
@click.option("--output", "-o", type=click.Path(file_okay=False), default=None,
              help="Output folder (default: $SNK_BENCH_PREPARED/SHREC19_r_rebuilt, $SNK_BENCH_PREPARED defaulting to <cache>/prepared).")
@renamed("--dest", "--output", type=click.Path(file_okay=False))
@click.option("--target-verts", type=int, default=5000, show_default=True)
@click.option("--jobs", "-j", type=int, default=1, show_default=True)
@click.option("--force", is_flag=True, help="Rebuild even when the copy there was built from the same release, size and code.")
@DATA_ROOT
def prepare(dataset, output, target_verts, jobs, force, data_root):
    """Rebuild a remeshed copy of SHREC'19 (about 5k vertices a shape) with its ground truth carried over;
    a copy already built from the same release, size and code is kept."""
    from .shrec import FOLDER, prepare_shrec19

    root = ds.data_root(data_root)
    if root is None:
        raise click.ClickException("no data root: pass --data-root or set SNK_BENCH_DATA")
    dest = Path(output) if output else ds.prepared_root() / FOLDER
    stamp = lambda: (dest / "manifest.json").stat().st_mtime_ns if (dest / "manifest.json").is_file() else None  # noqa: E731
    before = stamp()
    try:
        path = prepare_shrec19(root, dest, target_verts, jobs, force=force)
    except DataError as exc:
        raise click.ClickException(str(exc))
    click.echo(f"up to date: {path}" if before is not None and stamp() == before else f"wrote {path}")



@main.command()
@RESULTS
@click.option("--output", "-o", required=True, type=click.Path(file_okay=False),
              help="The shipped folder to write (runs.jsonl, pairs.csv.gz), e.g. results/ in the repository.")
@click.option("--dataset", "-d", "dsets", multiple=True, help="Only runs on these datasets (default: all).")
@click.option("--method", "-m", "labels", multiple=True, help="Only runs with these labels, as reports name them.")
@click.option("--split", "splits", multiple=True, help="Only runs on these splits (test, train; default: all).")
@click.option("--pairs-of", default=None, metavar="LABEL",
              help="Only the pairs the run LABEL has finished, in every run of its dataset (as report --pairs-of).")
@click.option("--add", is_flag=True,
              help="Keep the runs already in OUTPUT; an exported run replaces one with its label, dataset and split.")
@click.option("--beside", is_flag=True,
              help="With --add: keep shipped runs of the same label too, replacing only a run of the same path "
                   "(a base sample run beside the full run, for the ablation table).")
@click.option("--merge", is_flag=True,
              help="With --add: an exported run whose path is already shipped keeps the shipped pairs it lacks "
                   "(a run continued with `run --skip-shipped`); its curves merge, its median over all points "
                   "is not shipped.")
@DATA_ROOT
def export(results, output, dsets, labels, splits, pairs_of, add, beside, merge, data_root):
    """Write the per-pair records of stored runs (no arrays) as compact text: a folder that `report
    --results` reads on a clone without data or results (each run's median and curves computed here)."""
    from protocols import get_protocol
    from reports.tables import pairs_finished_by, run_dataset_label, run_label, total_pairs

    from .export import export_runs, is_shipped, run_path, shipped_parts
    from .store import read_runs, results_root

    if beside and not add:
        raise click.UsageError("--beside keeps shipped runs beside the exported ones: it needs --add")
    if merge and not add:
        raise click.UsageError("--merge adds to runs already shipped: it needs --add")
    names = {get_protocol(d)["name"] for d in dsets}
    runs = [r for r in read_runs(results_root(results)) if r.rows and not r.shipped
            and (not names or r.spec["dataset"] in names) and (not labels or run_label(r.spec) in labels)
            and (not splits or r.spec.get("split", "test") in splits)]
    if pairs_of:
        ref = pairs_finished_by(runs, pairs_of)
        runs = [r.only(ref[run_dataset_label(r.spec)]) for r in runs if run_dataset_label(r.spec) in ref]
        runs = [r for r in runs if r.rows]
    if not runs:
        raise click.ClickException("no stored run matches")
    totals = {run_path(r): total_pairs(r.spec["dataset"], r.spec.get("split", "test"), data_root)
              for r in runs}
    unknown = sorted({r.spec["dataset"] for r in runs if totals[run_path(r)] is None})
    if unknown:  # a partial run then reads as complete in every report of the shipped folder
        click.echo(f"warning: the protocol's pair count of {', '.join(unknown)} is unknown without its data "
                   "(--data-root or SNK_BENCH_DATA): those runs are shipped without it", err=True)
    keep, merged = [], {}
    if add and is_shipped(Path(output)):
        # what an exported run replaces: the shipped run of its path, or (a run of the same path has the
        # same spec) of its label, dataset and split
        def which(path: str, spec: dict):
            return path if beside else (spec["dataset"], spec.get("split", "test"), run_label(spec))

        replaced = {which(run_path(r), r.spec) for r in runs}
        shipped = shipped_parts(Path(output))
        keep = [(line, recs) for line, recs in shipped if which(line["path"], line["spec"]) not in replaced]
        exported = {run_path(r): {row["pair_id"] for row in r.rows} for r in runs}
        if merge:
            merged = {line["path"]: (line, recs) for line, recs in shipped if line["path"] in exported}
        else:  # a run continued elsewhere, exported again from its first folder, would lose the rest
            for line, recs in shipped:
                lost = {rec["pair_id"] for rec in recs} - exported.get(line["path"], {rec["pair_id"] for rec in recs})
                if lost:
                    click.echo(f"warning: {line['path']}: the shipped run holds {len(lost)} pairs the exported "
                               "one lacks; they are dropped (--merge keeps them)", err=True)
    try:
        n_runs, n_rows = export_runs(runs, Path(output), totals, keep, merged)
    except ValueError as exc:
        raise click.ClickException(str(exc))
    click.echo(f"wrote {n_runs} runs, {n_rows} pair records to {output}"
               + (f" ({len(keep)} runs kept from it)" if add else "")
               + (f" ({len(merged)} merged with their shipped part)" if merged else ""))


if __name__ == "__main__":
    main()
