"""The full-run shell scripts call `snk-bench run` once per dataset and method, with the options given."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def calls(tmp_path: Path, script: str, *args: str, env: dict | None = None) -> list[list[str]]:
    """Run a bench script with a stand-in `snk-bench` that logs its arguments; the logged calls."""
    log = tmp_path / "calls.txt"
    fake = tmp_path / "bin" / "snk-bench"
    fake.parent.mkdir()
    fake.write_text(f'#!/bin/sh\necho "$*" >> {log}\n')
    fake.chmod(0o755)
    path = f"{fake.parent}{os.pathsep}{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"
    subprocess.run(["bash", str(REPO / "bench" / script), *args], check=True, capture_output=True,
                   env={**os.environ, "PATH": path, "PYTHONPATH": str(REPO), **(env or {})})
    return [line.split() for line in log.read_text().splitlines()]


def test_ablations_script_runs_snk_then_every_registered_ablation_with_the_options(tmp_path):
    from snk.matcher import ABLATIONS

    got = calls(tmp_path, "snk_ablations.sh", "RES", "2", "5", "--", "--set", "align=oracle",
                env={"DATASETS": "faust smal"})
    methods = ["snk", *ABLATIONS]
    assert [(c[c.index("--dataset") + 1], c[c.index("--method") + 1]) for c in got] == \
        [(d, m) for d in ("faust", "smal") for m in methods]
    for c in got:
        assert c[0] == "run" and c[-2:] == ["--set", "align=oracle"]
        assert c[c.index("--pairs") + 1] == "5" and c[c.index("--results") + 1] == "RES"


def test_full_script_runs_the_sample_first_then_every_pair(tmp_path):
    got = calls(tmp_path, "snk_full.sh", "RES", "2", "10", env={"DATASETS": "faust scape"})
    runs = [c for c in got if c[0] == "run"]
    assert [("--pairs" in c, c[c.index("--dataset") + 1]) for c in runs] == \
        [(True, "faust"), (True, "scape"), (False, "faust"), (False, "scape")]
    assert all(c[-1] in ("--no-plot", "--retry-failed") for c in runs)  # no options given, none passed
