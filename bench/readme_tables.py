"""Regenerate the tables that README.md and docs/results.md show from the shipped results/ folder
(what tests/test_shipped_results.py checks on every clone).

    python bench/readme_tables.py [--results results]

README.md: the block between its generated-tables markers, `snk-bench report --results results
--no-quoted --no-details --heading-level 3` (the leaderboard; the table of every run is on the page).
docs/results.md: a short header, the paper's tables 1 and 2 (the leaderboard's columns of each), the full report with the quoted rows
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
truth) used the ground truth for the pose. How the runs were made: the README's Results section.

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
