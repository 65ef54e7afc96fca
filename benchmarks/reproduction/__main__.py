"""``python -m cotograsp_gym.benchmarks.reproduction OUT RUN_DIR ...``: the reproduction report."""

from cotograsp_gym.benchmarks.reproduction.report import main

raise SystemExit(main())
