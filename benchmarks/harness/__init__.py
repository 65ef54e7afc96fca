"""The harness's parts below the ``run`` command (``benchmarks/run.py``, which parses the
arguments, runs the units and writes the report).

- :mod:`.episodes`: the run's episodes and its units of work (planner, hand, object), with
  per-episode seeds.
- :mod:`.units`: running a unit (one ``plan_unit`` call, one scored batch) in this process,
  a spawned pool or Ray.
- :mod:`.object_specs`: what ``--objects`` names (sets, folders of meshes, ids).
- :mod:`.manifest`: the run folder's ``manifest.json``.
- :mod:`.run_folder`: a run folder's records (either layout), its lock, what a resume may change.
- :mod:`.convert_records`: converts a run folder to the compact layout, a re-scoring to the
  difference form (``python benchmarks/harness/convert_records.py FOLDER``).
"""
