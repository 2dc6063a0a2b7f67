"""Property-based bad input: every malformed file or degenerate mesh is either rejected with a DataError
that names the file, or goes through the whole pipeline with finite numbers; never a bare traceback.

`python -m pytest -q -s tests/test_bad_input.py -k census` prints how many cases of a fixed set of each
kind ended which way; it runs its own cases, alone or with the rest.
"""

from __future__ import annotations

import collections

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eval import datasets as ds
from eval.io import DataError, read_index_file, read_mesh, read_shrec_mat, write_off
from eval.runner import execute, plan_run
from eval.shapes import Shape
from eval.synthetic import make_shape
from protocols import get_protocol

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
MUST_REJECT = ("nan", "inf", "isolated", "components")
DEGENERATE = ("nan", "inf", "zero-area", "duplicate", "isolated", "non-manifold", "components")


def through_pipeline(path) -> str:
    """Load, decompose, measure geodesics; returns 'rejected' or 'accepted', and checks the contract."""
    try:
        verts, faces = read_mesh(path)
        shape = Shape(path.stem, verts, faces, source=str(path))
        evals, evecs, mass = shape.spectral(min(20, shape.n - 2))
        src, rows = shape.geodesics(np.arange(min(5, shape.n)))
    except DataError as exc:
        assert str(path) in str(exc) or path.name in str(exc), f"error does not name the file: {exc}"
        return "rejected with a DataError naming the file"
    assert np.isfinite(evals).all() and np.isfinite(evecs).all() and np.isfinite(rows).all()
    return "accepted, finite operators and geodesics"


def base_mesh():
    verts, faces, _ = make_shape("blob_00")
    return verts, faces


def garbage_file(folder, data: bytes, ext: str) -> str:
    path = folder / f"garbage{ext}"
    path.write_bytes(data)
    return through_pipeline(path)


