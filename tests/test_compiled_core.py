"""The compiled batch core (ppssa_envs.lifting.kernel) equals the numpy reference bit for bit."""

from __future__ import annotations

import dataclasses
import sys
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ppssa_envs
from ppssa_envs.lifting import simulator as lt
from ppssa_envs.lifting.simulator import HAND_DESIGNED, RESULT_FIELDS, LiftingEpisodes, LiftingParams, simulate

numba = pytest.importorskip("numba")
kernel = pytest.importorskip("ppssa_envs.lifting.kernel")

RECORDS = ("none", "trace", "full")
PARAMS = {
    "default": LiftingParams(),
    "hurry_up_literal": LiftingParams(hurry_up_literal=True),
    "fo_delta_z": LiftingParams(delta_z=0.05),
    "one_step": LiftingParams(horizon=1),
    "two_steps": LiftingParams(horizon=2),  # 6 rewards: numpy sums fewer than 8 one by one
    "short": LiftingParams(horizon=43),  # 129 rewards: just past one pairwise block
    "long": LiftingParams(horizon=700),  # several pairwise halvings
    "slippery": LiftingParams(tau0=1.0, tilt_limit=2.0),  # most episodes slip early
    "stiff": LiftingParams(contact_radius=0.7, cg_spread=1.0, load_slowdown=0.0, v_command_limit=3.0),
    "goal_low": LiftingParams(z_goal=0.5, delta_v=0.3, v_max=2.0, dt=0.05, initial_height_max=0.0),
}


@pytest.fixture(scope="module", autouse=True)
def compiled_core():
    """numba is installed here, so the kernel must compile and pass its check (no silent fallback)."""
    assert lt.compiled_core_available(), lt._COMPILED_CORE.error


def assert_identical(reference: LiftingEpisodes, compiled: LiftingEpisodes) -> None:
    assert set(RESULT_FIELDS) == {f.name for f in dataclasses.fields(LiftingEpisodes)} - {"outcome"}
    for name in RESULT_FIELDS:
        a, b = getattr(reference, name), getattr(compiled, name)
        if a is None or b is None:
            assert a is None and b is None, name
            continue
        assert a.dtype == b.dtype and a.shape == b.shape, (name, a.dtype, b.dtype, a.shape, b.shape)
        # array_equal with NaN == NaN would hide nothing here: no field is ever NaN
        assert np.array_equal(a, b), f"{name}: {int((a != b).sum())} of {a.size} differ"


def random_orderings(rng: np.random.Generator, batch: int, layers: int, per_robot: bool) -> np.ndarray:
    rows = np.array([rng.permutation(5)[:layers] for _ in range(batch * 3)])
    return rows.reshape(batch, 3, layers) if per_robot else rows[::3]


def both(orderings, seeds, params, record):
    reference = simulate(orderings, seeds, params, record=record, backend="numpy")
    compiled = simulate(orderings, seeds, params, record=record, backend="compiled")
    return reference, compiled


# --------------------------------------------------------------------------- bit for bit
@pytest.mark.parametrize("name", PARAMS)
def test_compiled_equals_numpy_on_random_batches(name):
    params = PARAMS[name]
    rng = np.random.default_rng(sum(map(ord, name)))
    for trial in range(6):
        layers = int(rng.integers(1, 6))
        batch = int(rng.choice([1, 15, 16, 17, 70]))  # below, at and above the lanes in flight
        orderings = random_orderings(rng, batch, layers, per_robot=trial % 2 == 1)
        seeds = rng.integers(0, 2**62, size=batch)
        for record in RECORDS:
            assert_identical(*both(orderings, seeds, params, record))


@pytest.mark.parametrize("record", RECORDS)
def test_compiled_equals_numpy_on_every_ordering(record):
    """All 120 full orderings and all 5 one-layer ones, many episodes each."""
    from ppssa_envs import all_orderings

    rng = np.random.default_rng(3)
    for layers in (5, 1):
        table = all_orderings(5, layers)
        orderings = np.repeat(table, 8, axis=0)
        seeds = rng.integers(0, 2**62, size=len(orderings))
        assert_identical(*both(orderings, seeds, LiftingParams(), record))


