"""Property-based bad input: every malformed file or degenerate mesh is either rejected with a DataError
that names the file, or goes through the whole pipeline with finite numbers; never a bare traceback.

`python -m pytest -q -s tests/test_bad_input.py -k census` prints how many cases of each kind ended
which way (the README quotes it).
"""

from __future__ import annotations

import collections

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eval import datasets as ds
from eval.io import DataError, read_index_file, read_mesh, read_shrec_mat, write_off
from eval.runner import execute, plan_run
from eval.shapes import Shape
from eval.synthetic import make_shape
from protocols import get_protocol

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
CENSUS: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)


def through_pipeline(path, kind: str) -> str:
    """Load, decompose, measure geodesics; returns 'rejected' or 'accepted', and checks the contract."""
    try:
        verts, faces = read_mesh(path)
        shape = Shape(path.stem, verts, faces, source=str(path))
        evals, evecs, mass = shape.spectral(min(20, shape.n - 2))
        src, rows = shape.geodesics(np.arange(min(5, shape.n)))
    except DataError as exc:
        assert str(path) in str(exc) or path.name in str(exc), f"error does not name the file: {exc}"
        CENSUS[kind]["rejected with a DataError naming the file"] += 1
        return "rejected"
    assert np.isfinite(evals).all() and np.isfinite(evecs).all() and np.isfinite(rows).all()
    CENSUS[kind]["accepted, finite operators and geodesics"] += 1
    return "accepted"


def base_mesh():
    verts, faces, _ = make_shape("blob_00")
    return verts, faces


@SETTINGS
@given(st.binary(max_size=400), st.sampled_from([".off", ".obj", ".ply"]))
def test_garbage_files(tmp_path, data, ext):
    path = tmp_path / f"garbage{ext}"
    path.write_bytes(data)
    through_pipeline(path, f"random bytes as {ext}")


@SETTINGS
@given(st.integers(min_value=1, max_value=95))
def test_truncated_off(tmp_path, percent):
    verts, faces = base_mesh()
    full = tmp_path / "full.off"
    write_off(full, verts, faces)
    text = full.read_text()
    path = tmp_path / "truncated.off"
    path.write_text(text[: len(text) * percent // 100])
    through_pipeline(path, "truncated OFF")


@SETTINGS
@given(st.sampled_from(["nan", "inf", "zero-area", "duplicate", "isolated", "non-manifold", "components"]),
       st.integers(min_value=0, max_value=10**6))
def test_degenerate_meshes(tmp_path, kind, seed):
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
    path = tmp_path / f"{kind}.off"
    write_off(path, verts, faces)
    outcome = through_pipeline(path, f"degenerate mesh: {kind}")
    if kind in ("nan", "inf", "isolated", "components"):
        assert outcome == "rejected", kind


@SETTINGS
@given(st.lists(st.integers(min_value=-5, max_value=1500), min_size=0, max_size=30), st.integers(5, 40))
def test_vts_files(tmp_path, values, expected):
    path = tmp_path / "shape.vts"
    path.write_text("\n".join(map(str, values)))
    try:
        idx = read_index_file(path, n_verts=1200, expected_len=expected)
    except DataError as exc:
        assert "shape.vts" in str(exc)
        CENSUS[".vts (random length and range)"]["rejected with a DataError naming the file"] += 1
        return
    assert len(idx) == expected and idx.min() >= 0 and idx.max() < 1200
    CENSUS[".vts (random length and range)"]["accepted, in range and of the template's length"] += 1


@SETTINGS
@given(st.integers(min_value=0, max_value=99))
def test_truncated_mat(tmp_path, percent):
    import scipy.io

    verts, faces = base_mesh()
    full = tmp_path / "full.mat"
    scipy.io.savemat(full, {"Shape_df": {"VERT": verts, "TRIV": faces + 1}, "smpl_matches": np.arange(1, 11)[:, None]})
    data = full.read_bytes()
    path = tmp_path / "cut.mat"
    path.write_bytes(data[: len(data) * percent // 100])
    try:
        read_shrec_mat(path)
    except DataError as exc:
        assert "cut.mat" in str(exc)
        CENSUS["truncated SHREC'19 .mat"]["rejected with a DataError naming the file"] += 1
        return
    CENSUS["truncated SHREC'19 .mat"]["accepted"] += 1


def test_pair_list_naming_missing_shapes(tiny_dataset, tmp_path):
    proto = next(p for p in (tiny_dataset.parent / "protocols").glob("*.toml"))
    proto.write_text(proto.read_text().replace('kind = "unordered"', 'kind = "list"\nfile = "pairs.txt"'))
    (tiny_dataset / "TINY" / "pairs.txt").write_text("blob_00,blob_01\nblob_00,ghost\nblob_02,blob_01\n")
    entry = get_protocol("tiny")
    pairs, notes = ds.all_pairs(entry, tiny_dataset)
    assert [(p.a, p.b) for p in pairs] == [("blob_00", "blob_01"), ("blob_02", "blob_01")]
    assert "ghost" in notes[0]
    CENSUS["pair list naming a missing shape"]["skipped with a note naming the shape"] += 1


def test_bad_mesh_in_a_run_is_a_failed_row(tiny_dataset, tmp_path):
    verts, faces, _ = make_shape("blob_01")
    verts[7] = np.nan
    write_off(tiny_dataset / "TINY" / "off" / "blob_01.off", verts, faces)
    summary = execute(plan_run("tiny", "wks", out=tmp_path), progress=False)
    assert summary["pairs_failed"] == 2 and summary["pairs_ok"] == 1
    CENSUS["NaN mesh inside a run"]["its pairs stored as failed, the run went on"] += 1


def test_census(capsys):
    """Runs last in this file: prints the tally of outcomes over every case generated above."""
    if not CENSUS:
        pytest.skip("run the whole file to take the census")
    lines = [f"{kind}: " + ", ".join(f"{n} {outcome}" for outcome, n in sorted(c.items())) for kind, c in sorted(CENSUS.items())]
    with capsys.disabled():
        print("\nbad-input census:\n  " + "\n  ".join(lines))
    assert sum(sum(c.values()) for c in CENSUS.values()) > 100
