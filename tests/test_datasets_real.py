"""Protocols on the real data: split sizes, pair counts, directions, listing of problems, rebuilt SHREC'19."""

from __future__ import annotations

import numpy as np
import pytest

from eval import datasets as ds
from eval.health import dataset_report
from protocols import get_protocol

pytestmark = pytest.mark.data


@pytest.mark.parametrize("name, shapes, pairs, first", [
    ("faust", 20, 190, ("tr_reg_080", "tr_reg_081")),
    ("SCAPE_r", 20, 190, ("mesh052", "mesh053")),
    ("Smal", 17, 136, None),
    ("shrec19-original", 37, 310, None),
])
def test_protocol_pairs(data_root, name, shapes, pairs, first):
    entry = get_protocol(name)
    assert len(ds.split_shapes(entry, data_root)) == shapes
    found, _ = ds.all_pairs(entry, data_root)
    assert len(found) == pairs
    if first:
        p = found[0]
        assert (p.a, p.b) == first and p.shape1 == first[0]  # map from j to i, error on i


def test_training_splits(data_root):
    assert len(ds.split_shapes(get_protocol("faust"), data_root, "train")) == 80
    scape_train = ds.split_shapes(get_protocol("scape"), data_root, "train")
    assert len(scape_train) == 51 and max(scape_train) < "mesh052"
    assert len(ds.split_shapes(get_protocol("smal"), data_root, "train")) == 32


def test_shrec_direction_and_exclusion(data_root):
    entry = get_protocol("shrec19-original")
    found, notes = ds.all_pairs(entry, data_root)
    assert all("40" not in (p.a, p.b) for p in found)
    p = next(p for p in found if (p.a, p.b) == ("1", "7"))
    assert (p.shape1, p.shape2) == ("7", "1")  # map a -> b: the source is a, errors on b
    gt = ds.pair_truth(entry, data_root, p)
    assert len(gt["idx1"]) == len(gt["idx2"]) == len(range(0, 6890, 7))


def test_listing_reports_problems(data_root):
    text = "\n".join(dataset_report(data_root))
    assert "sampleID.vts" in text  # stray ground-truth file
    assert "3, 5, 6, 27, 40, 42, 43" in text  # SHREC'19 shapes missing from this copy
    assert "FAUST_r" in text and "190 test pairs" in text
    poses = {line.split(" ")[1]: line.rsplit("poses: ", 1)[-1] for line in text.splitlines() if line.startswith("- ")}
    assert poses["FAUST_r"] == poses["SCAPE_r"] == "stored upright)"  # what align=auto's defaults follow
    assert poses["SMAL_r"] == "arbitrary, principal axes shared)" and poses["SHREC19_original"] == "arbitrary)"


def test_vts_ground_truth_is_consistent(data_root):
    """On the fixture pair, ground-truth points of the two shapes sit close in space (pre-aligned data)."""
    entry = get_protocol("faust")
    s1, s2 = (ds.load_shape(entry, data_root, n) for n in ("tr_reg_080", "tr_reg_081"))
    gt = ds.pair_truth(entry, data_root, ds.Pair("FAUST_r", "tr_reg_080", "tr_reg_081", "tr_reg_080", "tr_reg_081"))
    d = np.linalg.norm(s1.verts_unit[gt["idx1"]] - s2.verts_unit[gt["idx2"]], axis=1)
    assert np.median(d) < 0.15  # same person, two poses: most points stay close


def test_rebuilt_shrec_carries_truth(data_root, tmp_path, monkeypatch):
    from eval.shrec import prepare_shrec19

    dest = prepare_shrec19(data_root, tmp_path / "SHREC19_r_rebuilt", 5000, jobs=2, progress=False)
    monkeypatch.setenv("SNK_BENCH_PREPARED", str(tmp_path))
    ds._load_shape.cache_clear()
    entry = get_protocol("shrec19")
    assert entry["rebuilt"] and ds.dataset_dir(entry, data_root) == dest
    found, _ = ds.all_pairs(entry, data_root)
    assert len(found) == 310
    sizes = [ds.load_shape(entry, data_root, n).n for n in ("2", "8", "25")]
    assert all(4000 < n < 5200 for n in sizes)
    # Truth carried through decimation still matches the original truth in space.
    from eval.io import read_index_file, read_shrec_mat

    va, _, _ = read_shrec_mat(data_root / "SHREC19_original" / "mat" / "1.mat")
    vb, fb, _ = read_shrec_mat(data_root / "SHREC19_original" / "mat" / "11.mat")
    gt_orig = read_index_file(data_root / "SHREC19_original" / "gt" / "1_11.txt", len(vb), len(va))
    pair = next(p for p in found if (p.a, p.b) == ("1", "11"))
    gt = ds.pair_truth(entry, data_root, pair)
    b_new = ds.load_shape(entry, data_root, "11")
    a_new = ds.load_shape(entry, data_root, "1")
    from scipy.spatial import cKDTree

    _, a_old = cKDTree(va).query(a_new.verts)
    dist = np.linalg.norm(b_new.verts[gt["idx1"]] - vb[gt_orig[a_old[gt["idx2"]]]], axis=1)
    scale = np.sqrt(b_new.area)
    assert np.median(dist) / scale < 0.02 and np.percentile(dist, 95) / scale < 0.06
    ds._load_shape.cache_clear()


def test_rebuilt_shrec_is_kept_when_up_to_date(data_root, tmp_path, monkeypatch):
    """A second `prepare` of the same release and size keeps the copy (no shape is decimated again, no
    file rewritten); `force` rebuilds, and a copy missing a shape or of another size is not up to date."""
    from eval import shrec

    dest = tmp_path / "SHREC19_r_rebuilt"
    shrec.prepare_shrec19(data_root, dest, 5000, jobs=2, progress=False)
    stamp = (dest / "manifest.json").stat().st_mtime_ns
    built = []
    real = shrec.rebuild_shape
    monkeypatch.setattr(shrec, "rebuild_shape", lambda *a: (built.append(a[1]), real(*a))[1])
    assert shrec.prepare_shrec19(data_root, dest, 5000, progress=False) == dest
    assert built == [] and (dest / "manifest.json").stat().st_mtime_ns == stamp
    shrec.prepare_shrec19(data_root, dest, 5000, progress=False, force=True)
    assert len(built) == 37 and (dest / "manifest.json").stat().st_mtime_ns != stamp
    key = shrec.build_key(data_root / "SHREC19_original", 5000)
    assert shrec.is_up_to_date(dest, key)
    assert not shrec.is_up_to_date(dest, shrec.build_key(data_root / "SHREC19_original", 3000))
    (dest / "off" / "2.off").unlink()  # a half-written copy
    assert not shrec.is_up_to_date(dest, key)