def test_shared_ordering_and_behaviour_names():
    seeds = np.arange(40)
    for ordering in (HAND_DESIGNED, ("stop_at_goal", "slow_down", "hurry_up", "dont_go_fast", "push_more"),
                     (4, 3), (0,)):
        assert_identical(*both(ordering, seeds, LiftingParams(), "full"))


def test_idle_robots_keep_their_command():
    """Without push_more a robot can have no active layer: the previous command stays."""
    reference, compiled = both((2, 1), np.arange(30), LiftingParams(), "full")
    assert (compiled.controlling == -1).any()
    assert_identical(reference, compiled)


def test_numpys_hypot_loop_path_is_identical_too():
    """Where the inline hypot is not numpy's, the kernel calls numpy's loop: check that path here."""
    module, loops = lt._COMPILED_CORE.kernel
    through_numpy = (module, loops._replace(inline_hypot=False))
    rng = np.random.default_rng(11)
    orderings = random_orderings(rng, 50, 5, per_robot=True)
    seeds = rng.integers(0, 2**62, size=50)
    params = LiftingParams()
    order = lt._validated_orderings(orderings, 50)
    config = lt.sample_episodes(seeds, params)
    compiled = lt._simulate_compiled(order, config, params, "full", through_numpy)
    assert_identical(simulate(orderings, seeds, params, record="full", backend="numpy"), compiled)


def test_inline_hypot_equals_numpys_on_this_machine():
    # informative where it fails (another C library): the kernel then uses numpy's loop
    if not kernel._inline_hypot_is_numpys():
        pytest.skip("the C library's hypot is not glibc's: the kernel calls numpy's loop")
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(2, 200_000)) * 0.05
    assert np.array_equal(kernel._hypots(x, y), np.hypot(x, y))


def run_pairwise_plan(values: np.ndarray, plan: np.ndarray) -> float:
    """The kernel's evaluation of a pairwise plan, in Python (float64 scalars round alike)."""
    stack = []
    for start, length in plan:
        if start < 0:
            right = stack.pop()
            stack.append(stack.pop() + right)
            continue
        block = values[start:start + length]
        if length < 8:
            total = np.float64(0.0)
            for value in block:
                total += value
        else:
            partial = list(block[:8])
            for k in range(8, length - length % 8, 8):
                partial = [partial[j] + block[k + j] for j in range(8)]
            total = ((partial[0] + partial[1]) + (partial[2] + partial[3])) + (
                (partial[4] + partial[5]) + (partial[6] + partial[7]))
            for value in block[length - length % 8:]:
                total += value
        stack.append(total)
    return 0.0 + stack[0]


@pytest.mark.parametrize("n", [1, 7, 8, 9, 127, 128, 129, 255, 256, 600, 1000, 2100])
def test_pairwise_plan_sums_as_numpy_does(n):
    rng = np.random.default_rng(n)
    values = rng.normal(size=n) * 10.0 ** rng.integers(-8, 8, size=n)
    assert run_pairwise_plan(values, kernel.pairwise_plan(n)) == values.sum()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    batch=st.integers(1, 40),
    layers=st.integers(1, 5),
    per_robot=st.booleans(),
    horizon=st.integers(1, 260),
    hurry_up_literal=st.booleans(),
    tau0=st.floats(0.5, 8.0),
    tilt_gap=st.floats(0.1, 10.0),
    delta_z=st.floats(0.0, 0.5),
    cg_spread=st.floats(0.0, 0.8),  # 1.0 with the default load would stall a robot (invalid)
    record=st.sampled_from(RECORDS),
)
def test_compiled_equals_numpy_property(seed, batch, layers, per_robot, horizon, hurry_up_literal, tau0,
                                        tilt_gap, delta_z, cg_spread, record):
    params = LiftingParams(horizon=horizon, hurry_up_literal=hurry_up_literal, tau0=tau0,
                           tilt_limit=tau0 + tilt_gap, delta_z=delta_z, cg_spread=cg_spread)
    rng = np.random.default_rng(seed)
    orderings = random_orderings(rng, batch, layers, per_robot)
    seeds = rng.integers(0, 2**62, size=batch)
    assert_identical(*both(orderings, seeds, params, record))


