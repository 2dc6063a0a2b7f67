"""Mirror-free descriptor maps on a FAUST_r training pair: the target's own symmetry found without
ground truth, and a reversed map detected and replaced by the direct one."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.data


def _pair(data_root):
    from eval import datasets as ds
    from protocols import get_protocol

    entry = get_protocol("faust")
    p = next(p for p in ds.all_pairs(entry, data_root, "train")[0] if (p.shape1, p.shape2) == ("tr_reg_013", "tr_reg_037"))
    s1, s2 = ds.load_shape(entry, data_root, p.shape1), ds.load_shape(entry, data_root, p.shape2)
    return entry, p, s1, s2, ds.pair_truth(entry, data_root, p)


def _error(s1, truth, p2p_21, key="idx1"):
    from eval.metrics import pair_errors

    src, rows = s1.geodesics(np.union1d(truth["idx1"], truth["sym1"]))
    return 100 * pair_errors(p2p_21, truth[key], truth["idx2"], src, rows).mean()


def _true_symmetry(s1, truth):
    """The target's left-right symmetry from the .sym.vts truth, carried to every vertex."""
    from scipy.spatial import cKDTree

    S = np.arange(s1.n)
    S[truth["idx1"]] = truth["sym1"]
    have = np.zeros(s1.n, bool)
    have[truth["idx1"]] = True
    near = cKDTree(s1.verts[have]).query(s1.verts[~have])[1]
    S[~have] = S[np.flatnonzero(have)[near]]
    return S


def test_the_symmetry_found_without_truth_is_the_true_one(data_root):
    from baselines.matchers import DESCRIPTOR_DEFAULTS, descriptors_of
    from baselines.symmetry import self_symmetry

    _, _, s1, _, truth = _pair(data_root)
    sym = self_symmetry(s1, lambda s: descriptors_of(s, DESCRIPTOR_DEFAULTS, "wks"), DESCRIPTOR_DEFAULTS)
    assert sym["ok"]
    assert sym["orientation"] < 0.2  # reverses orientation; measured 0.06
    # error against the true symmetry on the template points, x100 (measured 2.35)
    from eval.metrics import pair_errors

    src, rows = s1.geodesics(truth["sym1"])
    err = 100 * pair_errors(sym["p2p_11"], truth["sym1"], truth["idx1"], src, rows).mean()
    assert err < 4.0


def test_a_reversed_map_is_replaced_by_the_direct_one(data_root):
    from baselines.matchers import DESCRIPTOR_DEFAULTS, descriptors_of
    from baselines.symmetry import direct_map
    from eval.matchers import resolve_config, run_matcher

    _, _, s1, s2, truth = _pair(data_root)
    direct = run_matcher("wks", s1, s2, resolve_config("wks"))
    assert not direct["info"]["mirror_corrected"] and direct["info"]["orientation"] > 0.5
    mirrored = _true_symmetry(s1, truth)[direct["p2p_21"]]
    assert _error(s1, truth, mirrored, "sym1") < _error(s1, truth, mirrored)  # it is the flipped map
    fixed, refined, info = direct_map(mirrored, s1, s2, lambda s: descriptors_of(s, DESCRIPTOR_DEFAULTS, "wks"),
                                      DESCRIPTOR_DEFAULTS)
    assert info["mirror_corrected"]
    assert info["orientation"] < 0.5 < info["orientation_mirrored"]
    err_direct, err_fixed = _error(s1, truth, direct["p2p_21"]), _error(s1, truth, fixed)
    assert err_fixed < 1.5 * err_direct + 1.0  # about as good as the map that was never flipped
    assert _error(s1, truth, fixed) < _error(s1, truth, fixed, "sym1")
