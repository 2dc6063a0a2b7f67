"""CI's regression check on the FAUST_r fixture pair: errors must stay below bounds set from a measured run.

Measured (heat geodesics, this code): zoomout 2.37 (2.27 with every ZoomOut step on every vertex),
wks 6.57, nn-xyz 19.62 (mean error x100).
"""

from __future__ import annotations

import pytest

from eval.runner import execute, plan_run

pytestmark = pytest.mark.data

BOUNDS = {"zoomout": 2.6, "wks": 7.6}


@pytest.mark.parametrize("method", sorted(BOUNDS))
def test_fixture_pair_error_below_bound(data_root, tmp_path, method):
    summary = execute(plan_run("fixture", method, out=tmp_path, data_root=str(data_root)), progress=False)
    assert summary["pairs_ok"] == 1
    assert summary["mean_error_x100"] < BOUNDS[method], summary
    # and well below the sanity floor of nearest neighbours in space
    assert summary["mean_error_x100"] < 0.5 * 19.62