# --------------------------------------------------------------------------- reproducibility
def test_compiled_is_bit_for_bit_reproducible_and_batch_independent():
    rng = np.random.default_rng(1)
    orderings = random_orderings(rng, 33, 5, per_robot=True)
    seeds = rng.integers(0, 2**62, size=33)
    first = simulate(orderings, seeds, record="full", backend="compiled")
    assert_identical(first, simulate(orderings, seeds, record="full", backend="compiled"))
    for b in (0, 16, 32):  # a batch of one equals its row in the batch
        alone = simulate(orderings[b:b + 1], seeds[b:b + 1], record="full", backend="compiled")
        for field in ("reward", "lost_reward", "z", "v", "tilt", "active", "controlling", "next_active",
                      "n_steps", "failed", "fail_step", "success", "max_tilt", "mean_tilt", "episode_reward"):
            assert np.array_equal(getattr(alone, field)[0], getattr(first, field)[b]), field


def test_auto_is_the_compiled_backend_when_available():
    seeds = np.arange(20)
    assert_identical(simulate(HAND_DESIGNED, seeds, backend="compiled"), simulate(HAND_DESIGNED, seeds))


def test_bad_backend_is_a_value_error():
    with pytest.raises(ValueError, match="backend must be 'auto', 'compiled' or 'numpy', got 'numba'"):
        simulate(HAND_DESIGNED, [0], backend="numba")


# --------------------------------------------------------------------------- fallback
@pytest.fixture
def fresh_loader(monkeypatch):
    """A loader that has not tried yet, and no kernel module imported."""
    monkeypatch.setattr(lt, "_COMPILED_CORE", lt._CompiledCore())
    monkeypatch.delitem(sys.modules, "ppssa_envs.lifting.kernel")
    monkeypatch.delattr(ppssa_envs.lifting, "kernel")
    return monkeypatch


def test_without_numba_auto_falls_back_to_numpy_and_warns_once(fresh_loader):
    fresh_loader.setitem(sys.modules, "numba", None)  # `import numba` raises ImportError
    seeds = np.arange(12)
    with pytest.warns(RuntimeWarning, match=r"pip install 'ppssa\[fast\]'") as caught:
        trace = simulate(HAND_DESIGNED, seeds, record="full")
    assert len(caught) == 1 and "using the numpy core" in str(caught[0].message)
    assert_identical(simulate(HAND_DESIGNED, seeds, record="full", backend="numpy"), trace)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no second warning
        simulate(HAND_DESIGNED, seeds)
        assert not lt.compiled_core_available()
    with pytest.raises(ImportError, match=r"the compiled lifting core is unavailable .*'fast' extra"):
        simulate(HAND_DESIGNED, seeds, backend="compiled")


def test_a_kernel_that_fails_to_compile_or_check_falls_back(fresh_loader):
    def broken():
        raise RuntimeError("the compiled kernel differs from the numpy reference in ['tilt']")

    fresh_loader.setattr(lt, "_load_compiled_core", broken)
    with pytest.warns(RuntimeWarning, match=r"differs from the numpy reference"):
        simulate(HAND_DESIGNED, [1, 2, 3])
    with pytest.raises(RuntimeError, match=r"'fast' extra"):
        simulate(HAND_DESIGNED, [1, 2, 3], backend="compiled")


def test_numpy_backend_never_loads_the_kernel(fresh_loader):
    fresh_loader.setitem(sys.modules, "numba", None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        simulate(HAND_DESIGNED, [0, 1], backend="numpy")
    assert lt._COMPILED_CORE.kernel is None and lt._COMPILED_CORE.error is None
