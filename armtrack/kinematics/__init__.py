"""The two-link arm from the segments' orientations: positions, joint angles, sensor-to-segment alignment.
"""

from armtrack.kinematics.positions import ArmKinematics, arm_kinematics
from armtrack.kinematics.joint_angles import JointAngles, joint_angles
from armtrack.kinematics.alignment import Alignment, align
from armtrack.kinematics.elbow_constraint import apply_heading_correction, forearm_heading_correction

__all__ = [
    "ArmKinematics", "arm_kinematics", "JointAngles", "joint_angles", "Alignment", "align",
    "apply_heading_correction", "forearm_heading_correction",
]
