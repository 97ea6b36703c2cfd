"""The PPSSA benchmark CLI, run from a checkout as ``python -m benchmarks <command>``.

Commands (``python -m benchmarks --help``; the registry is :data:`benchmarks.__main__.COMMANDS`):

* ``rank`` — the exhaustive ranking of every ordering of a task on common random episodes (the
  oracle, :mod:`benchmarks.oracle`), with the task's calibration checks (``docs/design.md`` §8);
* ``throughput`` — env-steps/s of the PettingZoo env and robot-steps/s of the batch simulator;
* ``reproduce`` — the paper's experiment (Fig. 3-5): ZO and FO learning the lifting hierarchy,
  with the sensitivity of the results to the choices the paper leaves open;
* ``synthetic`` — synthetic instances with exact values, up to 20 behaviours;
* ``compare`` — every registered learner at equal budgets of episodes of a task;
* ``flat`` — PPO end to end and PPO arbiters against the fixed orderings;
* ``direct_ppo`` — PPO on LunarLander's own actions, the reference for the architecture learners;
* ``executor_speedup`` — the same learning runs on the local executor and on Ray.

Every command takes one pipeline for every task (the hooks of :class:`ppssa_envs.core.task.Task`)
and one convention for its options (a frozen config dataclass; ``--runs``, ``--oracle-episodes``,
``--seed``, ``--cache-dir`` mean the same everywhere: ``docs/design.md`` §8). Beside the command
modules: :mod:`benchmarks.options` (the shared options and the learner seed),
:mod:`benchmarks.ledger` (compare's resumable ledger), :mod:`benchmarks.metrics` and
:mod:`benchmarks.report` (compare's metrics, table and plots), :mod:`benchmarks.stats`,
:mod:`benchmarks.executor` and :mod:`benchmarks.common`.

Every command writes plain files (CSV, JSON, Markdown, PNG) into its ``--out`` folder. The
learners, the learning loop and the tasks are the library's (``ppssa_envs``, ``ppssa_learners``);
this package holds only the commands and what only they need. Importing it imports nothing
heavy; each command module is imported only when used.
"""
