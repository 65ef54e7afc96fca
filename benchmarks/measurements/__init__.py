"""Timing and behaviour measurements of single parts (``bench_*.py``, each a script:
``python benchmarks/measurements/bench_score.py``). None is part of the test suite: wall-clock
numbers depend on the machine; the numbers quoted in the docs name the script that made them.
"""
