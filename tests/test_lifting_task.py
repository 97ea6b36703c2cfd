"""The batch lifting simulator: behaviours (26)-(30), reward (31)-(35), geometry, episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppssa_envs.lifting import simulator as lt
from ppssa_envs.lifting.simulator import (
    BEHAVIOR_NAMES,
    HAND_DESIGNED,
    EpisodeConfig,
    LiftingParams,
    activations,
    advance,
    commands,
    extremes,
    lost_step_reward,
    lost_tail_table,
    sample_episodes,
    simulate,
    step_reward,
    tilt_degrees,
)
from ppssa_envs.core.ppssa import NO_LAYER, arbitrate

P = LiftingParams()
# simulate's backends: the numpy reference and, where numba is installed, the compiled kernel
# (tests/test_compiled_core.py checks them equal bit for bit; here each meets the spec alone)
BACKENDS = ["numpy", pytest.param("compiled", marks=pytest.mark.skipif(
    not lt.compiled_core_available(), reason="numba (the 'fast' extra) is not installed"))]
PUSH_ON_TOP = (0, 1, 2, 3, 4)  # push_more > dont_go_fast > stop_at_goal > hurry_up > slow_down
NO_TILT = (2, 1, 0)  # stop_at_goal > dont_go_fast > push_more: no tilt behaviour


# --------------------------------------------------------------------------- constants
def test_behaviour_indices_names_and_hand_designed_ordering():
    assert BEHAVIOR_NAMES == ("push_more", "dont_go_fast", "stop_at_goal", "hurry_up", "slow_down")
    assert (lt.PUSH_MORE, lt.DONT_GO_FAST, lt.STOP_AT_GOAL, lt.HURRY_UP, lt.SLOW_DOWN) == (0, 1, 2, 3, 4)
    assert tuple(b.name for b in lt.behaviors(P)) == BEHAVIOR_NAMES
    # stop_at_goal > slow_down > hurry_up > dont_go_fast > push_more (docs/design.md §3)
    assert HAND_DESIGNED == (2, 4, 3, 1, 0)
    # the paper's constants are the defaults
    assert (P.delta_v, P.v_max, P.z_goal, P.tau0, P.dt) == (1.0, 5.0, 3.0, 5.0, 0.01)
    assert P.hurry_up_literal is False


# --------------------------------------------------------------------------- reward (31)-(35)
def r(tilt_before, tilt_after, z, v, k, params=P):
    return float(step_reward(np.array(tilt_before), np.array(tilt_after), np.array(z), np.array(v),
                             np.array(k), params))


# Baseline used below, k = 4 (sqrt(k) = 2): tilt 2 -> 2 (31: -0.1), tilt < tau0 (32: +1/2),
# z = 0 far from the goal (33: -0.1), no overshoot (34: 0), v = 0 (35: 0)  =>  0.3
def test_reward_baseline():
    assert r(2.0, 2.0, 0.0, 0.0, 4) == pytest.approx(-0.1 + 0.5 - 0.1)


def test_reward_31_tilt_reduction_by_more_than_half_a_degree():
    assert r(2.7, 2.1, 0.0, 0.0, 4) == pytest.approx(1.0 + 0.5 - 0.1)  # fell by 0.6 degrees
    assert r(2.5, 2.0, 0.0, 0.0, 4) == pytest.approx(-0.1 + 0.5 - 0.1)  # exactly 0.5: not < -0.5
    assert r(2.0, 3.0, 0.0, 0.0, 4) == pytest.approx(-0.1 + 0.5 - 0.1)  # rose
    assert r(9.0, 7.0, 0.0, 0.0, 4) == pytest.approx(1.0 - 0.2 - 0.1)  # fell by 2, still >= tau0


def test_reward_32_small_tilt_bonus_and_large_tilt_penalty_scale_with_sqrt_k():
    assert r(4.9, 4.9, 0.0, 0.0, 4) == pytest.approx(-0.1 + 1 / 2 - 0.1)
    assert r(1.0, 1.0, 0.0, 0.0, 9) == pytest.approx(-0.1 + 1 / 3 - 0.1)
    assert r(0.0, 0.0, 0.0, 0.0, 1) == pytest.approx(-0.1 + 1.0 - 0.1)
    assert r(5.0, 5.0, 0.0, 0.0, 4) == pytest.approx(-0.1 - 0.1 * 2 - 0.1)  # tau0 itself: penalty
    assert r(6.0, 6.0, 0.0, 0.0, 9) == pytest.approx(-0.1 - 0.1 * 3 - 0.1)
    assert r(6.0, 6.0, 0.0, 0.0, 100) == pytest.approx(-0.1 - 0.1 * 10 - 0.1)


def test_reward_32_is_evaluated_on_the_tilt_after_the_step():
    assert r(6.0, 4.9, 0.0, 0.0, 4) == pytest.approx(1.0 + 0.5 - 0.1)  # (31) +1 too
    assert r(4.0, 5.2, 0.0, 0.0, 4) == pytest.approx(-0.1 - 0.2 - 0.1)


def test_reward_33_near_goal():
    assert r(2.0, 2.0, 2.6, 0.0, 4) == pytest.approx(-0.1 + 0.5 + 1.0)
    assert r(2.0, 2.0, 3.15, 0.0, 4) == pytest.approx(-0.1 + 0.5 + 1.0)
    assert r(2.0, 2.0, 2.5, 0.0, 4) == pytest.approx(-0.1 + 0.5 - 0.1)  # |z - 3| = 0.5 is not < 0.5
    assert r(2.0, 2.0, 3.6, 0.0, 4) == pytest.approx(-0.1 + 0.5 - 0.1 - 1.0)  # (34) too


def test_reward_34_overshoot_penalty_uses_delta_z():
    fo = P.replace(delta_z=0.05)
    assert r(2.0, 2.0, 3.3, 0.0, 4) == pytest.approx(-0.1 + 0.5 + 1.0 - 1.0)
    assert r(2.0, 2.0, 3.1, 0.0, 4) == pytest.approx(-0.1 + 0.5 + 1.0)
    assert r(2.0, 2.0, 3.1, 0.0, 4, fo) == pytest.approx(-0.1 + 0.5 + 1.0 - 1.0)
    assert r(2.0, 2.0, 3.04, 0.0, 4, fo) == pytest.approx(-0.1 + 0.5 + 1.0)


def test_reward_35_speed_penalty():
    assert r(2.0, 2.0, 0.0, 5.0, 4) == pytest.approx(0.3)  # v_max itself is allowed
    assert r(2.0, 2.0, 0.0, 5.01, 4) == pytest.approx(0.3 - 0.1)
    assert r(2.0, 2.0, 0.0, 100.0, 4) == pytest.approx(0.3 - 0.1)
    assert r(2.0, 2.0, 0.0, 5.5, 4, P.replace(v_max=6.0)) == pytest.approx(0.3)


def test_reward_all_terms_together_and_per_robot_broadcasting():
    # tilt 7 -> 6.4: (31) +1; tilt >= tau0, k = 4: (32) -0.2
    reward = step_reward(np.array([[7.0]]), np.array([[6.4]]), np.array([[3.3, 2.7, 0.0]]),
                         np.array([[6.0, 5.0, 0.0]]), np.array([[4]]), P)
    assert reward.shape == (1, 3)
    np.testing.assert_allclose(reward[0], [
        1.0 - 0.2 + 1.0 - 1.0 - 0.1,  # near goal, overshoot, too fast
        1.0 - 0.2 + 1.0,  # near goal
        1.0 - 0.2 - 0.1,  # far from goal
    ])


def test_lost_step_reward_hand_values():
    np.testing.assert_allclose(lost_step_reward(np.array([1, 4, 9, 100]), P),
                               [-0.3, -0.4, -0.5, -1.2])


def test_lost_tail_table_hand_values():
    params = P.replace(horizon=4)
    tail = lost_tail_table(params)
    lost = [-0.3, -0.2 - 0.1 * math.sqrt(2), -0.2 - 0.1 * math.sqrt(3), -0.4]  # steps 1..4
    assert tail.shape == (5,)
    np.testing.assert_allclose(tail, [sum(lost), sum(lost[1:]), sum(lost[2:]), lost[3], 0.0])


# --------------------------------------------------------------------------- advance
def _state(z, v=None, step=0, cap=8.0, params=P):
    z = np.atleast_2d(np.asarray(z, dtype=np.float64))
    batch = z.shape[0]
    config = EpisodeConfig(z0=z.copy(), mass=np.ones(batch), cg_share=np.full((batch, 3), 1 / 3),
                           speed_cap=np.broadcast_to(np.asarray(cap, dtype=np.float64), z.shape).copy())
    state = lt.initial_state(config, params)
    if v is not None:
        state.v = np.atleast_2d(np.asarray(v, dtype=np.float64)).copy()
    state.step = np.full(batch, step, dtype=np.int64)
    return state


def test_advance_speed_saturation_and_command_clipping():
    state = _state([0.0, 0.0, 0.0], cap=[2.0, 8.0, 8.0])
    reward, slipped = advance(state, np.array([[5.0, 150.0, -3.0]]), P)
    np.testing.assert_allclose(state.v, [[5.0, 100.0, 0.0]])  # commands clipped to [0, 100]
    np.testing.assert_allclose(state.z, [[0.02, 0.08, 0.0]])  # min(v, cap) * dt
    np.testing.assert_allclose(state.tilt, tilt_degrees(state.z, P))
    assert state.step.tolist() == [1] and not slipped.any() and not state.failed.any()
    # k = 1, the tilt rose: -0.1 + 1 - 0.1, robot 1 commanded 100 > v_max: -0.1 more
    np.testing.assert_allclose(reward, [[0.8, 0.7, 0.8]])


def test_advance_slip_adds_lost_tail_and_then_freezes():
    params = P.replace(horizon=10)
    # contact 0 at 0.65 -> tilt atan(0.65/3.75) = 9.83 deg; raising it by 0.05 passes 10 deg
    state = _state([[0.65, 0.0, 0.0], [0.0, 0.0, 0.0]], step=3, params=params)
    assert state.tilt[0] == pytest.approx(math.degrees(math.atan(0.65 / 3.75)))
    assert state.tilt[0] < params.tilt_limit
    reward, slipped = advance(state, np.array([[5.0, 0.0, 0.0], [5.0, 5.0, 5.0]]), params)
    assert slipped.tolist() == [True, False]
    assert state.failed.tolist() == [True, False]
    assert state.tilt[0] == pytest.approx(math.degrees(math.atan(0.70 / 3.75)))
    # step k = 4: (31) -0.1 (tilt rose), (32) -0.1*sqrt(4), (33) -0.1; lost steps 5..10
    tail = sum(-0.2 - 0.1 * math.sqrt(j) for j in range(5, 11))
    np.testing.assert_allclose(reward[0], [-0.4 + tail] * 3)
    # the other episode: everything rose by 0.05, tilt stays 0: -0.1 + 1/2 - 0.1
    np.testing.assert_allclose(reward[1], [0.3] * 3)

    z_frozen, v_frozen = state.z[0].copy(), state.v[0].copy()
    reward, slipped = advance(state, np.array([[7.0, 7.0, 7.0], [5.0, 5.0, 5.0]]), params)
    np.testing.assert_array_equal(reward[0], 0.0)
    assert slipped.tolist() == [False, False]
    np.testing.assert_array_equal(state.z[0], z_frozen)
    np.testing.assert_array_equal(state.v[0], v_frozen)
    assert state.step.tolist() == [4, 5]


def test_advance_does_nothing_after_the_horizon():
    params = P.replace(horizon=5)
    state = _state([0.1, 0.2, 0.3], step=5, params=params)
    reward, slipped = advance(state, np.array([[5.0, 5.0, 5.0]]), params)
    np.testing.assert_array_equal(reward, 0.0)
    np.testing.assert_allclose(state.z, [[0.1, 0.2, 0.3]])
    assert state.step.tolist() == [5] and not slipped.any()


def _first_failing_seed(ordering, params=P, seeds=range(50)):
    trace = simulate(ordering, list(seeds), params, record="none")
    failing = np.nonzero(trace.failed)[0]
    assert failing.size, f"no failing episode for {ordering} in seeds {seeds}"
    return int(list(seeds)[failing[0]])


def _recomputed_step_rewards(trace, b, params):
    n = int(trace.n_steps[b])
    ks = np.arange(1, n + 1)[:, None]
    return step_reward(trace.tilt[b, :n, None], trace.tilt[b, 1:n + 1, None], trace.z[b, 1:n + 1],
                       trace.v[b, 1:n + 1], ks, params)


def test_failing_episode_rewards_are_steps_run_plus_lost_tail():
    seed = _first_failing_seed(PUSH_ON_TOP)
    trace = simulate(PUSH_ON_TOP, [seed])
    n, H = int(trace.n_steps[0]), P.horizon
    assert trace.failed[0] and not trace.success[0]
    assert 1 <= n < H and trace.fail_step[0] == n - 1
    assert trace.tilt[0, n] > P.tilt_limit >= trace.tilt[0, n - 1]
    steps = _recomputed_step_rewards(trace, 0, P)
    tail = lost_tail_table(P)[n]
    assert tail == pytest.approx(sum(-0.2 - 0.1 * math.sqrt(j) for j in range(n + 1, H + 1)))
    np.testing.assert_allclose(trace.reward[0, :n - 1], steps[:-1], rtol=0, atol=1e-12)
    # the slip step keeps its own reward; the lost steps are apart, one value per lost step
    np.testing.assert_allclose(trace.reward[0, n - 1], steps[-1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(trace.reward[0, n:], 0.0)
    np.testing.assert_array_equal(trace.lost_reward[0, :n], 0.0)
    np.testing.assert_allclose(trace.lost_reward[0, n:], [-0.2 - 0.1 * math.sqrt(j) for j in range(n + 1, H + 1)],
                               rtol=0, atol=1e-12)
    assert trace.reward[0].sum() == pytest.approx(steps.sum(), abs=1e-9)
    assert trace.episode_reward[0] == pytest.approx((steps.sum() + 3 * tail) / (H * 3), abs=1e-12)
    # after the slip the trace is empty
    assert not trace.active[0, n:].any()
    assert (trace.controlling[0, n:] == NO_LAYER).all() and (trace.next_active[0, n:] == NO_LAYER).all()


def test_successful_episode_rewards_are_the_step_rewards():
    trace = simulate(HAND_DESIGNED, [0, 1, 2])
    for b in range(3):
        if trace.failed[b]:
            continue
        assert trace.n_steps[b] == P.horizon
        np.testing.assert_allclose(trace.reward[b], _recomputed_step_rewards(trace, b, P), atol=1e-12)


# --------------------------------------------------------------------------- behaviours (26)-(30)
OBS = {
    "z": np.array([0.0, 3.0, 2.99, 3.5]),
    "v": np.array([0.5, 5.0, 5.01, 7.0]),
    "tilt": np.array([5.0, 5.01, 6.0, 4.0]),
    "lowest": np.array([True, True, False, True]),
    "highest": np.array([False, True, True, True]),
}


def test_activation_predicates_hand_cases():
    active = activations(OBS, P)
    assert active.shape == (4, 5) and active.dtype == bool
    assert active[:, 0].tolist() == [True, True, True, True]  # push_more: always
    assert active[:, 1].tolist() == [False, False, True, True]  # dont_go_fast: v > 5
    assert active[:, 2].tolist() == [False, True, False, True]  # stop_at_goal: z >= 3
    assert active[:, 3].tolist() == [False, True, False, False]  # hurry_up: tilt > 5 and lowest
    assert active[:, 4].tolist() == [False, True, True, False]  # slow_down: tilt > 5 and highest


def test_activation_predicates_follow_params():
    params = LiftingParams(v_max=4.0, z_goal=2.0, tau0=3.5, tilt_limit=8.0)
    active = activations(OBS, params)
    assert active[:, 1].tolist() == [False, True, True, True]  # v > 4
    assert active[:, 2].tolist() == [False, True, True, True]  # z >= 2
    assert active[:, 3].tolist() == [True, True, False, True]  # tilt > 3.5 and lowest
    assert active[:, 4].tolist() == [False, True, True, True]


def test_commands_hand_cases_default_hurry_up_is_min():
    cmd = commands(OBS, P)
    assert cmd.shape == (4, 5)
    np.testing.assert_allclose(cmd[:, 0], [1.5, 6.0, 6.01, 8.0])  # push_more: v + 1
    np.testing.assert_allclose(cmd[:, 1], [5.0, 5.0, 5.0, 5.0])  # dont_go_fast: v_max
    np.testing.assert_allclose(cmd[:, 2], [0.0, 0.0, 0.0, 0.0])  # stop_at_goal: 0
    np.testing.assert_allclose(cmd[:, 3], [1.5, 5.0, 5.0, 5.0])  # hurry_up: min(v + 1, 5)
    np.testing.assert_allclose(cmd[:, 4], [0.0, 4.0, 4.01, 6.0])  # slow_down: max(v - 1, 0)


def test_commands_hurry_up_literal_is_max():
    literal = P.replace(hurry_up_literal=True)
    cmd = commands(OBS, literal)
    np.testing.assert_allclose(cmd[:, 3], [5.0, 6.0, 6.01, 8.0])  # max(v + 1, 5)
    np.testing.assert_allclose(cmd[:, 0], commands(OBS, P)[:, 0])  # others unchanged
    np.testing.assert_allclose(cmd[:, 4], commands(OBS, P)[:, 4])


def test_commands_follow_delta_v():
    cmd = commands(OBS, P.replace(delta_v=2.0))
    np.testing.assert_allclose(cmd[:, 0], [2.5, 7.0, 7.01, 9.0])
    np.testing.assert_allclose(cmd[:, 3], [2.5, 5.0, 5.0, 5.0])
    np.testing.assert_allclose(cmd[:, 4], [0.0, 3.0, 3.01, 5.0])


# --------------------------------------------------------------------------- geometry
def test_tilt_flat_object_is_zero():
    np.testing.assert_allclose(tilt_degrees(np.array([[0.0, 0.0, 0.0], [1.7, 1.7, 1.7]]), P), 0.0,
                               atol=1e-12)


@pytest.mark.parametrize("robot", [0, 1, 2])
@pytest.mark.parametrize("dz", [0.05, 0.5, 1.0])
def test_tilt_raising_one_contact(robot, dz):
    # contacts on a circle of radius R at 120 degrees: the distance from a contact to the line
    # through the other two is R + R/2 = 3.75 for R = 2.5
    z = np.zeros(3)
    z[robot] = dz
    expected = math.degrees(math.atan(dz / 3.75))
    assert float(tilt_degrees(z[None], P)[0]) == pytest.approx(expected, rel=1e-12)
    # lowering the two others by dz instead is the same plane, shifted
    lowered = -dz * (1 - np.eye(3)[robot])
    assert float(tilt_degrees(lowered[None], P)[0]) == pytest.approx(expected, rel=1e-12)


def test_tilt_follows_contact_radius_and_matches_docstring_rate():
    assert float(tilt_degrees(np.array([[3.0, 0.0, 0.0]]), P.replace(contact_radius=2.0))[0]) == pytest.approx(45.0)
    # one robot at v_max for one step: about 0.76 degrees (module docstring)
    step = float(tilt_degrees(np.array([[P.v_max * P.dt, 0.0, 0.0]]), P)[0])
    assert step == pytest.approx(0.764, abs=5e-4)


def test_tilt_of_a_general_plane():
    R = P.contact_radius
    angles = np.deg2rad([90.0, 210.0, 330.0])
    xy = R * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    rng = np.random.default_rng(3)
    for a, b, c in rng.normal(scale=0.2, size=(20, 3)):
        z = a * xy[:, 0] + b * xy[:, 1] + c
        expected = math.degrees(math.atan(math.hypot(a, b)))
        assert float(tilt_degrees(z[None], P)[0]) == pytest.approx(expected, rel=1e-9, abs=1e-12)
        # symmetric in the robots (the triangle is equilateral)
        assert float(tilt_degrees(z[[1, 2, 0]][None], P)[0]) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_tilt_shapes():
    assert tilt_degrees(np.zeros((4, 3)), P).shape == (4,)
    assert tilt_degrees(np.zeros((2, 5, 3)), P).shape == (2, 5)


def test_extremes_strict_order_and_ties():
    z = np.array([
        [0.0, 1.0, 2.0],
        [2.0, 0.5, 1.0],
        [1.0, 1.0, 2.0],  # tie at the bottom: nobody is lowest
        [0.0, 1.0, 1.0],  # tie at the top: nobody is highest
        [1.0, 1.0, 1.0],  # all equal
    ])
    lowest, highest = extremes(z)
    assert lowest.tolist() == [[True, False, False], [False, True, False], [False, False, False],
                               [True, False, False], [False, False, False]]
    assert highest.tolist() == [[False, False, True], [True, False, False], [False, False, True],
                                [False, False, False], [False, False, False]]


def test_observe_gives_one_tilt_per_episode_and_uses_extremes():
    state = _state([[0.0, 0.1, 0.2], [0.3, 0.3, 0.1]])
    obs = lt.observe(state)
    assert obs["tilt"].shape == (2, 1)  # the same tilt for every robot, broadcast by the behaviours
    np.testing.assert_array_equal(obs["tilt"], state.tilt[:, None])
    assert lt.activations(obs, P).shape == (2, 3, 5)
    assert obs["lowest"].tolist() == [[True, False, False], [False, False, True]]
    assert obs["highest"].tolist() == [[False, False, True], [False, False, False]]


# --------------------------------------------------------------------------- episodes
def test_sample_episodes_ranges_shares_and_caps():
    config = sample_episodes(np.arange(1000), P)
    assert len(config) == 1000
    assert ((config.z0 >= 0) & (config.z0 <= P.initial_height_max)).all()
    assert ((config.mass >= 0.5) & (config.mass <= 1.0)).all()
    np.testing.assert_allclose(config.cg_share.sum(axis=1), 1.0)
    assert (config.cg_share >= (1 - P.cg_spread) / 3 - 1e-12).all()
    assert (config.speed_cap > 0).all()
    np.testing.assert_allclose(
        config.speed_cap, P.v_unloaded * (1 - P.load_slowdown * config.mass[:, None] * config.cg_share))
    # the draws actually vary
    assert config.z0.std() > 0.05 and config.mass.std() > 0.1 and config.cg_share.std() > 0.05


def test_sample_episodes_extreme_but_valid_params_keep_caps_positive():
    params = P.replace(cg_spread=1.0, load_slowdown=0.9, mass_range=(1.0, 1.0))
    config = sample_episodes(np.arange(500), params)
    np.testing.assert_allclose(config.cg_share.sum(axis=1), 1.0)
    assert (config.cg_share >= 0).all()
    assert (config.speed_cap > 0).all()


def test_sample_episodes_centroid_when_no_spread():
    config = sample_episodes(np.arange(20), P.replace(cg_spread=0.0))
    np.testing.assert_allclose(config.cg_share, 1 / 3)


def test_sample_episodes_common_random_numbers():
    alone = sample_episodes([7], P)
    mixed = sample_episodes([3, 7, 11, 7], P)
    for i in (1, 3):
        other = mixed.take(slice(i, i + 1))
        for field in ("z0", "mass", "cg_share", "speed_cap"):
            np.testing.assert_array_equal(getattr(other, field), getattr(alone, field))
    assert not np.array_equal(mixed.z0[0], mixed.z0[1])


def test_sample_episodes_rejects_bad_seeds():
    for bad in ([], [-1], [1.5], [[1, 2]]):
        with pytest.raises(ValueError, match="episode seeds"):
            sample_episodes(bad, P)


FIELDS = ("orderings", "active", "controlling", "next_active", "reward", "z", "v", "tilt", "n_steps",
          "failed", "fail_step", "success", "max_tilt", "mean_tilt", "final_heights", "episode_reward")


@pytest.mark.parametrize("backend", BACKENDS)
def test_simulate_is_bit_for_bit_reproducible(backend):
    seeds = np.arange(30)
    orderings = np.array([HAND_DESIGNED, PUSH_ON_TOP, (4, 3, 2, 1, 0)] * 10)
    a = simulate(orderings, seeds, backend=backend)
    b = simulate(orderings, seeds, backend=backend)
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


@pytest.mark.parametrize("backend", BACKENDS)
def test_simulate_batch_of_orderings_equals_episodes_run_one_by_one(backend):
    orderings = [HAND_DESIGNED, PUSH_ON_TOP, (2, 1, 0, 3, 4), (4, 3, 2, 1, 0), (1, 2, 3, 4, 0), HAND_DESIGNED]
    seeds = [0, 0, 5, 9, 11, 12]
    batch = simulate(np.array(orderings), seeds, backend=backend)
    assert batch.failed.any() and (~batch.failed).any()  # both kinds of episode are in the batch
    for b, (ordering, seed) in enumerate(zip(orderings, seeds)):
        one = simulate(ordering, [seed], backend=backend)
        n = int(one.n_steps[0])
        for field in ("active", "controlling", "next_active", "reward", "n_steps", "failed",
                      "fail_step", "success", "final_heights", "episode_reward"):
            np.testing.assert_array_equal(getattr(batch, field)[b], getattr(one, field)[0],
                                          err_msg=f"{field} of episode {b}")
        np.testing.assert_array_equal(batch.z[b, :n + 1], one.z[0, :n + 1])
        np.testing.assert_array_equal(batch.v[b, :n + 1], one.v[0, :n + 1])
        # tilt is compared to rounding here; exact equality is test_tilt_is_batch_invariant
        np.testing.assert_allclose(batch.tilt[b, :n + 1], one.tilt[0, :n + 1], rtol=1e-12)
        assert batch.max_tilt[b] == pytest.approx(one.max_tilt[0], rel=1e-12)
        assert batch.mean_tilt[b] == pytest.approx(one.mean_tilt[0], rel=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_failed_episode_trajectory_padding_does_not_depend_on_the_batch(backend):
    seed = _first_failing_seed(PUSH_ON_TOP)
    one = simulate(PUSH_ON_TOP, [seed], backend=backend)
    batch = simulate(np.array([PUSH_ON_TOP, HAND_DESIGNED]), [seed, 1], backend=backend)
    assert one.failed[0] and not batch.failed[1]
    np.testing.assert_array_equal(batch.z[0], one.z[0])
    np.testing.assert_array_equal(batch.v[0], one.v[0])


def test_tilt_is_batch_invariant():
    z = np.random.default_rng(0).random((200, 3)) * 3
    together = tilt_degrees(z, P)
    alone = np.array([tilt_degrees(row[None], P)[0] for row in z])
    np.testing.assert_array_equal(together, alone)


@pytest.mark.parametrize("backend", BACKENDS)
def test_simulate_partial_ordering_below_push_more_is_suppressed(backend):
    # push_more is always active: whatever sits below it never controls
    seeds = np.arange(40)
    short = simulate(NO_TILT, seeds, backend=backend)
    long = simulate((2, 1, 0, 3, 4), seeds, backend=backend)
    np.testing.assert_array_equal(short.reward, long.reward)
    np.testing.assert_array_equal(short.z, long.z)
    assert long.controlling.max() <= 2
    assert short.orderings.shape[-1] == 3


@pytest.mark.parametrize("params", [P, P.replace(hurry_up_literal=True), P.replace(delta_z=0.05, delta_v=2.0)],
                         ids=["default", "hurry_up_literal", "dz0.05-dv2"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_simulate_trace_is_consistent_with_behaviours_and_arbitration(params, backend):
    orderings = np.array([HAND_DESIGNED, PUSH_ON_TOP, (3, 4, 1, 2, 0), (4, 3, 2, 1, 0)] * 3)
    seeds = list(range(12))
    trace = simulate(orderings, seeds, params, backend=backend)
    hurry_controlled = 0
    for b in range(len(seeds)):
        n = int(trace.n_steps[b])
        z, v = trace.z[b, :n], trace.v[b, :n]
        lowest, highest = extremes(z)
        obs = {"z": z, "v": v, "tilt": np.repeat(trace.tilt[b, :n, None], 3, axis=1),
               "lowest": lowest, "highest": highest}
        active = activations(obs, params)
        np.testing.assert_array_equal(trace.active[b, :n], active)
        ctrl, nxt = arbitrate(active.reshape(1, n * 3, 5), orderings[b][None])
        np.testing.assert_array_equal(trace.controlling[b, :n], ctrl.reshape(n, 3))
        np.testing.assert_array_equal(trace.next_active[b, :n], nxt.reshape(n, 3))
        behaviour = orderings[b][trace.controlling[b, :n]]
        chosen = np.take_along_axis(commands(obs, params), behaviour[..., None], axis=-1)[..., 0]
        np.testing.assert_allclose(trace.v[b, 1:n + 1], np.clip(chosen, 0, params.v_command_limit))
        speed = np.minimum(trace.v[b, 1:n + 1], sample_episodes([seeds[b]], params).speed_cap)
        np.testing.assert_allclose(trace.z[b, 1:n + 1], z + speed * params.dt)
        hurry_controlled += int((behaviour == lt.HURRY_UP).sum())
    assert hurry_controlled > 0  # the hurry_up command was exercised


@pytest.mark.parametrize("backend", BACKENDS)
def test_simulate_record_modes(backend):
    seeds = np.arange(8)
    full = simulate(HAND_DESIGNED, seeds, record="full", backend=backend)
    trace = simulate(HAND_DESIGNED, seeds, record="trace", backend=backend)
    none = simulate(HAND_DESIGNED, seeds, record="none", backend=backend)
    assert trace.z is None and trace.v is None and trace.tilt is None
    assert none.active is None and none.controlling is None and none.next_active is None
    np.testing.assert_array_equal(trace.controlling, full.controlling)
    for t in (trace, none):
        np.testing.assert_array_equal(t.reward, full.reward)
        np.testing.assert_array_equal(t.episode_reward, full.episode_reward)
        np.testing.assert_array_equal(t.success, full.success)
    with pytest.raises(ValueError, match="'everything'"):
        simulate(HAND_DESIGNED, seeds, record="everything", backend=backend)


@pytest.mark.parametrize("ordering,match", [
    ((2, 4, 4, 1, 0), r"repeats behaviour\(s\) \['slow_down'\]"),
    ((2, 4, 3, 1, 5), r"behaviour index 5 .*out of range \[0, 5\)"),
    ((2, -1), r"behaviour index -1 .*out of range"),
    ((2.5, 0), r"2\.5.* is not an integer"),
    ((0, 1, 2, 3, 4, 0), r"6 layers but there are only 5 behaviours"),
    ("abc", r"orderings must be"),
    (np.array([[0, 1], [1, 0]]), r"orderings must be.*\(2, "),  # 2 orderings for 3 episodes
])
def test_simulate_rejects_bad_orderings(ordering, match):
    with pytest.raises(ValueError, match=match):
        simulate(ordering, [0, 1, 2])


def test_simulate_accepts_behaviour_names():
    names = [BEHAVIOR_NAMES[i] for i in HAND_DESIGNED]
    by_name = simulate(names, [0, 1])
    by_index = simulate(HAND_DESIGNED, [0, 1])
    np.testing.assert_array_equal(by_name.reward, by_index.reward)
    with pytest.raises(ValueError, match=r"unknown behaviour name 'fly'"):
        simulate(["stop_at_goal", "fly"], [0])


@pytest.mark.parametrize("backend", BACKENDS)
def test_simulate_per_robot_orderings(backend):
    seeds = np.arange(6)
    per_robot = np.array([[HAND_DESIGNED, PUSH_ON_TOP, (4, 3, 2, 1, 0)]] * 6)  # (B, 3, m)
    trace = simulate(per_robot, seeds, backend=backend)
    # the same ordering for every robot is the (B, m) form
    same = simulate(np.array([[HAND_DESIGNED] * 3] * 6), seeds, backend=backend)
    np.testing.assert_array_equal(same.reward, simulate(HAND_DESIGNED, seeds, backend=backend).reward)
    # each robot is arbitrated under its own ordering
    for robot in range(3):
        ctrl, nxt = arbitrate(trace.active[:, :, robot].reshape(1, -1, 5), per_robot[0, robot][None])
        live = trace.controlling[:, :, robot] != NO_LAYER
        np.testing.assert_array_equal(trace.controlling[:, :, robot][live], ctrl.reshape(6, -1)[live])
        np.testing.assert_array_equal(trace.next_active[:, :, robot][live], nxt.reshape(6, -1)[live])
    # the robot with push_more on top never obeys anything else
    assert set(np.unique(trace.controlling[:, :, 1])) <= {0, NO_LAYER}
    assert not np.array_equal(trace.reward, same.reward)


# --------------------------------------------------------------------------- calibration
def test_hand_designed_ordering_succeeds_in_at_least_95_percent():
    trace = simulate(HAND_DESIGNED, np.arange(400), record="none")
    assert (trace.success & ~trace.failed).mean() >= 0.95
    assert trace.failed.mean() <= 0.05


def _paired_gap(better, worse, seeds):
    a = simulate(better, seeds, record="none").episode_reward
    b = simulate(worse, seeds, record="none").episode_reward
    d = a - b
    return d.mean(), d.mean() - 1.96 * d.std(ddof=1) / math.sqrt(d.size)


def test_push_more_on_top_scores_clearly_lower_than_hand_designed():
    mean, low = _paired_gap(HAND_DESIGNED, PUSH_ON_TOP, np.arange(400))
    assert low > 0
    assert mean > 1.0  # per-step reward; the hand-designed ordering scores about 0.7
    assert simulate(PUSH_ON_TOP, np.arange(100), record="none").failed.mean() > 0.5


def test_omitting_the_tilt_behaviours_scores_clearly_lower_than_hand_designed():
    mean, low = _paired_gap(HAND_DESIGNED, NO_TILT, np.arange(400))
    assert low > 0 and mean > 0.05


# --------------------------------------------------------------------------- parameters
@pytest.mark.parametrize("changes,match", [
    ({"horizon": 0}, r"horizon .*got 0"),
    ({"horizon": -5}, r"horizon .*got -5"),
    ({"horizon": 2.5}, r"horizon .*got 2\.5"),
    ({"horizon": True}, r"horizon .*got True"),
    ({"dt": 0.0}, r"dt .*got 0\.0"),
    ({"dt": -0.01}, r"dt .*got -0\.01"),
    ({"dt": float("nan")}, r"dt .*got nan"),
    ({"dt": "0.01"}, r"dt .*got '0\.01'"),
    ({"tau0": float("nan")}, r"tau0 .*got nan"),
    ({"v_max": float("inf")}, r"v_max .*got inf"),
    ({"delta_z": -0.1}, r"delta_z .*got -0\.1"),
    ({"tilt_limit": 4.0}, r"tilt_limit \(4\.0\) must exceed tau0 \(5\.0\)"),
    ({"tilt_limit": 5.0}, r"tilt_limit \(5\.0\) must exceed tau0 \(5\.0\)"),
    ({"tilt_limit": float("nan")}, r"tilt_limit .*got nan"),
    ({"mass_range": (1.0, 0.5)}, r"mass_range .*\(1\.0, 0\.5\)"),
    ({"mass_range": (float("nan"), 1.0)}, r"mass_range .*nan"),
    ({"cg_spread": 1.5}, r"cg_spread .*got 1\.5"),
    ({"load_slowdown": 2.0}, r"load_slowdown=2\.0.*could not move"),
])
def test_lifting_params_validation_names_the_bad_value(changes, match):
    with pytest.raises(ValueError, match=match):
        LiftingParams(**changes)
    with pytest.raises(ValueError, match=match):
        P.replace(**changes)


def test_lifting_params_replace():
    q = P.replace(horizon=50, delta_z=0.05)
    assert (q.horizon, q.delta_z) == (50, 0.05)
    assert (P.horizon, P.delta_z) == (200, 0.2)
    assert q.replace(horizon=200, delta_z=0.2) == P
    assert LiftingParams(delta_z=0.0).delta_z == 0.0  # delta_z may be 0
    with pytest.raises(TypeError, match=r"unknown lifting parameter\(s\) \['bogus'\]"):
        P.replace(bogus=1)


def test_lifting_params_to_dict_round_trip():
    q = LiftingParams(**P.to_dict())
    assert q == P
    simulate(HAND_DESIGNED, [0], q, record="none")


@pytest.mark.parametrize("changes, match", [
    ({"hurry_up_literal": "no"}, "hurry_up_literal must be True or False"),
    ({"dt": True}, "dt must be a finite number > 0"),
    ({"mass_range": (0.5,)}, r"mass_range must be a pair"),
    ({"mass_range": (1.0, 0.5)}, r"mass_range must be \(lo, hi\)"),
])
def test_lifting_params_reject_wrong_types(changes, match):
    with pytest.raises(ValueError, match=match):
        P.replace(**changes)


def test_simulate_returns_the_episode_batch_itself_with_outcomes_that_are_its_fields():
    """One result from the simulator to the Trace: no container copies the arrays."""
    from ppssa_envs.core.task import EpisodeBatch, RelabelledTask
    from ppssa_envs.lifting.task import LiftingTask

    task = LiftingTask(horizon=40)
    result = task.run(np.array([HAND_DESIGNED, HAND_DESIGNED[::-1]]), np.array([5, 6]), record="full")
    assert isinstance(result, lt.LiftingEpisodes) and isinstance(result, EpisodeBatch)
    assert list(result.outcome) == list(lt.OUTCOME_SCHEMA)
    for name, values in result.outcome.items():
        assert values is getattr(result, name)
    direct = lt.simulate(np.array([HAND_DESIGNED, HAND_DESIGNED[::-1]]), np.array([5, 6]), task.params)
    assert all(np.array_equal(getattr(result, k), getattr(direct, k)) for k in lt.RESULT_FIELDS
               if getattr(direct, k) is not None)
    trace = result.trace(1)
    assert trace.n_steps == result.n_steps[1] and np.shares_memory(trace.reward, result.reward)
    relabelled = RelabelledTask(task, [4, 3, 2, 1, 0]).run(np.array([[0, 1, 2, 3, 4]]), np.array([5]), record="full")
    assert isinstance(relabelled, lt.LiftingEpisodes) and relabelled.z is not None  # extras kept
    assert relabelled.outcome["success"] is relabelled.success
