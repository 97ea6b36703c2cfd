"""Behaviour trees: a PPSSA layer ordering is the order of a priority ``Selector`` (a ``Fallback``).

A behaviour tree whose root is a ``Selector`` of ``Sequence(condition, action)`` children acts
exactly like a PPSSA (paper (1)-(3)): the Selector ticks its children top first, a child whose
condition fails fails at once and the next one is tried, and the first child whose condition
succeeds runs its action — the highest active layer controls. Learning the PPSSA's ordering is
learning the order of the Selector's children. Both directions, with ``py_trees`` (extra ``bt``;
imported only when used):

* **tree -> task**: :func:`priority_selector` builds such a tree from behaviours (name, condition,
  action) with this module's :func:`condition` / :func:`action` leaves (ordinary ``py_trees``
  behaviours that read the observation from, and write the action to, the blackboard; the tree
  can be ticked as any py_trees tree, :func:`tick`); :func:`behavior_task_from_tree` turns a
  tree of that shape into a :class:`~ppssa_envs.core.behavior_task.BehaviorTask` on an env, the
  Selector's children its behaviours (any leaves with a ``predicate(observation)`` /
  ``act(observation)`` method do).
* **ordering -> tree**: :func:`tree_from_ordering` gives the learned ordering back as a py_trees
  Selector, :func:`behaviortree_cpp_xml` as BehaviorTree.CPP XML (format 4, a ``Fallback`` of
  ``Sequence``\\s: the format Nav2 and other ROS 2 stacks load), and
  :func:`ordering_from_behaviortree_cpp_xml` reads such a file back.

A Selector ends when a condition succeeds; a PPSSA evaluates every behaviour's activation on every
step (its trace records them all). The two pick the same controlling behaviour as long as the
conditions have no side effects. With fewer layers than behaviours (``m < n``) the tree has ``m``
children; when no condition holds the Selector fails, where a BehaviorTask sends its
``default_action``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from collections.abc import Callable, Sequence
from functools import lru_cache
from typing import Any

__all__ = ["BT_INSTALL", "action", "behavior_task_from_tree", "behaviortree_cpp_xml", "condition",
           "ordering_from_behaviortree_cpp_xml", "priority_selector", "tick", "tree_from_ordering"]

BT_INSTALL = 'pip install "ppssa[bt]" (py_trees)'
OBSERVATION_KEY, ACTION_KEY = "/ppssa/observation", "/ppssa/action"


def _py_trees():
    try:
        import py_trees
    except ImportError as error:
        raise ImportError(f"ppssa_envs.core.behavior_trees needs py_trees: {BT_INSTALL} ({error})") from None
    return py_trees


@lru_cache(maxsize=None)
def _leaf_classes() -> tuple[type, type]:
    py_trees = _py_trees()
    Status, Access = py_trees.common.Status, py_trees.common.Access

    class Condition(py_trees.behaviour.Behaviour):
        """SUCCESS when ``predicate(observation)`` holds for the blackboard's observation, else FAILURE."""

        def __init__(self, name: str, predicate: Callable[[Any], bool]) -> None:
            super().__init__(name)
            self.predicate = predicate
            self.blackboard = self.attach_blackboard_client(name=f"{name} (condition)")
            self.blackboard.register_key(OBSERVATION_KEY, access=Access.READ)

        def update(self):
            observation = self.blackboard.get(OBSERVATION_KEY)
            return Status.SUCCESS if bool(self.predicate(observation)) else Status.FAILURE

    class Action(py_trees.behaviour.Behaviour):
        """Writes ``act(observation)`` to the blackboard's action; SUCCESS."""

        def __init__(self, name: str, act: Callable[[Any], Any]) -> None:
            super().__init__(name)
            self.act = act
            self.blackboard = self.attach_blackboard_client(name=f"{name} (action)")
            self.blackboard.register_key(OBSERVATION_KEY, access=Access.READ)
            self.blackboard.register_key(ACTION_KEY, access=Access.WRITE)

        def update(self):
            self.blackboard.set(ACTION_KEY, self.act(self.blackboard.get(OBSERVATION_KEY)))
            return Status.SUCCESS

    return Condition, Action


def condition(name: str, predicate: Callable[[Any], bool]):
    """A py_trees condition leaf: SUCCESS when ``predicate(observation)`` holds."""
    return _leaf_classes()[0](name, predicate)


