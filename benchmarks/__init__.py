"""The benchmark harness and its measurements (a package: ``from benchmarks import run``).

- :mod:`cotograsp_gym.benchmarks.run`: the harness (planners x hands x objects x topologies, scored in
  ``CoToGrasp-v1``); ``python benchmarks/run.py`` or ``python -m cotograsp_gym.benchmarks.run``.
- :mod:`cotograsp_gym.benchmarks.run_folder`: the run folder (``episodes.jsonl.gz`` or an older run's ``episodes.jsonl``, the lock, ``--resume``).
- :mod:`cotograsp_gym.benchmarks.report`: the report of a run folder (tables, CSVs, plots), with
  :mod:`cotograsp_gym.benchmarks.report_tables`, :mod:`cotograsp_gym.benchmarks.report_plots` and
  :mod:`cotograsp_gym.benchmarks.report_format`.
- ``bench_*.py``: timing and behaviour measurements of single parts (see ``README.md`` here).
"""
