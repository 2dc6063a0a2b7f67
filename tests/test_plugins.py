"""Your own method through the matcher interface: a plugin file named in SNK_BENCH_MATCHERS."""

from __future__ import annotations

import json
import textwrap

import pytest
from click.testing import CliRunner

from eval import matchers
from eval.cli import main

PLUGIN = textwrap.dedent('''
    import numpy as np
    from scipy.spatial import cKDTree
    from eval.matchers import register

    @register("my-nn", {"align": "none", "shift": 0.0}, "test plugin: nearest neighbour in space")
    def match(shape1, shape2, cfg):
        _, p2p_21 = cKDTree(shape1.verts_unit).query(shape2.verts_unit + cfg["shift"])
        return {"p2p_21": np.asarray(p2p_21, dtype=np.int64)}
''')


@pytest.fixture
def plugin(tmp_path):
    path = tmp_path / "my_method.py"
    path.write_text(PLUGIN)
    yield path
    matchers.MATCHERS.pop("my-nn", None)


def _summary(args):
    result = CliRunner().invoke(main, args + ["--json", "--no-plot"])
    assert result.exit_code == 0, result.output
    return json.loads(result.output.strip().splitlines()[-1])


def test_plugin_method_runs_in_worker_processes_and_matches_the_builtin(plugin, tmp_path, monkeypatch):
    """Two joblib workers, started before the variable was set (joblib reuses them), load the plugin
    the run names; it computes what nn-xyz computes."""
    out = str(tmp_path / "res")
    monkeypatch.delenv(matchers.PLUGINS_ENV, raising=False)
    ref = _summary(["run", "-m", "nn-xyz", "--pairs", "4", "--jobs", "2", "--results", out])
    monkeypatch.setenv(matchers.PLUGINS_ENV, str(plugin))
    mine = _summary(["run", "-m", "my-nn", "--pairs", "4", "--jobs", "2", "--results", out])
    assert mine["pairs_ok"] == 4 and mine["mean_error_x100"] == pytest.approx(ref["mean_error_x100"], abs=1e-6)
    shifted = _summary(["run", "-m", "my-nn", "--pairs", "4", "--set", "shift=0.3", "--results", out])
    assert shifted["mean_error_x100"] > ref["mean_error_x100"] + 1.0  # its options reach it
    listing = CliRunner().invoke(main, ["methods"]).output
    assert "my-nn: test plugin" in listing


def test_plugin_errors_name_the_entry(tmp_path, monkeypatch):
    monkeypatch.setenv(matchers.PLUGINS_ENV, str(tmp_path / "missing.py"))
    with pytest.raises(RuntimeError, match="missing.py.*no such file"):
        matchers.available()
    broken = tmp_path / "broken.py"
    broken.write_text("raise ValueError('boom')\n")
    monkeypatch.setenv(matchers.PLUGINS_ENV, str(broken))
    with pytest.raises(RuntimeError, match="broken.py.*ValueError: boom"):
        matchers.available()
    monkeypatch.setenv(matchers.PLUGINS_ENV, "no_such_module_here")
    with pytest.raises(matchers.PluginError, match="no_such_module_here"):
        matchers.available()
    result = CliRunner().invoke(main, ["run", "--pairs", "1", "--results", str(tmp_path / "res")])
    assert result.exit_code == 1 and "Error: SNK_BENCH_MATCHERS" in result.output and "no_such_module_here" in result.output


def test_a_plugin_cannot_take_a_builtin_name(tmp_path, monkeypatch):
    taken = tmp_path / "taken.py"
    taken.write_text("from eval.matchers import register\n"
                     "register('zoomout', {}, 'impostor')(lambda s1, s2, cfg: {})\n")
    monkeypatch.setenv(matchers.PLUGINS_ENV, str(taken))
    with pytest.raises(RuntimeError, match="'zoomout' is taken"):
        matchers.available()
    assert matchers.MATCHERS["zoomout"]["description"] != "impostor"


def test_a_matchers_warmup_runs_once_a_process_before_its_first_pair(tmp_path, monkeypatch):
    """Once-a-process work (SNK's first optimiser imports torch._dynamo) runs before the first pair,
    once, so that no row's seconds hold it."""
    calls = []
    matchers.register("warm-nn", {"align": "none"}, "test: nearest neighbour with a warm-up",
                      warmup=lambda: calls.append("warm"))(matchers.get_matcher("nn-xyz")["fn"])
    try:
        monkeypatch.setenv("SNK_BENCH_CACHE", str(tmp_path / "cache"))
        out = _summary(["run", "-m", "warm-nn", "--pairs", "3", "--results", str(tmp_path / "r")])
        assert out["pairs_ok"] == 3
        assert calls == ["warm"]
        matchers.warm_up("warm-nn")
        assert calls == ["warm"]
    finally:
        matchers.MATCHERS.pop("warm-nn", None)
