"""The harness's parts below the ``run`` command (``benchmarks/run.py``).

- :mod:`.run_folder`: a run folder's records (either layout), its lock, what a resume may change.
- :mod:`.convert_records`: converts a run folder to the compact layout, a re-scoring to the
  difference form (``python benchmarks/harness/convert_records.py FOLDER``).
"""
