"""The reproduction report: the paper's numbers beside ours and the paper's claims tested.

- :mod:`.paper_numbers` (+ ``paper_numbers.json``): the paper's numbers as data.
- :mod:`.bootstrap_stats`: the claims' statistics from per-stratum sums, resampled.
- :mod:`.claims`: claims (a)-(e) as differences between planners with bootstrap intervals.
- :mod:`.compare_paper`: our metric beside each paper number, per protocol.
- :mod:`.report`: reads run folders strictly and writes it all
  (``python -m cotograsp_gym.benchmarks.reproduction OUT RUN_DIR ...``).
"""
