"""Grasps that come from outside: our grasp file format, the importers of the field's public
formats, and the in-memory table they all produce (:class:`GraspTable`).

Everything that reads a grasp file produces a :class:`GraspTable` in our conventions (palm
pose of the hand's palm body in the object frame, joints in the hand's joint order, radians);
the ``score`` command and :func:`cotograsp_gym.score` consume it. Loading never executes code
from a file.
"""

from cotograsp_gym.grasp_files.table import GraspTable, ObjectRef

__all__ = ["GraspTable", "ObjectRef"]
