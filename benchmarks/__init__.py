"""The PPSSA benchmark CLI, run from a checkout as ``python -m benchmarks <command>``.

Commands (``python -m benchmarks --help``; the registry is :data:`benchmarks.__main__.COMMANDS`):

* ``rank`` — the exhaustive ranking of every ordering on common random episodes (the oracle,
  :mod:`benchmarks.oracle`), with the calibration checks of ``docs/design.md`` §3;
* ``throughput`` — env-steps/s of the PettingZoo env and robot-steps/s of the batch simulator;
* ``reproduce`` — the paper's experiment (Fig. 3-5): ZO and FO learning the lifting hierarchy,
  with the sensitivity of the results to the choices the paper leaves open;
* ``synthetic`` — synthetic instances with exact values, up to 20 behaviours;
* ``compare`` — every registered learner at equal budgets of lifting episodes.

Every command writes plain files (CSV, JSON, Markdown, PNG) into its ``--out`` folder. The
learners, the learning loop and the tasks are the library's (``ppssa_envs``, ``ppssa_learners``);
this package holds only the commands and what only they need. Importing it imports nothing
heavy; each command module is imported only when used.
"""
