"""Regenerate the tables that README.md and docs/results.md show from the shipped results/ folder
(what tests/test_shipped_results.py checks on every clone).

    python bench/readme_tables.py [--results results]

README.md: the block between its generated-tables markers, `snk-bench report --results results
--no-quoted --no-details --heading-level 3` (the leaderboard; the table of every run is on the page).
docs/results.md: a short header with the commands that made the rows, the paper's tables 1 and 2 (the leaderboard's columns of each), the full report with the quoted rows
of the SNK paper and of later papers, and the cumulative curves of every dataset (docs/figures/: the leaderboard's runs).
"""

from __future__ import annotations

import argparse
import re
import shutil
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BEGIN = "<!-- tables: snk-bench report --results results --no-quoted --no-details --heading-level 3 -->"
END = "<!-- end of tables -->"
PAGE_HEAD = """# Results

Generated from the per-pair records in [`results/`](../results) by `python bench/readme_tables.py`
(`snk-bench report --results results`); any clone regenerates it without the data. Measured rows sit
beside the numbers the SNK paper and later papers report ("quoted", each with its source). Rows
marked "ground-truth alignment, not zero-shot" (ours, `align=oracle`) or "ground-truth-aligned"
(quoted zero-shot methods of SNK's line, whose public code aligns the non-oriented sets with the
truth) used the ground truth for the pose.

## How the rows were made

    SNK_BENCH_DATA=DATA bash bench/baselines_full.sh RESULTS 2  # nn-xyz, wks, hks, zoomout: every test pair
    snk-bench run -d D -m snk --jobs 2 --results RESULTS --set align=oracle   # every test pair, D = faust, scape, smal, shrec19
    snk-bench run -d D -m snk --jobs 2 --results RESULTS                      # zero-shot, every test pair, D = faust, scape, smal, shrec19
    snk-bench run -d D -m snk --set pose_sync_pose=fitted --jobs 2 --results RESULTS   # D = faust, scape: their default before the ZoomOut pose
    snk-bench run -d D -m snk --set pose_map_orientation=0 --jobs 2 --results RESULTS   # D = faust, scape: the ZoomOut pose fitted on every map
    snk-bench run -d D -m snk --pairs 20 --jobs 2 --results RESULTS [--set align=oracle]
    snk-bench run -d D -m snk --pairs 20 --jobs 2 --results RESULTS [--set align=oracle] \\
        --set restarts=3 --set restart_pick=distortion --set restart_above=0.05   # the restarts rows
    snk-bench run -d faust -m snk --jobs 2 --results RESULTS --set restarts=3 --set restart_pick=distortion \\
        --set restart_above=0.05 --reuse RESULTS/FAUST_r/snk/KEY   # every test pair; KEY: the default run's folder
    snk-bench run -d smal -m snk --set pose_sync_pose=canonical --jobs 2 --results RESULTS   # the canonical-pose row
    snk-bench run -d smal -m snk --set pose_sync_pose=candidate --jobs 2 --results RESULTS   # SMAL_r's default before canonical-far
    snk-bench run -d shrec19 -m snk --set pose_contest=turns --jobs 2 --results RESULTS   # the half-turn contest row
    snk-bench run -d shrec19 -m snk --set pose_contest=turns --set contest_pick=vote --jobs 2 --results RESULTS \\
        --reuse RESULTS/SHREC19_r_rebuilt/snk/KEY   # the vote row; KEY: the contest row's folder (it refits only what that run passed over)
    snk-bench run -d D -m snk --set map_sync=distortion --jobs 2 --results RESULTS   # the synchronised rows: the zero-shot run, then the step over it
    snk-bench run -d D -m snk --set map_sync=pose --jobs 2 --results RESULTS         # the same with the pose filter (`map_sync=pose`)
    snk-bench export --results RESULTS -o results --split test [--add]
    snk-bench run ... --skip-shipped results && snk-bench export ... --add --merge   # a run continued on a fresh machine
    bash bench/snk_ablations.sh RESULTS 2 20 -- --set align=oracle           # the ablation table, FAUST_r and SMAL_r
    snk-bench run -d shrec19-original -m M --jobs 2 --results RESULTS  # the 60k-vertex release, every pair, M = zoomout, snk

"""


def main() -> None:
    from reports.plots import plot_curves
    from reports.tables import paper_tables, render

    ap = argparse.ArgumentParser()
    ap.add_argument("--results", default=str(REPO / "results"))
    args = ap.parse_args()
    block = render(Path(args.results), "md", with_quoted=False, heading_level=3, with_details=False).strip()
    readme = REPO / "README.md"
    text = readme.read_text()
    pattern = re.escape(BEGIN) + r"\n.*?" + re.escape(END)
    if not re.search(pattern, text, re.S):
        raise SystemExit(f"{readme}: no block between {BEGIN!r} and {END!r}")
    readme.write_text(re.sub(pattern, lambda _: f"{BEGIN}\n{block}\n{END}", text, flags=re.S))
    page = PAGE_HEAD + paper_tables(Path(args.results)) + "\n" + render(Path(args.results), "md", with_quoted=True).strip() + "\n"
    figures = REPO / "docs" / "figures"
    shutil.rmtree(figures, ignore_errors=True)
    pngs = [f for f in plot_curves(Path(args.results), figures, leaderboard_only=True) if f.suffix == ".png"]
    for pdf in figures.glob("*.pdf"):
        pdf.unlink()
    if pngs:
        page += "\n## Cumulative error curves\n\n" + "\n".join(f"![{f.stem}](figures/{f.name})" for f in sorted(pngs)) + "\n"
    (REPO / "docs" / "results.md").write_text(page)
    print(f"wrote the tables of {readme.name} and docs/results.md")


if __name__ == "__main__":
    main()
