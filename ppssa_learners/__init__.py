"""Architecture learners for PPSSA: the paper's zero-order (``"zo"``) and first-order (``"fo"``)
learners, behind one interface (:class:`~ppssa_learners.base.Learner`) and a registry by name.

    >>> import ppssa_learners
    >>> learner = ppssa_learners.make("zo", n_behaviors=5, seed=0)
    >>> ordering = learner.propose()
"""

from ppssa_learners import first_order, zero_order  # noqa: F401  (register the built-ins)
from ppssa_learners import bandits, optuna_search  # noqa: F401  (register the bandits and "optuna"; optuna is imported lazily)
from ppssa_learners.base import Learner
from ppssa_learners.registry import available, make, register

__all__ = ["Learner", "available", "make", "register"]
