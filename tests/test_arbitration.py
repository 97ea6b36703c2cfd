"""PPSSA arbitration: controlling layer, next active layer, suppression, tables, bit patterns."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ppssa_envs.core.ppssa import NO_LAYER, activation_patterns, arbitrate, arbitration_tables

MAX_N = 8


@st.composite
def batches(draw, max_n: int = MAX_N, max_batch: int = 6):
    """``(active (B, n) bool, orderings (B, m) int)``: one random ordering per batch element."""
    n = draw(st.integers(1, max_n))
    m = draw(st.integers(1, n))
    batch = draw(st.integers(1, max_batch))
    orderings = np.array([draw(st.permutations(range(n)))[:m] for _ in range(batch)], dtype=np.int64)
    active = draw(arrays(np.bool_, (batch, n)))
    return active, orderings


def reference(active_row, ordering):
    """Plain-Python arbitration of one element: (controlling, next_active) layers."""
    layers = [layer for layer, behavior in enumerate(ordering) if active_row[behavior]]
    controlling = layers[0] if layers else NO_LAYER
    next_active = layers[1] if len(layers) > 1 else NO_LAYER
    return controlling, next_active


@settings(max_examples=300, deadline=None)
@given(batches())
def test_arbitrate_matches_reference(case):
    active, orderings = case
    controlling, next_active = arbitrate(active, orderings)
    assert controlling.shape == next_active.shape == (active.shape[0],)
    for b in range(active.shape[0]):
        assert (controlling[b], next_active[b]) == reference(active[b], orderings[b])


@settings(max_examples=300, deadline=None)
@given(batches())
def test_controlling_is_highest_active_layer_and_next_is_highest_below(case):
    active, orderings = case
    controlling, next_active = arbitrate(active, orderings)
    for b in range(active.shape[0]):
        layer_active = active[b][orderings[b]]  # activation per layer, top first
        c, nx = int(controlling[b]), int(next_active[b])
        if not layer_active.any():
            assert c == NO_LAYER and nx == NO_LAYER
            continue
        assert layer_active[c]  # the controlling layer is active ...
        assert not layer_active[:c].any()  # ... and nothing above it is
        if layer_active.sum() == 1:
            assert nx == NO_LAYER
        else:
            assert nx > c
            assert layer_active[nx]
            assert not layer_active[c + 1:nx].any()


@settings(max_examples=200, deadline=None)
@given(batches(), st.data())
def test_suppression_behaviours_outside_the_ordering_never_control(case, data):
    active, orderings = case
    n, m = active.shape[1], orderings.shape[1]
    controlling, next_active = arbitrate(active, orderings)
    # toggling the activation of behaviours that are not in T changes nothing
    flipped = active.copy()
    for b in range(active.shape[0]):
        outside = sorted(set(range(n)) - set(orderings[b].tolist()))
        for j in outside:
            flipped[b, j] = data.draw(st.booleans())
        # the controlling behaviour (if any) is in T and active
        if controlling[b] != NO_LAYER:
            assert 0 <= controlling[b] < m
            assert active[b, orderings[b, controlling[b]]]
    c2, n2 = arbitrate(flipped, orderings)
    np.testing.assert_array_equal(c2, controlling)
    np.testing.assert_array_equal(n2, next_active)


def test_suppression_example_behaviour_outside_t_is_active_but_never_controls():
    # n = 4, T = (2, 0): behaviours 1 and 3 are outside the architecture.
    active = np.array([[False, True, False, True],  # only outsiders active
                       [True, True, False, True],   # 0 in layer 1, outsiders active
                       [True, True, True, True]])   # all active
    controlling, next_active = arbitrate(active, np.array([2, 0]))
    assert controlling.tolist() == [NO_LAYER, 1, 0]
    assert next_active.tolist() == [NO_LAYER, NO_LAYER, 1]


def test_hand_examples_none_one_several_active():
    ordering = np.array([2, 4, 3, 1, 0])  # layer 0 = behaviour 2, ..., layer 4 = behaviour 0
    active = np.array([
        [False, False, False, False, False],  # none active
        [True, False, False, False, False],   # only B0 (layer 4)
        [True, True, False, False, False],    # B0 (layer 4), B1 (layer 3)
        [True, False, True, False, True],     # B2 (layer 0), B4 (layer 1), B0 (layer 4)
        [False, False, False, True, False],   # only B3 (layer 2)
        [True, True, False, True, False],     # B3 (layer 2), B1 (layer 3), B0 (layer 4)
    ])
    controlling, next_active = arbitrate(active, ordering)
    assert controlling.tolist() == [NO_LAYER, 4, 3, 0, 2, 2]
    assert next_active.tolist() == [NO_LAYER, NO_LAYER, 4, 1, NO_LAYER, 3]


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_arbitrate_with_extra_robot_axis(data):
    n = data.draw(st.integers(1, MAX_N))
    m = data.draw(st.integers(1, n))
    batch = data.draw(st.integers(1, 4))
    robots = data.draw(st.integers(1, 4))
    orderings = np.array([data.draw(st.permutations(range(n)))[:m] for _ in range(batch)])
    active = data.draw(arrays(np.bool_, (batch, robots, n)))
    controlling, next_active = arbitrate(active, orderings)
    assert controlling.shape == next_active.shape == (batch, robots)
    for b in range(batch):
        for r in range(robots):
            assert (controlling[b, r], next_active[b, r]) == reference(active[b, r], orderings[b])


def test_arbitrate_rejects_mismatched_batch():
    with pytest.raises(ValueError, match=r"batch=3.*\(2, 2\)"):
        arbitrate(np.ones((3, 4), dtype=bool), np.array([[0, 1], [1, 0]]))


# --------------------------------------------------------------------------- bit patterns
@settings(max_examples=200, deadline=None)
@given(st.integers(1, 12).flatmap(lambda n: arrays(np.bool_, st.tuples(st.integers(1, 5), st.just(n)))))
def test_activation_patterns_bit_j_is_behaviour_j(active):
    patterns = activation_patterns(active)
    assert patterns.shape == active.shape[:-1]
    for row, p in zip(active, patterns):
        assert int(p) == sum(1 << j for j, a in enumerate(row) if a)
        assert [(int(p) >> j) & 1 == 1 for j in range(active.shape[-1])] == row.tolist()


def test_activation_patterns_examples():
    active = np.array([[True, False, False], [False, False, True], [True, True, True],
                       [False, False, False]])
    assert activation_patterns(active).tolist() == [1, 4, 7, 0]
    assert activation_patterns(np.zeros((2, 3, 5), dtype=bool)).shape == (2, 3)


# --------------------------------------------------------------------------- tables
@settings(max_examples=100, deadline=None)
@given(batches(max_batch=3))
def test_arbitration_tables_agree_with_arbitrate_on_every_pattern(case):
    active, orderings = case
    n = active.shape[1]
    ctrl, nxt = arbitration_tables(orderings, n)
    assert ctrl.shape == nxt.shape == (orderings.shape[0], 2**n)
    for p in range(2**n):
        active = np.array([[(p >> j) & 1 == 1 for j in range(n)]] * orderings.shape[0])
        assert activation_patterns(active)[0] == p
        c, x = arbitrate(active, orderings)
        np.testing.assert_array_equal(ctrl[:, p], c)
        np.testing.assert_array_equal(nxt[:, p], x)
        for b in range(orderings.shape[0]):
            assert (ctrl[b, p], nxt[b, p]) == reference(active[b], orderings[b])


@settings(max_examples=100, deadline=None)
@given(batches(max_batch=5))
def test_table_lookup_by_pattern_equals_arbitrate(case):
    active, orderings = case
    n = active.shape[1]
    ctrl, nxt = arbitration_tables(orderings, n)
    patterns = activation_patterns(active)
    rows = np.arange(active.shape[0])
    c, x = arbitrate(active, orderings)
    np.testing.assert_array_equal(ctrl[rows, patterns], c)
    np.testing.assert_array_equal(nxt[rows, patterns], x)


def test_arbitration_tables_single_ordering_and_limit():
    ctrl, nxt = arbitration_tables(np.array([1, 0]), 2)
    # patterns 0b00, 0b01 (B0), 0b10 (B1), 0b11
    assert ctrl.tolist() == [[NO_LAYER, 1, 0, 0]]
    assert nxt.tolist() == [[NO_LAYER, NO_LAYER, NO_LAYER, 1]]
    with pytest.raises(ValueError, match="17"):
        arbitration_tables(np.array([0]), 17)


# --------------------------------------------------------------------------- the one arbitration's shortcuts
@settings(max_examples=60, deadline=None)
@given(size=st.integers(1, 6).flatmap(lambda n: st.tuples(st.just(n), st.integers(1, n))),
       seed=st.integers(0, 2**32 - 1), n_patterns=st.integers(0, 40), enumerate_all=st.booleans())
def test_arbitrate_patterns_equals_arbitrate_on_every_path(size, seed, n_patterns, enumerate_all):
    """Every ordering in index order walks the prefix tree, a sample of orderings the matrix
    product; both give what arbitrate() gives for every ordering in every pattern."""
    from ppssa_envs.core.orderings import all_orderings
    from ppssa_envs.core.ppssa import _bit_layers, _enumerated_layers, _is_enumeration, arbitrate_patterns

    n, m = size
    rng = np.random.default_rng(seed)
    patterns = rng.random((n_patterns, n)) < 0.4
    orderings = all_orderings(n, m) if enumerate_all else np.array([rng.permutation(n)[:m] for _ in range(5)])
    assert _is_enumeration(orderings, n) == (enumerate_all or len(orderings) == len(all_orderings(n, m))
                                             and np.array_equal(orderings, all_orderings(n, m)))
    expected = arbitrate(np.broadcast_to(patterns, (orderings.shape[0],) + patterns.shape), orderings)
    for ctrl, nxt in (arbitrate_patterns(orderings, patterns), _bit_layers(orderings, patterns)):
        np.testing.assert_array_equal(ctrl, expected[0])
        np.testing.assert_array_equal(nxt, expected[1])
    if enumerate_all:
        ctrl, nxt = _enumerated_layers(n, m, patterns)
        np.testing.assert_array_equal(ctrl, expected[0])
        np.testing.assert_array_equal(nxt, expected[1])


def test_arbitrate_patterns_beyond_52_layers_is_arbitrate():
    from ppssa_envs.core.ppssa import arbitrate_patterns

    rng = np.random.default_rng(0)
    orderings = np.array([rng.permutation(60)[:55] for _ in range(3)])
    patterns = rng.random((4, 60)) < 0.05
    expected = arbitrate(np.broadcast_to(patterns, (3,) + patterns.shape), orderings)
    for got, want in zip(arbitrate_patterns(orderings, patterns), expected):
        np.testing.assert_array_equal(got, want)


@settings(max_examples=200, deadline=None)
@given(batches(max_batch=4), st.booleans())
def test_controlling_behavior_is_the_ordering_of_the_controlling_layer(case, with_default):
    from ppssa_envs.core.ppssa import controlling_behavior

    active, orderings = case
    ordering = orderings[0]
    default = int(ordering[-1]) if with_default else None
    behavior = controlling_behavior(active, ordering, default=default)
    assert behavior.dtype == np.int64 and behavior.shape == active.shape[:-1]
    for row, got in zip(active, behavior):
        layer, _ = reference(row, ordering)
        assert got == (ordering[layer] if layer != NO_LAYER else (NO_LAYER if default is None else default))


def test_controlling_behavior_equals_the_former_loops_of_the_arbiter_and_flat():
    """What lifting/arbiter.py's fallback loop and benchmarks/flat.py's _highest_active computed:
    the lowest layer's behaviour, overwritten from the bottom up by every active one."""
    from ppssa_envs.core.ppssa import controlling_behavior

    rng = np.random.default_rng(7)
    for _ in range(20):
        n = int(rng.integers(1, 7))
        ordering = tuple(int(b) for b in rng.permutation(n))
        active = rng.random((9, 3, n)) < 0.4
        former = np.full(active.shape[:-1], ordering[-1], dtype=np.int64)
        for b in ordering[-2::-1]:
            former = np.where(active[..., b], b, former)
        np.testing.assert_array_equal(controlling_behavior(active, ordering, default=ordering[-1]), former)


def test_one_behavior_type_for_the_lifting_model_and_user_tasks():
    from ppssa_envs.core import behavior_task, ppssa
    from ppssa_envs.lifting.model import LiftingParams, behaviors

    assert behavior_task.Behavior is ppssa.Behavior
    lifting = behaviors(LiftingParams())
    assert all(isinstance(b, ppssa.Behavior) and b.vectorized and b.description for b in lifting)
    v = np.array([[1.0, 6.0, 0.0]])
    np.testing.assert_array_equal(lifting[1].act(v=v), np.full_like(v, 5.0))  # (27) dont_go_fast
    user = behavior_task.as_behavior(("brake", lambda obs: True, lambda obs: 0))
    assert isinstance(user, ppssa.Behavior) and not user.vectorized