def truncated_off(folder, percent: int) -> str:
    verts, faces = base_mesh()
    full = folder / "full.off"
    write_off(full, verts, faces)
    text = full.read_text()
    path = folder / "truncated.off"
    path.write_text(text[: len(text) * percent // 100])
    return through_pipeline(path)


def degenerate_mesh(folder, kind: str, seed: int) -> str:
    rng = np.random.default_rng(seed)
    verts, faces = base_mesh()
    verts = verts.copy()
    if kind in ("nan", "inf"):
        verts[rng.integers(len(verts))] = np.nan if kind == "nan" else np.inf
    elif kind == "zero-area":  # collapse some faces to a point
        for f in faces[rng.choice(len(faces), 5, replace=False)]:
            verts[f[1]] = verts[f[2]] = verts[f[0]]
    elif kind == "duplicate":  # a second copy of a vertex, used by one face
        i = rng.integers(len(verts))
        verts = np.vstack([verts, verts[i]])
        f = np.nonzero((faces == i).any(1))[0][0]
        faces = faces.copy()
        faces[f][faces[f] == i] = len(verts) - 1
    elif kind == "isolated":
        verts = np.vstack([verts, rng.normal(size=(3, 3))])
    elif kind == "non-manifold":  # a fin: a third face on an existing edge
        a, b = faces[0, 0], faces[0, 1]
        verts = np.vstack([verts, verts[a] + rng.normal(size=3)])
        faces = np.vstack([faces, [a, b, len(verts) - 1]])
    elif kind == "components":  # a second, disjoint copy
        faces = np.vstack([faces, faces + len(verts)])
        verts = np.vstack([verts, verts + 10])
    path = folder / f"{kind}.off"
    write_off(path, verts, faces)
    outcome = through_pipeline(path)
    if kind in MUST_REJECT:
        assert outcome.startswith("rejected"), kind
    return outcome


def vts_file(folder, values: list[int], expected: int) -> str:
    path = folder / "shape.vts"
    path.write_text("\n".join(map(str, values)))
    try:
        idx = read_index_file(path, n_verts=1200, expected_len=expected)
    except DataError as exc:
        assert "shape.vts" in str(exc)
        return "rejected with a DataError naming the file"
    assert len(idx) == expected and idx.min() >= 0 and idx.max() < 1200
    return "accepted, in range and of the template's length"


def truncated_mat(folder, percent: int) -> str:
    import scipy.io

    verts, faces = base_mesh()
    full = folder / "full.mat"
    scipy.io.savemat(full, {"Shape_df": {"VERT": verts, "TRIV": faces + 1}, "smpl_matches": np.arange(1, 11)[:, None]})
    data = full.read_bytes()
    path = folder / "cut.mat"
    path.write_bytes(data[: len(data) * percent // 100])
    try:
        read_shrec_mat(path)
    except DataError as exc:
        assert "cut.mat" in str(exc)
        return "rejected with a DataError naming the file"
    return "accepted"


def pair_list_naming_missing_shapes(root) -> str:
    proto = next(p for p in (root.parent / "protocols").glob("*.toml"))
    proto.write_text(proto.read_text().replace('kind = "unordered"', 'kind = "list"\nfile = "pairs.txt"'))
    (root / "TINY" / "pairs.txt").write_text("blob_00,blob_01\nblob_00,ghost\nblob_02,blob_01\n")
    pairs, notes = ds.all_pairs(get_protocol("tiny"), root)
    assert [(p.a, p.b) for p in pairs] == [("blob_00", "blob_01"), ("blob_02", "blob_01")]
    assert "ghost" in notes[0]
    return "skipped with a note naming the shape"


def nan_mesh_in_a_run(root, results, method: str) -> str:
    verts, faces, _ = make_shape("blob_01")
    verts[7] = np.nan
    write_off(root / "TINY" / "off" / "blob_01.off", verts, faces)
    summary = execute(plan_run("tiny", method, out=results), progress=False)
    assert summary["pairs_failed"] == 2 and summary["pairs_ok"] == 1
    return "its pairs stored as failed, the run went on"


def property_test(case, **strategies):
    """A hypothesis test of `case(folder, **drawn)` over the given strategies, in a fresh tmp_path."""
    @SETTINGS
    @given(**strategies)
    def test(tmp_path, **drawn):
        case(tmp_path, **drawn)

    test.__doc__ = f"{case.__name__} on drawn inputs: rejected with the file named, or finite throughout."
    return test


test_garbage_files = property_test(garbage_file, data=st.binary(max_size=400),
                                   ext=st.sampled_from([".off", ".obj", ".ply"]))
test_truncated_off = property_test(truncated_off, percent=st.integers(min_value=1, max_value=95))
test_degenerate_meshes = property_test(degenerate_mesh, kind=st.sampled_from(DEGENERATE),
                                       seed=st.integers(min_value=0, max_value=10**6))
test_vts_files = property_test(vts_file, values=st.lists(st.integers(min_value=-5, max_value=1500), max_size=30),
                               expected=st.integers(5, 40))
test_truncated_mat = property_test(truncated_mat, percent=st.integers(min_value=0, max_value=99))


def test_pair_list_naming_missing_shapes(tiny_dataset):
    pair_list_naming_missing_shapes(tiny_dataset)


def test_bad_mesh_in_a_run_is_a_failed_row(tiny_dataset, tmp_path):
    nan_mesh_in_a_run(tiny_dataset, tmp_path / "results", "wks")


def test_census(tiny_dataset, tmp_path, capsys):
    """A fixed set of cases of every kind above, on its own: how many ended which way (`-s` prints it),
    each within the contract the property tests check."""
    rng = np.random.default_rng(0)
    census: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for i in range(12):
        ext = (".off", ".obj", ".ply")[i % 3]
        census[f"random bytes as {ext}"][garbage_file(tmp_path, rng.bytes(int(rng.integers(0, 400))), ext)] += 1
    for percent in (1, 5, 10, 25, 40, 50, 60, 75, 90, 95):
        census["truncated OFF"][truncated_off(tmp_path, percent)] += 1
    for kind in DEGENERATE:
        for seed in range(3):
            census[f"degenerate mesh: {kind}"][degenerate_mesh(tmp_path, kind, seed)] += 1
    for i in range(20):  # every other one of the template's length and in range
        expected = int(rng.integers(5, 40))
        values = (rng.integers(1, 1201, expected) if i % 2 else rng.integers(-5, 1500, int(rng.integers(0, 30)))).tolist()
        census[".vts (random length and range)"][vts_file(tmp_path, values, expected)] += 1
    for percent in range(0, 100, 10):
        census["truncated SHREC'19 .mat"][truncated_mat(tmp_path, percent)] += 1
    census["NaN mesh inside a run"][nan_mesh_in_a_run(tiny_dataset, tmp_path / "results", "nn-xyz")] += 1
    census["pair list naming a missing shape"][pair_list_naming_missing_shapes(tiny_dataset)] += 1  # after the run
    lines = [f"{kind}: " + ", ".join(f"{n} {outcome}" for outcome, n in sorted(c.items())) for kind, c in sorted(census.items())]
    with capsys.disabled():
        print("\nbad-input census:\n  " + "\n  ".join(lines))
    assert sum(sum(c.values()) for c in census.values()) == 12 + 10 + 3 * len(DEGENERATE) + 20 + 10 + 2
    assert all(set(census[f"degenerate mesh: {k}"]) == {"rejected with a DataError naming the file"} for k in MUST_REJECT)
    assert census[".vts (random length and range)"]["accepted, in range and of the template's length"] == 10


def test_a_bad_mesh_stays_out_of_the_pose_synchronisation_and_the_run_goes_on(tiny_dataset, tmp_path):
    """With `align=auto` the run first synchronises the split's pairs: the pairs of a NaN mesh are left
    out of it with their error recorded, and fail later as rows of their own."""
    import json

    verts, faces, _ = make_shape("blob_01")
    verts[7] = np.nan
    write_off(tiny_dataset / "TINY" / "off" / "blob_01.off", verts, faces)
    plan = plan_run("tiny", "nn-xyz", {"align": "auto"}, out=tmp_path / "auto")
    summary = execute(plan, progress=False)
    assert summary["pairs_failed"] == 2 and summary["pairs_ok"] == 1
    stored = json.loads((plan.rdir / "pose_sync.json").read_text())
    assert stored["graph_pairs"] == 1 and len(stored["failed"]) == 2
    assert all("blob_01" in pair and "nan" in error.lower() for pair, error in stored["failed"].items())
