"""ActivationStats: counts added episode by episode are the counts of all records at once."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ppssa_envs.core.ppssa import activation_patterns
from ppssa_learners.common.activation_stats import ActivationStats, count_patterns

N, M, ROBOTS = 4, 3, 2


@st.composite
def episodes(draw):
    """A few episodes' (active (T, robots, n), controlling (T, robots)) records."""
    out = []
    for _ in range(draw(st.integers(1, 6))):
        steps = draw(st.integers(0, 5))
        bits = draw(st.lists(st.booleans(), min_size=steps * ROBOTS * N, max_size=steps * ROBOTS * N))
        layers = draw(st.lists(st.integers(-1, M - 1), min_size=steps * ROBOTS, max_size=steps * ROBOTS))
        out.append((np.array(bits, dtype=bool).reshape(steps, ROBOTS, N),
                    np.array(layers, dtype=np.int64).reshape(steps, ROBOTS)))
    return out


@settings(max_examples=200, deadline=None)
@given(episodes())
def test_episode_by_episode_counts_are_the_counts_of_every_record(records):
    stats = ActivationStats(N, M)
    for active, controlling in records:
        stats.add(active, controlling)
    active = np.concatenate([a.reshape(-1, N) for a, _ in records])
    controlling = np.concatenate([c.reshape(-1) for _, c in records])
    keys, counts = np.unique(activation_patterns(active), return_counts=True)
    assert stats.pattern_keys.tolist() == keys.tolist()
    assert stats.pattern_counts.tolist() == counts.tolist()
    assert stats.layer_counts.tolist() == np.bincount(controlling[controlling >= 0], minlength=M).tolist()


@settings(max_examples=200, deadline=None)
@given(n=st.sampled_from([1, 3, 5, 12, 13, 20]), data=st.data())
def test_count_patterns_is_np_unique(n, data):
    # dense counting up to DENSE_PATTERNS behaviours, np.unique beyond: the same keys and counts,
    # and a record of each key that holds that key
    codes = np.array(data.draw(st.lists(st.integers(0, 2**n - 1), max_size=40)), dtype=np.int64)
    keys, counts = np.unique(codes, return_counts=True)
    got_keys, got_counts = count_patterns(codes, n)
    assert got_keys.dtype == np.int64 and got_keys.tolist() == keys.tolist()
    assert got_counts.tolist() == counts.tolist()
    got_keys, record, got_counts = count_patterns(codes, n, with_record=True)
    assert got_keys.tolist() == keys.tolist() and got_counts.tolist() == counts.tolist()
    assert codes[record].tolist() == keys.tolist()
