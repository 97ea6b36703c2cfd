"""Orderings (architectures) of a PPSSA: counting, encode/decode, enumeration, validation."""

from __future__ import annotations

import math
from itertools import permutations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppssa_envs.lifting.simulator import BEHAVIOR_NAMES
from ppssa_envs.core.orderings import all_orderings, decode, encode, encode_array, n_orderings, validate_ordering


@st.composite
def sized_orderings(draw, max_n: int = 7):
    """``(n, m, T)``: a random partial permutation of ``m`` out of ``n`` behaviours."""
    n = draw(st.integers(1, max_n))
    m = draw(st.integers(1, n))
    perm = draw(st.permutations(range(n)))
    return n, m, tuple(perm[:m])


# --------------------------------------------------------------------------- counting
@pytest.mark.parametrize("n", range(1, 8))
def test_n_orderings_matches_factorial_formula_and_enumeration(n):
    for m in range(1, n + 1):
        expected = math.factorial(n) // math.factorial(n - m)
        assert n_orderings(n, m) == expected
        assert len(all_orderings(n, m)) == expected
        assert all_orderings(n, m).shape == (expected, m)


def test_n_orderings_of_lifting_task_is_120_and_m_defaults_to_n():
    assert n_orderings(5) == 120
    assert n_orderings(5, 5) == 120
    assert n_orderings(5, 2) == 20
    assert all_orderings(5).shape == (120, 5)


