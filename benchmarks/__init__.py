"""The PPSSA benchmark CLI, run from a checkout as ``python -m benchmarks <command>``.

Commands (see ``python -m benchmarks --help``; the registry is
:data:`benchmarks.__main__.COMMANDS`):

* ``rank`` — the exhaustive ranking of every ordering (the oracle, :mod:`benchmarks.oracle`),
  with the calibration checks of DESIGN §3;
* ``throughput`` — env-steps/s of the PettingZoo env and robot-steps/s of the batch simulator.

Every command writes plain files (CSV, JSON, Markdown, PNG) into its ``--out`` folder.
Importing this package imports nothing heavy; each command module is imported only when used.
"""
