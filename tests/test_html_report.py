"""The HTML report opened in headless Chromium: the leaderboard has the expected rows and every image loads.

Chromium is Debian's `chromium` package (`.ci/run` installs it); the screenshot is kept as a test
artifact in `test-artifacts/report.png`.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from eval.runner import execute, plan_run
from reports.html import write_html

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium is not installed (apt-get install chromium)")
def test_html_report_in_chromium(tmp_path):
    out = tmp_path / "results"
    for method, sets in (("nn-xyz", {}), ("wks", {}), ("snk", {"iterations": 3, "width": 16, "decoder_width": 16})):
        execute(plan_run("synthetic", method, pairs=3, out=out, sets=sets), progress=False)
    page = write_html(out, tmp_path / "report")
    common = [CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run(common + ["--virtual-time-budget=10000", "--dump-dom", page.as_uri()],
                         capture_output=True, text=True, timeout=120).stdout
    assert "<table" in dom
    leaderboard = dom.split("<h2>Leaderboard</h2>")[1].split("</table>")[0]
    for method in ("nn-xyz", "wks", "snk[decoder_width=16,iterations=3,width=16]"):
        assert f"<td>{method}" in leaderboard, method
    assert "quoted: SNK paper" in leaderboard
    n_images = int(re.search(r'data-images="(\d+)"', dom).group(1))
    loaded = int(re.search(r'data-images-loaded="(\d+)"', dom).group(1))
    assert n_images == 1 + 1 + 9 and loaded == n_images  # one curve figure, one SNK loss curve, 3 x 3 gallery
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "report.png"
    subprocess.run(common + ["--window-size=1400,1800", f"--screenshot={shot}", page.as_uri()],
                   capture_output=True, timeout=120, cwd=tmp_path)
    assert shot.is_file() and shot.stat().st_size > 20_000