def action(name: str, act: Callable[[Any], Any]):
    """A py_trees action leaf: writes ``act(observation)`` as the tree's action; SUCCESS."""
    return _leaf_classes()[1](name, act)


def priority_selector(behaviors: Sequence[Any], name: str = "ppssa"):
    """A py_trees ``Selector`` (no memory) of one ``Sequence(condition, action)`` per behaviour,
    in the given order (top priority first). ``behaviors``: :class:`~ppssa_envs.core.behavior_task.Behavior`
    objects or ``(name, is_active, act)`` tuples."""
    py_trees = _py_trees()
    children = []
    for behavior in behaviors:
        label, is_active, act = _behavior_parts(behavior)
        children.append(py_trees.composites.Sequence(label, memory=False, children=[
            condition(f"{label}_active", is_active), action(label, act)]))
    return py_trees.composites.Selector(name, memory=False, children=children)


def _behavior_parts(behavior: Any) -> tuple[str, Callable, Callable]:
    if isinstance(behavior, tuple) and len(behavior) == 3:
        return behavior
    if all(hasattr(behavior, a) for a in ("name", "is_active", "act")):
        return behavior.name, behavior.is_active, behavior.act
    raise ValueError(f"a behaviour is a Behavior or a (name, is_active, act) tuple, got {behavior!r}")


def _selector_behaviors(tree: Any) -> list[tuple[str, Callable, Callable]]:
    """(name, predicate, act) of each child of a Selector of Sequence(condition, action), in order."""
    py_trees = _py_trees()
    root = getattr(tree, "root", tree)  # a py_trees BehaviourTree or its root
    if not isinstance(root, py_trees.composites.Selector):
        raise ValueError(f"the tree's root must be a py_trees Selector of Sequence(condition, action) children, "
                         f"got {type(root).__name__} {getattr(root, 'name', '')!r}")
    behaviors = []
    for child in root.children:
        leaves = getattr(child, "children", [])
        if not isinstance(child, py_trees.composites.Sequence) or len(leaves) != 2 \
                or not callable(getattr(leaves[0], "predicate", None)) or not callable(getattr(leaves[1], "act", None)):
            raise ValueError(f"child {child.name!r} of Selector {root.name!r} must be a Sequence of a condition "
                             "(a leaf with predicate(observation)) and an action (a leaf with act(observation)), "
                             "e.g. made by priority_selector()")
        behaviors.append((child.name, leaves[0].predicate, leaves[1].act))
    names = [b[0] for b in behaviors]
    if len(set(names)) != len(names):
        raise ValueError(f"the Selector's children need distinct names, got {names}")
    return behaviors


def behavior_task_from_tree(env: Any, tree: Any, **task_kwargs: Any):
    """A :class:`~ppssa_envs.core.behavior_task.BehaviorTask` on ``env`` whose behaviours are the
    children of ``tree``'s root Selector (behaviour ``k`` = child ``k``; the tree's own order is
    ``tuple(range(n))``); ``task_kwargs`` go to ``BehaviorTask`` (``name``, ``horizon``, ...)."""
    from ppssa_envs.core.behavior_task import Behavior, BehaviorTask

    behaviors = [Behavior(name, predicate, act) for name, predicate, act in _selector_behaviors(tree)]
    return BehaviorTask(env, behaviors, **task_kwargs)


def _ordered_names(source: Any, ordering: Sequence[int]) -> list[str]:
    from ppssa_envs.core.orderings import validate_ordering

    names = list(getattr(source, "behavior_names", source))
    return [names[b] for b in validate_ordering(ordering, len(names), len(ordering))]


def tree_from_ordering(tree_or_behaviors: Any, ordering: Sequence[int], name: str = "ppssa"):
    """The Selector with its children in ``ordering`` (top first): ``tree_or_behaviors`` is a tree
    as :func:`behavior_task_from_tree` takes, or the behaviours :func:`priority_selector` takes."""
    py_trees = _py_trees()
    root = getattr(tree_or_behaviors, "root", tree_or_behaviors)
    if isinstance(root, py_trees.behaviour.Behaviour):
        behaviors = _selector_behaviors(root)
    else:
        behaviors = [_behavior_parts(b) for b in tree_or_behaviors]
    chosen = _ordered_names([b[0] for b in behaviors], ordering)
    by_name = {b[0]: b for b in behaviors}
    return priority_selector([by_name[label] for label in chosen], name=name)


