"""Behaviour trees both ways: a py_trees Selector of (condition, action) children as a
BehaviorTask, its order learned on CartPole, and the learned ordering written back as a py_trees
tree and as BehaviorTree.CPP XML (a Fallback) that reads back to the same ordering."""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree

import gymnasium as gym
import numpy as np
import pytest

import ppssa_envs  # noqa: F401
import ppssa_learners
from ppssa_envs.core.behavior_task import Behavior
from ppssa_envs.core.ppssa import arbitrate

py_trees = pytest.importorskip("py_trees")
from ppssa_envs.core import behavior_trees as bt  # noqa: E402


def falling(o):  # the README's CartPole behaviours
    return o[2] + 0.5 * o[3]


BEHAVIORS = [  # deliberately in a bad order: the always-active one on top
    Behavior("recenter", lambda o: True, lambda o: int(o[0] < 0)),
    Behavior("catch_left", lambda o: falling(o) < -0.02, lambda o: 0),
    Behavior("catch_right", lambda o: falling(o) > 0.02, lambda o: 1),
]


def observations(n: int = 200) -> np.ndarray:
    return np.random.default_rng(0).normal(0, [1.0, 1.0, 0.1, 0.5], size=(n, 4))


def ppssa_action(ordering, o):
    """The action of the PPSSA ``ordering`` (paper (1)-(3)) on observation ``o``."""
    active = np.array([[b.is_active(o) for b in BEHAVIORS]])
    layer = int(arbitrate(active, np.asarray(ordering))[0][0])
    return BEHAVIORS[ordering[layer]].act(o)


def test_a_selector_ticks_like_the_ppssa_of_its_order():
    tree = bt.priority_selector(BEHAVIORS)
    assert isinstance(tree, py_trees.composites.Selector)
    assert [c.name for c in tree.children] == ["recenter", "catch_left", "catch_right"]
    reordered = bt.tree_from_ordering(tree, (2, 1, 0))
    for o in observations():
        assert bt.tick(tree, o) == int(o[0] < 0)  # recenter on top always controls
        f = falling(o)
        assert bt.tick(reordered, o) == (1 if f > 0.02 else 0 if f < -0.02 else int(o[0] < 0)) == ppssa_action((2, 1, 0), o)


def test_the_tree_becomes_a_task_its_order_is_learned_and_exported():
    tree = bt.priority_selector(BEHAVIORS, name="cartpole")
    task = bt.behavior_task_from_tree("CartPole-v1", tree, name="cartpole_tree", horizon=200)
    assert task.behavior_names == ("recenter", "catch_left", "catch_right")
    # the tree's own order is (0, 1, 2): recenter on top, the pole falls at once
    tree_value = task.run(np.array([(0, 1, 2)] * 5), np.arange(5), record="none").episode_reward.mean()
    meta = gym.make("ppssa/ArchitectureSelection-v1", task=task)
    # UCB1: with the always-active behaviour numbered first, fo's (22) puts it on top at 30 episodes
    # (the README's caution about all-positive rewards); this test is about the tree round trip
    learner = ppssa_learners.make("ucb1", n_behaviors=task.n_behaviors, seed=0)
    meta.reset(seed=0)
    for _ in range(30):
        ordering = learner.propose()
        _, reward, _, _, info = meta.step(meta.unwrapped.encode_ordering(ordering))
        learner.learn(ordering, reward, info)
    learned = learner.greedy()
    assert learned[-1] == task.behavior_names.index("recenter")  # the always-active one at the bottom
    learned_value = task.run(np.array([learned] * 5), np.arange(5), record="none").episode_reward.mean()
    assert learned_value > 0.9 > 0.5 > tree_value

    # back to py_trees: the learned Selector ticks as the learned PPSSA
    exported = bt.tree_from_ordering(tree, learned)
    assert [c.name for c in exported.children] == [task.behavior_names[b] for b in learned]
    for o in observations():
        assert bt.tick(exported, o) == ppssa_action(learned, o)

    # and to BehaviorTree.CPP XML: a Fallback of Sequence(Condition, Action), read back to the same order
    xml = bt.behaviortree_cpp_xml(task, learned)
    root = ElementTree.fromstring(xml)
    assert root.tag == "root" and root.get("BTCPP_format") == "4"
    fallback = root.find("BehaviorTree[@ID='PPSSA']/Fallback")
    assert [s.get("name") for s in fallback.findall("Sequence")] == [task.behavior_names[b] for b in learned]
    assert [[leaf.tag for leaf in s] for s in fallback] == [["Condition", "Action"]] * 3
    assert {e.get("ID") for e in root.find("TreeNodesModel")} == {
        *task.behavior_names, *(f"{n}_active" for n in task.behavior_names)}
    assert bt.ordering_from_behaviortree_cpp_xml(xml, task) == learned


def test_fewer_layers_give_a_shorter_fallback():
    names = ("a", "b", "c", "d")
    xml = bt.behaviortree_cpp_xml(names, (3, 1))
    assert bt.ordering_from_behaviortree_cpp_xml(xml, names) == (3, 1)


def test_trees_of_another_shape_are_refused():
    with pytest.raises(ValueError, match="root must be a py_trees Selector"):
        bt.behavior_task_from_tree("CartPole-v1", py_trees.composites.Sequence("s", memory=False))
    odd = py_trees.composites.Selector("root", memory=False, children=[py_trees.behaviours.Success("x")])
    with pytest.raises(ValueError, match="child 'x' of Selector 'root' must be a Sequence of a condition"):
        bt.behavior_task_from_tree("CartPole-v1", odd)
    with pytest.raises(ValueError, match="exactly one Fallback"):
        bt.ordering_from_behaviortree_cpp_xml('<root BTCPP_format="4"><BehaviorTree ID="T"><Sequence/>'
                                              "</BehaviorTree></root>", ("a",))
    with pytest.raises(ValueError, match="not a Sequence of a behaviour"):
        bt.ordering_from_behaviortree_cpp_xml(bt.behaviortree_cpp_xml(("a", "b"), (0, 1)), ("a", "c"))
    with pytest.raises(ValueError, match="not a BehaviorTree.CPP XML document"):
        bt.ordering_from_behaviortree_cpp_xml("<root", ("a",))
    with pytest.raises(ValueError, match="not a valid BehaviorTree.CPP node ID"):
        bt.behaviortree_cpp_xml(("go fast", "b"), (0, 1))
    with pytest.raises(ValueError):
        bt.behaviortree_cpp_xml(("a", "b"), (0, 0))


def test_the_docs_show_the_xml_the_code_writes():
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "behavior_trees.md").read_text(encoding="utf-8")
    shown = re.search(r"```xml\n(.*?)```", text, flags=re.S).group(1)
    assert shown == bt.behaviortree_cpp_xml(("recenter", "catch_left", "catch_right"), (2, 1, 0))
