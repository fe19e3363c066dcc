"""``armtrack kinematics``: the stage, in one small module per concept.

- :mod:`.run`: :func:`kinematics_file`, the stage's one path from a source to the arm's file;
- :mod:`.feed`: what it reads, brought to the upper arm's stamps a block at a time;
- :mod:`.joint`: the joint (axes, filter, centre, mounts) in passes over the blocks;
- :mod:`.pose`: the mounts from a still calibration pose;
- :mod:`.write`: the arm's topics, a block at a time, and the tables.
"""

from armtrack.pipeline.kinematics.run import ALIGN, JOINT_FITS, KinematicsReport, kinematics_file

__all__ = ["ALIGN", "JOINT_FITS", "KinematicsReport", "kinematics_file"]