def tick(tree: Any, observation: Any) -> Any:
    """Tick ``tree`` once on ``observation`` and return the action its controlling behaviour
    wrote (``None`` when no condition held: the Selector failed)."""
    py_trees = _py_trees()
    board = py_trees.blackboard.Client(name="ppssa tick")
    board.register_key(OBSERVATION_KEY, access=py_trees.common.Access.WRITE)
    board.register_key(ACTION_KEY, access=py_trees.common.Access.WRITE)
    board.set(OBSERVATION_KEY, observation)
    board.set(ACTION_KEY, None)
    root = getattr(tree, "root", tree)
    root.tick_once()
    return board.get(ACTION_KEY)


def behaviortree_cpp_xml(behavior_names: Sequence[str] | Any, ordering: Sequence[int], tree_id: str = "PPSSA",
                         condition_suffix: str = "_active") -> str:
    """The ordering as a BehaviorTree.CPP (format 4) tree: a ``Fallback`` of one
    ``Sequence(Condition, Action)`` per layer, top first, and a ``TreeNodesModel`` declaring the
    leaves (behaviour ``b``: action ID ``name``, condition ID ``name + condition_suffix``).
    ``behavior_names``: the names, or a task with ``behavior_names``."""
    names = _ordered_names(behavior_names, ordering)
    for label in names:
        if not (label + condition_suffix).isidentifier() or not label.isidentifier():
            raise ValueError(f"behaviour name {label!r} is not a valid BehaviorTree.CPP node ID (an identifier)")
    root = ElementTree.Element("root", BTCPP_format="4", main_tree_to_execute=tree_id)
    tree = ElementTree.SubElement(root, "BehaviorTree", ID=tree_id)
    fallback = ElementTree.SubElement(tree, "Fallback", name="ppssa_ordering")
    for label in names:
        sequence = ElementTree.SubElement(fallback, "Sequence", name=label)
        ElementTree.SubElement(sequence, "Condition", ID=label + condition_suffix)
        ElementTree.SubElement(sequence, "Action", ID=label)
    model = ElementTree.SubElement(root, "TreeNodesModel")
    for label in names:
        ElementTree.SubElement(model, "Condition", ID=label + condition_suffix)
        ElementTree.SubElement(model, "Action", ID=label)
    ElementTree.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ElementTree.tostring(root, encoding="unicode") + "\n"


def ordering_from_behaviortree_cpp_xml(xml: str, behavior_names: Sequence[str] | Any) -> tuple[int, ...]:
    """The ordering a :func:`behaviortree_cpp_xml` tree holds: the main tree's ``Fallback``
    children, by ``Sequence`` name (or, lacking one, its ``Action`` ID), as indices into
    ``behavior_names`` (or a task's ``behavior_names``). A tree of another shape is refused."""
    names = list(getattr(behavior_names, "behavior_names", behavior_names))
    try:
        root = ElementTree.fromstring(xml)
    except ElementTree.ParseError as error:
        raise ValueError(f"not a BehaviorTree.CPP XML document: {error}") from None
    trees = {t.get("ID"): t for t in root.findall("BehaviorTree")}
    main = trees.get(root.get("main_tree_to_execute")) if root.get("main_tree_to_execute") else None
    if main is None and len(trees) == 1:
        main = next(iter(trees.values()))
    if main is None or len(main) != 1 or main[0].tag != "Fallback":
        raise ValueError("the main BehaviorTree must hold exactly one Fallback (a PPSSA ordering)")
    ordering = []
    for child in main[0]:
        actions = [leaf.get("ID") for leaf in child if leaf.tag == "Action"]
        label = child.get("name") or (actions[0] if actions else None)
        if child.tag != "Sequence" or label not in names:
            raise ValueError(f"Fallback child <{child.tag} name={label!r}> is not a Sequence of a behaviour in {names}")
        ordering.append(names.index(label))
    if len(set(ordering)) != len(ordering) or not ordering:
        raise ValueError(f"the Fallback must list distinct behaviours, got {[names[b] for b in ordering]}")
    return tuple(ordering)
