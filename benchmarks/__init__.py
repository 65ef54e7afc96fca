"""The benchmark harness, its report, the paper's reproduction, re-scoring and measurements.

- :mod:`cotograsp_gym.benchmarks.run`: the harness (planners x hands x objects x topologies,
  scored in ``CoToGrasp-v1``); ``python benchmarks/run.py`` or ``cotograsp-run``.
- :mod:`cotograsp_gym.benchmarks.score`: grasps made elsewhere scored into a run folder
  (``cotograsp-score``).
- :mod:`cotograsp_gym.benchmarks.report`: the report of a run folder (``cotograsp-report``).
- :mod:`cotograsp_gym.benchmarks.harness`: run folders (records in either layout, the lock,
  resume) and their layout conversion.
- :mod:`cotograsp_gym.benchmarks.reporting`: the report's tables, plots, formatting, gallery.
- :mod:`cotograsp_gym.benchmarks.reproduction`: the paper's numbers, claims and comparison.
- :mod:`cotograsp_gym.benchmarks.rescoring`: the same grasps judged again, merged runs,
  compliance by stage.
- :mod:`cotograsp_gym.benchmarks.measurements`: ``bench_*.py`` timing and behaviour scripts.
"""