# --------------------------------------------------------------------------- encode / decode
@settings(max_examples=300, deadline=None)
@given(sized_orderings())
def test_encode_decode_round_trip(case):
    n, m, ordering = case
    index = encode(ordering, n)
    assert isinstance(index, int)
    assert 0 <= index < n_orderings(n, m)
    assert decode(index, n, m) == ordering
    assert tuple(all_orderings(n, m)[index]) == ordering


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 7).flatmap(lambda n: st.tuples(st.just(n), st.integers(1, n))))
def test_decode_encode_round_trip_over_every_index(sizes):
    n, m = sizes
    total = n_orderings(n, m)
    for index in {0, total - 1, total // 2, total // 3}:
        ordering = decode(index, n, m)
        assert len(ordering) == m and len(set(ordering)) == m
        assert encode(ordering, n) == index


@pytest.mark.parametrize("n,m", [(1, 1), (3, 2), (4, 4), (5, 3), (5, 5), (6, 2), (7, 3)])
def test_all_orderings_is_lexicographic_and_indexed_by_encode(n, m):
    table = all_orderings(n, m)
    rows = [tuple(int(x) for x in row) for row in table]
    # an independent construction of the partial permutations, sorted lexicographically
    expected = sorted({p[:m] for p in permutations(range(n))})
    assert rows == expected
    assert [encode(row, n) for row in rows] == list(range(len(rows)))
    assert [decode(i, n, m) for i in range(len(rows))] == rows


def test_lexicographic_first_and_last_of_five():
    assert decode(0, 5) == (0, 1, 2, 3, 4)
    assert decode(1, 5) == (0, 1, 2, 4, 3)
    assert decode(119, 5) == (4, 3, 2, 1, 0)
    assert encode((2, 4, 3, 1, 0), 5) == 2 * 24 + 3 * 6 + 2 * 2 + 1 * 1  # 71
    assert decode(71, 5) == (2, 4, 3, 1, 0)
    assert encode((1, 0), 3) == 2  # (0,1) (0,2) (1,0) ...


def test_all_orderings_is_read_only():
    table = all_orderings(4, 2)
    with pytest.raises(ValueError):
        table[0, 0] = 3
    assert tuple(all_orderings(4, 2)[0]) == (0, 1)


def test_all_orderings_refuses_huge_enumerations():
    with pytest.raises(ValueError, match="3628800"):
        all_orderings(10, 10)


@pytest.mark.parametrize("index", [120, -1, 1000])
def test_decode_rejects_out_of_range_index(index):
    with pytest.raises(ValueError, match=rf"ordering index {index}\b.*\[0, 120\)"):
        decode(index, 5)


@pytest.mark.parametrize("index", [True, 2.0, "3", None])
def test_decode_rejects_non_integer_index(index):
    with pytest.raises(ValueError, match=repr(index).replace(".", r"\.")):
        decode(index, 5)


@pytest.mark.parametrize("n,m,bad", [(3, 4, "4"), (3, 0, "0"), (0, None, "0"), (2.5, 1, "2.5")])
def test_sizes_are_validated(n, m, bad):
    with pytest.raises(ValueError, match=bad):
        n_orderings(n, m)


def test_encode_rejects_an_invalid_ordering():
    with pytest.raises(ValueError, match="repeats"):
        encode((1, 1), 3)
    with pytest.raises(ValueError, match="out of range"):
        encode((0, 3), 3)


# --------------------------------------------------------------------------- validate_ordering
def test_validate_ordering_returns_plain_int_tuple():
    result = validate_ordering(np.array([2, 0, 1], dtype=np.int32), 3)
    assert result == (2, 0, 1)
    assert all(type(x) is int for x in result)
    assert validate_ordering([4, 2], 5, n_layers=2) == (4, 2)


def test_validate_ordering_maps_names_to_indices():
    names = list(BEHAVIOR_NAMES)
    result = validate_ordering(["stop_at_goal", "slow_down", "hurry_up", "dont_go_fast", "push_more"],
                               5, names=BEHAVIOR_NAMES)
    assert result == (2, 4, 3, 1, 0)
    # names and indices may be mixed
    assert validate_ordering(["slow_down", 0], 5, names=names) == (4, 0)


def test_validate_ordering_repeated_index_is_named():
    with pytest.raises(ValueError, match=r"repeats behaviour\(s\) \[3\]"):
        validate_ordering([3, 0, 3], 5)


def test_validate_ordering_repeated_name_is_named():
    with pytest.raises(ValueError, match=r"repeats behaviour\(s\) \['hurry_up'\]"):
        validate_ordering(["hurry_up", "push_more", "hurry_up"], 5, names=BEHAVIOR_NAMES)


def test_validate_ordering_unknown_name_is_named():
    with pytest.raises(ValueError, match=r"unknown behaviour name 'fly'.*push_more"):
        validate_ordering(["push_more", "fly"], 5, names=BEHAVIOR_NAMES)


def test_validate_ordering_name_without_name_table():
    with pytest.raises(ValueError, match=r"unknown behaviour name 'push_more'"):
        validate_ordering(["push_more"], 5)


@pytest.mark.parametrize("bad", [5, 7, -1])
def test_validate_ordering_out_of_range_index_is_named(bad):
    with pytest.raises(ValueError, match=rf"behaviour index {bad} .*out of range \[0, 5\)"):
        validate_ordering([0, bad], 5)


def test_validate_ordering_more_layers_than_behaviours():
    with pytest.raises(ValueError, match=r"4 layers but there are only 3 behaviours"):
        validate_ordering([0, 1, 2, 0], 3)


def test_validate_ordering_wrong_number_of_layers():
    with pytest.raises(ValueError, match=r"2 layers, expected 3"):
        validate_ordering([0, 1], 5, n_layers=3)


@pytest.mark.parametrize("empty", [[], (), np.array([], dtype=int)])
def test_validate_ordering_empty(empty):
    with pytest.raises(ValueError, match="empty"):
        validate_ordering(empty, 5)


@pytest.mark.parametrize("bad,shown", [(1.5, r"1\.5"), (None, "None"), (True, "True"),
                                       (np.float64(np.nan), "nan"), ((1,), r"\(1,\)")])
def test_validate_ordering_non_integer_entry_is_named(bad, shown):
    with pytest.raises(ValueError, match=rf"behaviour index .*{shown}.* is not an integer"):
        validate_ordering([0, bad], 5)


@pytest.mark.parametrize("bad,shown", [("01234", "'01234'"), (3, "3")])
def test_validate_ordering_not_a_sequence(bad, shown):
    with pytest.raises(ValueError, match=shown):
        validate_ordering(bad, 5)


@settings(max_examples=200, deadline=None)
@given(sized_orderings(), st.data())
def test_validate_ordering_accepts_every_partial_permutation_and_rejects_a_repeat(case, data):
    n, m, ordering = case
    assert validate_ordering(list(ordering), n) == ordering
    if m >= 2:
        i, j = data.draw(st.lists(st.integers(0, m - 1), min_size=2, max_size=2, unique=True))
        broken = list(ordering)
        broken[j] = broken[i]
        with pytest.raises(ValueError, match=rf"repeats behaviour\(s\) \[{broken[i]}\]"):
            validate_ordering(broken, n)


# --------------------------------------------------------------------------- encode_array
@given(st.integers(1, 7).flatmap(lambda n: st.tuples(st.just(n), st.integers(1, n))), st.data())
def test_encode_array_is_encode_of_every_row(sizes, data):
    n, m = sizes
    rows = data.draw(st.lists(st.permutations(range(n)).map(lambda p: p[:m]), min_size=0, max_size=20))
    array = np.array(rows, dtype=np.int64).reshape(len(rows), m)
    expected = [encode(tuple(row), n) for row in rows]
    assert encode_array(array, n).tolist() == expected
    assert encode_array(array.astype(np.int8), n).tolist() == expected  # any integer dtype


@pytest.mark.parametrize("n,m", [(5, 5), (6, 3), (4, 1)])
def test_encode_array_of_all_orderings_is_their_row_index(n, m):
    assert (encode_array(all_orderings(n, m), n) == np.arange(n_orderings(n, m))).all()


@pytest.mark.parametrize("bad,message", [
    ([[0, 1, 2, 3, 4], [0, 1, 1, 3, 4]], r"ordering \(0, 1, 1, 3, 4\) repeats behaviour\(s\) \[1\]"),
    ([[0, 1, 5, 3, 4]], r"behaviour index 5 in ordering \(0, 1, 5, 3, 4\) is out of range \[0, 5\)"),
    ([[-1, 1, 2]], r"behaviour index -1 .* out of range"),
    ([[0, 1, 2, 3, 4, 5]], r"has 6 layers but there are only 5 behaviours"),
    ([[0.0, 1.0]], r"expected an \(N, m\) integer array of orderings, got shape \(1, 2\) and dtype float64"),
    ([0, 1, 2], r"expected an \(N, m\) integer array of orderings, got shape \(3,\)"),
])
def test_encode_array_names_the_bad_row(bad, message):
    with pytest.raises(ValueError, match=message):
        encode_array(np.array(bad), 5)


@given(sized_orderings())
def test_validate_ordering_fast_path_returns_what_the_full_checks_return(case):
    n, m, ordering = case
    # a tuple of plain ints takes the fast path; a list (or numpy ints) the full checks
    assert validate_ordering(ordering, n, m) == validate_ordering(list(ordering), n, m) == ordering
    assert validate_ordering(ordering, n, m) == validate_ordering(tuple(np.array(ordering)), n, m)


@pytest.mark.parametrize("bad", [(0, 0, 1), (0, 5, 1), (-1, 0, 1), (True, 1, 2), (0, 1, 2, 3, 4, 0)])
def test_validate_ordering_fast_path_lets_no_bad_tuple_through(bad):
    with pytest.raises(ValueError):
        validate_ordering(bad, 5)
