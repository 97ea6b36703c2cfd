"""Architecture learners for PPSSA: the paper's zero-order (``"zo"``) and first-order (``"fo"``)
learners, plain bandits and library baselines, behind one interface
(:class:`~ppssa_learners.common.base.Learner`) and one registry by name (:mod:`ppssa_learners.common.registry`).

    >>> import ppssa_learners
    >>> learner = ppssa_learners.make("zo", n_behaviors=5, seed=0)
    >>> ordering = learner.propose()

:func:`~ppssa_learners.common.loop.run_learning` runs many learners against a task in lockstep.
"""

# importing these registers the built-ins, in the order the benchmarks list them (SB3 and Optuna
# import their libraries only when a learner is made)
from ppssa_learners.decomposition import zero_order, first_order  # noqa: F401,I001
from ppssa_learners.trace import learner as _trace_learner  # noqa: F401
from ppssa_learners.baselines import bandits  # noqa: F401
from ppssa_learners.decomposition import semi_bandits  # noqa: F401  (built on the ZO/FO learners)
from ppssa_learners.trace import empirical_bayes as _trace_eb  # noqa: F401  (built on the semi-bandits)
from ppssa_learners.baselines import optuna_search, sb3_baselines  # noqa: F401
from ppssa_learners.common.base import Learner
from ppssa_learners.common.loop import LearningResult, episode_seed_table, run_learning
from ppssa_learners.common.registry import LearnerSpec, available, make, register, spec

__all__ = ["Learner", "LearnerSpec", "LearningResult", "available", "episode_seed_table", "make", "register",
           "run_learning", "spec"]
