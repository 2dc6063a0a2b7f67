"""Reading maps made elsewhere: every kind of bad map is a clear error naming the file."""

from __future__ import annotations

import numpy as np
import pytest

from eval.io import DataError
from eval.score import map_file, read_map

N_TARGET, N_SOURCE = 50, 40


def _write(tmp_path, name, values, fmt="txt"):
    path = tmp_path / f"{name}.{fmt}"
    if fmt == "npy":
        np.save(path, np.asarray(values))
    else:
        path.write_text("\n".join(str(v) for v in values) + "\n")
    return path


def test_a_good_map_reads_back_zero_and_one_based(tmp_path):
    rng = np.random.default_rng(0)
    p2p = rng.integers(0, N_TARGET, N_SOURCE)
    assert np.array_equal(read_map(_write(tmp_path, "a__b", p2p), N_TARGET, N_SOURCE), p2p)
    assert np.array_equal(read_map(_write(tmp_path, "c__d", p2p + 1), N_TARGET, N_SOURCE, one_based=True), p2p)
    assert np.array_equal(read_map(_write(tmp_path, "e__f", p2p, "npy"), N_TARGET, N_SOURCE), p2p)


@pytest.mark.parametrize("values, one_based, message", [
    (np.arange(N_SOURCE - 3), False, "37 entries, expected one per source vertex (40)"),
    (np.arange(N_TARGET) % N_TARGET, False, "other direction"),
    (np.r_[np.arange(N_SOURCE - 1), N_TARGET], False, "pass --one-based"),
    (np.r_[np.arange(N_SOURCE - 1), -3], False, "index -3 is out of range"),
    (np.r_[np.arange(N_SOURCE - 1), 0], True, "drop --one-based"),
    (np.r_[np.arange(N_SOURCE - 1), 2.5], False, "non-integer"),
    (np.r_[np.arange(N_SOURCE - 1), np.nan], False, "NaN"),
])
def test_bad_maps_are_errors_that_name_the_file(tmp_path, values, one_based, message):
    path = _write(tmp_path, "x__y", values)
    with pytest.raises(DataError) as err:
        read_map(path, N_TARGET, N_SOURCE, one_based)
    assert str(path) in str(err.value) and message in str(err.value)


def test_unreadable_and_missing_map_files(tmp_path):
    (tmp_path / "bad__map.txt").write_text("12\nnot a number\n")
    with pytest.raises(DataError, match="bad__map.txt: unreadable"):
        read_map(tmp_path / "bad__map.txt", N_TARGET, N_SOURCE)
    with pytest.raises(DataError, match="no map for pair p__q"):
        map_file(tmp_path, "p__q")
    _write(tmp_path, "two__maps", np.arange(3))
    _write(tmp_path, "two__maps", np.arange(3), "npy")
    with pytest.raises(DataError, match="two maps"):
        map_file(tmp_path, "two__maps")
