"""The command line of cotograsp-gym (one entry point, so no library module imports its CLI).

    python -m cotograsp_gym hands list | show HAND --out FILE.png [--pose open] [--kind dense]
    python -m cotograsp_gym objects list [SET] | show ID [--out FILE.png] | build-cache SET ...
    python -m cotograsp_gym score GRASPS [--format auto] [--protocol paper] [--out DIR] ...
    python -m cotograsp_gym export (--run DIR --episode-key KEY | --grasp FILE --hand H --object ID) --out FILE

``hands`` is :func:`cotograsp_gym.hands.figures.main`, ``objects`` is
:func:`cotograsp_gym.objects.figures.main`, ``score`` is
:func:`cotograsp_gym.benchmarks.score.main` (also the ``cotograsp-score`` script), ``export``
is :func:`cotograsp_gym.grasp_files.export_command.main` (a grasp's robot waypoints); each
prints its own ``--help``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

COMMANDS = ("hands", "objects", "score", "export")
USAGE = "usage: python -m cotograsp_gym {hands,objects,score,export} ... (each takes --help)"


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch ``argv`` (default ``sys.argv[1:]``) to the hands, objects, score or export command line."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        print(USAGE, file=sys.stderr)
        return 2
    if argv[0] == "hands":
        from cotograsp_gym.hands.figures import main as command
    elif argv[0] == "score":
        from cotograsp_gym.benchmarks.score import main as command
    elif argv[0] == "export":
        from cotograsp_gym.grasp_files.export_command import main as command
    else:
        from cotograsp_gym.objects.figures import main as command
    return command(argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
