"""The refactors of the runner, store and reports must not change a single number: the default job
(`snk-bench run`: zoomout on the synthetic set) and zoomout and wks on the FAUST_r fixture pair are run
and their stored rows and report table compared with values recorded from the code before them
(`tests/expected/behaviour.json`, recorded at commit 9f3271a; re-recorded when ZoomOut's steps moved to
2000 sampled points, which changed only the fixture pair's zoomout row: 2.27 -> 2.37).

`python tests/test_behaviour_preserved.py --record [DATA]` writes that file anew from this checkout.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from click.testing import CliRunner

EXPECTED = Path(__file__).parent / "expected" / "behaviour.json"
ROW_FIELDS = ("n1", "n2", "n_points", "mean_error_x100", "median_error_x100", "auc", "mean_error_flip_x100", "align")
# Columns of the report that are measured, not computed from the maps: left out of the comparison.
TIMING_COLUMNS = ("s_per_pair", "preprocess_s", "match_s", "peak_rss_mb")
RESULTS_FLAG = "--results"


def run_cli(args: list[str]) -> None:
    from eval.cli import main

    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output


def stored_rows(results: Path) -> dict:
    """pair id -> the row's error figures and diagnostics, per dataset and method."""
    from eval import store

    out = {}
    for rdir, spec in store.iter_runs(results):
        for row in store.load_rows(rdir):
            fields = {k: row.get(k) for k in ROW_FIELDS}
            fields["diagnostics"] = {k: row["diagnostics"][k] for k in ("orientation", "distortion")}
            out[f"{spec['dataset']}/{spec['method']}/{row['pair_id']}"] = fields
    return out


def report_table(results: Path) -> str:
    """The markdown report with the timing and memory columns of the measured runs cut out."""
    from reports.tables import render

    text = render(results, "md")
    lines = []
    drop: list[int] = []
    for line in text.splitlines():
        if line.startswith("| dataset | method | align"):
            cells = line.split("|")
            drop = [i for i, c in enumerate(cells) if c.strip() in TIMING_COLUMNS]
        if line.startswith("|") and drop:
            line = "|".join(c for i, c in enumerate(line.split("|")) if i not in drop)
        lines.append(line)
    return "\n".join(lines)


def recorded(results: Path) -> dict:
    """What is compared of a results folder: its rows' figures and its report."""
    return {"rows": stored_rows(results), "report": report_table(results)}


def synthetic_job(results: Path) -> dict:
    run_cli(["run", RESULTS_FLAG, str(results)])
    return recorded(results)


def fixture_job(results: Path, data: Path) -> dict:
    for method in ("zoomout", "wks"):
        run_cli(["run", "-d", "fixture", "-m", method, RESULTS_FLAG, str(results), "--no-plot",
                 "--data-root", str(data)])
    return recorded(results)


def differences(got: dict, want: dict) -> list[str]:
    """Every field of every row that differs (floats by more than 1e-9 relative), and the report's lines."""
    out = sorted(f"{key}: missing" if key not in got["rows"] else f"{key}: not expected"
                 for key in set(got["rows"]) ^ set(want["rows"]))
    for key, row in want["rows"].items():
        new = got["rows"].get(key, {})
        for name, value in {**row, **row["diagnostics"]}.items():
            have = {**new, **new.get("diagnostics", {})}.get(name)
            if name == "diagnostics":
                continue
            same = (math.isclose(have, value, rel_tol=1e-9, abs_tol=1e-12)
                    if isinstance(value, float) and isinstance(have, float) else have == value)
            if not same:
                out.append(f"{key} {name}: {have!r}, recorded {value!r}")
    # Quoted rows are published numbers (protocols/*.csv), not computed: they grew with later papers'.
    want_lines, got_lines = ([line for line in r["report"].splitlines() if not line.startswith("| quoted:")]
                             for r in (want, got))
    out += [f"report: {g!r}, recorded {w!r}" for g, w in zip(got_lines, want_lines) if g != w]
    if len(want_lines) != len(got_lines):
        out.append(f"report: {len(got_lines)} lines, recorded {len(want_lines)}")
    return out


def test_synthetic_default_job_is_unchanged(default_job, monkeypatch):
    monkeypatch.delenv("SNK_BENCH_DATA", raising=False)
    got = recorded(default_job[0])  # `run --results DIR`, as synthetic_job runs it for --record
    assert differences(got, json.loads(EXPECTED.read_text())["synthetic"]) == []


def test_fixture_pair_is_unchanged(data_root, tmp_path, monkeypatch):
    monkeypatch.setenv("SNK_BENCH_DATA", str(data_root))
    assert differences(fixture_job(tmp_path, data_root), json.loads(EXPECTED.read_text())["fixture"]) == []


if __name__ == "__main__" and sys.argv[1:2] == ["--record"]:
    import os
    import tempfile

    data = Path(sys.argv[2] if len(sys.argv) > 2 else os.environ["SNK_BENCH_DATA"])
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["SNK_BENCH_CACHE"] = str(Path(tmp) / "cache")
        os.environ.pop("SNK_BENCH_DATA", None)
        synthetic = synthetic_job(Path(tmp) / "synthetic")
        os.environ["SNK_BENCH_DATA"] = str(data)
        fixture = fixture_job(Path(tmp) / "fixture", data)
    EXPECTED.parent.mkdir(exist_ok=True)
    EXPECTED.write_text(json.dumps({"synthetic": synthetic, "fixture": fixture}, indent=1, sort_keys=True) + "\n")
    print(f"wrote {EXPECTED}")
